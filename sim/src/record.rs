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

/// The band of Remark 5 (rad).
pub const SETTLING_BAND: f64 = 2e-5;
/// The paper's ODE45 step (s), to express settling times as Table 2/3 iterations.
pub const PAPER_STEP_S: f64 = 0.15;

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
            end: self.end,
        }
    }
}

/// max that propagates NaN (f64::max drops it): a diverged run must not report a finite maximum.
#[inline]
fn nan_max(a: f64, b: f64) -> f64 {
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

/// h_i + φ_i z* for every robot (see the module doc), or why it is not defined.
pub fn end_offsets(s: &Scenario) -> Result<Vec<Vector2<f64>>, String> {
    if s.topologies.len() > 1 {
        return Err(format!("the graph switches ({} topologies): no fixed end point", s.topologies.len()));
    }
    let h: Vec<Vector2<f64>> = s.robots.iter().map(|r| r.h).collect();
    formation_core::graph::formation_end_point(&s.graph, &s.gauge, &h)
        .ok_or_else(|| "pi is not defined: the graph has no spanning tree (or more than 512 robots)".to_string())
}

/// q* at T: the end offsets, plus b_i(T) J(T) with tracking.
pub fn q_star_at_end(s: &Scenario) -> Result<Vec<Vector2<f64>>, String> {
    let mut q = end_offsets(s)?;
    if let Some(tr) = &s.tracking {
        let j = tr.signal.sample(s.sim.horizon).j;
        for (i, qi) in q.iter_mut().enumerate() {
            *qi += j * tr.tenders.b(i, s.sim.horizon);
        }
    }
    Ok(q)
}

/// Settling time of every coordinate against a fixed target (q*), T included.
fn settling_times_to(history: &[[f64; 2]], n: usize, period: f64, target: &[Vector2<f64>]) -> Vec<[Option<f64>; 2]> {
    let ticks = history.len() / n;
    let mut out = vec![[None; 2]; n];
    if ticks == 0 {
        return out;
    }
    for i in 0..n {
        for k in 0..2 {
            // A NaN is outside every band.
            let inside = |m: usize| (history[m * n + i][k] - target[i][k]).abs() < SETTLING_BAND;
            let outside = (0..ticks).rev().find(|&m| !inside(m));
            out[i][k] = match outside {
                Some(m) if m == ticks - 1 => None,
                Some(m) => Some((m + 1) as f64 * period),
                None => Some(0.0),
            };
        }
    }
    out
}

/// Settling time of every coordinate from q at every tick (see the module doc).
fn settling_times(history: &[[f64; 2]], n: usize, period: f64) -> Vec<[Option<f64>; 2]> {
    let ticks = history.len() / n;
    let mut out = vec![[None; 2]; n];
    if ticks < 2 {
        return out;
    }
    for i in 0..n {
        for k in 0..2 {
            let fin = history[(ticks - 1) * n + i][k];
            // Last tick outside the band, scanning back from the tick before T.
            let outside = (0..ticks - 1).rev().find(|&m| (history[m * n + i][k] - fin).abs() >= SETTLING_BAND);
            out[i][k] = match outside {
                Some(m) if m == ticks - 2 => None,
                Some(m) => Some((m + 1) as f64 * period),
                None => Some(0.0),
            };
        }
    }
    out
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct Recording {
    /// Robots.
    pub n: usize,
    /// Recorded times (s); the last is T.
    pub times: Vec<f64>,
    /// `rows[k * n + i]`: robot i at `times[k]`.
    pub rows: Vec<RobotSample>,
    /// Formation error at each recorded time.
    pub formation_error: Vec<f64>,
    /// Every robot at T.
    pub final_state: Vec<RobotSample>,
    /// Formation error at T.
    pub formation_error_final: f64,
    /// Settling times per robot and joint (None: history not kept).
    pub settling_time_s: Option<Vec<[Option<f64>; 2]>>,
    /// Settling times against q* (None: not a formation scenario with a fixed end point, or no
    /// history, or the run ended early).
    pub settling_time_q_star_s: Option<Vec<[Option<f64>; 2]>>,
    /// max |τ_ik| over the run.
    pub max_abs_torque: Vec<[f64; 2]>,
    /// Per tender phase (empty without tracking).
    pub tracking: Vec<PhaseTracking>,
    /// Plant integration steps (all arms).
    pub steps: u64,
    /// Wall time of the run (s).
    pub wall_time_s: f64,
    /// Threads the run's loop used (1 unless the in-process run spread a large fleet over them).
    pub threads: usize,
    /// How the run ended before its horizon, if it did.
    pub end: Option<End>,
}

impl Recording {
    /// `"ok"`, `"diverged"`, `"reflex"` or `"aborted"`.
    pub fn outcome(&self) -> &'static str {
        match &self.end {
            None => "ok",
            Some(End::Diverged(_)) => "diverged",
            Some(End::Reflex(_)) => "reflex",
            Some(End::Aborted(_)) => "aborted",
        }
    }

    /// Marks a finished recording as aborted (the launcher learns why after the fact).
    pub fn set_aborted(&mut self, reason: String) {
        if self.end.is_none() {
            self.end = Some(End::Aborted(reason));
        }
    }

    /// Robot i at recorded index k.
    pub fn at(&self, k: usize, i: usize) -> &RobotSample {
        &self.rows[k * self.n + i]
    }

    /// The metrics of metrics.json.
    pub fn metrics(&self, s: &Scenario) -> Metrics {
        let max_speed_final =
            self.final_state.iter().map(|r| (r.dq[0] * r.dq[0] + r.dq[1] * r.dq[1]).sqrt()).fold(0.0, nan_max);
        let q_star = q_star_at_end(s);
        let distance_to_q_star_final = q_star.as_ref().ok().map(|q| {
            self.final_state
                .iter()
                .zip(q)
                .flat_map(|(r, qs)| [(r.q[0] - qs[0]).abs(), (r.q[1] - qs[1]).abs()])
                .fold(0.0, nan_max)
        });
        let settling_iterations_0_15 = self
            .settling_time_s
            .as_ref()
            .map(|st| st.iter().map(|r| [r[0].map(|t| t / PAPER_STEP_S), r[1].map(|t| t / PAPER_STEP_S)]).collect());
        Metrics {
            outcome: self.outcome(),
            divergence: match &self.end {
                Some(End::Diverged(d)) => Some(d.clone()),
                _ => None,
            },
            aborted: match &self.end {
                Some(End::Aborted(r)) => Some(r.clone()),
                _ => None,
            },
            reflex: match &self.end {
                Some(End::Reflex(r)) => Some(r.clone()),
                _ => None,
            },
            ended_at_s: self.times.last().copied().unwrap_or(0.0),
            scenario: s.name.clone(),
            robots: self.n,
            protocol: s.protocol.as_str().into(),
            horizon_s: s.sim.horizon,
            dt_s: s.sim.dt,
            control_period_s: s.sim.control_period,
            controller: s.sim.controller.as_str().into(),
            integrator: s.sim.integrator.as_str().into(),
            neighbour_data: s.sim.neighbour_pattern.as_str().into(),
            steps: self.steps,
            ticks: s.sim.ticks,
            wall_time_s: self.wall_time_s,
            threads: self.threads,
            formation_error_initial: self.formation_error.first().copied().unwrap_or(f64::NAN),
            formation_error_final: self.formation_error_final,
            max_speed_final,
            settling_time_s: self.settling_time_s.clone(),
            settling_iterations_0_15,
            final_q_star: q_star.as_ref().ok().map(|q| q.iter().map(|v| [v[0], v[1]]).collect()),
            q_star_note: match (&q_star, &s.tracking) {
                (Err(why), _) => Some(why.clone()),
                (Ok(_), Some(_)) => Some(
                    "tracking: q*(T) = b_i(T) J(T) + h_i + phi_i z*; no settling against it (it moves with J)".into(),
                ),
                (Ok(_), None) => None,
            },
            distance_to_q_star_final,
            settling_time_q_star_s: self.settling_time_q_star_s.clone(),
            final_q: self.final_state.iter().map(|r| r.q).collect(),
            max_abs_torque: self.max_abs_torque.clone(),
            tracking_error: self.tracking.clone(),
            schedule_change_at_t: self.schedule_change_at_t(s),
            inputs: inputs_json(s),
        }
    }

    /// When a tender phase ends exactly at the horizon (a `--horizon` that cuts it, or a file
    /// whose phase runs to T), B(T) is already the next schedule, so the error at T is measured
    /// against a reference that just jumped (h4-g2-b2 `--horizon 10`: 0.22 at 9.99 s, 1.15 at
    /// T). Says so, with the error at the last recorded time before T, under the phase's own
    /// schedule. None when B does not change at T.
    fn schedule_change_at_t(&self, s: &Scenario) -> Option<ScheduleChangeAtT> {
        let tr = s.tracking.as_ref()?;
        let horizon = s.sim.horizon;
        let ending: Vec<&formation_core::scenario::TenderPhase> =
            tr.tenders.phases.iter().filter(|p| (p.until - horizon).abs() <= 1e-9 * horizon.max(1.0)).collect();
        if ending.is_empty() || self.end.is_some() {
            return None;
        }
        let k = self.times.len().checked_sub(2)?;
        let mut robots: Vec<usize> = ending.iter().flat_map(|p| p.robots.iter().map(|i| i + 1)).collect();
        robots.sort_unstable();
        robots.dedup();
        Some(ScheduleChangeAtT {
            robots,
            before_t_s: self.times[k],
            formation_error_before_t: self.formation_error[k],
            why: "a tender phase ends at the horizon: at T these robots' b is already that of the next schedule, so \
                  the error at T is measured against a reference that jumped; formation_error_before_t is the error \
                  at the last recorded time under the phase's own schedule"
                .into(),
        })
    }
}

/// metrics.json `schedule_change_at_t` (see [`Recording::metrics`]).
#[derive(Debug, Clone, Serialize)]
pub struct ScheduleChangeAtT {
    /// The robots whose tender phase ends at T.
    pub robots: Vec<usize>,
    /// The last recorded time before T (s).
    pub before_t_s: f64,
    /// The formation error then (rad).
    pub formation_error_before_t: f64,
    /// Why the two differ.
    pub why: String,
}

/// metrics.json (documented field by field in docs/outputs.md).
#[derive(Debug, Clone, Serialize)]
pub struct Metrics {
    /// How the run ended: `ok` (at its horizon), `diverged` (the plant left the finite numbers
    /// or the state bound: see `divergence`) or `aborted` (stopped early: see `aborted`).
    pub outcome: &'static str,
    /// When, which robot and what, for a diverged run.
    pub divergence: Option<Divergence>,
    /// Why, for an aborted run.
    pub aborted: Option<String>,
    /// What happened, for a run the plant's reflex ended (real time).
    pub reflex: Option<String>,
    /// Sim time of the last recorded state (T for a complete run) (s).
    pub ended_at_s: f64,
    /// Scenario name.
    pub scenario: String,
    /// Robot count.
    pub robots: usize,
    /// Protocol.
    pub protocol: String,
    /// T (s).
    pub horizon_s: f64,
    /// Plant step (s).
    pub dt_s: f64,
    /// Control period (s).
    pub control_period_s: f64,
    /// `sampled` (the law once per control period, torque held) or `continuous` (the law inside
    /// the integrator; `steps` then counts accepted Dormand-Prince steps of the whole fleet's ODE).
    pub controller: String,
    /// Integrator.
    pub integrator: String,
    /// Information pattern.
    pub neighbour_data: String,
    /// Plant integration steps over all arms.
    pub steps: u64,
    /// Control ticks.
    pub ticks: usize,
    /// Wall time (s).
    pub wall_time_s: f64,
    /// Threads of the run's loop.
    pub threads: usize,
    /// The same at t = 0.
    pub formation_error_initial: f64,
    /// max over edges of ‖φ_i r̄_i(T) − φ_j r̄_j(T)‖₂.
    pub formation_error_final: f64,
    /// max_i ‖q̇_i(T)‖₂.
    pub max_speed_final: f64,
    /// `[robot][joint]` settling time (s) or null.
    pub settling_time_s: Option<Vec<[Option<f64>; 2]>>,
    /// The same in 0.15 s iterations.
    pub settling_iterations_0_15: Option<Vec<[Option<f64>; 2]>>,
    /// q*: where the law ends (module doc), at T; null when not defined (see `q_star_note`).
    pub final_q_star: Option<Vec<[f64; 2]>>,
    /// Why q* is null, or how it was taken (tracking).
    pub q_star_note: Option<String>,
    /// max_ik |q_ik(T) − q*_ik|.
    pub distance_to_q_star_final: Option<f64>,
    /// `[robot][joint]` settling time against q* (s) or null.
    pub settling_time_q_star_s: Option<Vec<[Option<f64>; 2]>>,
    /// q_i(T).
    pub final_q: Vec<[f64; 2]>,
    /// max |τ_ik|.
    pub max_abs_torque: Vec<[f64; 2]>,
    /// Per tender phase.
    pub tracking_error: Vec<PhaseTracking>,
    /// Set when B(t) changes at T (a tender phase ends at the horizon): the error just before.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub schedule_change_at_t: Option<ScheduleChangeAtT>,
    /// The resolved scenario.
    pub inputs: serde_json::Value,
}

/// The resolved scenario, so that a result carries what produced it.
pub fn inputs_json(s: &Scenario) -> serde_json::Value {
    use serde_json::json;
    let pi = formation_core::graph::left_null_vector(&s.graph, &s.gauge).map(|p| p.iter().copied().collect::<Vec<_>>());
    json!({
        "protocol": s.protocol.as_str(),
        "edges": s.graph.edges().iter().map(|e| json!({"from": RobotId::from_index(e.from), "to": RobotId::from_index(e.to), "weight": e.weight})).collect::<Vec<_>>(),
        "phi": s.gauge.phi,
        "pi": pi,
        "h": s.robots.iter().map(|r| [r.h[0], r.h[1]]).collect::<Vec<_>>(),
        "gains": s.robots.iter().map(|r| json!({
            "alpha": r.gains.alpha,
            "beta": [r.gains.beta[0], r.gains.beta[1]],
            "k1": [r.gains.k1[0], r.gains.k1[1]],
            "k2": [r.gains.k2[0], r.gains.k2[1]],
            "gamma": r.gains.gamma.as_slice(),
            "sig_derivative_delta": r.gains.sig_delta,
        })).collect::<Vec<_>>(),
        "robots": s.robots.iter().enumerate().map(|(i, r)| json!({
            "id": RobotId::from_index(i),
            "m1": r.params.m1, "m2": r.params.m2, "l1": r.params.l1, "l2": r.params.l2,
            "theta": r.theta.as_slice(),
            "q0": [r.q0[0], r.q0[1]],
            "dq0": [r.dq0[0], r.dq0[1]],
            "theta_hat0": r.theta_hat0.as_slice(),
        })).collect::<Vec<_>>(),
        "tracking": s.file.tracking,
        "torque_limit": s.torque_limit.map(|l| [l[0], l[1]]),
        "simulation": s.file.simulation,
    })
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
