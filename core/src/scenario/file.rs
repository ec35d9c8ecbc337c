//! The scenario file as written (TOML, `#[serde(deny_unknown_fields)]` everywhere): what the
//! user typed, before [`super::validate`] turns it into a checked [`super::Scenario`].
//!
//! Robots are numbered from 1 in the file. Every field is documented in `README.md`
//! ("Writing a scenario") and in `scenarios/paper/*.toml`.

pub use crate::graph::{EdgeFile, TopologySwitchFile};
use serde::{Deserialize, Serialize};

/// Default `simulation.continuous_sig_band`: where the continuous law's sig^α is smoothed
/// (`crate::plant::closed_loop`).
pub const DEFAULT_SIG_BAND: f64 = 1e-6;

/// A whole scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Short name, used in reports and metrics.json.
    pub name: String,
    /// Free text: what this scenario is and where its numbers come from.
    #[serde(default)]
    pub description: String,
    /// `"finite-time"` (default) or `"non-finite-time"` (ERRATA 10).
    #[serde(default = "default_protocol")]
    pub protocol: String,
    /// Time settings.
    pub simulation: SimulationFile,
    /// Plant-side settings (torque limit).
    #[serde(default)]
    pub plant: PlantFile,
    /// Gains for every robot, with optional per-robot overrides.
    pub gains: GainsFile,
    /// One entry per robot, in order 1..n.
    pub robots: Vec<RobotFile>,
    /// The signed digraph.
    pub topology: TopologyFile,
    /// The desired formation h_1..h_n.
    pub formation: FormationFile,
    /// Tender tracking; absent for pure formation scenarios.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking: Option<TrackingFile>,
    /// Network faults the relay injects (`[chaos]`, see [`crate::faults::plan`]); absent = a
    /// transparent relay.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chaos: Option<crate::faults::ChaosFile>,
    /// What the fleet does about its own process faults (`[faults]`); absent = the defaults.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub faults: Option<FaultsFile>,
}

/// `[faults]`: the fleet's behaviour under process faults.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultsFile {
    /// What the plant applies to a robot whose controller is gone (its agent's liveliness
    /// token went away): `"brake"` (default: τ = -D q̇ with `plant.brake_damping`), `"hold"`
    /// its last torque, or `"zero"` torque.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub on_controller_loss: Option<super::ControllerLoss>,
    /// Every how many ticks an agent puts its controller state on
    /// `{p}/agent/{i}/checkpoint` (default 10; 0: never). A restarted agent resumes from the
    /// newest; the in-process twin of a planned crash uses the same one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint_every: Option<u64>,
    /// Real time: an agent whose newest measurement is older than this (plant seconds)
    /// commands its robot's brake (`formation/brake/v1` on its torque key) until a new one
    /// comes; absent = 0.1 s (or two control periods, if longer): the plant's reflex is the
    /// first line, the agent's command the second (and the only one of a plant without a
    /// reflex). At least two control periods.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stale_measurement_s: Option<f64>,
    /// Real time, the reflex's first limit: the plant brakes a robot whose newest torque
    /// answers a measurement older than this (plant seconds), as a drive stops when its
    /// commands come late; absent = 0.005 s
    /// ([`crate::scenario::ActuatorWatchdog::DEFAULT_AFTER_S`], docs/timing.md "Real-time safety"), at
    /// least one control period. `plant.actuator_watchdog_s` is the older name of this limit
    /// (one of the two, not both).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_command_age_s: Option<f64>,
    /// Real time, the reflex's second limit: the plant brakes a robot after this many
    /// consecutive ticks without a fresh torque (one answering the tick's own measurement,
    /// arrived within its tick), until a fresh one comes; absent or 0 = no such limit
    /// ([`crate::scenario::ActuatorWatchdog::DEFAULT_MISSED_TICKS`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_missed_ticks: Option<u64>,
    /// Real time: when every robot has been in the reflex (braked) for this long (plant
    /// seconds), the run ends with outcome `reflex` (exit code 4): the fleet stopped safely
    /// because its controllers fell behind; absent = 5 s
    /// ([`crate::scenario::ActuatorWatchdog::DEFAULT_STOP_AFTER_S`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflex_stop_s: Option<f64>,
}

impl ScenarioFile {
    /// Parses TOML text without validating it (so overrides can be applied first), refusing a
    /// text over [`bounds::MAX_SCENARIO_BYTES`](super::bounds::MAX_SCENARIO_BYTES) before the
    /// parser sees it. Every reader of a scenario file goes through here.
    pub fn parse(text: &str) -> Result<Self, crate::error::ConfigError> {
        use super::bounds::MAX_SCENARIO_BYTES;
        if text.len() > MAX_SCENARIO_BYTES {
            return Err(crate::error::ConfigError::Parse(format!(
                "{} bytes: a scenario file may have at most {MAX_SCENARIO_BYTES} (refused before parsing)",
                text.len()
            )));
        }
        toml::from_str(text).map_err(|e| crate::error::ConfigError::Parse(e.to_string()))
    }

    /// The same scenario with another horizon: tender phases and topology switches after it are
    /// dropped and phases that run past it are cut at it (so `--horizon` works on any file).
    pub fn with_horizon(mut self, horizon_s: f64) -> Self {
        self.simulation.horizon_s = horizon_s;
        if let Some(t) = &mut self.tracking {
            t.tenders.retain(|p| p.from_s < horizon_s);
            for p in &mut t.tenders {
                p.until_s = p.until_s.min(horizon_s);
            }
        }
        self.topology.switch.retain(|s| s.at_s < horizon_s);
        if let Some(c) = &mut self.chaos {
            c.switch.retain(|s| s.at_s < horizon_s);
        }
        self
    }
}

fn default_protocol() -> String {
    "finite-time".into()
}

/// `[simulation]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationFile {
    /// Simulated duration T (s).
    pub horizon_s: f64,
    /// Plant integration step (s): RK4 sub-step, or the first trial step of dopri5.
    pub dt_s: f64,
    /// Controller period (s): a whole multiple of `dt_s`; torque is held in between.
    pub control_period_s: f64,
    /// `"sampled"` (default: the law evaluated once per control period, its torque held, as on a
    /// robot) or `"continuous"` (the paper's law inside the integrator's right-hand side, with
    /// θ̂ and s̄ as states of the ODE; in process only).
    #[serde(default = "default_controller")]
    pub controller: String,
    /// The continuous controller evaluates sig^α(x) as x (x² + b²)^((α−1)/2) with this b (the
    /// units of ε and ξ): the exact sig^α for |x| ≫ b, Lipschitz at 0, so that the explicit
    /// integrator is not held to nanosecond steps on the sliding surfaces; 0 = the exact sig^α.
    /// The sampled controller always uses the exact sig^α.
    #[serde(default = "default_continuous_sig_band")]
    pub continuous_sig_band: f64,
    /// `"rk4"` (fixed step) or `"dopri5"` (adaptive Dormand-Prince, the accurate mode); the
    /// continuous controller always integrates with dopri5.
    #[serde(default = "default_integrator")]
    pub integrator: String,
    /// dopri5 relative tolerance.
    #[serde(default = "default_rtol")]
    pub rtol: f64,
    /// dopri5 absolute tolerance.
    #[serde(default = "default_atol")]
    pub atol: f64,
    /// Period of the rows in trajectory.csv (s), a multiple of `control_period_s`.
    #[serde(default = "default_record")]
    pub record_every_s: f64,
    /// Information pattern: `"same-tick"` (neighbours' data of tick k) or `"previous-tick"`
    /// (of tick k-1, the pattern of the lockstep fleet).
    #[serde(default = "default_neighbour_data")]
    pub neighbour_data: String,
    /// δ of the regularised d/dt sig^α (ERRATA 6), rad.
    #[serde(default = "default_sig_delta")]
    pub sig_derivative_delta: f64,
    /// An agent stops using a neighbour whose newest data is older than this (sim s); until
    /// then it holds the last value (docs/faults.md "Robust agents").
    #[serde(default = "default_neighbour_timeout")]
    pub neighbour_timeout_s: f64,
}

fn default_controller() -> String {
    "sampled".into()
}
fn default_continuous_sig_band() -> f64 {
    DEFAULT_SIG_BAND
}
fn default_integrator() -> String {
    "rk4".into()
}
fn default_rtol() -> f64 {
    1e-10
}
fn default_atol() -> f64 {
    1e-12
}
fn default_record() -> f64 {
    0.01
}
fn default_neighbour_data() -> String {
    "same-tick".into()
}
fn default_neighbour_timeout() -> f64 {
    0.5
}
fn default_sig_delta() -> f64 {
    crate::control::Gains::DEFAULT_SIG_DELTA
}

/// `[plant]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantFile {
    /// Per-joint torque limit (N·m) applied by the plant; absent = unlimited (the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_limit: Option<[f64; 2]>,
    /// Real-time fleet: the older name of `faults.max_command_age_s` (the reflex brakes a
    /// robot whose newest torque answers a measurement older than this, plant seconds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuator_watchdog_s: Option<f64>,
    /// Viscous brake of a robot the watchdog stopped, per joint (N·m·s/rad: τ = -D q̇);
    /// absent = 50 ([`crate::scenario::ActuatorWatchdog::DEFAULT_DAMPING`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub brake_damping: Option<[f64; 2]>,
}

/// `[gains]`: defaults for every robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsFile {
    /// α in (0, 1).
    pub alpha: f64,
    /// diag(β_i), 1/s.
    pub beta: [f64; 2],
    /// diag(K1_i).
    pub k1: [f64; 2],
    /// diag(K2_i).
    pub k2: [f64; 2],
    /// diag(Γ_i), 5 entries.
    pub gamma: [f64; 5],
    /// What the law's integrators (θ̂ and s̄) do while a commanded torque is beyond the plant's
    /// limit (`plant.torque_limit`): `"integrate"` (the paper's law, the default) or
    /// `"freeze"` (conditional integration: neither θ̂ nor s̄ moves on a tick whose τ is
    /// beyond the limit on a joint, so neither winds up while the motor cannot follow).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub saturation: Option<String>,
    /// Per-robot overrides (`[[gains.robot]]`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub robot: Vec<GainOverride>,
}

/// `[[gains.robot]]`: any subset of the gains for one robot.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainOverride {
    /// Robot number (1-based).
    pub id: usize,
    /// α override.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    /// β override.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta: Option<[f64; 2]>,
    /// K1 override.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k1: Option<[f64; 2]>,
    /// K2 override.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k2: Option<[f64; 2]>,
    /// Γ override.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gamma: Option<[f64; 5]>,
}

/// `[[robots]]`: one arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotFile {
    /// Robot number; must equal its position (1, 2, ...).
    pub id: usize,
    /// Mass of link 1 (kg).
    pub m1: f64,
    /// Mass of link 2 (kg).
    pub m2: f64,
    /// Length of link 1 (m).
    pub l1: f64,
    /// Length of link 2 (m).
    pub l2: f64,
    /// q_i(0) (rad).
    pub q0: [f64; 2],
    /// q̇_i(0) (rad/s).
    #[serde(default)]
    pub dq0: [f64; 2],
    /// θ̂_i(0), the controller's initial estimate of θ_i.
    pub theta_hat0: [f64; 5],
}

/// `[topology]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopologyFile {
    /// Directed signed edges; `from = j, to = i` means robot i listens to robot j.
    pub edges: Vec<EdgeFile>,
    /// Scheduled switches (`[[topology.switch]]`), applied by the relay at their sim time.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub switch: Vec<TopologySwitchFile>,
}

/// `[formation]`: exactly one of `preset` or `h`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FormationFile {
    /// `"H1"`, `"H2"`, `"H3"`, `"H4"` (eqs 40-43, 8 robots) or `"circle"` (any n).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    /// Explicit h_i, one `[x, y]` per robot (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub h: Option<Vec<[f64; 2]>>,
    /// Circle preset: radius (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    /// Circle preset: centre (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center: Option<[f64; 2]>,
}

/// `[tracking]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingFile {
    /// The tracking signal J(t).
    pub signal: SignalFile,
    /// Tender phases: who tracks when (`[[tracking.tenders]]`).
    #[serde(default)]
    pub tenders: Vec<TenderFile>,
}

/// `[tracking.signal]`, tagged by `kind`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SignalFile {
    /// Eq (44): J = [3 e^(-t/10) sin 2t, 3 e^(-t/10) cos 2t].
    PaperEq44 {},
    /// J_k(t) = offset_k + Σ amplitude e^(-decay_rate t) sin(omega t + phase), per axis.
    DampedSines {
        /// Components of J_1.
        #[serde(default)]
        x: Vec<SineFile>,
        /// Components of J_2.
        #[serde(default)]
        y: Vec<SineFile>,
        /// Constant offset (rad).
        #[serde(default)]
        offset: [f64; 2],
    },
    /// Rest-to-rest quintic moves between waypoints (J̇ = J̈ = 0 at every waypoint).
    Waypoints {
        /// Waypoints in increasing time; J is held before the first and after the last.
        points: Vec<WaypointFile>,
    },
}

/// One damped sinusoid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SineFile {
    /// Amplitude (rad).
    pub amplitude: f64,
    /// Decay rate λ (1/s), >= 0.
    #[serde(default)]
    pub decay_rate: f64,
    /// Angular frequency ω (rad/s).
    pub omega: f64,
    /// Phase (rad).
    #[serde(default)]
    pub phase: f64,
}

/// One waypoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaypointFile {
    /// Time (s).
    pub t_s: f64,
    /// J at that time (rad).
    pub at: [f64; 2],
}

/// `[[tracking.tenders]]`: robots whose b_i = `b` during [from_s, until_s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TenderFile {
    /// Start (s), inclusive.
    pub from_s: f64,
    /// End (s), exclusive; at most the horizon.
    pub until_s: f64,
    /// Robot numbers (1-based) that track during the phase.
    pub robots: Vec<usize>,
    /// Tender value b_i for those robots (default 1).
    #[serde(default = "default_b")]
    pub b: f64,
}

fn default_b() -> f64 {
    1.0
}
