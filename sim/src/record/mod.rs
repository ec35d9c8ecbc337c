//! What a run records (for trajectory.csv and the figures) and the metrics of metrics.json.
//!
//! The same [`Recorder`] serves the in-process simulator and the networked fleet, so both
//! produce the same outputs from the same definitions:
//!
//! - formation error e(t) = max over edges (j -> i) of ‖φ_i r̄_i − φ_j r̄_j‖₂, with
//!   r̄_i = q_i − b_i J − h_i (= r_i without tracking);
//! - settling time of q_ik: the earliest tick t after which |q_ik(τ) − q_ik(T)| < 2e-5 for every
//!   recorded τ >= t (Remark 5), null when the coordinate is still outside that band at the
//!   last tick before T; `settling_iterations_0_15` divides it by the paper's 0.15 s step;
//! - the analytic end point q* ([`formation_core::graph::formation_end_point`]): for a fixed
//!   balanced graph with a spanning tree, q_i* = h_i + φ_i z*, z* = −Σ_j π_j φ_j h_j, and with
//!   tracking b_i(T) J(T) + h_i + φ_i z* (ERRATA 13); `distance_to_q_star_final` is
//!   max_ik |q_ik(T) − q*_ik|, and (formation scenarios) the settling time against q* is the
//!   earliest tick after which |q_ik − q*_ik| < 2e-5 for every recorded tick up to T, T
//!   included (null when outside the band at T). Unlike settling against q(T), it does not
//!   "settle" a slow run just before whatever horizon it is given;
//! - tracking, per tender phase, over the last 20 % of the phase (ERRATA 13): the formation
//!   error of r̄, the velocity error max_i ‖q̇_i − b_i J̇‖ and the literal max_i ‖r_i − b_i J‖.

use formation_core::ids::{RobotId, SimClock};
use formation_core::plant::{ArmState, Divergence};
use formation_core::scenario::{Scenario, SignalSample};
use nalgebra::Vector2;
use serde::Serialize;

mod metrics;
mod tick;
pub use metrics::{
    Metrics, PAPER_STEP_S, Recording, SETTLING_BAND, ScheduleChangeAtT, end_offsets, inputs_json, q_star_at_end,
};
use metrics::{settling_times, settling_times_to};
pub use tick::{Observe, Theta};

/// One robot at one recorded time.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RobotSample {
    /// q (rad).
    pub q: [f64; 2],
    /// q̇ (rad/s).
    pub dq: [f64; 2],
    /// Applied τ (N·m), held from this time to the next tick.
    pub tau: [f64; 2],
    /// ‖θ̂‖₂.
    pub theta_hat_norm: f64,
}

/// Tracking figures of one tender phase.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhaseTracking {
    /// Phase start (s).
    pub from_s: f64,
    /// Phase end (s).
    pub until_s: f64,
    /// Start of the evaluation window, the last 20 % of the phase (s).
    pub window_from_s: f64,
    /// Robots (1-based) with b_i > 0 in this phase.
    pub tracking_robots: Vec<usize>,
    /// max over the window of the formation error of r̄ (rad).
    pub formation_error_r_bar: f64,
    /// max over the window of max_i ‖q̇_i − b_i J̇‖ (rad/s).
    pub velocity_error: f64,
    /// max over the window of max_i ‖r_i − b_i J‖ (rad), reported beside the others (ERRATA 13).
    pub literal_error: f64,
    /// Ticks in the window.
    pub samples: usize,
}

/// One graph of the timeline as the recorder needs it: (from sim time, edges (i, j) for each
/// j -> i, gauge φ).
type GraphAt = (f64, Vec<(usize, usize)>, Vec<f64>);

/// Records a run tick by tick.
#[derive(Debug, Clone)]
pub struct Recorder {
    n: usize,
    /// Per graph of the timeline: (from sim time, edges (i, j) for j -> i, gauge).
    topologies: Vec<GraphAt>,
    h: Vec<Vector2<f64>>,
    record_every: usize,
    period: f64,
    times: Vec<f64>,
    rows: Vec<RobotSample>,
    formation_error: Vec<f64>,
    settle: Option<Vec<[f64; 2]>>,
    /// q* of a formation scenario (no tracking), when defined.
    q_star: Option<Vec<Vector2<f64>>>,
    max_abs_torque: Vec<[f64; 2]>,
    phases: Vec<PhaseTracking>,
    r_bar: Vec<Vector2<f64>>,
    /// b_i of the last recorded row (the one at T when the run reached its horizon).
    b_last: Vec<f64>,
    end: Option<End>,
}

impl Recorder {
    /// A recorder for a scenario. `keep_settling_history` stores q at every tick (16 bytes per
    /// robot and tick) for the settling times; benchmarks of huge fleets turn it off.
    pub fn new(s: &Scenario, keep_settling_history: bool) -> Self {
        let n = s.len();
        let rows_expected = s.sim.ticks / s.sim.record_every + 2;
        let mut phases = Vec::new();
        if let Some(tr) = &s.tracking {
            let b = tr.tenders.boundaries(s.sim.horizon);
            for w in b.windows(2) {
                let (from, until) = (w[0], w[1]);
                let mid = 0.5 * (from + until);
                let tracking_robots =
                    (0..n).filter(|&i| tr.tenders.b(i, mid) > 0.0).map(|i| RobotId::from_index(i).get()).collect();
                phases.push(PhaseTracking {
                    from_s: from,
                    until_s: until,
                    window_from_s: until - 0.2 * (until - from),
                    tracking_robots,
                    formation_error_r_bar: 0.0,
                    velocity_error: 0.0,
                    literal_error: 0.0,
                    samples: 0,
                });
            }
        }
        Self {
            n,
            topologies: s
                .topologies
                .iter()
                .map(|p| (p.from_s, p.graph.edges().iter().map(|e| (e.to, e.from)).collect(), p.gauge.phi.clone()))
                .collect(),
            h: s.robots.iter().map(|r| r.h).collect(),
            record_every: s.sim.record_every,
            period: s.sim.control_period,
            end: None,
            times: Vec::with_capacity(rows_expected),
            rows: Vec::with_capacity(rows_expected * n),
            formation_error: Vec::with_capacity(rows_expected),
            settle: keep_settling_history.then(|| Vec::with_capacity((s.sim.ticks + 1) * n)),
            q_star: s.tracking.is_none().then(|| end_offsets(s).ok()).flatten(),
            max_abs_torque: vec![[0.0; 2]; n],
            phases,
            r_bar: vec![Vector2::zeros(); n],
            b_last: vec![0.0; n],
        }
    }

    /// Formation error of the current r̄ under the graph in force at t (see the module doc).
    fn formation_error_now(&self, t: f64) -> f64 {
        let k = self.topologies.iter().rposition(|p| p.0 <= t).unwrap_or(0);
        let (_, edges, phi) = &self.topologies[k];
        // NaN-propagating max: a diverged run must not report a formation error of 0.
        edges.iter().map(|&(i, j)| (phi[i] * self.r_bar[i] - phi[j] * self.r_bar[j]).norm()).fold(0.0, nan_max)
    }

    /// Observes tick `tick` (time t = tick · period): the measured state, the applied torques
    /// (`None` for the final state at T), ‖θ̂_i‖, b_i(t) and J(t).
    pub fn observe(
        &mut self,
        tick: usize,
        arms: &[ArmState],
        tau: Option<&[Vector2<f64>]>,
        theta_hat_norm: impl Fn(usize) -> f64,
        b: &[f64],
        j: &SignalSample,
    ) {
        let t = SimClock::new(self.period).time(tick as u64);
        for i in 0..self.n {
            self.r_bar[i] = arms[i].q - b[i] * j.j - self.h[i];
        }
        if let Some(settle) = &mut self.settle {
            settle.extend(arms.iter().map(|a| [a.q[0], a.q[1]]));
        }
        if let Some(tau) = tau {
            for (m, t) in self.max_abs_torque.iter_mut().zip(tau) {
                m[0] = nan_max(m[0], t[0].abs());
                m[1] = nan_max(m[1], t[1].abs());
            }
        }
        let in_window = self.phases.iter().position(|p| t >= p.window_from_s && t < p.until_s);
        let record = tau.is_none() || tick.is_multiple_of(self.record_every);
        if in_window.is_none() && !record {
            return;
        }
        if record {
            self.b_last.copy_from_slice(b);
        }
        let fe = self.formation_error_now(t);
        if let Some(k) = in_window {
            let mut vel = 0.0f64;
            let mut lit = 0.0f64;
            for i in 0..self.n {
                vel = nan_max(vel, (arms[i].dq - b[i] * j.dj).norm());
                lit = nan_max(lit, self.r_bar[i].norm());
            }
            let p = &mut self.phases[k];
            p.formation_error_r_bar = nan_max(p.formation_error_r_bar, fe);
            p.velocity_error = nan_max(p.velocity_error, vel);
            p.literal_error = nan_max(p.literal_error, lit);
            p.samples += 1;
        }
        if record {
            self.times.push(t);
            self.formation_error.push(fe);
            for (i, a) in arms.iter().enumerate() {
                let tau_i = tau.map_or([f64::NAN; 2], |t| [t[i][0], t[i][1]]);
                self.rows.push(RobotSample {
                    q: [a.q[0], a.q[1]],
                    dq: [a.dq[0], a.dq[1]],
                    tau: tau_i,
                    theta_hat_norm: theta_hat_norm(i),
                });
            }
        }
    }

    /// The formation error of the newest row recorded (None before the first).
    pub fn last_formation_error(&self) -> Option<f64> {
        self.formation_error.last().copied()
    }

    /// The run diverged (it ends here: the caller records the state it found and finishes).
    pub fn diverged(&mut self, d: Divergence) {
        self.end.get_or_insert(End::Diverged(d));
    }

    /// Real time: the whole fleet has been in the plant's reflex (braked: its controllers fell
    /// behind) for the scenario's `faults.reflex_stop_s`; the run ends here, its state finite.
    pub fn reflex(&mut self, reason: String) {
        self.end.get_or_insert(End::Reflex(reason));
    }

    /// The run ended before its horizon for `reason` (a signal, a dead process).
    pub fn aborted(&mut self, reason: String) {
        self.end.get_or_insert(End::Aborted(reason));
    }

    /// Ends the recording. The last [`Self::observe`] must have been the final state (tau None).
    pub fn finish(self, steps: u64, wall_time_s: f64) -> Recording {
        let final_row = self.rows.len().saturating_sub(self.n);
        let final_state: Vec<RobotSample> = self.rows[final_row..].to_vec();
        let formation_error_final = self.formation_error.last().copied().unwrap_or(f64::NAN);
        // Settling is measured against the state at T: meaningless for a run that ended early.
        let settling_time_s =
            self.settle.as_ref().filter(|_| self.end.is_none()).map(|h| settling_times(h, self.n, self.period));
        let settling_time_q_star_s = match (&self.q_star, &self.settle, &self.end) {
            (Some(q), Some(h), None) => Some(settling_times_to(h, self.n, self.period, q)),
            _ => None,
        };
        Recording {
            n: self.n,
            times: self.times,
            rows: self.rows,
            formation_error: self.formation_error,
            final_state,
            formation_error_final,
            settling_time_s,
            settling_time_q_star_s,
            max_abs_torque: self.max_abs_torque,
            tracking: self.phases,
            steps,
            wall_time_s,
            threads: 1,
            b_final: self.b_last,
            end: self.end,
        }
    }
}

/// max that propagates NaN (f64::max drops it): a diverged run must not report a finite maximum.
#[inline]
pub(super) fn nan_max(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() { f64::NAN } else { a.max(b) }
}

/// How a run ended, when not at its horizon.
#[derive(Debug, Clone, PartialEq)]
pub enum End {
    /// The plant left the finite numbers or the state bound.
    Diverged(Divergence),
    /// Real time: the fleet stood braked by the plant's reflex (its torques too late or too
    /// old) for `faults.reflex_stop_s`: stopped safely, as a real arm's controller interface
    /// stops it, with what happened.
    Reflex(String),
    /// Stopped early (signal, a dead process), with the reason.
    Aborted(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settling_against_q_star_is_never_before_the_last_time_outside_the_band() {
        let target = [Vector2::new(1.0, -1.0)];
        // Outside at ticks 0..=5 (a late excursion at 5), inside from 6 on: settled at 6 periods.
        let mut h: Vec<[f64; 2]> = (0..10).map(|m| [1.0 + if m <= 3 || m == 5 { 0.1 } else { 1e-6 }, -1.0]).collect();
        let st = settling_times_to(&h, 1, 0.1, &target);
        assert!((st[0][0].unwrap() - 0.6).abs() < 1e-12, "{st:?}");
        assert_eq!(st[0][1], Some(0.0), "always inside");
        // Outside at T: not settled, even though q(T) itself is "stable".
        h.push([1.5, -1.0]);
        h.push([1.5, -1.0]);
        assert_eq!(settling_times_to(&h, 1, 0.1, &target)[0][0], None);
        // A NaN is outside every band.
        let nan = [[1.0, f64::NAN], [1.0, -1.0]];
        assert!((settling_times_to(&nan, 1, 0.1, &target)[0][1].unwrap() - 0.1).abs() < 1e-12);
    }

    #[test]
    fn settling_finds_the_last_excursion() {
        // One robot, joint 0 moves until tick 3 then holds; joint 1 moves at the last tick.
        let h = vec![[0.0, 0.0], [1.0, 0.0], [0.5, 0.0], [0.2, 0.0], [0.2, 0.0], [0.2, 0.0], [0.2, 1.0]];
        let st = settling_times(&h, 1, 0.1);
        assert!((st[0][0].unwrap() - 0.3).abs() < 1e-12, "{st:?}");
        assert_eq!(st[0][1], None);
        let still = vec![[0.0, 0.0]; 4];
        assert_eq!(settling_times(&still, 1, 0.1)[0], [Some(0.0), Some(0.0)]);
    }
}
