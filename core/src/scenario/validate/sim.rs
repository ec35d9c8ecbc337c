//! Validation of `[simulation]` (the clock, the horizon, the integrator, the information
//! pattern), of the run's size before anything is allocated, and of the plant's reflex
//! (`[faults]`, `plant.brake_damping`).

use super::super::bounds;
use super::super::file::*;
use super::super::{Controller, Integrator, NeighbourPattern, SimSettings};
use super::{finite, finite_all, invalid, positive, v2};
use crate::error::ConfigError;
use nalgebra::Vector2;

/// Most robot-ticks a run may have: the recorder keeps every robot's q at every tick for the
/// settling times (16 B each, so 3.2 GB at the limit).
pub const MAX_ROBOT_TICKS: f64 = 2e8;

/// Most recorded robot-rows (trajectory.csv: rows x robots).
pub const MAX_RECORDED: f64 = 2e7;

/// Refuses a run too large to record in memory, before anything is allocated.
pub(super) fn check_size(sim: &SimSettings, n: usize) -> Result<(), ConfigError> {
    let robot_ticks = (sim.ticks as f64 + 1.0) * n as f64;
    if robot_ticks > MAX_ROBOT_TICKS {
        return Err(invalid(
            "simulation.horizon_s",
            format!(
                "{} s is {:.3e} control periods of {} s for {n} robots = {robot_ticks:.3e} robot-ticks; at most \
                 {MAX_ROBOT_TICKS:.0e} per run (the run keeps every robot-tick for the settling times)",
                sim.horizon, sim.ticks as f64, sim.control_period
            ),
        ));
    }
    let recorded = (sim.ticks / sim.record_every + 1) as f64 * n as f64;
    if recorded > MAX_RECORDED {
        return Err(invalid(
            "simulation.record_every_s",
            format!(
                "{} s gives {recorded:.3e} recorded robot-rows; at most {MAX_RECORDED:.0e} (record less often)",
                sim.record_every as f64 * sim.control_period
            ),
        ));
    }
    Ok(())
}

pub(super) fn validate_sim(s: &SimulationFile) -> Result<SimSettings, ConfigError> {
    let horizon = positive("simulation.horizon_s", s.horizon_s)?;
    let dt = positive("simulation.dt_s", s.dt_s)?;
    let period = positive("simulation.control_period_s", s.control_period_s)?;
    if dt < bounds::MIN_DT_S {
        return Err(invalid("simulation.dt_s", format!("{dt} s is below the floor {:e} s", bounds::MIN_DT_S)));
    }
    if period < bounds::MIN_CONTROL_PERIOD_S {
        return Err(invalid(
            "simulation.control_period_s",
            format!("{period} s is below the floor {:e} s", bounds::MIN_CONTROL_PERIOD_S),
        ));
    }
    if period / dt > bounds::MAX_STEPS_PER_PERIOD * (1.0 + 1e-9) {
        return Err(invalid(
            "simulation.dt_s",
            format!(
                "{dt} s gives {:.0} plant steps per control period of {period} s; at most {}",
                period / dt,
                bounds::MAX_STEPS_PER_PERIOD
            ),
        ));
    }
    if dt > period * (1.0 + 1e-9) {
        return Err(invalid("simulation.dt_s", format!("{dt} s is longer than the control period {period} s")));
    }
    let substeps = (period / dt).round();
    if ((substeps * dt - period) / period).abs() > 1e-9 {
        return Err(invalid(
            "simulation.dt_s",
            format!("the control period {period} s is not a whole multiple of {dt} s"),
        ));
    }
    let ticks = (horizon / period).round();
    if ((ticks * period - horizon) / horizon).abs() > 1e-9 {
        return Err(invalid(
            "simulation.horizon_s",
            format!("{horizon} s is not a whole number of control periods of {period} s"),
        ));
    }
    let record = positive("simulation.record_every_s", s.record_every_s)?;
    let record_every = (record / period).round().max(1.0);
    if ((record_every * period - record) / record).abs() > 1e-6 {
        return Err(invalid(
            "simulation.record_every_s",
            format!("{record} s is not a whole multiple of the control period {period} s"),
        ));
    }
    let integrator = match s.integrator.as_str() {
        "rk4" => Integrator::Rk4,
        "dopri5" => Integrator::Dopri5 {
            rtol: positive("simulation.rtol", s.rtol)?,
            atol: positive("simulation.atol", s.atol)?,
        },
        other => return Err(invalid("simulation.integrator", format!("\"{other}\" is not \"rk4\" or \"dopri5\""))),
    };
    let controller = match s.controller.as_str() {
        "sampled" => Controller::Sampled,
        "continuous" => Controller::Continuous,
        other => {
            return Err(invalid("simulation.controller", format!("\"{other}\" is not \"sampled\" or \"continuous\"")));
        }
    };
    let integrator = match controller {
        // The continuous law is integrated by Dormand-Prince whatever `integrator` says (the
        // fixed-step RK4 would sample it again, at dt).
        Controller::Continuous => Integrator::Dopri5 {
            rtol: positive("simulation.rtol", s.rtol)?,
            atol: positive("simulation.atol", s.atol)?,
        },
        Controller::Sampled => integrator,
    };
    let neighbour_pattern = match s.neighbour_data.as_str() {
        "same-tick" => NeighbourPattern::SameTick,
        "previous-tick" => NeighbourPattern::PreviousTick,
        other => {
            return Err(invalid(
                "simulation.neighbour_data",
                format!("\"{other}\" is not \"same-tick\" or \"previous-tick\""),
            ));
        }
    };
    if controller == Controller::Continuous && neighbour_pattern == NeighbourPattern::PreviousTick {
        return Err(invalid(
            "simulation.neighbour_data",
            "\"previous-tick\" is a pattern of sampled data; the continuous controller sees its neighbours at the \
             same instant (use \"same-tick\")",
        ));
    }
    let band = finite("simulation.continuous_sig_band", s.continuous_sig_band)?;
    if !(0.0..=1e-2).contains(&band) {
        return Err(invalid("simulation.continuous_sig_band", format!("{band} must lie in [0, 0.01]")));
    }
    let delta = positive("simulation.sig_derivative_delta", s.sig_derivative_delta)?;
    bounds::at_most("simulation.sig_derivative_delta", delta, 1.0)?;
    let neighbour_timeout = positive("simulation.neighbour_timeout_s", s.neighbour_timeout_s)?;
    Ok(SimSettings {
        horizon,
        control_period: period,
        dt: period / substeps,
        substeps: substeps as usize,
        ticks: ticks as usize,
        controller,
        continuous_sig_band: band,
        integrator,
        record_every: record_every as usize,
        neighbour_pattern,
        neighbour_timeout,
    })
}

/// The reflex: `faults.max_command_age_s` (or its older name `plant.actuator_watchdog_s`; at
/// least one control period, at most an hour), `faults.max_missed_ticks` (at most a million),
/// `faults.reflex_stop_s` (positive, at most an hour) and `plant.brake_damping`
/// (non-negative, bounded like a gain).
pub(super) fn validate_watchdog(
    p: &PlantFile,
    f: Option<&FaultsFile>,
    period: f64,
) -> Result<super::super::ActuatorWatchdog, ConfigError> {
    use super::super::ActuatorWatchdog as W;
    let age = f.and_then(|f| f.max_command_age_s);
    let (field, age) = match (age, p.actuator_watchdog_s) {
        (Some(_), Some(_)) => {
            return Err(invalid(
                "plant.actuator_watchdog_s",
                "is the older name of faults.max_command_age_s: give one of the two",
            ));
        }
        (Some(a), None) => ("faults.max_command_age_s", Some(a)),
        (None, a) => ("plant.actuator_watchdog_s", a),
    };
    let after_s = match age {
        Some(a) => {
            let a = positive(field, a)?;
            if a < period {
                return Err(invalid(
                    field,
                    format!("{a} s is shorter than the control period ({period} s): every torque would be late"),
                ));
            }
            bounds::at_most(field, a, 3600.0)?
        }
        None => W::DEFAULT_AFTER_S.max(period),
    };
    let missed_ticks = match f.and_then(|f| f.max_missed_ticks) {
        Some(m) if m > 1_000_000 => {
            return Err(invalid("faults.max_missed_ticks", format!("{m} is over the limit of 1000000 ticks")));
        }
        Some(m) => m,
        None => W::DEFAULT_MISSED_TICKS,
    };
    let stop_after_s = match f.and_then(|f| f.reflex_stop_s) {
        Some(t) => bounds::at_most("faults.reflex_stop_s", positive("faults.reflex_stop_s", t)?, 3600.0)?,
        None => W::DEFAULT_STOP_AFTER_S,
    };
    let damping = match p.brake_damping {
        Some(d) => {
            finite_all("plant.brake_damping", &d)?;
            if let Some(k) = d.iter().position(|&x| x < 0.0) {
                return Err(invalid(format!("plant.brake_damping[{k}]"), "a brake cannot push: must be >= 0"));
            }
            bounds::all_at_most("plant.brake_damping", &d, bounds::MAX_TORQUE_NM)?;
            v2(d)
        }
        None => Vector2::repeat(W::DEFAULT_DAMPING),
    };
    Ok(W { after_s, damping, missed_ticks, stop_after_s })
}
