//! The continuous-time controller run (`simulation.controller = "continuous"`): the fleet's
//! [`ClosedLoop`] (every arm and every controller as one ODE) integrated by Dormand-Prince with
//! the scenario's `rtol` and `atol`.
//!
//! The integration runs from one control-period grid point t_k = k·T to the next, carrying the
//! step size across, so the [`Recorder`] observes the same times as a sampled run (T is then
//! only the observation period; `dt_s` is the first trial step). At a tender or topology switch
//! inside an interval the interval is split there and the step restarts, so no step crosses a
//! discontinuity of the right-hand side. The recorded torque at t_k is the law's τ(t_k).
//! Allocates nothing per step (every buffer is sized before the first).

use crate::options::RunOptions;
use crate::record::{Recorder, Recording};
use formation_core::ids::SimClock;
use formation_core::plant::{ArmState, ClosedLoop, Dopri5, check_arms};
use formation_core::scenario::{Integrator, Scenario};
use std::time::Instant;

/// Runs a scenario with the continuous-time law to its horizon (or to a divergence).
pub fn run_continuous(s: &Scenario, opts: &RunOptions<'_>) -> Recording {
    let start = Instant::now();
    let n = s.len();
    let (rtol, atol) = match s.sim.integrator {
        Integrator::Dopri5 { rtol, atol } => (rtol, atol),
        // Validation gives the continuous controller dopri5; keep its defaults if built by hand.
        Integrator::Rk4 => (1e-10, 1e-12),
    };
    let clock = SimClock::new(s.sim.control_period);
    let switches = switch_times(s);
    let mut cl = ClosedLoop::new(s);
    let mut x = ClosedLoop::initial_state(s);
    let mut dp = Dopri5::new(&x);
    let mut rec = Recorder::new(s, opts.settling_history);
    let mut arms = vec![ArmState::default(); n];
    let mut b = vec![0.0; n];
    let mut h = s.sim.dt;
    let mut steps = 0u64;
    for k in 0..=s.sim.ticks {
        let t = clock.time(k as u64);
        let mut seg = ClosedLoop::segment_at(s, t);
        // f(t_k, x): the law's torque at t_k for the recorder, and the first stage of the step.
        dp.prime(&mut |t, x, dx| cl.rhs(&seg, t, x, dx), t, &x);
        ClosedLoop::arms(&x, &mut arms);
        let j = s.reference_at(t, &mut b);
        let theta_norm = |i: usize| ClosedLoop::theta_hat(&x, i).norm();
        if k == s.sim.ticks {
            rec.observe(k, &arms, None, theta_norm, &b, &j);
            break;
        }
        rec.observe(k, &arms, Some(cl.torques()), theta_norm, &b, &j);
        // [t, t_next], split at the switches inside it.
        let t_next = clock.time(k as u64 + 1);
        let mut from = t;
        let mut primed = true;
        for &ts in switches.iter().filter(|&&ts| ts > t && ts < t_next) {
            let st =
                dp.integrate(&mut |t, x, dx| cl.rhs(&seg, t, x, dx), from, &mut x, ts - from, h, (rtol, atol), primed);
            (h, steps) = (st.last_h.max(1e-12), steps + st.accepted as u64);
            (from, primed) = (ts, false);
            seg = ClosedLoop::segment_at(s, ts);
        }
        let st =
            dp.integrate(&mut |t, x, dx| cl.rhs(&seg, t, x, dx), from, &mut x, t_next - from, h, (rtol, atol), primed);
        (h, steps) = (st.last_h.max(1e-12), steps + st.accepted as u64);
        ClosedLoop::arms(&x, &mut arms);
        if let Some(d) = check_arms(&arms, t_next) {
            rec.diverged(d);
            let j = s.reference_at(t_next, &mut b);
            rec.observe(k + 1, &arms, None, |i| ClosedLoop::theta_hat(&x, i).norm(), &b, &j);
            break;
        }
        if let Some(p) = opts.progress
            && k.is_multiple_of(opts.progress_every)
        {
            p(k, s.sim.ticks);
        }
    }
    rec.finish(steps, start.elapsed().as_secs_f64())
}

/// The times in (0, T) where the right-hand side switches: tender phase boundaries and
/// topology switches, sorted, without duplicates.
fn switch_times(s: &Scenario) -> Vec<f64> {
    let mut t: Vec<f64> = s.topologies.iter().map(|p| p.from_s).collect();
    if let Some(tr) = &s.tracking {
        t.extend(tr.tenders.boundaries(s.sim.horizon));
    }
    t.retain(|&x| x > 0.0 && x < s.sim.horizon);
    t.sort_by(f64::total_cmp);
    t.dedup();
    t
}
