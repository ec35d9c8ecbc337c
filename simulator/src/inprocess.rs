//! The in-process fleet: the plant plus one controller per robot, sampled-data as on a real
//! robot. At tick k (t_k = k·T_c):
//!
//! 1. every robot measures its own (q, q̇)(t_k) and reads b_i(t_k), J(t_k), J̇, J̈;
//! 2. every robot computes the data it shares, (r̄, dr̄, s̄)(t_k);
//! 3. every controller runs once with its in-neighbours' data of tick k (`same-tick`) or of
//!    tick k-1 (`previous-tick`, the lockstep fleet's pattern; tick 0 uses tick 0);
//! 4. the plant holds each torque (after its torque limit) over [t_k, t_{k+1}) and integrates
//!    every arm with its true θ_i (RK4 sub-steps or Dormand-Prince).
//!
//! The loop allocates nothing: every buffer is sized before the first tick.

use crate::plant::Plant;
use crate::record::{Recorder, Recording};
use formation_core::chaos::{Engine, Inbox, LockstepRelay, PlantLinks, Timeline};
use formation_core::control::{AgentController, Measurement, NeighbourData, Reference};
use formation_core::messages::agent_to_agent::SharedData;
use formation_core::scenario::{NeighbourPattern, Scenario};
use nalgebra::Vector2;
use std::time::Instant;

/// Options of an in-process run.
pub struct RunOptions<'a> {
    /// Keep q at every tick for the settling times (off for huge benchmark fleets).
    pub settling_history: bool,
    /// Called every `progress_every` ticks with (tick, total ticks).
    pub progress: Option<&'a dyn Fn(usize, usize)>,
    /// Ticks between progress calls.
    pub progress_every: usize,
}

impl Default for RunOptions<'_> {
    fn default() -> Self {
        Self { settling_history: true, progress: None, progress_every: 1000 }
    }
}

/// The controllers of a scenario at t = 0.
pub fn controllers(s: &Scenario) -> Vec<AgentController> {
    s.robots.iter().map(|r| AgentController::new(r.h, r.gains, s.protocol, r.theta_hat0)).collect()
}

/// Runs a scenario to its horizon. With faults in `[chaos]` the run goes through the same
/// relay logic as the fleet ([`run_relayed`]).
pub fn run(s: &Scenario, opts: &RunOptions<'_>) -> Recording {
    if !s.chaos.is_transparent() {
        return run_relayed(s, opts);
    }
    let start = Instant::now();
    let n = s.len();
    let period = s.sim.control_period;
    let mut plant = Plant::new(s);
    let mut ctl = controllers(s);
    let mut rec = Recorder::new(s, opts.settling_history);
    let mut b = vec![0.0; n];
    let mut shared = vec![NeighbourData::default(); n];
    let mut previous = vec![NeighbourData::default(); n];
    let mut tau = vec![Vector2::zeros(); n];
    for k in 0..s.sim.ticks {
        let t = k as f64 * period;
        let j = s.reference_at(t, &mut b);
        for i in 0..n {
            let m = Measurement { q: plant.arms[i].q, dq: plant.arms[i].dq };
            shared[i] = ctl[i].share(&m, &reference(b[i], &j));
        }
        if k == 0 {
            previous.copy_from_slice(&shared);
        }
        let view = match s.sim.neighbour_pattern {
            NeighbourPattern::SameTick => &shared,
            NeighbourPattern::PreviousTick => &previous,
        };
        // Weights of the graph in force at the consuming tick t_k (ERRATA 2: j -> i).
        let graph = &s.topology_at(t).graph;
        for i in 0..n {
            let m = Measurement { q: plant.arms[i].q, dq: plant.arms[i].dq };
            let nbrs = graph.in_neighbours(i).iter().map(|&(jx, a)| (a, &view[jx]));
            let out = ctl[i].step_unchecked(&m, &reference(b[i], &j), nbrs, period);
            tau[i] = plant.applied(&out.tau);
        }
        rec.observe(k, &plant.arms, Some(&tau), |i| ctl[i].theta_hat.norm(), &b, &j);
        for (i, t) in tau.iter().enumerate() {
            plant.advance_arm(i, t, period);
        }
        previous.copy_from_slice(&shared);
        progress(opts, k, s.sim.ticks);
    }
    finish(s, &plant, &ctl, rec, &mut b, start)
}

fn progress(opts: &RunOptions<'_>, k: usize, ticks: usize) {
    if let Some(p) = opts.progress
        && k.is_multiple_of(opts.progress_every)
    {
        p(k, ticks);
    }
}

/// Records the final state at T and closes the recording.
fn finish(
    s: &Scenario,
    plant: &Plant,
    ctl: &[AgentController],
    mut rec: Recorder,
    b: &mut [f64],
    start: Instant,
) -> Recording {
    let t_end = s.sim.ticks as f64 * s.sim.control_period;
    let j = s.reference_at(t_end, b);
    rec.observe(s.sim.ticks, &plant.arms, None, |i| ctl[i].theta_hat.norm(), b, &j);
    rec.finish(plant.steps, start.elapsed().as_secs_f64())
}

#[inline]
fn reference(b: f64, j: &formation_core::scenario::SignalSample) -> Reference {
    Reference { b, j: j.j, dj: j.dj, ddj: j.ddj }
}

/// The in-process twin of a lockstep fleet under chaos: every robot's shared data goes
/// through [`LockstepRelay`] (the `chaos` process's routing, fault engine and seed) and each
/// controller reads its neighbours from its own [`Inbox`] (the agent process's rules); sensor
/// and actuator faults go through [`PlantLinks`] as in the `simulator` process. So a lockstep
/// fleet run equals this run bit for bit. The information pattern is previous-tick
/// whatever `simulation.neighbour_data` says. Allocates per tick (the bundles).
pub fn run_relayed(s: &Scenario, opts: &RunOptions<'_>) -> Recording {
    let start = Instant::now();
    let n = s.len();
    let period = s.sim.control_period;
    let mut plant = Plant::new(s);
    let mut ctl = controllers(s);
    let mut rec = Recorder::new(s, opts.settling_history);
    let mut relay = LockstepRelay::new(n, period, s.sim.ticks as u64, Timeline::new(s), Engine::new(s.chaos.clone()));
    let mut inbox: Vec<Inbox> = (0..n).map(|_| Inbox::new(n)).collect();
    let mut plant_links = PlantLinks::new(&s.chaos, n, period);
    let mut b = vec![0.0; n];
    let mut tau = vec![Vector2::zeros(); n];
    // The torque each law computed last (before the plant's limit).
    let mut raw = vec![Vector2::zeros(); n];
    let mut meas = vec![Measurement::default(); n];
    let mut bundles = Vec::new();
    let mut used = Vec::with_capacity(n);
    let mut deliver = |relay: &mut LockstepRelay, inbox: &mut [Inbox], data: &mut dyn Iterator<Item = SharedData>| {
        for m in data {
            relay.offer(m);
        }
        bundles.clear();
        relay.drain(&mut bundles);
        for bd in bundles.drain(..) {
            let to = bd.to;
            inbox[to - 1].stash(bd);
        }
    };
    for k in 0..s.sim.ticks {
        let t = k as f64 * period;
        let j = s.reference_at(t, &mut b);
        // What each agent measures (its sensor link may delay or lose samples).
        for (i, m) in meas.iter_mut().enumerate() {
            let truth = Measurement { q: plant.arms[i].q, dq: plant.arms[i].dq };
            *m = match &mut plant_links {
                Some(l) => l.sense(k as u64, i, truth),
                None => truth,
            };
        }
        let share = |i: usize, c: &AgentController| SharedData {
            robot: i + 1,
            tick: k as u64,
            seq: k as u64,
            data: c.share(&meas[i], &reference(b[i], &j)),
        };
        if k == 0 {
            // Tick 0 uses tick-0 data: it goes out before the first step.
            let mut it = (0..n).map(|i| share(i, &ctl[i]));
            deliver(&mut relay, &mut inbox, &mut it);
        }
        let mut later = Vec::with_capacity(if k == 0 { 0 } else { n });
        for i in 0..n {
            if k != 0 {
                // s̄ of tick k is shared before the step advances it (as the agent does).
                later.push(share(i, &ctl[i]));
            }
            inbox[i].apply_through(k as u64);
            inbox[i].select(t, period, s.sim.neighbour_timeout, &mut used);
            // A refused step (non-finite result) sends the previous torque again, as the agent.
            if let Ok(out) = ctl[i].step(&meas[i], &reference(b[i], &j), used.iter().map(|(w, d)| (*w, d)), period) {
                raw[i] = out.tau;
            }
            let computed = match &mut plant_links {
                Some(l) => l.actuate(k as u64, i, raw[i]),
                None => raw[i],
            };
            tau[i] = plant.applied(&computed);
        }
        rec.observe(k, &plant.arms, Some(&tau), |i| ctl[i].theta_hat.norm(), &b, &j);
        for (i, t) in tau.iter().enumerate() {
            plant.advance_arm(i, t, period);
        }
        deliver(&mut relay, &mut inbox, &mut later.into_iter());
        progress(opts, k, s.sim.ticks);
    }
    finish(s, &plant, &ctl, rec, &mut b, start)
}
