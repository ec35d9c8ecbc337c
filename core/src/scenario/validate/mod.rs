//! Validation: a [`ScenarioFile`] becomes a [`Scenario`] only here, and every rejection names
//! the field and the reason, before anything starts.

use super::bounds;
use super::file::*;
use super::{Controller, Robot, Scenario, Signal, TenderPhase, TenderSchedule, TopologyPhase, Tracking};
use super::{formation, signal::DampedSine};
use crate::control::{Gains, Protocol};
use crate::dynamics::{ArmParams, Theta, mass_is_positive_definite};
pub use crate::error::ConfigError;
use crate::graph::{Digraph, Edge, check_assumptions, spanning_tree_root, structural_balance};
use nalgebra::{SVector, Vector2};

mod sim;
use sim::{check_size, validate_sim, validate_watchdog};

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid { field: field.into(), reason: reason.into() }
}

fn finite(field: &str, x: f64) -> Result<f64, ConfigError> {
    if x.is_finite() { Ok(x) } else { Err(invalid(field, format!("{x} is not a finite number"))) }
}

fn finite_all(field: &str, xs: &[f64]) -> Result<(), ConfigError> {
    for (k, &x) in xs.iter().enumerate() {
        if !x.is_finite() {
            return Err(invalid(format!("{field}[{k}]"), format!("{x} is not a finite number")));
        }
    }
    Ok(())
}

fn positive(field: &str, x: f64) -> Result<f64, ConfigError> {
    finite(field, x)?;
    if x > 0.0 { Ok(x) } else { Err(invalid(field, format!("{x} must be positive"))) }
}

fn positive_all(field: &str, xs: &[f64]) -> Result<(), ConfigError> {
    finite_all(field, xs)?;
    for (k, &x) in xs.iter().enumerate() {
        if x <= 0.0 {
            return Err(invalid(format!("{field}[{k}]"), format!("gain {x} must be positive")));
        }
    }
    Ok(())
}

fn robot_index(field: &str, id: usize, n: usize) -> Result<usize, ConfigError> {
    if (1..=n).contains(&id) {
        Ok(id - 1)
    } else {
        Err(invalid(field, format!("robot {id} is out of range: robots are numbered 1..={n}")))
    }
}

fn v2(a: [f64; 2]) -> Vector2<f64> {
    Vector2::new(a[0], a[1])
}

/// Validates a scenario file (see the module doc).
pub fn validate(file: ScenarioFile) -> Result<Scenario, ConfigError> {
    let n = file.robots.len();
    if n == 0 {
        return Err(invalid("robots", "at least one robot is needed"));
    }
    if n > bounds::MAX_ROBOTS {
        return Err(invalid("robots", format!("{n} robots: a scenario may have at most {}", bounds::MAX_ROBOTS)));
    }
    let protocol = match file.protocol.as_str() {
        "finite-time" => Protocol::FiniteTime,
        "non-finite-time" => Protocol::NonFiniteTime,
        other => return Err(invalid("protocol", format!("\"{other}\" is not \"finite-time\" or \"non-finite-time\""))),
    };
    let sim = validate_sim(&file.simulation)?;
    check_size(&sim, n)?;
    let torque_limit = match file.plant.torque_limit {
        Some(l) => {
            positive_all("plant.torque_limit", &l)?;
            bounds::all_at_most("plant.torque_limit", &l, bounds::MAX_TORQUE_NM)?;
            Some(v2(l))
        }
        None => None,
    };
    let watchdog = validate_watchdog(&file.plant, file.faults.as_ref(), sim.control_period)?;
    let h = validate_formation(&file.formation, n)?;
    let mut gains = validate_gains(&file.gains, n, file.simulation.sig_derivative_delta)?;
    match (file.gains.saturation.as_deref(), torque_limit) {
        (None | Some("integrate"), _) => {}
        (Some("freeze"), Some(l)) => gains.iter_mut().for_each(|g| g.freeze_at = Some(l)),
        (Some("freeze"), None) => {
            return Err(invalid(
                "gains.saturation",
                "\"freeze\" stops the integrators while a torque is beyond plant.torque_limit, and the scenario sets none",
            ));
        }
        (Some(other), _) => {
            return Err(invalid("gains.saturation", format!("\"{other}\" is not \"integrate\" or \"freeze\"")));
        }
    }

    let mut robots = Vec::with_capacity(n);
    for (k, r) in file.robots.iter().enumerate() {
        let f = |name: &str| format!("robots[{k}].{name}");
        if r.id != k + 1 {
            return Err(invalid(
                f("id"),
                format!("robot {} is listed in position {}: list robots in order 1..={n}", r.id, k + 1),
            ));
        }
        let params = ArmParams {
            m1: bounds::at_most(&f("m1"), positive(&f("m1"), r.m1)?, bounds::MAX_MASS_KG)?,
            m2: bounds::at_most(&f("m2"), positive(&f("m2"), r.m2)?, bounds::MAX_MASS_KG)?,
            l1: bounds::at_most(&f("l1"), positive(&f("l1"), r.l1)?, bounds::MAX_LENGTH_M)?,
            l2: bounds::at_most(&f("l2"), positive(&f("l2"), r.l2)?, bounds::MAX_LENGTH_M)?,
        };
        finite_all(&f("q0"), &r.q0)?;
        finite_all(&f("dq0"), &r.dq0)?;
        finite_all(&f("theta_hat0"), &r.theta_hat0)?;
        bounds::magnitudes(&f("q0"), &r.q0, bounds::MAX_ANGLE_RAD)?;
        bounds::magnitudes(&f("dq0"), &r.dq0, bounds::MAX_SPEED_RAD_S)?;
        bounds::magnitudes(&f("theta_hat0"), &r.theta_hat0, bounds::MAX_THETA)?;
        let theta = params.theta();
        if !mass_is_positive_definite(&theta) {
            return Err(invalid(
                f("m1"),
                "these masses and lengths give an inertia matrix that is not positive definite",
            ));
        }
        robots.push(Robot {
            params,
            theta,
            q0: v2(r.q0),
            dq0: v2(r.dq0),
            theta_hat0: Theta::from_column_slice(&r.theta_hat0),
            gains: gains[k],
            h: h[k],
        });
    }

    let graph = edges_to_graph("topology.edges", &file.topology.edges, n)?;
    let gauge = check_assumptions(&graph)?;
    let mut topologies =
        vec![TopologyPhase { from_s: 0.0, graph: graph.clone(), gauge: gauge.clone(), spanning: true }];
    // One timeline: the scenario's switches and the fault plan's, by time.
    let mut switches: Vec<(String, &TopologySwitchFile)> =
        file.topology.switch.iter().enumerate().map(|(k, sw)| (format!("topology.switch[{k}]"), sw)).collect();
    if let Some(c) = &file.chaos {
        switches.extend(c.switch.iter().enumerate().map(|(k, sw)| (format!("chaos.switch[{k}]"), sw)));
    }
    switches.sort_by(|a, b| a.1.at_s.total_cmp(&b.1.at_s));
    for (f, sw) in switches {
        let at = finite(&format!("{f}.at_s"), sw.at_s)?;
        let prev = topologies.last().map_or(0.0, |p| p.from_s);
        if at <= prev || at >= sim.horizon {
            return Err(invalid(
                format!("{f}.at_s"),
                format!(
                    "{at} s must come after the previous graph ({prev} s) and before the horizon {} s",
                    sim.horizon
                ),
            ));
        }
        let g = edges_to_graph(&format!("{f}.edges"), &sw.edges, n)?;
        let gauge = match structural_balance(&g) {
            Ok(gauge) => gauge,
            Err(_) if sw.allow_unbalanced => crate::graph::Gauge::identity(n),
            Err(e) => {
                return Err(invalid(
                    format!("{f}.edges"),
                    format!("{e} (set allow_unbalanced = true to switch to it on purpose)"),
                ));
            }
        };
        let spanning = match spanning_tree_root(&g) {
            Ok(_) => true,
            Err(_) if sw.allow_no_spanning_tree => false,
            Err(e) => {
                return Err(invalid(
                    format!("{f}.edges"),
                    format!("{e} (set allow_no_spanning_tree = true to switch to it on purpose)"),
                ));
            }
        };
        topologies.push(TopologyPhase { from_s: at, graph: g, gauge, spanning });
    }

    let tracking = match &file.tracking {
        None => None,
        Some(t) => Some(validate_tracking(t, n, sim.horizon)?),
    };

    let chaos = match &file.chaos {
        None => crate::faults::ChaosPlan::default(),
        Some(c) => crate::faults::ChaosPlan::from_file(c, n, "chaos.")?,
    };
    let process_faults = match &file.chaos {
        None => Vec::new(),
        Some(c) => {
            crate::faults::process::validate_processes(&c.process, n, sim.control_period, sim.ticks as u64, "chaos.")?
        }
    };
    let checkpoint_every = file.faults.as_ref().and_then(|f| f.checkpoint_every).unwrap_or(CHECKPOINT_EVERY);
    if checkpoint_every > sim.ticks as u64 {
        return Err(invalid(
            "faults.checkpoint_every",
            format!("{checkpoint_every} ticks is longer than the run ({} ticks)", sim.ticks),
        ));
    }
    let stale_measurement_s = match file.faults.as_ref().and_then(|f| f.stale_measurement_s) {
        Some(a) => {
            let a = positive("faults.stale_measurement_s", a)?;
            if a < 2.0 * sim.control_period {
                return Err(invalid(
                    "faults.stale_measurement_s",
                    format!(
                        "{a} s is shorter than two control periods ({} s): an agent would brake between two samples",
                        2.0 * sim.control_period
                    ),
                ));
            }
            bounds::at_most("faults.stale_measurement_s", a, 3600.0)?
        }
        None => STALE_MEASUREMENT_S.max(2.0 * sim.control_period),
    };
    if sim.controller == Controller::Continuous && !(chaos.is_transparent() && process_faults.is_empty()) {
        return Err(invalid(
            "simulation.controller",
            "\"continuous\" has no messages for `[chaos]` to delay, drop or corrupt: network faults need the \
             sampled controller",
        ));
    }

    Ok(Scenario {
        name: file.name.clone(),
        description: file.description.clone(),
        protocol,
        robots,
        graph,
        gauge,
        topologies,
        tracking,
        torque_limit,
        watchdog,
        controller_loss: file.faults.as_ref().and_then(|f| f.on_controller_loss).unwrap_or_default(),
        checkpoint_every,
        stale_measurement_s,
        sim,
        chaos,
        process_faults,
        file,
    })
}

/// Default of `faults.stale_measurement_s` (plant s): twice the reflex's former 50 ms, so an
/// agent commands the brake only when the plant's own reflex could not (a plant without one).
pub const STALE_MEASUREMENT_S: f64 = 0.1;

/// Default of `faults.checkpoint_every`: 10 ticks (10 ms of plant time at 1 kHz; 8 robots add
/// 0.8 messages per tick, BENCHMARKS.md "Checkpoint cost").
pub const CHECKPOINT_EVERY: u64 = 10;

fn edges_to_graph(field: &str, edges: &[EdgeFile], n: usize) -> Result<Digraph, ConfigError> {
    let mut out = Vec::with_capacity(edges.len());
    for (k, e) in edges.iter().enumerate() {
        let from = robot_index(&format!("{field}[{k}].from"), e.from, n)?;
        let to = robot_index(&format!("{field}[{k}].to"), e.to, n)?;
        finite(&format!("{field}[{k}].weight"), e.weight)?;
        bounds::magnitude(&format!("{field}[{k}].weight"), e.weight, bounds::MAX_WEIGHT)?;
        out.push(Edge { from, to, weight: e.weight });
    }
    Digraph::new(n, out)
        .map_err(|e| if field == "topology.edges" { ConfigError::Graph(e) } else { invalid(field, e.to_string()) })
}

fn validate_formation(f: &FormationFile, n: usize) -> Result<Vec<Vector2<f64>>, ConfigError> {
    let h = match (&f.preset, &f.h) {
        (Some(_), Some(_)) => return Err(invalid("formation", "give either `preset` or `h`, not both")),
        (None, None) => return Err(invalid("formation", "give `preset` (H1..H4, circle) or `h`")),
        (None, Some(h)) => {
            for (k, p) in h.iter().enumerate() {
                finite_all(&format!("formation.h[{k}]"), p)?;
                bounds::magnitudes(&format!("formation.h[{k}]"), p, bounds::MAX_ANGLE_RAD)?;
            }
            h.iter().map(|&p| v2(p)).collect::<Vec<_>>()
        }
        (Some(name), None) if name == "circle" => {
            let radius = positive("formation.radius", f.radius.unwrap_or(1.0))?;
            bounds::at_most("formation.radius", radius, bounds::MAX_ANGLE_RAD)?;
            let c = f.center.unwrap_or([0.0, 0.0]);
            finite_all("formation.center", &c)?;
            bounds::magnitudes("formation.center", &c, bounds::MAX_ANGLE_RAD)?;
            formation::circle(n, radius, v2(c))
        }
        (Some(name), None) => {
            if f.radius.is_some() || f.center.is_some() {
                return Err(invalid("formation.radius", "`radius` and `center` only apply to the circle preset"));
            }
            formation::preset(name).ok_or_else(|| {
                invalid("formation.preset", format!("\"{name}\" is not one of H1, H2, H3, H4, circle"))
            })?
        }
    };
    if h.len() != n {
        return Err(invalid(
            "formation",
            format!("the formation has {} places but the scenario has {n} robots", h.len()),
        ));
    }
    Ok(h)
}

fn validate_gains(g: &GainsFile, n: usize, sig_delta: f64) -> Result<Vec<Gains>, ConfigError> {
    let check = |prefix: &str,
                 alpha: f64,
                 beta: &[f64; 2],
                 k1: &[f64; 2],
                 k2: &[f64; 2],
                 gamma: &[f64; 5]|
     -> Result<Gains, ConfigError> {
        finite(&format!("{prefix}.alpha"), alpha)?;
        if !(alpha > 0.0 && alpha < 1.0) {
            return Err(invalid(
                format!("{prefix}.alpha"),
                format!("α = {alpha} must lie in the open interval (0, 1)"),
            ));
        }
        positive_all(&format!("{prefix}.beta"), beta)?;
        positive_all(&format!("{prefix}.k1"), k1)?;
        positive_all(&format!("{prefix}.k2"), k2)?;
        positive_all(&format!("{prefix}.gamma"), gamma)?;
        bounds::all_at_most(&format!("{prefix}.beta"), beta, bounds::MAX_GAIN)?;
        bounds::all_at_most(&format!("{prefix}.k1"), k1, bounds::MAX_GAIN)?;
        bounds::all_at_most(&format!("{prefix}.k2"), k2, bounds::MAX_GAIN)?;
        bounds::all_at_most(&format!("{prefix}.gamma"), gamma, bounds::MAX_GAIN)?;
        Ok(Gains {
            alpha,
            beta: v2(*beta),
            k1: v2(*k1),
            k2: v2(*k2),
            gamma: SVector::<f64, 5>::from_column_slice(gamma),
            sig_delta,
            sig_band: 0.0,
            freeze_at: None,
        })
    };
    let base = check("gains", g.alpha, &g.beta, &g.k1, &g.k2, &g.gamma)?;
    let mut out = vec![base; n];
    let mut seen = vec![false; n];
    for (k, o) in g.robot.iter().enumerate() {
        let prefix = format!("gains.robot[{k}]");
        let i = robot_index(&format!("{prefix}.id"), o.id, n)?;
        if std::mem::replace(&mut seen[i], true) {
            return Err(invalid(format!("{prefix}.id"), format!("robot {} has two gain overrides", o.id)));
        }
        out[i] = check(
            &prefix,
            o.alpha.unwrap_or(g.alpha),
            &o.beta.unwrap_or(g.beta),
            &o.k1.unwrap_or(g.k1),
            &o.k2.unwrap_or(g.k2),
            &o.gamma.unwrap_or(g.gamma),
        )?;
    }
    Ok(out)
}

/// Validates a `[tracking]` section for `n` robots and the horizon (also used by agents for the
/// schedules the tender-service sends, and by the tender-service for runtime awards).
pub fn validate_tracking(t: &TrackingFile, n: usize, horizon: f64) -> Result<Tracking, ConfigError> {
    let signal = match &t.signal {
        SignalFile::PaperEq44 {} => Signal::paper_eq44(),
        SignalFile::DampedSines { x, y, offset } => {
            finite_all("tracking.signal.offset", offset)?;
            bounds::magnitudes("tracking.signal.offset", offset, bounds::MAX_SIGNAL)?;
            let conv = |axis: &str, comps: &[SineFile]| -> Result<Vec<DampedSine>, ConfigError> {
                comps
                    .iter()
                    .enumerate()
                    .map(|(k, c)| {
                        let f = format!("tracking.signal.{axis}[{k}]");
                        finite_all(&f, &[c.amplitude, c.decay_rate, c.omega, c.phase])?;
                        bounds::magnitudes(&f, &[c.amplitude, c.decay_rate, c.omega], bounds::MAX_SIGNAL)?;
                        if c.decay_rate < 0.0 {
                            return Err(invalid(
                                format!("{f}.decay_rate"),
                                "a growing signal is unbounded (Assumption 3): decay_rate must be >= 0",
                            ));
                        }
                        Ok(DampedSine {
                            amplitude: c.amplitude,
                            decay_rate: c.decay_rate,
                            omega: c.omega,
                            phase: c.phase,
                        })
                    })
                    .collect()
            };
            Signal::DampedSines { x: conv("x", x)?, y: conv("y", y)?, offset: v2(*offset) }
        }
        SignalFile::Waypoints { points } => {
            if points.is_empty() {
                return Err(invalid("tracking.signal.points", "at least one waypoint is needed"));
            }
            let mut out = Vec::with_capacity(points.len());
            for (k, p) in points.iter().enumerate() {
                let f = format!("tracking.signal.points[{k}]");
                finite(&format!("{f}.t_s"), p.t_s)?;
                finite_all(&format!("{f}.at"), &p.at)?;
                bounds::magnitudes(&format!("{f}.at"), &p.at, bounds::MAX_SIGNAL)?;
                if let Some(&(prev, _)) = out.last()
                    && p.t_s <= prev
                {
                    return Err(invalid(
                        format!("{f}.t_s"),
                        format!("{} s does not come after the previous waypoint at {prev} s", p.t_s),
                    ));
                }
                out.push((p.t_s, v2(p.at)));
            }
            Signal::Waypoints(out)
        }
    };
    let mut phases = Vec::with_capacity(t.tenders.len());
    for (k, p) in t.tenders.iter().enumerate() {
        let f = format!("tracking.tenders[{k}]");
        let from = finite(&format!("{f}.from_s"), p.from_s)?;
        let until = finite(&format!("{f}.until_s"), p.until_s)?;
        finite(&format!("{f}.b"), p.b)?;
        if from < 0.0 {
            return Err(invalid(format!("{f}.from_s"), format!("{from} s is before the start of the run")));
        }
        if until <= from {
            return Err(invalid(format!("{f}.until_s"), format!("{until} s is not after from_s = {from} s")));
        }
        if until > horizon * (1.0 + 1e-12) {
            return Err(invalid(format!("{f}.until_s"), format!("{until} s runs past the horizon {horizon} s")));
        }
        if p.b < 0.0 {
            return Err(invalid(format!("{f}.b"), format!("tender value {} must be non-negative", p.b)));
        }
        if p.b > bounds::MAX_TENDER_B {
            return Err(invalid(
                format!("{f}.b"),
                format!("tender value {} is above the plausible limit {:e}", p.b, bounds::MAX_TENDER_B),
            ));
        }
        if p.robots.is_empty() {
            return Err(invalid(format!("{f}.robots"), "a tender phase needs at least one robot"));
        }
        let mut robots = Vec::with_capacity(p.robots.len());
        for (m, &id) in p.robots.iter().enumerate() {
            let i = robot_index(&format!("{f}.robots[{m}]"), id, n)?;
            if robots.contains(&i) {
                return Err(invalid(format!("{f}.robots[{m}]"), format!("robot {id} is listed twice")));
            }
            robots.push(i);
        }
        phases.push((k, TenderPhase { from, until, robots, b: p.b }));
    }
    // Overlap check per robot.
    for i in 0..n {
        let mut mine: Vec<&(usize, TenderPhase)> = phases.iter().filter(|(_, p)| p.robots.contains(&i)).collect();
        mine.sort_by(|a, b| a.1.from.total_cmp(&b.1.from));
        for w in mine.windows(2) {
            if w[1].1.from < w[0].1.until {
                return Err(invalid(
                    format!("tracking.tenders[{}]", w[1].0),
                    format!(
                        "robot {} is already tendered by tracking.tenders[{}] during [{}, {}) s; its phases overlap",
                        i + 1,
                        w[0].0,
                        w[0].1.from,
                        w[0].1.until
                    ),
                ));
            }
        }
    }
    let mut phases: Vec<TenderPhase> = phases.into_iter().map(|(_, p)| p).collect();
    phases.sort_by(|a, b| a.from.total_cmp(&b.from));
    Ok(Tracking { signal, tenders: TenderSchedule { phases } })
}
