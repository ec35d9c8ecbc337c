//! Tender-service messages (JSON): the schedule B(t) with the tracking signal J(t), and runtime
//! awards.

use crate::scenario::{TenderFile, TrackingFile};
use serde::{Deserialize, Serialize};

/// `{p}/tender/state` (queryable) and `{p}/tender/schedule` (put on every change).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TenderState {
    /// Schedule version, +1 at every accepted award.
    pub version: u64,
    /// Tender-service sequence number of this message.
    pub seq: u64,
    /// Latest sim time the service has heard of (s).
    pub t_s: f64,
    /// Horizon of the run (s).
    pub horizon_s: f64,
    /// Robot count.
    pub robots: usize,
    /// The signal J and the schedule; `None` for a pure formation scenario (B = 0).
    pub tracking: Option<TrackingFile>,
    /// b_i(t_s) for every robot.
    pub b: Vec<f64>,
    /// J(t_s), when there is a signal.
    pub j: Option<[f64; 2]>,
    /// `{p}/sim/progress` messages refused as implausible (sim time past the horizon, or not
    /// finite): taken, one would make every later award "too early".
    #[serde(default)]
    pub refused_progress: u64,
    /// Samples dropped because they carried another run's id as their attachment, or none
    /// (traffic of another run, or of a process started without `--run-id`).
    #[serde(default)]
    pub stray: u64,
}

/// `{p}/tender/award` query payload: robots that track J from `from_s` until `until_s`
/// (default: the horizon) with tender value `b` (default 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AwardRequest {
    /// Robot numbers (1-based).
    pub robots: Vec<usize>,
    /// Start, sim time (s).
    pub from_s: f64,
    /// End, sim time (s); default the horizon.
    #[serde(default)]
    pub until_s: Option<f64>,
    /// Tender value; default 1.
    #[serde(default)]
    pub b: Option<f64>,
}

/// Reply to an award.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AwardReply {
    /// True when the award is now part of the schedule.
    pub accepted: bool,
    /// Why it was refused.
    pub reason: Option<String>,
    /// Schedule version after the request.
    pub version: u64,
    /// The schedule after the request.
    pub tenders: Vec<TenderFile>,
}
