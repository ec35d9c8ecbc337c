//! The paper's law in continuous time: every arm and every controller as one ODE.
//!
//! The state of robot i is x_i = (q_i, q̇_i, θ̂_i, s̄_i), 11 numbers, and the fleet's state is
//! x = (x_1, ..., x_n). Its right-hand side at time t is the closed loop of eqs 7-13 / 29-34:
//!
//! ```text
//! q̇_i  = q̇_i
//! q̈_i  = M_i(q_i)⁻¹ (sat(τ_i) − C_i(q_i, q̇_i) q̇_i − g_i(q_i))      true θ_i, plant torque limit
//! θ̂̇_i = −Γ_i Y_iᵀ ξ_i                                               (eq 13/34)
//! s̄̇_i  = r̄_i                                                        (s̄_i = ∫ r̄_i dt)
//! ```
//!
//! with τ_i, ξ_i from [`AgentController::rates`], the very function the sampled controller
//! steps by forward Euler once per period: the law is written once, only its use in time
//! differs. Neighbours are seen at the same instant (no sampling, no delay).
//!
//! **Switches.** b_i(t) (tender phases) and the graph in force are piecewise constant; the
//! right-hand side takes them as fixed inputs (a [`Segment`]), so that the integrator never
//! steps across a discontinuity: the caller integrates segment by segment, restarting the
//! step (no FSAL) at each switch. As in the sampled controller, q̇_r uses the b_i in force and
//! drops the Dirac impulse ḃ_i J of a switch (ERRATA 5).
//!
//! **Non-Lipschitz points** (ERRATA 6). q̇_r contains d/dt sig^α(ε) = α|ε|^(α−1) ε̇, unbounded
//! at ε = 0; the law uses the same regularised derivative α(ε² + δ²)^((α−1)/2) as the sampled
//! controller (`simulation.sig_derivative_delta`), so the right-hand side is bounded there.
//! sig^α(ε) in q_r and K2 sig^α(ξ) in τ stay as the paper writes them: continuous but not
//! Lipschitz at 0. Near ξ = 0 the local Lipschitz constant α K2 |ξ|^(α−1) / M grows without
//! bound, so an explicit step h is stable only while |ξ| ≳ (α K2 h / M)^(1/(1−α)): Dormand-Prince's
//! error estimate sees the chattering of larger steps and shrinks h until the estimate meets the
//! tolerance. Nothing is regularised there; README ("Continuous-time controller") gives the
//! step counts and wall times this costs.

use crate::control::{AgentController, Gains, Measurement, NeighbourData, Reference};
use crate::dynamics::{Theta, forward_dynamics};
use crate::graph::Digraph;
use crate::plant::ArmState;
use crate::scenario::{Scenario, Signal, SignalSample};
use nalgebra::Vector2;

/// Numbers per robot in the closed-loop state: q (2), q̇ (2), θ̂ (5), s̄ (2).
pub const STATE_PER_ROBOT: usize = 11;
const THETA: usize = 4;
/// Default `simulation.continuous_sig_band` (see the module doc).
pub use crate::scenario::DEFAULT_SIG_BAND;
const S_BAR: usize = 9;

/// The discrete inputs of the right-hand side, fixed between two switches.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Index into [`Scenario::topologies`] of the graph in force.
    pub topology: usize,
    /// b_i for every robot (zeros without tracking).
    pub b: Vec<f64>,
}

/// The closed loop of a scenario: controllers (h, gains, protocol), true arm parameters, the
/// torque limit, the graphs of the timeline and J(t), with scratch sized once.
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    controllers: Vec<AgentController>,
    theta: Vec<Theta>,
    torque_limit: Option<Vector2<f64>>,
    graphs: Vec<Digraph>,
    signal: Option<Signal>,
    meas: Vec<Measurement>,
    shared: Vec<NeighbourData>,
    /// The applied (limited) torque of every robot at the last evaluation.
    tau: Vec<Vector2<f64>>,
}

impl ClosedLoop {
    /// The closed loop of a scenario.
    pub fn new(s: &Scenario) -> Self {
        let n = s.len();
        Self {
            controllers: s
                .robots
                .iter()
                .map(|r| {
                    let gains = Gains { sig_band: s.sim.continuous_sig_band, ..r.gains };
                    AgentController::new(r.h, gains, s.protocol, r.theta_hat0)
                })
                .collect(),
            theta: s.robots.iter().map(|r| r.theta).collect(),
            torque_limit: s.torque_limit,
            graphs: s.topologies.iter().map(|p| p.graph.clone()).collect(),
            signal: s.tracking.as_ref().map(|t| t.signal.clone()),
            meas: vec![Measurement::default(); n],
            shared: vec![NeighbourData::default(); n],
            tau: vec![Vector2::zeros(); n],
        }
    }

    /// x(0): q_i(0), q̇_i(0), θ̂_i(0) and s̄_i(0) = 0.
    pub fn initial_state(s: &Scenario) -> Vec<f64> {
        let mut x = vec![0.0; s.len() * STATE_PER_ROBOT];
        for (r, xi) in s.robots.iter().zip(x.chunks_exact_mut(STATE_PER_ROBOT)) {
            xi[..2].copy_from_slice(r.q0.as_slice());
            xi[2..4].copy_from_slice(r.dq0.as_slice());
            xi[THETA..S_BAR].copy_from_slice(r.theta_hat0.as_slice());
        }
        x
    }

    /// The segment in force at time t (the graph and b_i(t)).
    pub fn segment_at(s: &Scenario, t: f64) -> Segment {
        let mut b = vec![0.0; s.len()];
        s.reference_at(t, &mut b);
        Segment { topology: s.topology_index(t), b }
    }

    /// J(t), J̇(t), J̈(t) (zeros without tracking).
    #[inline]
    fn reference_signal(&self, t: f64) -> SignalSample {
        self.signal.as_ref().map_or_else(SignalSample::default, |sg| sg.sample(t))
    }

    /// ẋ = f(t, x) within `seg`; also keeps the applied torques ([`Self::torques`]).
    pub fn rhs(&mut self, seg: &Segment, t: f64, x: &[f64], dx: &mut [f64]) {
        let j = self.reference_signal(t);
        let reference = |b: f64| Reference { b, j: j.j, dj: j.dj, ddj: j.ddj };
        for (i, xi) in x.chunks_exact(STATE_PER_ROBOT).enumerate() {
            let c = &mut self.controllers[i];
            c.theta_hat = Theta::from_column_slice(&xi[THETA..S_BAR]);
            c.s_bar = Vector2::new(xi[S_BAR], xi[S_BAR + 1]);
            self.meas[i] = Measurement { q: Vector2::new(xi[0], xi[1]), dq: Vector2::new(xi[2], xi[3]) };
            self.shared[i] = c.share(&self.meas[i], &reference(seg.b[i]));
        }
        let graph = &self.graphs[seg.topology];
        for (i, di) in dx.chunks_exact_mut(STATE_PER_ROBOT).enumerate() {
            let nbrs = graph.in_neighbours(i).iter().map(|&(jx, a)| (a, &self.shared[jx]));
            let rates = self.controllers[i].rates(&self.meas[i], &reference(seg.b[i]), nbrs);
            let tau = super::limited(&rates.out.tau, self.torque_limit.as_ref());
            self.tau[i] = tau;
            let m = &self.meas[i];
            let ddq = forward_dynamics(&self.theta[i], &m.q, &m.dq, &tau);
            di[0] = m.dq[0];
            di[1] = m.dq[1];
            di[2] = ddq[0];
            di[3] = ddq[1];
            di[THETA..S_BAR].copy_from_slice(rates.theta_hat.as_slice());
            di[S_BAR] = rates.s_bar[0];
            di[S_BAR + 1] = rates.s_bar[1];
        }
    }

    /// The applied torque of every robot at the last [`Self::rhs`] call.
    pub fn torques(&self) -> &[Vector2<f64>] {
        &self.tau
    }

    /// The arms' (q, q̇) of a state, into `out`.
    pub fn arms(x: &[f64], out: &mut [ArmState]) {
        for (xi, a) in x.chunks_exact(STATE_PER_ROBOT).zip(out) {
            *a = ArmState { q: Vector2::new(xi[0], xi[1]), dq: Vector2::new(xi[2], xi[3]) };
        }
    }

    /// θ̂ of robot i in a state.
    pub fn theta_hat(x: &[f64], i: usize) -> Theta {
        Theta::from_column_slice(&x[i * STATE_PER_ROBOT + THETA..i * STATE_PER_ROBOT + S_BAR])
    }

    /// s̄ of robot i in a state.
    pub fn s_bar(x: &[f64], i: usize) -> Vector2<f64> {
        let k = i * STATE_PER_ROBOT + S_BAR;
        Vector2::new(x[k], x[k + 1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ControlOutput;
    use crate::dynamics::{coriolis, gravity, mass};
    use approx::assert_relative_eq;

    fn paper(name: &str, extra: &str) -> Scenario {
        let path = format!("{}/../scenarios/paper/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(path).expect("paper scenario") + extra;
        Scenario::from_toml(&text).expect("valid")
    }

    /// H4 on the signed G2 (competitive edges), without and with tender tracking (B1).
    fn scenario(tracking: bool) -> Scenario {
        paper(if tracking { "h4-g2-b1" } else { "h4-g2-ft" }, "")
    }

    /// A state away from every special point, different per robot.
    fn state(s: &Scenario) -> Vec<f64> {
        let mut x = ClosedLoop::initial_state(s);
        for (k, v) in x.iter_mut().enumerate() {
            *v += 0.1 * ((k as f64) * 0.7).sin();
        }
        x
    }

    /// Each block of ẋ, by hand from the equations, with signs that a flipped term would break.
    #[test]
    fn right_hand_side_is_the_closed_loop_of_the_paper() {
        for tracking in [false, true] {
            let s = scenario(tracking);
            let mut cl = ClosedLoop::new(&s);
            let x = state(&s);
            let seg = ClosedLoop::segment_at(&s, 0.3);
            let mut dx = vec![0.0; x.len()];
            cl.rhs(&seg, 0.3, &x, &mut dx);
            let j = s.tracking.as_ref().map_or_else(SignalSample::default, |t| t.signal.sample(0.3));
            for i in 0..s.len() {
                let r = &s.robots[i];
                let xi = &x[i * STATE_PER_ROBOT..(i + 1) * STATE_PER_ROBOT];
                let di = &dx[i * STATE_PER_ROBOT..(i + 1) * STATE_PER_ROBOT];
                let q = Vector2::new(xi[0], xi[1]);
                let dq = Vector2::new(xi[2], xi[3]);
                // q̇ block.
                assert_eq!((di[0], di[1]), (dq[0], dq[1]));
                // s̄̇ = r̄ = q − b J − h.
                let r_bar = q - seg.b[i] * j.j - r.h;
                assert_relative_eq!(di[S_BAR], r_bar[0], epsilon = 1e-14);
                assert_relative_eq!(di[S_BAR + 1], r_bar[1], epsilon = 1e-14);
                // The controller, as the sampled controller would compute it at this state.
                let gains = Gains { sig_band: s.sim.continuous_sig_band, ..r.gains };
                let mut c = AgentController::new(r.h, gains, s.protocol, ClosedLoop::theta_hat(&x, i));
                c.s_bar = ClosedLoop::s_bar(&x, i);
                let nb: Vec<(f64, NeighbourData)> = s.topologies[seg.topology]
                    .graph
                    .in_neighbours(i)
                    .iter()
                    .map(|&(jx, a)| {
                        let xj = &x[jx * STATE_PER_ROBOT..];
                        let (qj, dqj) = (Vector2::new(xj[0], xj[1]), Vector2::new(xj[2], xj[3]));
                        let d = NeighbourData {
                            r_bar: qj - seg.b[jx] * j.j - s.robots[jx].h,
                            dr_bar: dqj - seg.b[jx] * j.dj,
                            s_bar: ClosedLoop::s_bar(&x, jx),
                        };
                        (a, d)
                    })
                    .collect();
                let rf = Reference { b: seg.b[i], j: j.j, dj: j.dj, ddj: j.ddj };
                let out: ControlOutput =
                    c.clone().rates(&Measurement { q, dq }, &rf, nb.iter().map(|(a, d)| (*a, d))).out;
                // θ̂̇ = −Γ Yᵀ ξ, with Y from M a + C v + g (not the regressor function).
                let th = ClosedLoop::theta_hat(&x, i);
                for k in 0..5 {
                    let mut e = Theta::zeros();
                    e[k] = 1.0;
                    let yk = mass(&e, &q) * out.dq_r + coriolis(&e, &q, &dq) * out.q_r + gravity(&e, &q);
                    assert_relative_eq!(di[THETA + k], -r.gains.gamma[k] * yk.dot(&out.xi), epsilon = 1e-9);
                }
                // q̈ = M⁻¹ (τ − C q̇ − g) with the TRUE θ, τ the law's torque.
                let m = mass(&r.theta, &q);
                let lhs = m * Vector2::new(di[2], di[3]) + coriolis(&r.theta, &q, &dq) * dq + gravity(&r.theta, &q);
                assert_relative_eq!(lhs, out.tau, epsilon = 1e-8, max_relative = 1e-10);
                assert_eq!(cl.torques()[i], out.tau);
                assert!(th != r.theta, "the test needs θ̂ ≠ θ to tell them apart");
            }
        }
    }

    #[test]
    fn torque_limit_applies_inside_the_right_hand_side() {
        let s = paper("h4-g2-ft", "\n[plant]\ntorque_limit = [0.5, 0.25]\n");
        let mut cl = ClosedLoop::new(&s);
        let x = state(&s);
        let mut dx = vec![0.0; x.len()];
        cl.rhs(&ClosedLoop::segment_at(&s, 0.0), 0.0, &x, &mut dx);
        for t in cl.torques() {
            assert!(t[0].abs() <= 0.5 && t[1].abs() <= 0.25, "{t:?}");
        }
        assert!(cl.torques().iter().any(|t| t[0].abs() == 0.5), "the limit should bind somewhere");
    }

    #[test]
    fn continuous_is_refused_where_it_cannot_mean_anything() {
        let field = |e: crate::scenario::ConfigError| e.field().map(str::to_string);
        let base = |extra: &str| {
            let path = format!("{}/../scenarios/paper/h1-g1-ft.toml", env!("CARGO_MANIFEST_DIR"));
            let text = std::fs::read_to_string(path).unwrap();
            text.replace("neighbour_data = \"same-tick\"", extra)
        };
        // The fleet refuses it (processes and `fleet up`), naming the field.
        let s = Scenario::from_toml(&base("controller = \"continuous\"")).unwrap();
        assert_eq!(s.sim.integrator.as_str(), "dopri5", "the continuous law always integrates with dopri5");
        assert_eq!(field(s.require_sampled("the fleet").unwrap_err()).as_deref(), Some("simulation.controller"));
        // previous-tick is a sampled pattern.
        let e =
            Scenario::from_toml(&base("controller = \"continuous\"\nneighbour_data = \"previous-tick\"")).unwrap_err();
        assert_eq!(field(e).as_deref(), Some("simulation.neighbour_data"));
        // Network faults need messages.
        let e = Scenario::from_toml(
            &(base("controller = \"continuous\"")
                + "\n[chaos]\nseed = 1\n[[chaos.fault]]\nkind = \"loss\"\nrate = 0.1\n"),
        );
        if let Err(e) = e {
            assert_eq!(field(e).as_deref(), Some("simulation.controller"));
        } else {
            panic!("continuous with [chaos] must be refused");
        }
        // Unknown names and bands out of range.
        let e = Scenario::from_toml(&base("controller = \"analog\"")).unwrap_err();
        assert_eq!(field(e).as_deref(), Some("simulation.controller"));
        let e = Scenario::from_toml(&base("continuous_sig_band = -1.0")).unwrap_err();
        assert_eq!(field(e).as_deref(), Some("simulation.continuous_sig_band"));
        // Sampled stays the default.
        let s = Scenario::from_toml(&base("")).unwrap();
        assert!(s.require_sampled("the fleet").is_ok());
    }
}
