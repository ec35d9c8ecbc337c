//! The plant: every arm with its true θ_i, integrated under held torques (sampled data).
//! [`crate::protocol::PlantTick`] wraps it with the sensor/actuator links and the held torques.

pub mod closed_loop;
pub mod integrate;
use crate::dynamics::{Theta, forward_dynamics};
use crate::ids::RobotId;
use crate::scenario::{Integrator, Scenario};
pub use closed_loop::{ClosedLoop, Segment};
pub use integrate::{AdaptiveStats, Dopri5, OdeState, dopri5, rk4_step};
use nalgebra::{Vector2, Vector4};

/// |q| (rad) and |q̇| (rad/s) past which an arm has left any plausible motion (a 2-link arm at
/// 10^6 rad/s turns 160 000 times a second): a state beyond it, or non-finite, means the run has
/// diverged. Far above anything a converging or even a badly tuned run reaches (the paper's runs
/// stay below 10^2), so it never flags a run that is merely slow.
pub const STATE_BOUND: f64 = 1e6;

/// A run left the finite numbers (or [`STATE_BOUND`]): when, which robot, and what.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Divergence {
    /// Sim time of the first state found out of bounds (s).
    pub t_s: f64,
    /// The first robot (in robot order) out of bounds.
    pub robot: RobotId,
    /// What, e.g. `q̇[2] = NaN` or `q[1] = 3.1e7 rad (bound 1e6)`.
    pub what: String,
}

/// One arm's measured state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmState {
    /// q (rad).
    pub q: Vector2<f64>,
    /// q̇ (rad/s).
    pub dq: Vector2<f64>,
}

impl ArmState {
    fn pack(&self) -> Vector4<f64> {
        Vector4::new(self.q[0], self.q[1], self.dq[0], self.dq[1])
    }
    fn unpack(x: &Vector4<f64>) -> Self {
        Self { q: Vector2::new(x[0], x[1]), dq: Vector2::new(x[2], x[3]) }
    }
}

/// The torque a plant applies for a commanded τ: clamped per joint to `limit`, if any.
#[inline]
pub fn limited(tau: &Vector2<f64>, limit: Option<&Vector2<f64>>) -> Vector2<f64> {
    match limit {
        Some(l) => Vector2::new(tau[0].clamp(-l[0], l[0]), tau[1].clamp(-l[1], l[1])),
        None => *tau,
    }
}

/// The first arm whose state is non-finite or beyond [`STATE_BOUND`], as of sim time `t`.
pub fn check_arms(arms: &[ArmState], t: f64) -> Option<Divergence> {
    let ok = |x: &f64| x.abs() <= STATE_BOUND; // false for NaN
    let i = arms.iter().position(|a| !(a.q.iter().all(ok) && a.dq.iter().all(ok)))?;
    let a = &arms[i];
    let named =
        [("q[1]", a.q[0], "rad"), ("q[2]", a.q[1], "rad"), ("q̇[1]", a.dq[0], "rad/s"), ("q̇[2]", a.dq[1], "rad/s")];
    let (name, v, unit) = named.into_iter().find(|(_, v, _)| !ok(v)).unwrap_or(named[0]);
    let what =
        if v.is_finite() { format!("{name} = {v:e} {unit} (bound {STATE_BOUND:e})") } else { format!("{name} = {v}") };
    Some(Divergence { t_s: t, robot: RobotId::from_index(i), what })
}

/// How the plant integrates an arm: the scenario's integrator, its step and torque limit.
#[derive(Debug, Clone, Copy)]
struct Integration {
    torque_limit: Option<Vector2<f64>>,
    integrator: Integrator,
    dt: f64,
    substeps: usize,
}

impl Integration {
    /// One control period of an arm under the (already limited) torque `tau`; the steps taken.
    #[inline]
    fn period(&self, theta: &Theta, arm: &mut ArmState, h_last: &mut f64, tau: &Vector2<f64>, period: f64) -> u64 {
        let f = |x: &Vector4<f64>| {
            let q = Vector2::new(x[0], x[1]);
            let dq = Vector2::new(x[2], x[3]);
            let ddq = forward_dynamics(theta, &q, &dq, tau);
            Vector4::new(x[2], x[3], ddq[0], ddq[1])
        };
        let mut x = arm.pack();
        let steps = match self.integrator {
            Integrator::Rk4 => {
                for _ in 0..self.substeps {
                    x = rk4_step(&f, &x, self.dt);
                }
                self.substeps as u64
            }
            Integrator::Dopri5 { rtol, atol } => {
                let st = dopri5(&f, &mut x, period, *h_last, rtol, atol);
                *h_last = st.last_h.max(1e-9);
                st.accepted as u64
            }
        };
        *arm = ArmState::unpack(&x);
        steps
    }

    /// RK4 steps of at most `dt` over `span`, the torque a function of q̇; the steps taken.
    fn rk4_span(
        &self,
        theta: &Theta,
        arm: &mut ArmState,
        span: f64,
        tau: impl Fn(&Vector2<f64>) -> Vector2<f64>,
    ) -> u64 {
        if span <= 0.0 {
            return 0;
        }
        let steps = ((span / self.dt) - 1e-9).ceil().max(1.0) as usize;
        let f = |x: &Vector4<f64>| {
            let dq = Vector2::new(x[2], x[3]);
            let ddq = forward_dynamics(theta, &Vector2::new(x[0], x[1]), &dq, &tau(&dq));
            Vector4::new(x[2], x[3], ddq[0], ddq[1])
        };
        let mut x = arm.pack();
        let h = span / steps as f64;
        for _ in 0..steps {
            x = rk4_step(&f, &x, h);
        }
        *arm = ArmState::unpack(&x);
        steps as u64
    }

    /// `span` seconds of an arm under a viscous brake, τ = -D q̇ per joint (then the torque
    /// limit), evaluated inside every RK4 step.
    fn braked(&self, theta: &Theta, arm: &mut ArmState, damping: &Vector2<f64>, span: f64) -> u64 {
        let limit = self.torque_limit;
        self.rk4_span(theta, arm, span, |dq| limited(&-damping.component_mul(dq), limit.as_ref()))
    }
}

/// All arms of the fleet with their true parameters.
#[derive(Debug, Clone)]
pub struct Plant {
    /// Current state of every arm.
    pub arms: Vec<ArmState>,
    theta: Vec<Theta>,
    cfg: Integration,
    /// Per-arm last accepted dopri5 step (first trial of the next interval).
    h_last: Vec<f64>,
    /// Per-arm accepted integration steps so far.
    arm_steps: Vec<u64>,
}

impl Plant {
    /// The plant of a scenario at t = 0.
    pub fn new(s: &Scenario) -> Self {
        Self {
            arms: s.robots.iter().map(|r| ArmState { q: r.q0, dq: r.dq0 }).collect(),
            theta: s.robots.iter().map(|r| r.theta).collect(),
            cfg: Integration {
                torque_limit: s.torque_limit,
                integrator: s.sim.integrator,
                dt: s.sim.dt,
                substeps: s.sim.substeps,
            },
            h_last: vec![s.sim.dt; s.len()],
            arm_steps: vec![0; s.len()],
        }
    }

    /// Accepted integration steps so far (all arms).
    pub fn steps(&self) -> u64 {
        self.arm_steps.iter().sum()
    }

    /// The first arm whose state is non-finite or beyond [`STATE_BOUND`], as of sim time `t`.
    pub fn check(&self, t: f64) -> Option<Divergence> {
        check_arms(&self.arms, t)
    }

    /// The torque the plant applies for a commanded τ: clamped per joint to the limit, if any.
    #[inline]
    pub fn applied(&self, tau: &Vector2<f64>) -> Vector2<f64> {
        limited(tau, self.cfg.torque_limit.as_ref())
    }

    /// Advances arm `i` by `span` seconds (less than a control period: the real-time plant
    /// applies a torque from the moment it arrives), with RK4 steps of at most `dt`.
    pub fn advance_arm_span(&mut self, i: usize, tau: &Vector2<f64>, span: f64) {
        match self.cfg.integrator {
            Integrator::Rk4 => {
                self.arm_steps[i] += self.cfg.rk4_span(&self.theta[i], &mut self.arms[i], span, |_| *tau)
            }
            Integrator::Dopri5 { .. } if span > 0.0 => self.advance_arm(i, tau, span),
            Integrator::Dopri5 { .. } => {}
        }
    }

    /// Advances arm `i` by `span` seconds under a viscous brake, τ = -D q̇ per joint (then the
    /// torque limit), evaluated inside every RK4 step of at most `dt` (so a stiff brake stays
    /// stable where a torque sampled once per control period would not). The actuator
    /// watchdog's brake (real time, [`crate::scenario::ActuatorWatchdog`]).
    pub fn advance_arm_braked(&mut self, i: usize, damping: &Vector2<f64>, span: f64) {
        self.arm_steps[i] += self.cfg.braked(&self.theta[i], &mut self.arms[i], damping, span);
    }

    /// The viscous brake's torque on arm `i` now (what [`Self::advance_arm_braked`] applies at
    /// the start of a span).
    pub fn brake_torque(&self, i: usize, damping: &Vector2<f64>) -> Vector2<f64> {
        limited(&-damping.component_mul(&self.arms[i].dq), self.cfg.torque_limit.as_ref())
    }

    /// Advances arm `i` by one control period under the (already limited) torque `tau`.
    #[inline]
    pub fn advance_arm(&mut self, i: usize, tau: &Vector2<f64>, period: f64) {
        self.arm_steps[i] += self.cfg.period(&self.theta[i], &mut self.arms[i], &mut self.h_last[i], tau, period);
    }

    /// Every arm, to advance one control `period` under `applied` (or, where `brake` has a
    /// damping, braked) as an [`ArmSpan`] that may be split and advanced on any thread.
    pub fn span<'a>(
        &'a mut self,
        applied: &'a [Vector2<f64>],
        brake: &'a [Option<Vector2<f64>>],
        period: f64,
    ) -> ArmSpan<'a> {
        ArmSpan {
            first: 0,
            cfg: self.cfg,
            period,
            arms: &mut self.arms,
            h_last: &mut self.h_last,
            steps: &mut self.arm_steps,
            theta: &self.theta,
            applied,
            brake,
        }
    }
}

/// Consecutive arms of a [`Plant`] to advance one control period ([`Plant::span`]). Each arm's
/// period depends on its own state, torque and parameters only, so however the arms are split
/// ([`Self::split_at`]) and on whatever threads the parts run, the plant ends bit for bit where
/// [`crate::protocol::PlantTick::advance`] (one span, in order) takes it.
#[derive(Debug)]
pub struct ArmSpan<'a> {
    first: usize,
    cfg: Integration,
    period: f64,
    arms: &'a mut [ArmState],
    h_last: &'a mut [f64],
    steps: &'a mut [u64],
    theta: &'a [Theta],
    applied: &'a [Vector2<f64>],
    brake: &'a [Option<Vector2<f64>>],
}

impl<'a> ArmSpan<'a> {
    /// Arms in this span.
    pub fn len(&self) -> usize {
        self.arms.len()
    }

    /// Whether the span has no arm.
    pub fn is_empty(&self) -> bool {
        self.arms.is_empty()
    }

    /// Index of the span's first arm in the plant.
    pub fn first(&self) -> usize {
        self.first
    }

    /// The first `at` arms and the rest (`at` ≤ [`Self::len`]).
    pub fn split_at(self, at: usize) -> (Self, Self) {
        let Self { first, cfg, period, arms, h_last, steps, theta, applied, brake } = self;
        let (a0, a1) = arms.split_at_mut(at);
        let (h0, h1) = h_last.split_at_mut(at);
        let (s0, s1) = steps.split_at_mut(at);
        let (t0, t1) = theta.split_at(at);
        let (p0, p1) = applied.split_at(at);
        let (b0, b1) = brake.split_at(at);
        (
            ArmSpan { first, cfg, period, arms: a0, h_last: h0, steps: s0, theta: t0, applied: p0, brake: b0 },
            ArmSpan {
                first: first + at,
                cfg,
                period,
                arms: a1,
                h_last: h1,
                steps: s1,
                theta: t1,
                applied: p1,
                brake: b1,
            },
        )
    }

    /// One control period of every arm of the span.
    pub fn advance(self) {
        let it = self.arms.iter_mut().zip(self.h_last.iter_mut()).zip(self.steps.iter_mut());
        for (i, ((arm, h), n)) in it.enumerate() {
            let theta = &self.theta[i];
            *n += match &self.brake[i] {
                Some(d) => self.cfg.braked(theta, arm, d, self.period),
                None => self.cfg.period(theta, arm, h, &self.applied[i], self.period),
            };
        }
    }
}
