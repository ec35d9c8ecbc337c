//! Flags of `fleet view` (the live view in a browser).

use super::ToolBus;
use clap::Args;
use std::net::SocketAddr;
use std::path::PathBuf;

/// The address the live view listens on unless told.
pub const DEFAULT_VIEW_LISTEN: &str = "127.0.0.1:8080";

/// `fleet view`.
#[derive(Debug, Args)]
pub struct ViewArgs {
    /// Address to serve the page on (loopback unless you mean to show the fleet's state to
    /// the network; port 0 picks a free one, printed at the start).
    #[arg(long, value_name = "ADDR:PORT", default_value = DEFAULT_VIEW_LISTEN)]
    pub listen: SocketAddr,
    /// Play this recording (`fleet record`, `fleet up --record`) instead of watching a fleet on
    /// Zenoh; the page keeps the last frame when it ends.
    #[arg(long, value_name = "FILE.mcap")]
    pub play: Option<PathBuf>,
    /// With --play: speed (1 = as recorded, 10 = ten times faster, 0 = at once).
    #[arg(long, default_value_t = 1.0, value_parser = formation_bus::non_negative, requires = "play")]
    pub rate: f64,
    /// Connection (ignored with --play).
    #[command(flatten)]
    pub bus: ToolBus,
}
