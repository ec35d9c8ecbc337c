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
//!    the relay's in-neighbour tables ([`Timeline`]: the graph in force at t_k);
//! 4. [`PlantTick::end_tick`] (the end of a tick of every runner): the plant holds each torque
//!    (after its torque limit) over [t_k, t_{k+1}), records, and integrates
//!    every arm with its true θ_i (RK4 sub-steps or Dormand-Prince).
//!
//! That loop allocates nothing: every buffer is sized before the first tick.
//!
//! [`run_relayed`] is the in-process twin of a lockstep fleet: [`AgentMachine`]s, the chaos
//! proxy's [`LockstepRelay`] and the plant links, wired as the processes are.

pub use crate::options::RunOptions;
use crate::parallel::{Robots, Workers};
use crate::record::{Observe, Recorder, Recording, Theta};
use formation_core::control::{Measurement, NeighbourData, Reference};
use formation_core::faults::process::{Boundary, agent_outages, boundary};
use formation_core::faults::{Engine, Recovery};
use formation_core::ids::{RobotId, SimClock};
use formation_core::messages::agent_to_agent::Bundle;
use formation_core::messages::checkpoint::Checkpoint;
use formation_core::messages::state::Mode;
use formation_core::network::{LockstepRelay, Timeline};
use formation_core::plant::ArmSpan;
use formation_core::protocol::{AgentMachine, AgentStep, MachineConfig, Output, PlantTick};
use formation_core::scenario::{Controller, NeighbourPattern, Scenario, SignalSample};
use nalgebra::Vector2;
use std::convert::Infallible;
use std::time::{Duration, Instant};

/// Runs a scenario to its horizon. With faults in `[chaos]` the run goes through the same
/// relay logic as the fleet ([`run_relayed`]); with `simulation.controller = "continuous"` it
/// is [`crate::continuous::run_continuous`].
pub fn run(s: &Scenario, opts: &RunOptions<'_>) -> Recording {
    if s.sim.controller == Controller::Continuous {
        return crate::continuous::run_continuous(s, opts);
    }
    if !s.chaos.is_transparent() || !s.process_faults.is_empty() {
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
    let timeline = Timeline::new(s);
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
        // Previous-tick data is the relay's rule: data of tick c is consumed at tick
        // `base_tick(c)` (c + 1; tick 0's at tick 0).
        if k == 0 {
            previous.copy_from_slice(&shared);
        }
        let view = match s.sim.neighbour_pattern {
            NeighbourPattern::SameTick => &shared,
            NeighbourPattern::PreviousTick => &previous,
        };
        // The relay's in-neighbour tables: the graph in force at the consuming tick t_k, its
        // edges j -> i by j (ERRATA 2), the table every bundle of tick k carries.
        let phase = timeline.at(t);
        w.each(Robots::all(&mut steps, &mut taus), &|p: Robots<'_, AgentStep, Vector2<f64>>| {
            for (x, (step, tau)) in p.a.iter_mut().zip(p.b.iter_mut()).enumerate() {
                let i = p.first + x;
                let nbrs = phase.inn[i].iter().map(|e| (e.weight, &view[e.from.index()]));
                *tau = step.step(&meas[i], &reference(b[i], &j), nbrs).out.tau;
            }
        });
        for (i, tau) in taus.iter().enumerate() {
            plant.command(i, *tau);
        }
        let mut obs = Observe::new(&mut rec, s, &mut b, Theta::Steps(&steps)).at(k as u64, j);
        let Ok(end) = plant.end_tick(k as u64, &mut obs, |p| {
            w.each(p.advance_parts(), &|p: ArmSpan<'_>| p.advance());
            Ok::<_, Infallible>(())
        });
        if !rec.ended(end) {
            return rec.finish(plant.steps(), start.elapsed().as_secs_f64());
        }
        previous.copy_from_slice(&shared);
        progress(opts, k, s.sim.ticks);
    }
    // The horizon: the final state.
    let mut obs = Observe::new(&mut rec, s, &mut b, Theta::Steps(&steps));
    let Ok(end) = plant.end_tick(s.sim.ticks as u64, &mut obs, |_| Ok::<_, Infallible>(()));
    rec.ended(end);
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

/// The plant and its recorder, for a lockstep run whose torques are offered as messages: the
/// in-process twin ([`run_relayed`]) and `fleet report`'s re-run of a recording. Its
/// [`Self::end_tick`] is [`PlantTick::end_tick`], as in the simulator process.
pub struct RecordedPlant<'a> {
    s: &'a Scenario,
    /// The plant: sense each tick, offer the torques to it, then [`Self::end_tick`].
    pub plant: PlantTick,
    rec: Recorder,
    b: Vec<f64>,
}

impl<'a> RecordedPlant<'a> {
    /// The plant of `s` at t = 0 and an empty recorder.
    pub fn new(s: &'a Scenario, settling_history: bool) -> Self {
        Self { s, plant: PlantTick::new(s), rec: Recorder::new(s, settling_history), b: vec![0.0; s.len()] }
    }

    /// Ends tick `k` (its torques offered): at the horizon records the final state; else
    /// actuates, records the state with the applied torques, advances and checks the state
    /// bound. False when the run is over (the horizon, or a divergence, recorded as such).
    pub fn end_tick(&mut self, k: u64) -> bool {
        let Self { s, plant, rec, b } = self;
        let Ok(end) = plant.end_tick(k, &mut Observe::new(rec, s, b, Theta::Held), |p| {
            p.advance();
            Ok::<_, Infallible>(())
        });
        rec.ended(end)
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
///
/// Planned agent crashes (`[[chaos.process]]`) are modelled as the fleet lives them at the
/// tick boundary k the simulator holds: the robot gets `faults.on_controller_loss`, the relay
/// routes without it, and nothing of its agent runs over [k, k + d); at k + d a new machine
/// starts, from the newest checkpoint its predecessor emitted (every
/// `faults.checkpoint_every` ticks, as the simulator's store holds it) or cold, and rejoins
/// ([`AgentMachine::rejoin`]). Pauses and router crashes leave a lockstep run unchanged.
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
    let crashes = agent_outages(&s.process_faults).next().is_some();
    let cfg = MachineConfig {
        mode: Mode::Lockstep,
        wait: Duration::from_secs(3600),
        timeout_s: s.sim.neighbour_timeout,
        // Checkpoints matter only to a restarted agent.
        checkpoint_every: if crashes { s.checkpoint_every } else { 0 },
        // Lockstep: a measurement is never stale, the plant waits for the torque.
        stale_after: None,
    };
    let machine = |id: RobotId| {
        let mut m = AgentMachine::new(s, id, cfg);
        m.set_tracking(s.tracking.clone());
        m
    };
    let mut agents: Vec<AgentMachine> = RobotId::all(n).map(machine).collect();
    let mut up = vec![true; n];
    let mut store: Vec<Option<Checkpoint>> = vec![None; n];
    let mut bundles = Vec::new();
    for k in 0..=ticks {
        // The boundary of tick k (the order the simulator carries it out in).
        for e in boundary(&s.process_faults, k) {
            match e {
                Boundary::Start(o) => {
                    let i = o.robot - 1;
                    let mut m = machine(RobotId::from_index(i));
                    m.rejoin();
                    if let (Recovery::Checkpoint, Some(c)) = (o.recover, &store[i]) {
                        m.restore(c);
                    }
                    agents[i] = m;
                    up[i] = true;
                    relay.set_alive(i, true, &mut bundles);
                }
                Boundary::Fault(f) => {
                    if let Some(o) = f.outage() {
                        let i = o.robot - 1;
                        up[i] = false;
                        pr.plant.controller_lost(i, s.controller_loss);
                        relay.set_alive(i, false, &mut bundles);
                    }
                }
            }
        }
        deliver(&mut agents, &up, &mut bundles);
        let plant = &mut pr.plant;
        let samples = plant.sense(k);
        for ((a, m), _) in agents.iter_mut().zip(samples).zip(&up).filter(|(_, u)| **u) {
            a.on_sensor(*m, now);
        }
        // Poll every agent; at tick 0 each shares first and waits for the bundle of tick 0,
        // so the relay routes and every agent is polled once more.
        for round in 0..2 {
            for (a, _) in agents.iter_mut().zip(&up).filter(|(_, u)| **u) {
                a.poll(now, &mut |o| match o {
                    Output::Shared(d) => {
                        relay.offer(d);
                    }
                    Output::Torque(c) => {
                        plant.offer(&c, k + 1);
                    }
                    Output::Checkpoint(c) => store[c.robot.index()] = Some(c),
                    // Lockstep never brakes (`stale_after` is None; the fleet's plant ignores one).
                    Output::Brake { .. } | Output::LateBundle { .. } | Output::Refused { .. } => {}
                });
            }
            relay.drain(&mut bundles);
            relay.route_past_absent(&mut bundles);
            deliver(&mut agents, &up, &mut bundles);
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

/// Hands each bundle to its robot's machine (a bundle for a robot whose agent is down is lost,
/// as on the network).
fn deliver(agents: &mut [AgentMachine], up: &[bool], bundles: &mut Vec<Bundle>) {
    for bd in bundles.drain(..) {
        let i = bd.to.index();
        if up[i] {
            agents[i].on_bundle(bd);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper(name: &str) -> Scenario {
        let path = format!("{}/../scenarios/paper/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        Scenario::from_toml(&std::fs::read_to_string(path).expect("paper scenario")).expect("valid")
    }

    /// switching.toml with these planned process faults and controller-loss policy.
    fn planned(process: &str, loss: &str) -> Scenario {
        let path = format!("{}/../scenarios/test/switching.toml", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(path).expect("switching.toml");
        let text = format!("{text}\n[faults]\non_controller_loss = \"{loss}\"\n[chaos]\n{process}");
        Scenario::from_toml(&text).expect("valid")
    }

    fn crash(at: f64, for_s: f64, recover: &str) -> String {
        format!(
            "[[chaos.process]]\naction = \"crash\"\nprocess = \"agent/3\"\nat_s = {at}\nfor_s = {for_s}\nrecover = \"{recover}\"\n"
        )
    }

    /// Tick k's row of a run recorded every tick: its q (state at t_k) and applied τ.
    fn row(r: &Recording, robot: usize, k: usize) -> [f64; 4] {
        let x = &r.rows[k * 8 + robot - 1];
        [x.q[0], x.q[1], x.tau[0], x.tau[1]]
    }

    /// A planned crash of agent 3 over [0.8 s, 1.3 s): the twin is the undisturbed relayed
    /// run up to the boundary, then robot 3 holds (or gets zero) torque for exactly the
    /// outage's ticks, and the run is reproducible; hold, zero, checkpoint and cold differ.
    #[test]
    fn a_planned_crash_starts_at_its_boundary_and_holds_or_zeroes_the_torque() {
        let mut base = planned("", "hold");
        base.sim.record_every = 1;
        let opts = RunOptions::default();
        let undisturbed = run_relayed(&base, &opts);
        let runs: Vec<Recording> = [("hold", "checkpoint"), ("zero", "checkpoint"), ("hold", "cold")]
            .iter()
            .map(|(loss, rec)| {
                let mut s = planned(&crash(0.8, 0.5, rec), loss);
                s.sim.record_every = 1;
                assert_eq!(agent_outages(&s.process_faults).next().unwrap().until_tick, Some(1300));
                let r = run(&s, &opts);
                assert!(bits(&r) == bits(&run(&s, &opts)), "{loss} {rec}: not reproducible");
                assert!(r.end.is_none() && r.formation_error_final.is_finite(), "{loss} {rec}");
                r
            })
            .collect();
        let (hold, zero, cold) = (&runs[0], &runs[1], &runs[2]);
        for k in [0, 400, 799] {
            assert_eq!(row(hold, 3, k), row(&undisturbed, 3, k), "tick {k}: before the crash nothing changes");
            assert_eq!(row(zero, 3, k), row(&undisturbed, 3, k), "tick {k}");
        }
        // Over the outage robot 3 holds its torque of tick 799, or gets zero.
        let held = row(&undisturbed, 3, 799);
        for k in [800, 1000, 1299] {
            assert_eq!(row(hold, 3, k)[2..], held[2..], "tick {k}: the held torque");
            assert_eq!(row(zero, 3, k)[2..], [0.0, 0.0], "tick {k}: zero torque");
        }
        assert_ne!(row(hold, 3, 1300)[2..], held[2..], "at 1.3 s the agent is back and commands again");
        assert_ne!(row(hold, 3, 1000)[..2], row(&undisturbed, 3, 1000)[..2], "the outage moved robot 3");
        // Cold: θ̂(0) again from tick 1300 (the held ‖θ̂‖ of the plant is the checkpoint's or θ̂(0)'s).
        let theta = |r: &Recording, k: usize| r.rows[k * 8 + 2].theta_hat_norm;
        assert_eq!(theta(cold, 1299), theta(hold, 1299));
        assert_ne!(theta(cold, 1300), theta(hold, 1300), "cold and checkpoint recoveries differ");
        assert!(bits(hold) != bits(zero) && bits(hold) != bits(cold));
    }

    fn bits(r: &Recording) -> Vec<u64> {
        let rows = r.rows.iter().flat_map(|s| [s.q[0], s.q[1], s.dq[0], s.dq[1], s.tau[0], s.tau[1], s.theta_hat_norm]);
        rows.chain(r.formation_error.iter().copied()).chain(r.times.iter().copied()).map(f64::to_bits).collect()
    }

    /// Without faults the sampled loop and the lockstep fleet's in-process twin are the same
    /// run bit for bit (previous-tick data): the loop's neighbour rule (the graph in force at
    /// the consuming tick, tick 0 on tick-0 data) is the relay's. Tender phases with their
    /// switch (h4-g2-b2), the signed graph G2, and the graph switch of switching.toml; every
    /// tick recorded, the limited plant of scenarios/limited/ too.
    #[test]
    fn the_sampled_loop_is_the_relayed_twin_without_faults() {
        let file = |rel: &str| {
            let path = format!("{}/../{rel}", env!("CARGO_MANIFEST_DIR"));
            Scenario::from_toml(&std::fs::read_to_string(path).expect("scenario")).expect("valid")
        };
        for (name, mut s) in [
            ("h4-g2-b2", paper("h4-g2-b2")),
            ("switching", planned("", "hold")),
            ("limited h4-g1-ft", file("scenarios/limited/h4-g1-ft.toml")),
        ] {
            s.sim.neighbour_pattern = NeighbourPattern::PreviousTick;
            s.sim.ticks = s.sim.ticks.min(20_000);
            s.sim.record_every = 1;
            let opts = RunOptions::default();
            let one = Workers::with_grain(1, 1);
            let sampled = one.install(|| run_sampled(&s, &opts, &one));
            let relayed = run_relayed(&s, &opts);
            assert!(sampled.end.is_none() && sampled.rows.len() > 8 * 1000, "{name}");
            assert!(bits(&sampled) == bits(&relayed), "{name}: the sampled loop and the relayed twin differ");
        }
        // And the check can fail: same-tick data is another run.
        let mut s = paper("h4-g2-b2");
        s.sim.ticks = 2000;
        let one = Workers::with_grain(1, 1);
        let same = one.install(|| run_sampled(&s, &RunOptions::default(), &one));
        assert!(bits(&same) != bits(&run_relayed(&s, &RunOptions::default())));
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
