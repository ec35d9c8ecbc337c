//! The in-process fleet: one [`PlantTick`] and one controller per robot in one loop,
//! sampled-data as on a real robot. Both runs here are drivers of the protocol types of
//! [`formation_core::protocol`] — the same code the `agent` and `simulator` processes run —
//! and add only the loop.
//!
//! [`run`] (no faults), at tick k (t_k = k·T_c):
//! 1. every robot senses its own (q, q̇)(t_k) and reads b_i(t_k), J(t_k), J̇, J̈;
//! 2. every robot computes the data it shares, (r̄, dr̄, s̄)(t_k);
//! 3. every [`AgentStep`] runs once with its in-neighbours' data of tick k (`same-tick`) or of
//!    tick k-1 (`previous-tick`, the lockstep fleet's pattern; tick 0 uses tick 0), read from
//!    the graph in force;
//! 4. the plant holds each torque (after its torque limit) over [t_k, t_{k+1}) and integrates
//!    every arm with its true θ_i (RK4 sub-steps or Dormand-Prince).
//!
//! That loop allocates nothing: every buffer is sized before the first tick.
//!
//! [`run_relayed`] is the in-process twin of a lockstep fleet: [`AgentMachine`]s, the chaos
//! proxy's [`LockstepRelay`] and the plant links, wired as the processes are.

use crate::parallel::{Robots, Workers};
use crate::record::{Recorder, Recording};
use formation_core::control::{Measurement, NeighbourData, Reference};
use formation_core::faults::Engine;
use formation_core::ids::{RobotId, SimClock};
use formation_core::messages::state::Mode;
use formation_core::network::{LockstepRelay, Timeline};
use formation_core::plant::ArmSpan;
use formation_core::protocol::{AgentMachine, AgentStep, MachineConfig, Output, PlantTick};
use formation_core::scenario::{Controller, NeighbourPattern, Scenario, SignalSample};
use nalgebra::Vector2;
use std::time::{Duration, Instant};

/// Options of an in-process run.
pub struct RunOptions<'a> {
    /// Keep q at every tick for the settling times (off for huge benchmark fleets).
    pub settling_history: bool,
    /// Called every `progress_every` ticks with (tick, total ticks), from the run's thread.
    pub progress: Option<&'a (dyn Fn(usize, usize) + Sync)>,
    /// Ticks between progress calls.
    pub progress_every: usize,
    /// Threads of the sampled in-process run ([`run`] without faults): 0 = as many as the
    /// machine has for large fleets, one below [`crate::parallel::AUTO_MIN_ROBOTS`] robots
    /// ([`crate::parallel::auto_threads`]). Any count gives the same run bit for bit. The
    /// in-process twin and the continuous law run on one thread.
    pub threads: usize,
}

impl Default for RunOptions<'_> {
    fn default() -> Self {
        Self { settling_history: true, progress: None, progress_every: 1000, threads: 0 }
    }
}

/// Runs a scenario to its horizon. With faults in `[chaos]` the run goes through the same
/// relay logic as the fleet ([`run_relayed`]); with `simulation.controller = "continuous"` it
/// is [`crate::continuous::run_continuous`].
pub fn run(s: &Scenario, opts: &RunOptions<'_>) -> Recording {
    if s.sim.controller == Controller::Continuous {
        return crate::continuous::run_continuous(s, opts);
    }
    if !s.chaos.is_transparent() {
        return run_relayed(s, opts);
    }
    let workers = Workers::new(opts.threads, s.len());
    let mut rec = workers.install(|| run_sampled(s, opts, &workers));
    rec.threads = workers.threads();
    rec
}

/// The sampled loop of [`run`] on `w`'s threads (see [`crate::parallel`] for why any split of
/// the robots computes the same run).
fn run_sampled(s: &Scenario, opts: &RunOptions<'_>, w: &Workers) -> Recording {
    let start = Instant::now();
    let n = s.len();
    let clock = SimClock::new(s.sim.control_period);
    let mut plant = PlantTick::new(s);
    let mut steps: Vec<AgentStep> = RobotId::all(n).map(|id| AgentStep::new(s, id, false)).collect();
    let mut rec = Recorder::new(s, opts.settling_history);
    let mut b = vec![0.0; n];
    let mut shared = vec![NeighbourData::default(); n];
    let mut previous = vec![NeighbourData::default(); n];
    let mut meas = vec![Measurement::default(); n];
    let mut taus = vec![Vector2::zeros(); n];
    for k in 0..s.sim.ticks {
        let t = clock.time(k as u64);
        // One J(t) for the fleet (every robot's schedule is the scenario's).
        let j = s.reference_at(t, &mut b);
        let samples = plant.sense(k as u64);
        // Every robot's measurement and the data it shares at t_k.
        w.each(Robots::all(&mut meas, &mut shared), &|p: Robots<'_, Measurement, NeighbourData>| {
            for (x, (m, sh)) in p.a.iter_mut().zip(p.b.iter_mut()).enumerate() {
                let i = p.first + x;
                *m = Measurement { q: samples[i].q, dq: samples[i].dq };
                *sh = steps[i].share(k as u64, m, &reference(b[i], &j)).data;
            }
        });
        if k == 0 {
            previous.copy_from_slice(&shared);
        }
        let view = match s.sim.neighbour_pattern {
            NeighbourPattern::SameTick => &shared,
            NeighbourPattern::PreviousTick => &previous,
        };
        // Weights of the graph in force at the consuming tick t_k (ERRATA 2: j -> i).
        let graph = &s.topology_at(t).graph;
        w.each(Robots::all(&mut steps, &mut taus), &|p: Robots<'_, AgentStep, Vector2<f64>>| {
            for (x, (step, tau)) in p.a.iter_mut().zip(p.b.iter_mut()).enumerate() {
                let i = p.first + x;
                let nbrs = graph.in_neighbours(i).iter().map(|&(jx, a)| (a, &view[jx]));
                *tau = step.step(&meas[i], &reference(b[i], &j), nbrs).out.tau;
            }
        });
        for (i, tau) in taus.iter().enumerate() {
            plant.command(i, *tau);
        }
        plant.actuate(k as u64);
        rec.observe(k, plant.arms(), Some(plant.applied()), |i| steps[i].controller().theta_hat.norm(), &b, &j);
        w.each(plant.advance_parts(), &|p: ArmSpan<'_>| p.advance());
        if let Some(d) = plant.check(k as u64 + 1) {
            // Diverged: record the state found, end the run here (an outcome, not a success).
            rec.diverged(d);
            let j = s.reference_at(clock.time(k as u64 + 1), &mut b);
            rec.observe(k + 1, plant.arms(), None, |i| steps[i].controller().theta_hat.norm(), &b, &j);
            return rec.finish(plant.steps(), start.elapsed().as_secs_f64());
        }
        previous.copy_from_slice(&shared);
        progress(opts, k, s.sim.ticks);
    }
    let t_end = clock.time(s.sim.ticks as u64);
    let j = s.reference_at(t_end, &mut b);
    rec.observe(s.sim.ticks, plant.arms(), None, |i| steps[i].controller().theta_hat.norm(), &b, &j);
    rec.finish(plant.steps(), start.elapsed().as_secs_f64())
}

fn progress(opts: &RunOptions<'_>, k: usize, ticks: usize) {
    if let Some(p) = opts.progress
        && k.is_multiple_of(opts.progress_every)
    {
        p(k, ticks);
    }
}

#[inline]
fn reference(b: f64, j: &SignalSample) -> Reference {
    Reference { b, j: j.j, dj: j.dj, ddj: j.ddj }
}

/// The plant's half of a lockstep tick once its torques are offered, and the recorder: the
/// one order that the in-process twin ([`run_relayed`]) and `fleet report`'s re-run of a
/// recording share (the simulator process keeps the same order in its loop, between its
/// waits).
pub struct RecordedPlant<'a> {
    s: &'a Scenario,
    clock: SimClock,
    /// The plant: sense each tick, offer the torques to it, then [`Self::end_tick`].
    pub plant: PlantTick,
    rec: Recorder,
    b: Vec<f64>,
}

impl<'a> RecordedPlant<'a> {
    /// The plant of `s` at t = 0 and an empty recorder.
    pub fn new(s: &'a Scenario, settling_history: bool) -> Self {
        Self {
            s,
            clock: SimClock::new(s.sim.control_period),
            plant: PlantTick::new(s),
            rec: Recorder::new(s, settling_history),
            b: vec![0.0; s.len()],
        }
    }

    /// Ends tick `k` (its torques offered): at the horizon records the final state; else
    /// actuates, records the state with the applied torques, advances and checks the state
    /// bound. False when the run is over (the horizon, or a divergence, recorded as such).
    pub fn end_tick(&mut self, k: u64) -> bool {
        let Self { s, clock, plant, rec, b } = self;
        let j = s.reference_at(clock.time(k), b);
        if k >= s.sim.ticks as u64 {
            rec.observe(k as usize, plant.arms(), None, |i| plant.held_theta_norm(i), plant.held_b(), &j);
            return false;
        }
        plant.actuate(k);
        rec.observe(k as usize, plant.arms(), Some(plant.applied()), |i| plant.held_theta_norm(i), plant.held_b(), &j);
        plant.advance();
        if let Some(d) = plant.check(k + 1) {
            rec.diverged(d);
            let j = s.reference_at(clock.time(k + 1), b);
            rec.observe(k as usize + 1, plant.arms(), None, |i| plant.held_theta_norm(i), plant.held_b(), &j);
            return false;
        }
        true
    }

    /// Ends the run before its horizon for `reason` (the outputs say so).
    pub fn abort(&mut self, reason: String) {
        self.rec.aborted(reason);
    }

    /// The recording of the run, `wall_time_s` long.
    pub fn finish(self, wall_time_s: f64) -> Recording {
        self.rec.finish(self.plant.steps(), wall_time_s)
    }
}

/// The in-process twin of a lockstep fleet under chaos: the processes' state machines wired
/// in one loop. Each robot is an [`AgentMachine`] (the `agent` process's protocol: inbox,
/// duplicate/reorder/silence rules, refused steps); its shared data goes through
/// [`LockstepRelay`] (the `chaos` process's routing, fault engine and seed); the plant is a
/// [`PlantTick`] fed with the machines' torque messages, as in the `simulator` process. So a
/// lockstep fleet run equals this run bit for bit. The information pattern is previous-tick
/// whatever `simulation.neighbour_data` says. Allocates per tick (the messages).
pub fn run_relayed(s: &Scenario, opts: &RunOptions<'_>) -> Recording {
    let start = Instant::now();
    let n = s.len();
    let clock = SimClock::new(s.sim.control_period);
    let ticks = s.sim.ticks as u64;
    let mut pr = RecordedPlant::new(s, opts.settling_history);
    let mut relay = LockstepRelay::new(n, clock.period, ticks, Timeline::new(s), Engine::new(s.chaos.clone()));
    // The wall clock never matters here: every bundle is in before its tick is polled, so
    // one instant serves as "now" for the whole run and no wait can expire.
    let now = Instant::now();
    let cfg = MachineConfig {
        mode: Mode::Lockstep,
        wait: Duration::from_secs(3600),
        timeout_s: s.sim.neighbour_timeout,
        checkpoint_every: 0,
    };
    let mut agents: Vec<AgentMachine> = RobotId::all(n)
        .map(|id| {
            let mut m = AgentMachine::new(s, id, cfg);
            m.set_tracking(s.tracking.clone());
            m
        })
        .collect();
    let mut bundles = Vec::new();
    for k in 0..=ticks {
        let plant = &mut pr.plant;
        let samples = plant.sense(k);
        for (a, m) in agents.iter_mut().zip(samples) {
            a.on_sensor(*m, now);
        }
        // Poll every agent; at tick 0 each shares first and waits for the bundle of tick 0,
        // so the relay routes and every agent is polled once more.
        for round in 0..2 {
            for a in agents.iter_mut() {
                a.poll(now, &mut |o| match o {
                    Output::Shared(d) => {
                        relay.offer(d);
                    }
                    Output::Torque(c) => {
                        plant.offer(&c, k + 1);
                    }
                    Output::LateBundle { .. } | Output::Refused { .. } | Output::Checkpoint(_) => {}
                });
            }
            relay.drain(&mut bundles);
            for bd in bundles.drain(..) {
                let to = bd.to;
                agents[to.index()].on_bundle(bd);
            }
            if k != 0 || round == 1 {
                break;
            }
        }
        if !pr.end_tick(k) {
            break;
        }
        progress(opts, k as usize, s.sim.ticks);
    }
    pr.finish(start.elapsed().as_secs_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper(name: &str) -> Scenario {
        let path = format!("{}/../scenarios/paper/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        Scenario::from_toml(&std::fs::read_to_string(path).expect("paper scenario")).expect("valid")
    }

    fn bits(r: &Recording) -> Vec<u64> {
        let rows = r.rows.iter().flat_map(|s| [s.q[0], s.q[1], s.dq[0], s.dq[1], s.tau[0], s.tau[1], s.theta_hat_norm]);
        rows.chain(r.formation_error.iter().copied()).chain(r.times.iter().copied()).map(f64::to_bits).collect()
    }

    /// Tender tracking with its phase switch, a graph switch, both information patterns and
    /// the adaptive plant, with the 8 robots split down to one per part on 2 and 3 threads:
    /// the same run, bit for bit, as on one thread.
    #[test]
    fn any_split_of_the_robots_over_threads_is_the_same_run() {
        for (name, pattern, dopri) in [
            ("h4-g2-b2", NeighbourPattern::SameTick, false),
            ("h4-g2-b2", NeighbourPattern::PreviousTick, false),
            ("h4-g1-ft", NeighbourPattern::SameTick, true),
        ] {
            let mut s = paper(name);
            s.sim.neighbour_pattern = pattern;
            if dopri {
                s.sim.integrator = formation_core::scenario::Integrator::Dopri5 { rtol: 1e-9, atol: 1e-11 };
            }
            s.sim.ticks = s.sim.ticks.min(20_000);
            let opts = RunOptions::default();
            let one = Workers::with_grain(1, 1);
            let base = one.install(|| run_sampled(&s, &opts, &one));
            assert!(base.end.is_none() && base.formation_error.len() > 100, "{name}");
            for threads in [2, 3] {
                let w = Workers::with_grain(threads, 1);
                assert_eq!(w.threads(), threads);
                let r = w.install(|| run_sampled(&s, &opts, &w));
                assert!(bits(&r) == bits(&base), "{name} {pattern:?} on {threads} threads differs");
                assert_eq!(r.steps, base.steps);
            }
        }
    }
}
