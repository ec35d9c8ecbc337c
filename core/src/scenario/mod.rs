//! Scenarios: everything one run needs, read from TOML and validated before anything starts.

mod file;
pub mod formation;
mod generate;
mod signal;
mod tender;
mod validate;

pub mod bounds;
pub use file::*;
pub use generate::generate;
pub use signal::{DampedSine, Signal, SignalSample};
pub use tender::{TenderPhase, TenderSchedule};
pub use validate::{CHECKPOINT_EVERY, ConfigError, validate, validate_tracking};

use crate::control::{Gains, Protocol};
use crate::dynamics::{ArmParams, Theta};
use crate::graph::{Digraph, Gauge};
use nalgebra::Vector2;

/// Plant integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Integrator {
    /// Fixed-step classical Runge-Kutta, `substeps` per control period.
    Rk4,
    /// Adaptive Dormand-Prince 5(4), restarted at every control period (the accurate mode).
    Dopri5 {
        /// Relative tolerance.
        rtol: f64,
        /// Absolute tolerance.
        atol: f64,
    },
}

impl Integrator {
    /// Name used in files and metrics.json.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Rk4 => "rk4",
            Self::Dopri5 { .. } => "dopri5",
        }
    }
}

/// How the law is evaluated in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Controller {
    /// Once per control period, the torque held over the period (a robot's controller; the
    /// fleet's agents). θ̂ and s̄ advance by forward Euler.
    Sampled,
    /// Inside the integrator's right-hand side: the paper's continuous-time law, with θ̂ and s̄
    /// states of one ODE for the whole fleet, integrated by Dormand-Prince
    /// ([`crate::plant::closed_loop`]). In process only.
    Continuous,
}

impl Controller {
    /// Name used in files, on the command line and in metrics.json.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Sampled => "sampled",
            Self::Continuous => "continuous",
        }
    }
}

/// Which neighbour data a controller uses at tick k.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NeighbourPattern {
    /// Neighbours' data of tick k (the ideal, zero-latency pattern).
    SameTick,
    /// Neighbours' data of tick k-1 (tick 0 uses tick 0): the lockstep fleet's pattern.
    PreviousTick,
}

impl NeighbourPattern {
    /// Name used in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::SameTick => "same-tick",
            Self::PreviousTick => "previous-tick",
        }
    }
}

/// Validated time settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSettings {
    /// T (s).
    pub horizon: f64,
    /// Control period (s).
    pub control_period: f64,
    /// Plant step (s) = control_period / substeps.
    pub dt: f64,
    /// Plant steps per control period.
    pub substeps: usize,
    /// Sampled (default) or continuous-time law.
    pub controller: Controller,
    /// Band of the Lipschitz sig^α of the continuous controller (0 = the exact sig^α).
    pub continuous_sig_band: f64,
    /// Control ticks in the horizon.
    pub ticks: usize,
    /// Integrator.
    pub integrator: Integrator,
    /// A trajectory row every this many ticks.
    pub record_every: usize,
    /// Information pattern.
    pub neighbour_pattern: NeighbourPattern,
    /// Silence timeout of an agent's neighbour data (sim s).
    pub neighbour_timeout: f64,
}

/// One validated robot.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    /// Physical parameters (true).
    pub params: ArmParams,
    /// True θ_i (used only by the plant).
    pub theta: Theta,
    /// q_i(0).
    pub q0: Vector2<f64>,
    /// q̇_i(0).
    pub dq0: Vector2<f64>,
    /// θ̂_i(0).
    pub theta_hat0: Theta,
    /// Gains.
    pub gains: Gains,
    /// h_i.
    pub h: Vector2<f64>,
}

/// Tender tracking: J(t) and B(t).
#[derive(Debug, Clone, PartialEq)]
pub struct Tracking {
    /// J(t).
    pub signal: Signal,
    /// B(t).
    pub tenders: TenderSchedule,
}

/// One graph of the topology timeline.
#[derive(Debug, Clone, PartialEq)]
pub struct TopologyPhase {
    /// Sim time from which it holds (s); 0 for the base `[topology]`.
    pub from_s: f64,
    /// The graph.
    pub graph: Digraph,
    /// Its gauge.
    pub gauge: Gauge,
    /// False when the graph has no directed spanning tree (allowed by the file).
    pub spanning: bool,
}

/// A validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name.
    pub name: String,
    /// Description.
    pub description: String,
    /// Protocol.
    pub protocol: Protocol,
    /// The robots, index i is robot i + 1.
    pub robots: Vec<Robot>,
    /// The topology at t = 0.
    pub graph: Digraph,
    /// Its gauge Φ.
    pub gauge: Gauge,
    /// The topology timeline: `[topology]` at 0 then every `[[topology.switch]]`, by time.
    pub topologies: Vec<TopologyPhase>,
    /// Tracking, if any.
    pub tracking: Option<Tracking>,
    /// Per-joint plant torque limit.
    pub torque_limit: Option<Vector2<f64>>,
    /// The real-time plant's reflex (`[faults]`, `plant.brake_damping`).
    pub watchdog: ActuatorWatchdog,
    /// What the plant applies to a robot whose controller is gone (`[faults]`).
    pub controller_loss: ControllerLoss,
    /// Time settings.
    pub sim: SimSettings,
    /// The network faults of `[chaos]` (transparent when absent).
    pub chaos: crate::faults::ChaosPlan,
    /// The planned process faults of `[chaos]` (`[[chaos.process]]`), in time order.
    pub process_faults: Vec<crate::faults::ProcessFault>,
    /// `faults.checkpoint_every`: ticks between an agent's checkpoints (0: never).
    pub checkpoint_every: u64,
    /// `faults.stale_measurement_s`: real time, the age (plant s) of an agent's newest
    /// measurement beyond which it commands the brake.
    pub stale_measurement_s: f64,
    /// The file as read, echoed into metrics.json so a result carries what produced it.
    pub file: ScenarioFile,
}

/// `faults.on_controller_loss`: what the plant applies to a robot whose controller is gone
/// (its agent process died: its liveliness token went away), until the controller is back.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerLoss {
    /// Brake the robot, τ = -D q̇ per joint with D = `plant.brake_damping` (a drive's dynamic
    /// brake: it dissipates energy and cannot push): the default, since holding a torque on a
    /// moving arm with nobody closing the loop adds energy without bound.
    #[default]
    Brake,
    /// Keep applying the last torque received (a drive holding its setpoint).
    Hold,
    /// Apply zero torque (the actuators switched off; gravity still acts).
    Zero,
}

impl ControllerLoss {
    /// The name used in files and metrics.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Brake => "brake",
            Self::Hold => "hold",
            Self::Zero => "zero",
        }
    }
}

/// The real-time plant's reflex (its actuator watchdog), as a real arm's controller interface
/// stops the arm when its commands come late: a robot whose newest torque answers a
/// measurement older than `after_s` (a controller paused, dead, cut off or starved; a torque
/// delayed that long), or that went `missed_ticks` consecutive ticks without a fresh torque
/// (one for the tick's own measurement, within its tick), is braked, τ = -D q̇ per joint inside
/// the integration (a drive's dynamic brake), until a fresh torque arrives. When every robot
/// has been braked for `stop_after_s` the run ends with outcome `reflex`. Lockstep waits for
/// every torque instead and never arms it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorWatchdog {
    /// Age of the newest torque's measurement (s) beyond which the robot is braked.
    pub after_s: f64,
    /// Brake damping per joint (N·m·s/rad).
    pub damping: Vector2<f64>,
    /// Consecutive ticks without a fresh torque after which the robot is braked (0: never).
    pub missed_ticks: u64,
    /// Plant time (s) with every robot braked after which the run ends `reflex`.
    pub stop_after_s: f64,
}

impl ActuatorWatchdog {
    /// Default `faults.max_command_age_s` (plant s): the largest constant torque delay that
    /// every paper scenario survives after its start-up transient (`fleet sim` with an
    /// actuator delay from 0.5 s: all ok at 5 ms, h4-g2-b2 and h4-g2-b1 diverge at 10 ms, all at
    /// 20 ms; docs/timing.md "Real-time safety"). The former 50 ms let a starved fleet run away.
    pub const DEFAULT_AFTER_S: f64 = 0.005;
    /// Default `faults.max_missed_ticks`: 0, no such limit. Measured: a real-time fleet whose
    /// torques were all a tick late (99 % of the ticks, beside busy loops) converged, and a
    /// limit of 50 ticks ended it in reflex at 2 s; the age limit catches the
    /// torques old enough to harm. Set it for a controller interface with a per-tick contract.
    pub const DEFAULT_MISSED_TICKS: u64 = 0;
    /// Default `faults.reflex_stop_s` (plant s): longer than an agent host's restart (a
    /// back-off of 0.25 s and a start of under a second) while every robot it drives stands
    /// braked, short against a run.
    pub const DEFAULT_STOP_AFTER_S: f64 = 5.0;
    /// Default `plant.brake_damping` (N·m·s/rad per joint): the Table 1 arms' joint inertias
    /// are ~2-40 kg·m², so a braked joint's speed decays in 0.04-0.8 s.
    pub const DEFAULT_DAMPING: f64 = 50.0;
    /// A real-time plant loop this far behind the wall clock (plant s, at least the command
    /// age) resumes at the wall clock instead of running the missed ticks in a burst.
    pub const STALL_AFTER_S: f64 = 0.05;
}

impl Scenario {
    /// Parses and validates TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let file = ScenarioFile::parse(text)?;
        validate(file)
    }

    /// Refuses a scenario the networked fleet cannot run: the continuous-time controller exists
    /// only in process (`who` names the process, for the message).
    pub fn require_sampled(&self, who: &str) -> Result<(), ConfigError> {
        match self.sim.controller {
            Controller::Sampled => Ok(()),
            Controller::Continuous => Err(ConfigError::Invalid {
                field: "simulation.controller".into(),
                reason: format!(
                    "\"continuous\" evaluates the law inside the integrator, which only an in-process run can do \
                     (`fleet sim`, `fleet reproduce`); {who} runs sampled-data controllers over the network: \
                     use \"sampled\" (the default)"
                ),
            }),
        }
    }

    /// Number of robots.
    pub fn len(&self) -> usize {
        self.robots.len()
    }

    /// True with no robots (never for a validated scenario).
    pub fn is_empty(&self) -> bool {
        self.robots.is_empty()
    }

    /// Index into [`Self::topologies`] of the graph in force at sim time t.
    pub fn topology_index(&self, t: f64) -> usize {
        self.topologies.iter().rposition(|p| p.from_s <= t).unwrap_or(0)
    }

    /// The graph in force at sim time t.
    pub fn topology_at(&self, t: f64) -> &TopologyPhase {
        &self.topologies[self.topology_index(t)]
    }

    /// b_i(t) for every robot (zeros without tracking) and J(t) with derivatives.
    pub fn reference_at(&self, t: f64, b: &mut [f64]) -> SignalSample {
        match &self.tracking {
            Some(tr) => {
                tr.tenders.fill(t, b);
                tr.signal.sample(t)
            }
            None => {
                b.iter_mut().for_each(|x| *x = 0.0);
                SignalSample::default()
            }
        }
    }
}
