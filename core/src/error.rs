//! The error of every configuration the fleet reads (scenario files, fault plans, tender
//! awards): it names the field and the reason. Its own module so that `scenario` and `faults`,
//! which both validate, depend on it and not on each other.

use crate::graph::GraphError;

/// Why a scenario was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The TOML did not parse or had an unknown field or a wrong type (toml's message).
    #[error("scenario file: {0}")]
    Parse(String),
    /// A field has a bad value (numbers in the reason printed compactly: 1e-300, not 300
    /// digits; [`crate::num::compact_numbers`]).
    #[error("{field}: {}", crate::num::compact_numbers(.reason))]
    Invalid {
        /// Dotted path of the field, e.g. `gains.robot[2].k1`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The topology breaks an assumption of the paper.
    #[error("topology.edges: {0}")]
    Graph(#[from] GraphError),
}

impl ConfigError {
    /// The field named by this error, if any.
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::Invalid { field, .. } => Some(field),
            Self::Graph(_) => Some("topology.edges"),
            Self::Parse(_) => None,
        }
    }
}
