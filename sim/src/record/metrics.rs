//! A finished run ([`Recording`]) and its metrics (metrics.json), as the module doc of
//! [`super`] defines them.

use super::{End, PhaseTracking, RobotSample, nan_max};
use formation_core::ids::RobotId;
use formation_core::plant::Divergence;
use formation_core::scenario::Scenario;
use nalgebra::Vector2;
use serde::Serialize;

/// The paper's ODE45 step (s), to express settling times as Table 2/3 iterations.
pub const PAPER_STEP_S: f64 = 0.15;
/// The band of Remark 5 (rad).
pub const SETTLING_BAND: f64 = 2e-5;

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
pub(super) fn settling_times_to(
    history: &[[f64; 2]],
    n: usize,
    period: f64,
    target: &[Vector2<f64>],
) -> Vec<[Option<f64>; 2]> {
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
pub(super) fn settling_times(history: &[[f64; 2]], n: usize, period: f64) -> Vec<[Option<f64>; 2]> {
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
    /// b_i of the last recorded row: the schedule's at T in process, the one the held torque
    /// came with in a fleet (in real time an earlier tick's).
    pub b_final: Vec<f64>,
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
    /// schedule. None when the recorded b of those robots at T is still the phase's own (B does
    /// not change at T, or a real-time row at T holds an earlier tick's torque and its b).
    fn schedule_change_at_t(&self, s: &Scenario) -> Option<ScheduleChangeAtT> {
        let tr = s.tracking.as_ref()?;
        let horizon = s.sim.horizon;
        let ending: Vec<&formation_core::scenario::TenderPhase> =
            tr.tenders.phases.iter().filter(|p| (p.until - horizon).abs() <= 1e-9 * horizon.max(1.0)).collect();
        if ending.is_empty() || self.end.is_some() {
            return None;
        }
        let k = self.times.len().checked_sub(2)?;
        // The robots whose recorded b at T is not the one of the phase that ends there. A
        // real-time row at T holds the torque (and its b) of an earlier tick: no jump there.
        let before = horizon - 0.5 * s.sim.control_period;
        let mut robots: Vec<usize> = ending
            .iter()
            .flat_map(|p| p.robots.iter().copied())
            .filter(|&i| self.b_final[i] != tr.tenders.b(i, before))
            .map(|i| i + 1)
            .collect();
        if robots.is_empty() {
            return None;
        }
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
