//! Integrators: RK4 and Dormand-Prince for one arm's state x = (q1, q2, q̇1, q̇2) under a torque
//! held constant over the interval (the controller's zero-order hold, so the right-hand side is
//! smooth inside), and the same Dormand-Prince for the continuous closed loop of a whole fleet
//! ([`super::closed_loop`]).

use nalgebra::Vector4;

/// Classical RK4 step of length `h` for ẋ = f(x).
#[inline]
pub fn rk4_step(f: &impl Fn(&Vector4<f64>) -> Vector4<f64>, x: &Vector4<f64>, h: f64) -> Vector4<f64> {
    let k1 = f(x);
    let k2 = f(&(x + 0.5 * h * k1));
    let k3 = f(&(x + 0.5 * h * k2));
    let k4 = f(&(x + h * k3));
    x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
}

/// Outcome of one adaptive integration over an interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveStats {
    /// Accepted steps.
    pub accepted: usize,
    /// Rejected steps.
    pub rejected: usize,
    /// Last accepted step size (a good first trial for the next interval).
    pub last_h: f64,
}

// Dormand-Prince 5(4) tableau (Hairer, Nørsett & Wanner, Solving ODEs I, Table 5.2). The
// nodes c_i matter only to the continuous closed loop (J(t)); with a torque held, one arm's f
// is autonomous on the interval.
const C2: f64 = 1.0 / 5.0;
const C3: f64 = 3.0 / 10.0;
const C4: f64 = 4.0 / 5.0;
const C5: f64 = 8.0 / 9.0;
const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
const B1: f64 = 35.0 / 384.0;
const B3: f64 = 500.0 / 1113.0;
const B4: f64 = 125.0 / 192.0;
const B5: f64 = -2187.0 / 6784.0;
const B6: f64 = 11.0 / 84.0;
// Error coefficients: b - b* (fifth- minus fourth-order weights).
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;

/// A state the Dormand-Prince stepper works on in place: a fixed 4-vector (one arm under a
/// held torque) or a whole fleet's closed loop (`Vec<f64>`).
pub trait OdeState: Clone {
    /// The numbers.
    fn values(&self) -> &[f64];
    /// The numbers, writable.
    fn values_mut(&mut self) -> &mut [f64];
}

impl OdeState for Vector4<f64> {
    #[inline]
    fn values(&self) -> &[f64] {
        self.as_slice()
    }
    #[inline]
    fn values_mut(&mut self) -> &mut [f64] {
        self.as_mut_slice()
    }
}

impl OdeState for Vec<f64> {
    #[inline]
    fn values(&self) -> &[f64] {
        self
    }
    #[inline]
    fn values_mut(&mut self) -> &mut [f64] {
        self
    }
}

/// out = x + h · Σ c_j k_j, element by element, the sum taken in the order given (so a
/// 4-vector gives the same bits as nalgebra's `x + h * (c1 * k1 + c2 * k2 + ...)`).
#[inline]
fn stage<const N: usize>(out: &mut [f64], x: &[f64], h: f64, terms: [(f64, &[f64]); N]) {
    for (e, o) in out.iter_mut().enumerate() {
        let mut s = terms[0].0 * terms[0].1[e];
        for (c, k) in &terms[1..] {
            s += c * k[e];
        }
        *o = x[e] + h * s;
    }
}

/// Dormand-Prince 5(4) with its stage buffers, sized once (no allocation per step).
#[derive(Debug, Clone)]
pub struct Dopri5<S> {
    k: [S; 7],
    y: S,
    tmp: S,
}

impl<S: OdeState> Dopri5<S> {
    /// Buffers shaped like `like`.
    pub fn new(like: &S) -> Self {
        let z = like.clone();
        Self { k: std::array::from_fn(|_| z.clone()), y: z.clone(), tmp: z }
    }

    /// Evaluates f(t, x) into the first stage, so that the next [`Self::integrate`] with
    /// `primed = true` starts from it (and the caller can read whatever f recorded at (t, x)).
    pub fn prime(&mut self, f: &mut impl FnMut(f64, &[f64], &mut [f64]), t: f64, x: &S) {
        f(t, x.values(), self.k[0].values_mut());
    }

    /// Integrates ẋ = f(t, x) from `t0` over exactly `span` seconds, first trial step `h0`,
    /// step-size control on the mixed error norm max_k |err_k| / (atol + rtol |x_k|). With
    /// `primed`, the first stage holds f(t0, x) already ([`Self::prime`]).
    #[allow(clippy::too_many_arguments)]
    pub fn integrate(
        &mut self,
        f: &mut impl FnMut(f64, &[f64], &mut [f64]),
        t0: f64,
        x: &mut S,
        span: f64,
        h0: f64,
        tol: (f64, f64),
        primed: bool,
    ) -> AdaptiveStats {
        let (rtol, atol) = tol;
        let mut t = 0.0;
        let mut h = h0.min(span);
        let mut stats = AdaptiveStats { accepted: 0, rejected: 0, last_h: h };
        if !primed {
            f(t0, x.values(), self.k[0].values_mut());
        }
        while t < span {
            let last = t + h >= span * (1.0 - 1e-12);
            if last {
                h = span - t;
            }
            let xs = x.values();
            let [k1, k2, k3, k4, k5, k6, k7] = &mut self.k;
            let tmp = self.tmp.values_mut();
            stage(tmp, xs, h, [(A21, k1.values())]);
            f(t0 + t + C2 * h, tmp, k2.values_mut());
            stage(tmp, xs, h, [(A31, k1.values()), (A32, k2.values())]);
            f(t0 + t + C3 * h, tmp, k3.values_mut());
            stage(tmp, xs, h, [(A41, k1.values()), (A42, k2.values()), (A43, k3.values())]);
            f(t0 + t + C4 * h, tmp, k4.values_mut());
            stage(tmp, xs, h, [(A51, k1.values()), (A52, k2.values()), (A53, k3.values()), (A54, k4.values())]);
            f(t0 + t + C5 * h, tmp, k5.values_mut());
            let ks =
                [(A61, k1.values()), (A62, k2.values()), (A63, k3.values()), (A64, k4.values()), (A65, k5.values())];
            stage(tmp, xs, h, ks);
            f(t0 + t + h, tmp, k6.values_mut());
            let y = self.y.values_mut();
            let ks = [(B1, k1.values()), (B3, k3.values()), (B4, k4.values()), (B5, k5.values()), (B6, k6.values())];
            stage(y, xs, h, ks);
            f(t0 + t + h, y, k7.values_mut());
            let mut e = 0.0f64;
            for i in 0..xs.len() {
                let err = h
                    * (E1 * k1.values()[i]
                        + E3 * k3.values()[i]
                        + E4 * k4.values()[i]
                        + E5 * k5.values()[i]
                        + E6 * k6.values()[i]
                        + E7 * k7.values()[i]);
                // f64::max skips NaN: a state gone non-finite is accepted and left for the
                // caller's divergence check instead of shrinking the step forever.
                e = e.max(err.abs() / (atol + rtol * xs[i].abs().max(y[i].abs())));
            }
            if e <= 1.0 || h < 1e-12 {
                t = if last { span } else { t + h };
                std::mem::swap(x, &mut self.y);
                self.k.swap(0, 6); // FSAL
                stats.accepted += 1;
                stats.last_h = h;
            } else {
                stats.rejected += 1;
            }
            let factor = if e == 0.0 { 5.0 } else { (0.9 * e.powf(-0.2)).clamp(0.2, 5.0) };
            h *= factor;
        }
        stats
    }
}

/// Integrates the autonomous ẋ = f(x) of one arm over exactly `span` seconds with
/// Dormand-Prince 5(4) ([`Dopri5`]), first trial step `h0`.
pub fn dopri5(
    f: &impl Fn(&Vector4<f64>) -> Vector4<f64>,
    x: &mut Vector4<f64>,
    span: f64,
    h0: f64,
    rtol: f64,
    atol: f64,
) -> AdaptiveStats {
    let mut g = |_t: f64, x: &[f64], dx: &mut [f64]| dx.copy_from_slice(f(&Vector4::from_column_slice(x)).as_slice());
    Dopri5::new(x).integrate(&mut g, 0.0, x, span, h0, (rtol, atol), false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// ẍ = -x as (x, ẋ) twice: exact solution (cos t, -sin t).
    fn oscillator(x: &Vector4<f64>) -> Vector4<f64> {
        Vector4::new(x[2], x[3], -x[0], -x[1])
    }

    #[test]
    fn rk4_has_fourth_order_error() {
        let run = |h: f64| {
            let mut x = Vector4::new(1.0, 0.0, 0.0, 1.0);
            let n = (1.0 / h).round() as usize;
            for _ in 0..n {
                x = rk4_step(&oscillator, &x, h);
            }
            (x[0] - 1f64.cos()).abs()
        };
        let (e1, e2) = (run(0.1), run(0.05));
        let order = (e1 / e2).log2();
        assert!((3.8..4.2).contains(&order), "order {order}");
    }

    #[test]
    fn dopri5_meets_its_tolerance_and_lands_on_the_interval_end() {
        let mut x = Vector4::new(1.0, 0.0, 0.0, 1.0);
        let stats = dopri5(&oscillator, &mut x, 3.0, 0.1, 1e-10, 1e-12);
        assert_relative_eq!(x[0], 3f64.cos(), epsilon = 1e-8);
        assert_relative_eq!(x[1], 3f64.sin(), epsilon = 1e-8);
        assert_relative_eq!(x[2], -3f64.sin(), epsilon = 1e-8);
        assert!(stats.accepted > 10);
    }

    #[test]
    fn dopri5_integrates_a_time_dependent_system_from_any_start_and_primed() {
        // ẋ = (cos t, −x_1) from t0 = 2: x_0 = sin t − sin 2, x_1(t) by quadrature (dense check
        // of the nodes c_i: a wrong node would miss the tolerance by orders of magnitude).
        let mut f = |t: f64, x: &[f64], dx: &mut [f64]| {
            dx[0] = t.cos();
            dx[1] = -x[0];
        };
        let exact0 = |t: f64| t.sin() - 2f64.sin();
        // ∫_2^t −(sin u − sin 2) du = cos t − cos 2 + (t − 2) sin 2.
        let exact1 = |t: f64| t.cos() - 2f64.cos() + (t - 2.0) * 2f64.sin();
        let mut x = vec![0.0, 0.0];
        let mut dp = Dopri5::new(&x);
        // Two legs, the second primed with f at its start (as the continuous run does).
        dp.integrate(&mut f, 2.0, &mut x, 1.5, 0.1, (1e-11, 1e-13), false);
        dp.prime(&mut f, 3.5, &x);
        let st = dp.integrate(&mut f, 3.5, &mut x, 2.0, 0.1, (1e-11, 1e-13), true);
        assert_relative_eq!(x[0], exact0(5.5), epsilon = 1e-9);
        assert_relative_eq!(x[1], exact1(5.5), epsilon = 1e-9);
        assert!(st.accepted > 3);
    }

    #[test]
    fn generic_dopri5_is_the_one_arm_integrator_bit_for_bit() {
        // The Vec<f64> path and the Vector4 path are the same code: same bits.
        let mut x4 = Vector4::new(1.0, 0.2, -0.3, 1.0);
        dopri5(&oscillator, &mut x4, 0.7, 0.05, 1e-10, 1e-12);
        let mut xv = vec![1.0, 0.2, -0.3, 1.0];
        let mut f = |_t: f64, x: &[f64], dx: &mut [f64]| {
            let v = oscillator(&Vector4::from_column_slice(x));
            dx.copy_from_slice(v.as_slice());
        };
        Dopri5::new(&xv).integrate(&mut f, 0.0, &mut xv, 0.7, 0.05, (1e-10, 1e-12), false);
        assert_eq!(x4.as_slice(), xv.as_slice());
    }
}
