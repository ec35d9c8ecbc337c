//! The paper's formations H1..H4 (eqs 40-43, ERRATA 9) and a circle for generated fleets.
//! Column i of H is h_i (rad).

use nalgebra::Vector2;
use std::f64::consts::PI;

/// H1, the octagon (eq 40).
pub fn h1() -> Vec<Vector2<f64>> {
    table([0.51, 2.04, 4.59, 6.12, 6.12, 4.59, 2.04, 0.51], [2.55, 0.51, 0.51, 2.55, 5.10, 7.14, 7.14, 5.10])
}

/// H2, the number 4 (eq 41).
pub fn h2() -> Vec<Vector2<f64>> {
    table([7.00, 5.00, 3.00, 9.00, 8.50, 6.50, 4.50, 8.50], [3.00, 5.00, 7.00, 1.00, 7.50, 5.50, 3.50, 1.50])
}

/// H3, the double square (eq 42 as printed): 1.25 (cos, sin)(πi/2 - π/2) + 1.25 for i = 1..4,
/// 3.30 (cos, sin)(πi/2 - 3π/2) + 3.30 for i = 5..8. The squares are not concentric.
pub fn h3() -> Vec<Vector2<f64>> {
    (1..=8)
        .map(|i| {
            let fi = f64::from(i);
            let (r, a) = if i <= 4 { (1.25, PI * fi / 2.0 - PI / 2.0) } else { (3.30, PI * fi / 2.0 - 3.0 * PI / 2.0) };
            r * Vector2::new(a.cos() + 1.0, a.sin() + 1.0)
        })
        .collect()
}

/// H4, triangle and pentagon (eq 43 as printed): 2.30 (cos, sin)(2πi/3) - 2.30 for i = 1..3,
/// 4.60 (cos, sin)(2πi/5) - 4.60 for i = 4..8, centred at (-2.3, -2.3) and (-4.6, -4.6).
pub fn h4() -> Vec<Vector2<f64>> {
    (1..=8)
        .map(|i| {
            let fi = f64::from(i);
            let (r, a) = if i <= 3 { (2.30, 2.0 * PI * fi / 3.0) } else { (4.60, 2.0 * PI * fi / 5.0) };
            r * Vector2::new(a.cos() - 1.0, a.sin() - 1.0)
        })
        .collect()
}

/// n robots evenly on a circle: h_i = center + radius (cos 2πi/n, sin 2πi/n).
pub fn circle(n: usize, radius: f64, center: Vector2<f64>) -> Vec<Vector2<f64>> {
    (0..n)
        .map(|i| {
            let a = 2.0 * PI * i as f64 / n as f64;
            center + radius * Vector2::new(a.cos(), a.sin())
        })
        .collect()
}

/// A preset by its file name, for 8 robots (`"H1"`..`"H4"`).
pub fn preset(name: &str) -> Option<Vec<Vector2<f64>>> {
    match name {
        "H1" => Some(h1()),
        "H2" => Some(h2()),
        "H3" => Some(h3()),
        "H4" => Some(h4()),
        _ => None,
    }
}

fn table(x: [f64; 8], y: [f64; 8]) -> Vec<Vector2<f64>> {
    x.iter().zip(y.iter()).map(|(&a, &b)| Vector2::new(a, b)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn h1_is_an_octagon_with_equal_sides() {
        let h = h1();
        let sides: Vec<f64> = (0..8).map(|i| (h[(i + 1) % 8] - h[i]).norm()).collect();
        // Alternating axis-aligned (2.55) and diagonal (≈ 2.55·√(1.0)) sides: all close.
        for s in &sides {
            assert!((s - 2.55).abs() < 0.35, "{sides:?}");
        }
    }

    #[test]
    fn h3_and_h4_follow_the_printed_formulas() {
        let h = h3();
        assert_relative_eq!(h[0], Vector2::new(2.5, 1.25), epsilon = 1e-12); // i=1: angle 0
        assert_relative_eq!(h[4], Vector2::new(0.0, 3.3), epsilon = 1e-12); // i=5: angle π
        let h = h4();
        // Triangle vertices are 2.3 from (-2.3, -2.3); pentagon vertices 4.6 from (-4.6, -4.6).
        for (i, p) in h.iter().enumerate() {
            let (c, r) = if i < 3 { (-2.3, 2.3) } else { (-4.6, 4.6) };
            assert_relative_eq!((p - Vector2::new(c, c)).norm(), r, epsilon = 1e-12);
        }
    }

    #[test]
    fn circle_is_even() {
        let h = circle(6, 2.0, Vector2::new(1.0, 1.0));
        for p in &h {
            assert_relative_eq!((p - Vector2::new(1.0, 1.0)).norm(), 2.0, epsilon = 1e-12);
        }
        assert_relative_eq!((h[1] - h[0]).norm(), 2.0, epsilon = 1e-12);
    }
}
