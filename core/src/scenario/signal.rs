//! Tracking signals J(t) with their first two derivatives (the law needs J̇ and J̈).

use nalgebra::Vector2;

/// J(t), J̇(t), J̈(t) at one time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SignalSample {
    /// J (rad).
    pub j: Vector2<f64>,
    /// J̇ (rad/s).
    pub dj: Vector2<f64>,
    /// J̈ (rad/s²).
    pub ddj: Vector2<f64>,
}

/// One damped sinusoid a e^(-λ t) sin(ω t + φ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DampedSine {
    /// a (rad).
    pub amplitude: f64,
    /// λ (1/s).
    pub decay_rate: f64,
    /// ω (rad/s).
    pub omega: f64,
    /// φ (rad).
    pub phase: f64,
}

impl DampedSine {
    /// (f, f', f'') at t.
    #[inline]
    fn eval(&self, t: f64) -> (f64, f64, f64) {
        let (a, l, w) = (self.amplitude, self.decay_rate, self.omega);
        let e = a * (-l * t).exp();
        let (s, c) = (w * t + self.phase).sin_cos();
        (e * s, e * (w * c - l * s), e * ((l * l - w * w) * s - 2.0 * l * w * c))
    }
}

/// A tracking signal.
#[derive(Debug, Clone, PartialEq)]
pub enum Signal {
    /// offset + Σ damped sines per axis (eq 44 is one of these).
    DampedSines {
        /// Components of J_1.
        x: Vec<DampedSine>,
        /// Components of J_2.
        y: Vec<DampedSine>,
        /// Constant offset.
        offset: Vector2<f64>,
    },
    /// Rest-to-rest quintic moves between (t, J) waypoints, held outside their span.
    Waypoints(Vec<(f64, Vector2<f64>)>),
}

impl Signal {
    /// Eq (44): J = [3 e^(-t/10) sin 2t, 3 e^(-t/10) cos 2t].
    pub fn paper_eq44() -> Self {
        let s = |phase| DampedSine { amplitude: 3.0, decay_rate: 0.1, omega: 2.0, phase };
        Self::DampedSines { x: vec![s(0.0)], y: vec![s(std::f64::consts::FRAC_PI_2)], offset: Vector2::zeros() }
    }

    /// J, J̇, J̈ at time t (s).
    pub fn sample(&self, t: f64) -> SignalSample {
        match self {
            Self::DampedSines { x, y, offset } => {
                let mut out = SignalSample { j: *offset, ..Default::default() };
                for (axis, comps) in [(0, x), (1, y)] {
                    for c in comps {
                        let (f, df, ddf) = c.eval(t);
                        out.j[axis] += f;
                        out.dj[axis] += df;
                        out.ddj[axis] += ddf;
                    }
                }
                out
            }
            Self::Waypoints(points) => waypoint_sample(points, t),
        }
    }
}

fn waypoint_sample(points: &[(f64, Vector2<f64>)], t: f64) -> SignalSample {
    let hold = |p: Vector2<f64>| SignalSample { j: p, ..Default::default() };
    let Some(&(t0, p0)) = points.first() else {
        return SignalSample::default();
    };
    if t <= t0 {
        return hold(p0);
    }
    for w in points.windows(2) {
        let ((ta, pa), (tb, pb)) = (w[0], w[1]);
        if t < tb {
            let d = tb - ta;
            let u = (t - ta) / d;
            // Quintic smoothstep s(u) = 10u³ - 15u⁴ + 6u⁵: s' and s'' vanish at both ends.
            let s = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
            let ds = 30.0 * u * u * (1.0 - u) * (1.0 - u) / d;
            let dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (d * d);
            let dp = pb - pa;
            return SignalSample { j: pa + s * dp, dj: ds * dp, ddj: dds * dp };
        }
    }
    hold(points[points.len() - 1].1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn check_derivatives(sig: &Signal, t: f64) {
        let h = 1e-5;
        let (a, b, c) = (sig.sample(t - h), sig.sample(t), sig.sample(t + h));
        assert_relative_eq!(b.dj, (c.j - a.j) / (2.0 * h), epsilon = 1e-6);
        assert_relative_eq!(b.ddj, (c.dj - a.dj) / (2.0 * h), epsilon = 1e-5);
    }

    #[test]
    fn eq44_values_and_derivatives() {
        let s = Signal::paper_eq44();
        let at = s.sample(1.3);
        let e = 3.0 * (-0.13f64).exp();
        assert_relative_eq!(at.j, Vector2::new(e * 2.6f64.sin(), e * 2.6f64.cos()), epsilon = 1e-12);
        assert_relative_eq!(s.sample(0.0).j, Vector2::new(0.0, 3.0), epsilon = 1e-12);
        for t in [0.0, 0.7, 5.0, 14.9, 33.3] {
            check_derivatives(&s, t);
        }
    }

    #[test]
    fn waypoints_are_smooth_and_rest_at_each_point() {
        let s = Signal::Waypoints(vec![
            (1.0, Vector2::new(0.0, 0.0)),
            (3.0, Vector2::new(2.0, -1.0)),
            (4.0, Vector2::new(2.0, 1.0)),
        ]);
        assert_relative_eq!(s.sample(0.0).j, Vector2::zeros());
        assert_relative_eq!(s.sample(3.0).j, Vector2::new(2.0, -1.0), epsilon = 1e-12);
        assert_relative_eq!(s.sample(3.0).dj, Vector2::zeros(), epsilon = 1e-12);
        assert_relative_eq!(s.sample(9.0).j, Vector2::new(2.0, 1.0));
        assert_relative_eq!(s.sample(2.0).j, Vector2::new(1.0, -0.5), epsilon = 1e-12);
        for t in [1.5, 2.2, 3.5] {
            check_derivatives(&s, t);
        }
    }
}
