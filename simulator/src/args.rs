//! The `simulator` process's flags.

use formation_bus::{BusArgs, ModeArgs};
use formation_core::Ids;
use formation_core::messages::state::Mode;
use std::path::PathBuf;

/// Default of `--lockstep-deadline-ms`: a minute (a hang guard, not a timing parameter).
pub const LOCKSTEP_DEADLINE_MS: f64 = 60_000.0;
/// Default of `--resend-ms`.
pub const RESEND_MS: f64 = 500.0;
/// Default of `--settle-s`.
pub const SETTLE_S: f64 = 0.5;

/// Flags of the `simulator` process.
#[derive(Debug, Clone, PartialEq, clap::Parser)]
#[command(
    name = "simulator",
    version,
    about = "The plant of the formation fleet: integrates every arm with its true parameters, \
             publishes each robot's measured state and applies the torques the agents send."
)]
pub struct Args {
    /// Zenoh connection.
    #[command(flatten)]
    pub bus: BusArgs,
    /// Scenario file (the plant uses the robots' true parameters, initial state and timing).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Timing mode.
    #[command(flatten)]
    pub timing: ModeArgs,
    /// Real-time rate: 1.0 is wall-clock speed, 5.0 five times faster (realtime mode).
    #[arg(long, default_value_t = 1.0, value_parser = formation_bus::positive)]
    pub rate: f64,
    /// Lockstep: how long to wait for the torque of a live agent (ms) before holding its
    /// previous one and counting a miss. A guard against an agent that is alive but stuck: a
    /// paused one (SIGSTOP) shorter than this only slows the run; a dead one (no liveliness
    /// token) is not waited for at all.
    #[arg(long, default_value_t = LOCKSTEP_DEADLINE_MS, value_parser = formation_bus::positive)]
    pub lockstep_deadline_ms: f64,
    /// Lockstep: send a tick's sensor sample again to an agent whose torque has not come
    /// after this long (ms), and then every as long again.
    #[arg(long, default_value_t = RESEND_MS, value_parser = formation_bus::positive)]
    pub resend_ms: f64,
    /// Realtime: a sensor sample published later than this fraction of its period counts as
    /// an overrun (the plant loop fell behind the wall clock).
    #[arg(long, default_value_t = 0.5, value_parser = formation_bus::positive)]
    pub deadline_fraction: f64,
    /// Real time: for this long at the start (plant s; 0: not at all) the plant, still paced
    /// by the wall clock, also waits for every live agent's torque before the next tick, as in
    /// lockstep (at most 1 s a tick). The start-up transient has the largest torques of a run,
    /// and the first ticks of freshly started processes are their slowest; a high-gain law
    /// fed late torques then can diverge in its first half second. Counted apart in
    /// metrics.json (`fleet.settle`); the real-time clock starts anew after it.
    #[arg(long, default_value_t = SETTLE_S, value_parser = formation_bus::non_negative)]
    pub settle_s: f64,
    /// How long to wait for every agent, the relay and the tender-service to be alive (s).
    #[arg(long, default_value_t = 60.0, value_parser = formation_bus::positive)]
    pub wait_fleet_s: f64,
    /// An agent host to batch for (repeat the flag for each: `--host 1-4 --host 5-8`): each
    /// tick's sensor samples of its robots go out in one message on `{p}/host/{LIST}/sensor`
    /// (`formation/sensor-batch/v1`), and their own sensor keys carry only re-sends. Every
    /// host's torque batches (`{p}/host/*/torque`) are taken whatever this says.
    #[arg(long = "host", value_name = "LIST", value_parser = formation_core::ids::parse_ids)]
    pub hosts: Vec<Ids>,
    /// Output directory for trajectory.csv, metrics.json, figures and report.md.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Skip the figures.
    #[arg(long)]
    pub no_figures: bool,
}

impl Args {
    /// The plant of `scenario` on `bus` in `mode`, every other flag at its default.
    pub fn new(bus: BusArgs, scenario: PathBuf, mode: Mode) -> Self {
        Self {
            bus,
            scenario,
            timing: ModeArgs { mode },
            rate: 1.0,
            lockstep_deadline_ms: LOCKSTEP_DEADLINE_MS,
            resend_ms: RESEND_MS,
            deadline_fraction: 0.5,
            settle_s: SETTLE_S,
            wait_fleet_s: 60.0,
            hosts: Vec::new(),
            out: None,
            no_figures: false,
        }
    }
}

impl formation_bus::ToArgs for Args {
    fn to_args(&self) -> Vec<String> {
        use formation_bus::{push_flag, push_opt, push_switch};
        let mut a = self.bus.to_args();
        push_flag(&mut a, "scenario", self.scenario.display());
        a.extend(self.timing.to_args());
        push_flag(&mut a, "rate", self.rate);
        push_flag(&mut a, "lockstep-deadline-ms", self.lockstep_deadline_ms);
        push_flag(&mut a, "resend-ms", self.resend_ms);
        push_flag(&mut a, "deadline-fraction", self.deadline_fraction);
        push_flag(&mut a, "settle-s", self.settle_s);
        push_flag(&mut a, "wait-fleet-s", self.wait_fleet_s);
        for h in &self.hosts {
            push_flag(&mut a, "host", h);
        }
        push_opt(&mut a, "out", self.out.as_ref().map(|o| o.display()));
        push_switch(&mut a, "no-figures", self.no_figures);
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use formation_bus::ToArgs;

    #[test]
    fn flags_round_trip_through_to_args() {
        let mut a = Args::new(BusArgs::client("tcp/127.0.0.1:7447", "p1"), "s.toml".into(), Mode::Realtime);
        (a.rate, a.out, a.no_figures, a.settle_s) = (2.5, Some("out/x".into()), true, 0.25);
        a.hosts = vec![Ids(vec![1, 2, 3]), Ids(vec![5, 4])];
        let argv = std::iter::once("simulator".to_string()).chain(a.to_args());
        assert_eq!(Args::try_parse_from(argv).unwrap(), a);
        let d = Args::try_parse_from(["simulator", "--scenario", "s.toml"]).unwrap();
        assert_eq!(Args::new(BusArgs::default(), "s.toml".into(), Mode::Lockstep), d, "defaults agree");
    }
}
