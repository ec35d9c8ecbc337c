//! Flags of `fleet lab` (lab hosts: network namespaces on this machine).

use clap::{Args, Subcommand};

/// `fleet lab`.
#[derive(Debug, Args)]
pub struct LabArgs {
    /// What to do.
    #[command(subcommand)]
    pub action: LabAction,
}

/// `fleet lab ...`.
#[derive(Debug, Subcommand)]
pub enum LabAction {
    /// Make a lab: hosts h0..hN, each a network namespace `fleet-<name>-hK` with its own
    /// address in 198.18.0.0/15, joined by veth links to one bridge, plus a port to this
    /// machine's own namespace (`fl-<name>`, address .254) so its shell reaches the lab.
    /// Needs root and iproute2. Prints the hosts and how to run a command on one.
    Up(LabUpArgs),
    /// Remove a lab (its namespaces, links, addresses, firewall rules and queues): idempotent,
    /// also after a crash (leftovers are found by name).
    Down(LabDownArgs),
    /// List the labs on this machine (recorded, and leftovers without a record).
    List(LabListArgs),
}

/// `fleet lab up`.
#[derive(Debug, Args)]
pub struct LabUpArgs {
    /// N: the lab has hosts h0..hN (N+1 namespaces). `fleet up --lab NAME` runs the router and
    /// the services on h0 and spreads the agents over h1..hN.
    #[arg(long, default_value_t = 3)]
    pub hosts: usize,
    /// The lab's name (1 to 10 lower-case letters and digits; default: a fresh one).
    #[arg(long)]
    pub name: Option<String>,
    /// MTU of every link (bytes).
    #[arg(long, default_value_t = 1500)]
    pub mtu: u32,
    /// Print the lab as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// `fleet lab down`.
#[derive(Debug, Args)]
pub struct LabDownArgs {
    /// The labs to remove.
    #[arg(required_unless_present_any = ["all", "stale"])]
    pub names: Vec<String>,
    /// Remove every lab on this machine.
    #[arg(long, conflicts_with_all = ["names", "stale"])]
    pub all: bool,
    /// Remove the labs whose `fleet up` is no longer running (killed before it could), and
    /// leftovers without a record.
    #[arg(long, conflicts_with = "names")]
    pub stale: bool,
}

/// `fleet lab list`.
#[derive(Debug, Args)]
pub struct LabListArgs {
    /// One JSON object per lab, a line each.
    #[arg(long)]
    pub json: bool,
}
