//! One robot's controller: its own θ̂_i and s̄_i, evaluated once per control period.
//!
//! With r̄_i = q_i - b_i J - h_i and s̄_i = ∫ r̄_i dt (ERRATA 5; b_i = 0 gives eqs 7-13):
//!
//! ```text
//! ε_i   = q_i - b_i J + (L s̄)_i                          (eq 30; eq 8 when b_i = 0)
//! ε̇_i   = q̇_i - b_i J̇ + (L r̄)_i                          (eq 31 as corrected)
//! q_ri  = b_i J̇ - (L r̄)_i - β_i sig^α(ε_i)                (eq 29; eq 7)
//! q̇_ri  = b_i J̈ - (L dr̄)_i - β_i sig^α'(ε_i) ∘ ε̇_i       (d/dt of q_ri, ERRATA 4 and 6)
//! ξ_i   = q̇_i - q_ri                                     (eq 32; eq 10)
//! τ_i   = Y_i(q_i, q̇_i, q̇_ri, q_ri) θ̂_i - K1 ξ_i - K2 sig^α(ξ_i)       (eq 33; eq 12)
//! θ̂_i  += -Γ_i Y_iᵀ ξ_i · T          (eq 34/13, forward Euler over the control period T)
//! s̄_i  += r̄_i · T                    (forward Euler)
//! ```
//!
//! where (L x)_i = Σ_j (|a_ij| x_i - a_ij x_j) (ERRATA 3). For a structurally balanced graph
//! a_ij = |a_ij| φ_i φ_j, so the robot needs no knowledge of the gauge Φ: the sign of each
//! in-edge carries it.
//!
//! A neighbour j shares (r̄_j, dr̄_j = q̇_j - b_j J̇, s̄_j): the displacement-based method needs
//! no absolute positions of others, and h_j stays private to j.
//!
//! **Tender switches** (ERRATA 5). b_i is piecewise constant. At a switch r̄_i and ε_i jump by
//! ∓J(t); s̄_i keeps integrating (it is continuous). The controller evaluates q̇_r with the b_i
//! in force at that tick and drops the Dirac impulse d b_i/dt · J that the jump would add: the
//! jump then shows up as one step of ξ, which K1 and the finite-time term absorb. A test pins
//! that the torque stays finite and bounded through a switch.
//!
//! **A step that would leave the finite numbers** (a forged or corrupt input that is finite but
//! huge, or a plant that has blown up) is refused with [`NonFiniteStep`]: θ̂_i and s̄_i keep their
//! values and the caller holds the previous torque, so one bad sample can neither reach the arm
//! as a non-finite torque nor poison the controller's state for the rest of the run.

use super::{Gains, Protocol, sig_banded, sig_derivative};
use crate::dynamics::{Regressor, Theta, regressor};
use nalgebra::Vector2;

/// A robot's own measurement at a tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// Joint angles q_i (rad).
    pub q: Vector2<f64>,
    /// Joint velocities q̇_i (rad/s).
    pub dq: Vector2<f64>,
}

/// The tracking reference this robot sees: its tender b_i and J(t), J̇(t), J̈(t).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    /// Tender element b_i(t) (0 = keep formation, 1 = track).
    pub b: f64,
    /// J(t) (rad).
    pub j: Vector2<f64>,
    /// J̇(t) (rad/s).
    pub dj: Vector2<f64>,
    /// J̈(t) (rad/s²).
    pub ddj: Vector2<f64>,
}

/// What robot j shares with the robots that listen to it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NeighbourData {
    /// r̄_j = q_j - b_j J - h_j (rad).
    pub r_bar: Vector2<f64>,
    /// d r̄_j / dt = q̇_j - b_j J̇ (rad/s).
    pub dr_bar: Vector2<f64>,
    /// s̄_j = ∫ r̄_j dt (rad·s).
    pub s_bar: Vector2<f64>,
}

impl NeighbourData {
    /// True when every number is finite (a received sample that fails this is dropped).
    pub fn is_finite(&self) -> bool {
        self.r_bar.iter().chain(self.dr_bar.iter()).chain(self.s_bar.iter()).all(|x| x.is_finite())
    }
}

/// Everything one evaluation of the law computed (for logs, state queries and tests).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlOutput {
    /// τ_i (N·m), before any plant-side torque limit.
    pub tau: Vector2<f64>,
    /// ε_i, the first sliding variable.
    pub epsilon: Vector2<f64>,
    /// ξ_i, the second sliding variable (rad/s).
    pub xi: Vector2<f64>,
    /// q_ri, the reference velocity (rad/s).
    pub q_r: Vector2<f64>,
    /// q̇_ri, the reference acceleration (rad/s²).
    pub dq_r: Vector2<f64>,
}

/// What the law gives at one instant ([`AgentController::rates`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rates {
    /// τ_i, ε_i, ξ_i, q_ri, q̇_ri.
    pub out: ControlOutput,
    /// d θ̂_i / dt = −Γ_i Y_iᵀ ξ_i (eq 13/34).
    pub theta_hat: Theta,
    /// d s̄_i / dt = r̄_i.
    pub s_bar: Vector2<f64>,
}

/// [`AgentController::step`] refused a step: the law gave a non-finite value; nothing changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the law gave a non-finite {0} for this input: step refused, θ̂ and s̄ kept")]
pub struct NonFiniteStep(pub &'static str);

/// Names the first non-finite quantity of a refused step (off the hot path).
#[cold]
fn non_finite(tau: &Vector2<f64>, theta_hat: &Theta) -> NonFiniteStep {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !finite(tau.as_slice()) {
        NonFiniteStep("torque")
    } else if !finite(theta_hat.as_slice()) {
        NonFiniteStep("θ̂")
    } else {
        NonFiniteStep("s̄")
    }
}

/// The controller of one robot.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentController {
    /// h_i, this robot's place in the formation (rad).
    pub h: Vector2<f64>,
    /// Gains of this robot.
    pub gains: Gains,
    /// Finite-time or comparison law.
    pub protocol: Protocol,
    /// θ̂_i, the current estimate of the kinetic constants.
    pub theta_hat: Theta,
    /// s̄_i = ∫ r̄_i dt, the integral formation error (rad·s), s̄_i(0) = 0.
    pub s_bar: Vector2<f64>,
}

impl AgentController {
    /// A controller at t = 0 with s̄_i = 0.
    pub fn new(h: Vector2<f64>, gains: Gains, protocol: Protocol, theta_hat0: Theta) -> Self {
        Self { h, gains, protocol, theta_hat: theta_hat0, s_bar: Vector2::zeros() }
    }

    /// The data this robot shares at this tick (computed from its own sensor data).
    #[inline]
    pub fn share(&self, m: &Measurement, r: &Reference) -> NeighbourData {
        NeighbourData { r_bar: m.q - r.b * r.j - self.h, dr_bar: m.dq - r.b * r.dj, s_bar: self.s_bar }
    }

    /// Evaluates the law at one tick and advances θ̂_i and s̄_i over the control period
    /// `period` (s). `neighbours` yields (a_ij, data of j) for every in-neighbour j whose data
    /// the robot holds. A step whose τ, θ̂ or s̄ would not be finite is refused and changes
    /// nothing (the caller holds its previous torque).
    pub fn step<'a>(
        &mut self,
        m: &Measurement,
        r: &Reference,
        neighbours: impl IntoIterator<Item = (f64, &'a NeighbourData)>,
        period: f64,
    ) -> Result<ControlOutput, NonFiniteStep> {
        let (theta_hat, s_bar) = (self.theta_hat, self.s_bar);
        let out = self.step_unchecked(m, r, neighbours, period);
        // x·0 is 0 for every finite x and NaN for ±∞ and NaN: one branch for all nine numbers.
        let probe = (out.tau * 0.0).sum() + (self.theta_hat * 0.0).sum() + (self.s_bar * 0.0).sum();
        if probe != 0.0 {
            let e = non_finite(&out.tau, &self.theta_hat);
            (self.theta_hat, self.s_bar) = (theta_hat, s_bar);
            return Err(e);
        }
        Ok(out)
    }

    /// [`Self::step`] without the finiteness check, for the in-process fast loop whose inputs
    /// come from its own plant (no untrusted input): in that loop the check costs 130 -> 205-290
    /// ns per robot-tick at 1024 robots (BENCHMARKS.md). The agents and the chaos twin use
    /// [`Self::step`]; in a run where no step is refused both give the same numbers.
    #[inline]
    pub fn step_unchecked<'a>(
        &mut self,
        m: &Measurement,
        r: &Reference,
        neighbours: impl IntoIterator<Item = (f64, &'a NeighbourData)>,
        period: f64,
    ) -> ControlOutput {
        let rates = self.rates(m, r, neighbours);
        // Forward Euler over the control period (eq 13/34 and s̄ = ∫ r̄ dt).
        self.theta_hat += rates.theta_hat * period;
        self.s_bar += rates.s_bar * period;
        rates.out
    }

    /// The law at one instant, changing nothing: its outputs and the time derivatives of the
    /// controller's own states, d θ̂_i/dt = −Γ_i Y_iᵀ ξ_i (eq 13/34) and d s̄_i/dt = r̄_i. The
    /// sampled controller ([`Self::step`]) advances θ̂ and s̄ with them by forward Euler over its
    /// period; the continuous closed loop ([`crate::plant::closed_loop`]) integrates them with
    /// the plant, as the paper writes the law.
    #[inline]
    pub fn rates<'a>(
        &self,
        m: &Measurement,
        r: &Reference,
        neighbours: impl IntoIterator<Item = (f64, &'a NeighbourData)>,
    ) -> Rates {
        let own = self.share(m, r);
        let (mut lr, mut ldr, mut ls) = (Vector2::zeros(), Vector2::zeros(), Vector2::zeros());
        for (a, nb) in neighbours {
            let w = a.abs();
            lr += w * own.r_bar - a * nb.r_bar;
            ldr += w * own.dr_bar - a * nb.dr_bar;
            ls += w * own.s_bar - a * nb.s_bar;
        }
        let (out, y) = self.evaluate(m, r, &own, &lr, &ldr, &ls);
        // Conditional integration: while the motor cannot give the torque asked, neither
        // integrator winds up (gains.saturation = "freeze").
        if let Some(l) = &self.gains.freeze_at
            && (out.tau[0].abs() >= l[0] || out.tau[1].abs() >= l[1])
        {
            return Rates { out, theta_hat: Theta::zeros(), s_bar: Vector2::zeros() };
        }
        let grad = y.transpose() * out.xi;
        Rates { out, theta_hat: -self.gains.gamma.component_mul(&grad), s_bar: own.r_bar }
    }

    /// The law itself, given the three Laplacian sums (L r̄)_i, (L dr̄)_i, (L s̄)_i; also returns
    /// the regressor Y_i(q, q̇, q̇_r, q_r) for the adaptation law.
    #[inline]
    fn evaluate(
        &self,
        m: &Measurement,
        r: &Reference,
        own: &NeighbourData,
        lr: &Vector2<f64>,
        ldr: &Vector2<f64>,
        ls: &Vector2<f64>,
    ) -> (ControlOutput, Regressor) {
        let g = &self.gains;
        let eps_alpha = match self.protocol {
            Protocol::FiniteTime => g.alpha,
            Protocol::NonFiniteTime => 1.0,
        };
        let epsilon = m.q - r.b * r.j + ls;
        let depsilon = own.dr_bar + lr;
        let q_r = r.b * r.dj - lr - g.beta.component_mul(&sig_banded(&epsilon, eps_alpha, g.sig_band));
        let dsig = sig_derivative(&epsilon, eps_alpha, g.sig_delta);
        let dq_r = r.b * r.ddj - ldr - g.beta.component_mul(&dsig.component_mul(&depsilon));
        let xi = m.dq - q_r;
        let y = regressor(&m.q, &m.dq, &dq_r, &q_r);
        let mut tau = y * self.theta_hat - g.k1.component_mul(&xi);
        if self.protocol == Protocol::FiniteTime {
            tau -= g.k2.component_mul(&sig_banded(&xi, g.alpha, g.sig_band));
        }
        (ControlOutput { tau, epsilon, xi, q_r, dq_r }, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::sig;
    use crate::dynamics::{ArmParams, coriolis, gravity, mass};
    use approx::assert_relative_eq;

    fn controller(protocol: Protocol) -> AgentController {
        let theta = ArmParams::table1(0).theta();
        AgentController::new(Vector2::new(1.0, -0.5), Gains::paper(0), protocol, theta)
    }

    #[test]
    fn a_step_that_overflows_is_refused_and_changes_nothing() {
        let mut c = controller(Protocol::FiniteTime);
        let before = c.clone();
        // Finite but absurd: K1 ξ overflows.
        let huge = Measurement { q: Vector2::zeros(), dq: Vector2::new(1e308, 0.0) };
        let err = c.step(&huge, &Reference::default(), std::iter::empty(), 1e-3).unwrap_err();
        assert_eq!(err, NonFiniteStep("torque"));
        assert_eq!(c, before, "θ̂ and s̄ must be kept");
        // A finite torque whose adaptation overflows is refused too, by θ̂.
        let nb = NeighbourData { r_bar: Vector2::new(1e307, 0.0), dr_bar: Vector2::zeros(), s_bar: Vector2::zeros() };
        let m = Measurement { q: Vector2::new(0.1, 0.2), dq: Vector2::zeros() };
        let r = c.clone().step(&m, &Reference::default(), [(1.0, &nb)], 1e-3);
        assert!(r.is_err(), "{r:?}");
        assert_eq!(c, before);
        // The next sane sample steps as if the bad ones never came.
        let a = c.step(&m, &Reference::default(), std::iter::empty(), 1e-3).unwrap();
        let b = before.clone().step(&m, &Reference::default(), std::iter::empty(), 1e-3).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn lone_robot_at_rest_on_its_slot_with_zero_integral_has_gravity_torque_only_when_epsilon_zero() {
        // No neighbours, q = 0 => ε = 0, r̄ = -h; q_r = 0, ξ = 0: τ = g(q) with exact θ̂.
        let c = controller(Protocol::FiniteTime);
        let mut c2 = c.clone();
        let m = Measurement { q: Vector2::zeros(), dq: Vector2::zeros() };
        let out = c2.step(&m, &Reference::default(), std::iter::empty(), 1e-3).unwrap();
        assert_relative_eq!(out.epsilon, Vector2::zeros());
        assert_relative_eq!(out.xi, Vector2::zeros());
        assert_relative_eq!(out.tau, gravity(&c.theta_hat, &m.q), epsilon = 1e-12);
        // s̄ integrates r̄ = q - h.
        assert_relative_eq!(c2.s_bar, -c.h * 1e-3);
        // θ̂ unchanged when ξ = 0.
        assert_relative_eq!(c2.theta_hat, c.theta_hat);
    }

    #[test]
    fn torque_matches_equation_12_term_by_term() {
        let mut c = controller(Protocol::FiniteTime);
        c.s_bar = Vector2::new(0.2, -0.1);
        let m = Measurement { q: Vector2::new(0.4, 1.3), dq: Vector2::new(-0.6, 0.25) };
        let nb = NeighbourData {
            r_bar: Vector2::new(0.1, 0.3),
            dr_bar: Vector2::new(-0.2, 0.05),
            s_bar: Vector2::new(0.0, 0.4),
        };
        let a = -2.0; // a competitive in-neighbour
        let theta = c.theta_hat;
        let g = c.gains;
        let out = c.clone().step(&m, &Reference::default(), [(a, &nb)], 1e-3).unwrap();
        // By hand, with (L x)_i = |a| x_i - a x_j.
        let r_i = m.q - c.h;
        let lr = 2.0 * r_i + 2.0 * nb.r_bar;
        let ldr = 2.0 * m.dq + 2.0 * nb.dr_bar;
        let ls = 2.0 * c.s_bar + 2.0 * nb.s_bar;
        let eps = m.q + ls;
        let deps = m.dq + lr;
        let sg = |x: f64| x.abs().powf(g.alpha).copysign(x);
        let q_r = -lr - Vector2::new(g.beta[0] * sg(eps[0]), g.beta[1] * sg(eps[1]));
        let d = |x: f64| g.alpha * (x * x + g.sig_delta * g.sig_delta).powf((g.alpha - 1.0) / 2.0);
        let dq_r = -ldr - Vector2::new(g.beta[0] * d(eps[0]) * deps[0], g.beta[1] * d(eps[1]) * deps[1]);
        let xi = m.dq - q_r;
        let model = mass(&theta, &m.q) * dq_r + coriolis(&theta, &m.q, &m.dq) * q_r + gravity(&theta, &m.q);
        let tau = model - g.k1.component_mul(&xi) - Vector2::new(g.k2[0] * sg(xi[0]), g.k2[1] * sg(xi[1]));
        assert_relative_eq!(out.epsilon, eps, epsilon = 1e-12);
        assert_relative_eq!(out.q_r, q_r, epsilon = 1e-12);
        assert_relative_eq!(out.dq_r, dq_r, epsilon = 1e-10);
        assert_relative_eq!(out.xi, xi, epsilon = 1e-12);
        assert_relative_eq!(out.tau, tau, epsilon = 1e-9);
    }

    #[test]
    fn adaptation_descends_along_minus_gamma_y_transpose_xi() {
        let mut c = controller(Protocol::FiniteTime);
        let before = c.theta_hat;
        let m = Measurement { q: Vector2::new(0.4, 1.3), dq: Vector2::new(1.0, -2.0) };
        let out = c.step(&m, &Reference::default(), std::iter::empty(), 0.01).unwrap();
        let y = regressor(&m.q, &m.dq, &out.dq_r, &out.q_r);
        let expected = before - 3.0 * 0.01 * (y.transpose() * out.xi);
        assert_relative_eq!(c.theta_hat, expected, epsilon = 1e-12);
        // The update is not trivially zero.
        assert!((c.theta_hat - before).norm() > 1e-6);
    }

    /// `gains.saturation = "freeze"`: a tick whose commanded torque reaches the limit on a
    /// joint moves neither θ̂ nor s̄; below the limit the step is the paper's, to the bit.
    #[test]
    fn conditional_integration_freezes_theta_hat_and_s_bar_at_the_limit_only() {
        let m = Measurement { q: Vector2::new(0.4, 1.3), dq: Vector2::new(1.0, -2.0) };
        let free = {
            let mut c = controller(Protocol::FiniteTime);
            let out = c.step(&m, &Reference::default(), std::iter::empty(), 0.01).unwrap();
            (c, out)
        };
        let tau = free.1.tau;
        assert!(tau.norm() > 1.0, "a torque to saturate: {tau}");
        // A limit the torque reaches on joint 2 only: frozen.
        let mut c = controller(Protocol::FiniteTime);
        c.gains.freeze_at = Some(Vector2::new(tau[0].abs() * 2.0, tau[1].abs() * 0.5));
        let before = c.clone();
        let out = c.step(&m, &Reference::default(), std::iter::empty(), 0.01).unwrap();
        assert_eq!(out.tau, tau, "the law's torque itself is unchanged (the plant limits it)");
        assert_eq!((c.theta_hat, c.s_bar), (before.theta_hat, before.s_bar), "frozen at the limit");
        assert!((free.0.theta_hat - before.theta_hat).norm() > 1e-6 && free.0.s_bar.norm() > 1e-6);
        // A limit above both torques: exactly the paper's step.
        let mut c = controller(Protocol::FiniteTime);
        c.gains.freeze_at = Some(tau.abs() * 2.0);
        c.step(&m, &Reference::default(), std::iter::empty(), 0.01).unwrap();
        assert_eq!((c.theta_hat, c.s_bar), (free.0.theta_hat, free.0.s_bar));
    }

    #[test]
    fn non_finite_time_law_drops_k2_and_uses_linear_epsilon() {
        let mut c = controller(Protocol::NonFiniteTime);
        let m = Measurement { q: Vector2::new(0.4, 1.3), dq: Vector2::new(1.0, -2.0) };
        let out = c.clone().step(&m, &Reference::default(), std::iter::empty(), 1e-3).unwrap();
        let eps = m.q;
        assert_relative_eq!(out.q_r, -c.gains.beta.component_mul(&eps), epsilon = 1e-12);
        assert_relative_eq!(out.dq_r, -c.gains.beta.component_mul(&m.dq), epsilon = 1e-12);
        let y = regressor(&m.q, &m.dq, &out.dq_r, &out.q_r);
        let tau = y * c.theta_hat - c.gains.k1.component_mul(&out.xi);
        assert_relative_eq!(out.tau, tau, epsilon = 1e-9);
        c.protocol = Protocol::FiniteTime;
        let ft = c.step(&m, &Reference::default(), std::iter::empty(), 1e-3).unwrap();
        assert!((ft.tau - out.tau).norm() > 1.0);
    }

    #[test]
    fn tracking_reference_shifts_r_bar_and_feeds_forward_j_dot() {
        let c = controller(Protocol::FiniteTime);
        let m = Measurement { q: Vector2::new(0.4, 1.3), dq: Vector2::new(1.0, -2.0) };
        let r =
            Reference { b: 1.0, j: Vector2::new(0.5, 2.0), dj: Vector2::new(1.0, -1.0), ddj: Vector2::new(0.3, 0.1) };
        let shared = c.share(&m, &r);
        assert_relative_eq!(shared.r_bar, m.q - r.j - c.h);
        assert_relative_eq!(shared.dr_bar, m.dq - r.dj);
        let out = c.clone().step(&m, &r, std::iter::empty(), 1e-3).unwrap();
        let eps = m.q - r.j;
        let sg = sig(&eps, c.gains.alpha);
        assert_relative_eq!(out.q_r, r.dj - c.gains.beta.component_mul(&sg), epsilon = 1e-12);
        // Tender switch: b jumps 1 -> 0; the torque stays finite and of the same magnitude.
        let off = c.clone().step(&m, &Reference { b: 0.0, ..r }, std::iter::empty(), 1e-3).unwrap();
        assert!(off.tau.iter().all(|x| x.is_finite()));
        assert!((off.tau - out.tau).norm() < 1e3);
    }
}
