//! JSON replies of the state queryables (`{p}/agent/{i}/state`, `{p}/sim/state`,
//! `{p}/chaos/state`) and the simulator's progress message. Field by field in README.

use serde::{Deserialize, Serialize};

/// Timing mode of the fleet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The simulator advances tick k once it holds every torque of tick k (or a deadline).
    Lockstep,
    /// The simulator paces ticks to the wall clock.
    Realtime,
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Mode {
    /// Name on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Lockstep => "lockstep",
            Self::Realtime => "realtime",
        }
    }
}

/// What an agent knows of one in-neighbour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NeighbourView {
    /// Robot number j.
    pub id: crate::ids::RobotId,
    /// a_ij.
    pub weight: f64,
    /// Tick of the newest data held from j (None before any).
    pub last_tick: Option<u64>,
    /// Age of that data in sim time at the agent's current tick (s).
    pub age_s: Option<f64>,
    /// False when that data is older than the silence timeout: j is left out of the sums.
    pub used: bool,
    /// Samples accepted from j.
    pub received: u64,
    /// Duplicates of j's samples dropped.
    pub duplicates: u64,
    /// Reordered (older than held) samples of j dropped.
    pub stale: u64,
}

/// Message counters of a process.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    /// Samples accepted.
    pub received: u64,
    /// Samples dropped because they did not decode (malformed, non-finite, wrong robot).
    pub dropped_malformed: u64,
    /// Samples dropped because a newer one from the same sender was already held.
    pub stale: u64,
    /// Samples dropped as duplicates (same sequence number again).
    pub duplicates: u64,
    /// Lockstep ticks computed without the relay's bundle (it missed the wait deadline).
    pub late_neighbour_data: u64,
    /// Ticks at which at least one in-neighbour was left out of the sums (silent past the
    /// timeout, or never heard from).
    pub silent_neighbours: u64,
    /// Ticks whose law step was refused because it gave a non-finite value (the previous
    /// torque was sent again and θ̂, s̄ kept).
    #[serde(default)]
    pub refused_steps: u64,
    /// Well-formed sensor samples refused as implausible (`{p}/agent/{i}/sensor`): a tick
    /// other than the next one (lockstep) or more than a second ahead of it (realtime).
    #[serde(default)]
    pub implausible_sensor: u64,
    /// Well-formed bundles refused as implausible (`{p}/agent/{i}/inbox`): a topology version
    /// or in-neighbour table that is not the scenario's, or data from after the bundle's tick.
    #[serde(default)]
    pub implausible_bundles: u64,
    /// Samples dropped because they carried another run's id as their attachment, or none
    /// (traffic of another run, or of a process started without `--run-id`).
    #[serde(default)]
    pub stray: u64,
    /// Lockstep: sensor samples of a tick already received that came again (the simulator
    /// re-requests a torque it is waiting for): the agent answered each by sending its last
    /// shared data again, and the torque if it had computed it.
    #[serde(default)]
    pub rerequests: u64,
    /// Real time: spells with no measurement newer than `faults.stale_measurement_s` in which
    /// the agent commanded its robot's brake.
    #[serde(default)]
    pub safe_stops: u64,
    /// Brake commands sent (`formation/brake/v1`; one per `stale_measurement_s` of a spell).
    #[serde(default)]
    pub brake_commands: u64,
    /// Real time: sensor samples already older than `faults.stale_measurement_s` when they
    /// arrived (by their Zenoh timestamp), not used: a woken agent's backlog.
    #[serde(default)]
    pub stale_on_arrival: u64,
}

/// `{p}/agent/{i}/state`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    /// Robot number.
    pub id: crate::ids::RobotId,
    /// Sim time of the last sensor sample used (s).
    pub t: f64,
    /// Its tick.
    pub tick: u64,
    /// Timing mode.
    pub mode: Mode,
    /// q_i (rad).
    pub q: [f64; 2],
    /// q̇_i (rad/s).
    pub dq: [f64; 2],
    /// s̄_i = ∫ r̄_i dt (rad·s).
    pub s: [f64; 2],
    /// ε_i.
    pub epsilon: [f64; 2],
    /// ξ_i (rad/s).
    pub xi: [f64; 2],
    /// θ̂_i.
    pub theta_hat: [f64; 5],
    /// τ_i last sent (N·m).
    pub tau: [f64; 2],
    /// b_i(t).
    pub b: f64,
    /// Topology version of the neighbour table.
    pub topology_version: u64,
    /// In-neighbours.
    pub neighbors: Vec<NeighbourView>,
    /// Counters.
    pub counters: Counters,
    /// The tick of the checkpoint this agent resumed from after a restart (None: it started
    /// from the scenario's θ̂(0), s̄ = 0).
    #[serde(default)]
    pub recovered_from: Option<u64>,
    /// Real time: the agent's measurement is stale and it commands the brake (until its next
    /// sample).
    #[serde(default)]
    pub braking: bool,
}

/// `{p}/sim/state`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    /// Scenario name.
    pub scenario: String,
    /// Sim time (s).
    pub t: f64,
    /// Current tick.
    pub tick: u64,
    /// Ticks in the horizon.
    pub ticks: u64,
    /// Timing mode.
    pub mode: Mode,
    /// Real-time rate (1 = wall clock); None in lockstep.
    pub rate: Option<f64>,
    /// Robot count.
    pub robots: usize,
    /// Ticks at which at least one torque was missing at the deadline.
    pub deadline_misses: u64,
    /// Torques missing at their deadline (robot-ticks).
    pub missing_torques: u64,
    /// Torque messages dropped (malformed, stale, wrong robot).
    pub dropped_torques: u64,
    /// True once the horizon is reached.
    pub done: bool,
    /// Samples dropped because they carried another run's id as their attachment, or none
    /// (traffic of another run, or of a process started without `--run-id`).
    #[serde(default)]
    pub stray: u64,
    /// The run id (`--run-id`), if the simulator has one.
    #[serde(default)]
    pub run_id: Option<String>,
    /// Real time: robots (1-based) the actuator watchdog brakes now (their newest torque
    /// answers a measurement older than `plant.actuator_watchdog_s`).
    #[serde(default)]
    pub braked: Vec<usize>,
    /// Real time: times the plant loop stalled (the process paused or starved) for longer
    /// than the watchdog and resumed at the wall clock instead of running the missed ticks.
    #[serde(default)]
    pub stalls: u64,
    /// Robots (1-based) whose controller is gone now (its agent's liveliness token went
    /// away): the plant applies `faults.on_controller_loss` to them and does not wait for
    /// their torques.
    #[serde(default)]
    pub lost: Vec<usize>,
}

/// `{p}/sim/progress`, put by the simulator a few times per wall second.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimProgress {
    /// Tick.
    pub tick: u64,
    /// Sim time (s).
    pub t_s: f64,
    /// Horizon (s).
    pub horizon_s: f64,
    /// True on the last message.
    pub done: bool,
    /// Sequence number.
    pub seq: u64,
    /// The formation error (rad) of the newest recorded row, under the gauge in force (for
    /// plots of a live or recorded run; absent before the first row).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub formation_error: Option<f64>,
}

pub use crate::faults::engine::LinkCounters;

/// One directed edge of the topology in force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TopologyEdge {
    /// Sender j.
    pub from: crate::ids::RobotId,
    /// Receiver i.
    pub to: crate::ids::RobotId,
    /// a_ij.
    pub weight: f64,
}

/// One fault of the plan in force, as `{p}/chaos/state` shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChaosFaultView {
    /// Index in the plan.
    pub index: usize,
    /// Active at the relay's current sim time.
    pub active: bool,
    /// Agent links (applied by the proxy) or sensor / actuator links (applied by the simulator).
    pub channel: crate::faults::Channel,
    /// Start (sim s).
    pub from_s: f64,
    /// End (sim s); None = never.
    pub until_s: Option<f64>,
    /// Links hit.
    pub scope: crate::faults::Scope,
    /// What it does.
    pub effect: crate::faults::Effect,
}

/// The proxy's own time per message: from the shared data's arrival in the callback to its
/// last delivery handed to Zenoh (µs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ProcessingTime {
    /// Messages measured.
    pub count: u64,
    /// Median (µs).
    pub p50: u64,
    /// 99th percentile (µs).
    pub p99: u64,
    /// Maximum (µs).
    pub max: u64,
}

/// `{p}/chaos/state`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelayState {
    /// Newest sim time seen in shared data (s).
    pub t: f64,
    /// Timing mode.
    pub mode: Mode,
    /// Topology version.
    pub topology_version: u64,
    /// Index into the topology schedule in force.
    pub topology_index: usize,
    /// Scheduled graphs: (sim time s, edge count).
    pub schedule: Vec<(f64, usize)>,
    /// The edges in force.
    pub topology: Vec<TopologyEdge>,
    /// Seed of the plan in force.
    pub seed: u64,
    /// 1 for the scenario's plan, +1 at every `chaos/plan` or `chaos/clear`.
    pub plan_version: u64,
    /// The faults of the plan in force.
    pub faults: Vec<ChaosFaultView>,
    /// Per directed link that carried a message: forwarded, dropped, delayed, duplicated,
    /// reordered.
    pub links: Vec<LinkCounters>,
    /// The proxy's processing time per shared-data message.
    pub processing_us: ProcessingTime,
    /// Shared-data messages that did not decode.
    pub dropped_malformed: u64,
    /// Shared data of a robot and tick already held (lockstep).
    pub duplicate_offers: u64,
    /// Shared data too far ahead of the tick being collected, or after the horizon (lockstep).
    pub out_of_window: u64,
    /// Ticks routed without every robot's data after the tick deadline (lockstep).
    pub forced_ticks: u64,
    /// Shared-data messages from a robot that is nobody's in-neighbour then.
    pub unrouted: u64,
    /// Samples dropped because they carried another run's id as their attachment, or none
    /// (traffic of another run, or of a process started without `--run-id`).
    #[serde(default)]
    pub stray: u64,
    /// Lockstep: ticks routed without the robots whose agent was gone (its liveliness token
    /// went away) or had not rejoined yet; such robots are not waited for.
    #[serde(default)]
    pub routed_without_absent: u64,
    /// Lockstep: bundles sent again because their receiver sent data of a tick already
    /// routed (it re-sends on the simulator's re-request: its bundle may have been lost).
    #[serde(default)]
    pub resent_bundles: u64,
    /// Robots (1-based) whose agent is gone now.
    #[serde(default)]
    pub absent: Vec<usize>,
    /// Real time: how late the delay line handed each delayed bundle to Zenoh after its due
    /// instant (µs): the machine's wake-up latency, measured where the delay is made.
    #[serde(default)]
    pub delay_line_late_us: ProcessingTime,
}
