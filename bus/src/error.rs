//! Why a bus operation failed (a leaf: every other module of the bus may use it).

use std::time::Duration;

/// Why a bus operation failed.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The Zenoh configuration was refused.
    #[error("Zenoh configuration: {0}")]
    Config(String),
    /// Opening the session failed (e.g. nothing listens on the endpoint).
    #[error("opening a Zenoh session ({mode}, connect {connect:?}, listen {listen:?}): {reason}")]
    Open {
        /// Session mode.
        mode: &'static str,
        /// Endpoints to connect to.
        connect: Vec<String>,
        /// Endpoints to listen on.
        listen: Vec<String>,
        /// Zenoh's error.
        reason: String,
    },
    /// A declaration, put or query failed.
    #[error("{op} on {key}: {reason}")]
    Op {
        /// Operation.
        op: &'static str,
        /// Key expression.
        key: String,
        /// Zenoh's error.
        reason: String,
    },
    /// A wait ran out of time.
    #[error("timed out after {0:?} waiting for {1}")]
    Timeout(Duration, String),
    /// The wait was cancelled.
    #[error("cancelled while waiting for {0}")]
    Cancelled(String),
}

pub(crate) fn op(op: &'static str, key: &str, e: impl std::fmt::Display) -> BusError {
    BusError::Op { op, key: key.into(), reason: e.to_string() }
}
