//! Integrators for one arm's state x = (q1, q2, q̇1, q̇2) under a torque held constant over
//! the interval (the controller's zero-order hold), so the right-hand side is smooth inside.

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
// nodes c_i are not needed: with the torque held, f is autonomous on the interval.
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

/// Integrates ẋ = f(x) over exactly `span` seconds with Dormand-Prince 5(4), step-size control
/// on the mixed error norm max_k |err_k| / (atol + rtol |x_k|), first trial step `h0`.
pub fn dopri5(
    f: &impl Fn(&Vector4<f64>) -> Vector4<f64>,
    x: &mut Vector4<f64>,
    span: f64,
    h0: f64,
    rtol: f64,
    atol: f64,
) -> AdaptiveStats {
    let mut t = 0.0;
    let mut h = h0.min(span);
    let mut stats = AdaptiveStats { accepted: 0, rejected: 0, last_h: h };
    let mut k1 = f(x);
    while t < span {
        let last = t + h >= span * (1.0 - 1e-12);
        if last {
            h = span - t;
        }
        let k2 = f(&(*x + h * (A21 * k1)));
        let k3 = f(&(*x + h * (A31 * k1 + A32 * k2)));
        let k4 = f(&(*x + h * (A41 * k1 + A42 * k2 + A43 * k3)));
        let k5 = f(&(*x + h * (A51 * k1 + A52 * k2 + A53 * k3 + A54 * k4)));
        let k6 = f(&(*x + h * (A61 * k1 + A62 * k2 + A63 * k3 + A64 * k4 + A65 * k5)));
        let y = *x + h * (B1 * k1 + B3 * k3 + B4 * k4 + B5 * k5 + B6 * k6);
        let k7 = f(&y);
        let err = h * (E1 * k1 + E3 * k3 + E4 * k4 + E5 * k5 + E6 * k6 + E7 * k7);
        let mut e = 0.0f64;
        for i in 0..4 {
            e = e.max(err[i].abs() / (atol + rtol * x[i].abs().max(y[i].abs())));
        }
        if e <= 1.0 || h < 1e-12 {
            t = if last { span } else { t + h };
            *x = y;
            k1 = k7; // FSAL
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
}
