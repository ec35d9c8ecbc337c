//! A generator for large scenarios, so the simulator can be scaled (`fleet generate --robots N`).
//!
//! - arms: masses and lengths spread linearly over the ranges of Table 1 (robot 1 has the
//!   smallest, robot N the largest), so every arm is different, as in the paper;
//! - topology: a bidirectional ring (weight 1) plus directed chords i -> i + ⌊√N⌋ on every
//!   fourth robot; the ring alone is a spanning tree, so Assumption 2 holds for any N >= 2;
//! - formation: a circle of radius 2 rad around the origin, whatever N (a radius growing with N,
//!   N/4 as before, sends each arm hundreds of radians from its start at N = 1024, where the
//!   high-gain law diverges within 0.1 s: `fleet bench` then timed NaN arithmetic);
//! - initial conditions: q_i(0) = 1.5 (sin(1.3 i + 0.2), cos(0.7 i + 0.4)), q̇ = 0; θ̂(0) is the
//!   θ of the mid-range arm (the controllers believe every arm is the average one);
//! - gains: the paper's (ERRATA 8), K2 cycling through z = (2, 6, 3, 2, 3, 2, 2, 2).

use super::file::*;
use crate::control::Gains;
use crate::dynamics::ArmParams;

fn lerp(a: f64, b: f64, u: f64) -> f64 {
    a + (b - a) * u
}

/// A valid scenario file with `n` robots and the given horizon (s).
pub fn generate(n: usize, horizon_s: f64) -> ScenarioFile {
    let nominal = ArmParams { m1: 2.1, m2: 1.94, l1: 2.16, l2: 2.48 }.theta();
    let robots = (0..n)
        .map(|i| {
            let u = if n > 1 { i as f64 / (n - 1) as f64 } else { 0.0 };
            let fi = (i + 1) as f64;
            RobotFile {
                id: i + 1,
                m1: lerp(1.4, 2.8, u),
                m2: lerp(1.52, 2.36, u),
                l1: lerp(1.88, 2.44, u),
                l2: lerp(2.34, 2.62, u),
                q0: [1.5 * (1.3 * fi + 0.2).sin(), 1.5 * (0.7 * fi + 0.4).cos()],
                dq0: [0.0, 0.0],
                theta_hat0: nominal.as_slice().try_into().expect("θ has 5 entries"),
            }
        })
        .collect();
    let mut edges = Vec::new();
    if n >= 2 {
        for i in 0..n {
            let j = (i + 1) % n;
            if n == 2 && i == 1 {
                break; // ring of two: one pair of edges
            }
            edges.push(EdgeFile { from: i + 1, to: j + 1, weight: 1.0 });
            edges.push(EdgeFile { from: j + 1, to: i + 1, weight: 1.0 });
        }
        let chord = (n as f64).sqrt().floor() as usize;
        if chord >= 2 && n > 2 * chord {
            for i in (0..n).step_by(4) {
                let j = (i + chord) % n;
                edges.push(EdgeFile { from: i + 1, to: j + 1, weight: 0.5 });
            }
        }
    }
    let g = Gains::paper(0);
    let robot_gains = (0..n)
        .map(|i| GainOverride { id: i + 1, k2: Some(Gains::paper(i).k2.into()), ..Default::default() })
        .filter(|o| o.k2 != Some(g.k2.into()))
        .collect();
    ScenarioFile {
        name: format!("generated-{n}"),
        description: format!(
            "Generated: {n} arms on a ring-plus-chords graph, circle formation (formation-core::scenario::generate)."
        ),
        protocol: "finite-time".into(),
        simulation: SimulationFile {
            horizon_s,
            dt_s: 1e-3,
            control_period_s: 1e-3,
            controller: "sampled".into(),
            continuous_sig_band: crate::scenario::DEFAULT_SIG_BAND,
            integrator: "rk4".into(),
            rtol: 1e-10,
            atol: 1e-12,
            record_every_s: 0.05,
            neighbour_data: "same-tick".into(),
            sig_derivative_delta: Gains::DEFAULT_SIG_DELTA,
            neighbour_timeout_s: 0.5,
        },
        plant: PlantFile::default(),
        gains: GainsFile {
            alpha: g.alpha,
            beta: g.beta.into(),
            k1: g.k1.into(),
            k2: g.k2.into(),
            gamma: g.gamma.as_slice().try_into().expect("Γ has 5 entries"),
            saturation: None,
            robot: robot_gains,
        },
        robots,
        topology: TopologyFile { edges, switch: Vec::new() },
        formation: FormationFile {
            preset: Some("circle".into()),
            radius: Some(2.0),
            center: Some([0.0, 0.0]),
            h: None,
        },
        tracking: None,
        chaos: None,
        faults: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::validate;

    #[test]
    fn generated_scenarios_validate_for_many_sizes() {
        for n in [1, 2, 3, 8, 17, 64, 1024] {
            let file = generate(n, 5.0);
            let text = toml::to_string(&file).unwrap();
            let back: ScenarioFile = toml::from_str(&text).unwrap();
            assert_eq!(back, file);
            let s = validate(file).unwrap_or_else(|e| panic!("n = {n}: {e}"));
            assert_eq!(s.len(), n);
            assert!(s.gauge.is_identity());
        }
    }
}
