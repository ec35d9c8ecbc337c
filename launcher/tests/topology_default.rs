//! Which command lines get the real-time default topology (docs/timing.md "Real time by default"):
//! only `fleet up --mode realtime` with no flag that chooses where the router lives or how the
//! agents are grouped; any such flag is taken as given.

use clap::Parser;
use launcher::{Cli, Command, UpArgs};

fn up(args: &[&str]) -> UpArgs {
    let argv = ["fleet", "up"].into_iter().chain(args.iter().copied());
    match Cli::try_parse_from(argv).expect("a valid command line").command {
        Command::Up(a) => *a,
        _ => unreachable!("fleet up"),
    }
}

#[test]
fn only_a_command_line_without_topology_flags_gets_the_default() {
    assert!(!up(&["--mode", "realtime"]).topology_given());
    assert!(!up(&["--mode", "realtime", "--rate", "0.5", "--secure", "--record", "r.mcap"]).topology_given());
    for flags in [
        &["--agents-per-process", "1"][..],
        &["--sim-hosts-router"],
        &["--proxy-hosts-router"],
        &["--routers", "2"],
        &["--connect", "tcp/127.0.0.1:7447"],
        &["--agents", "1-4"],
        &["--lab-hosts", "2"],
        &["--lab", "x"],
        &["--agents-per-process", "4", "--per-robot-wire"],
    ] {
        assert!(up(flags).topology_given(), "{flags:?}");
    }
    // Unresolved, a command line without the flag means a process per robot.
    assert_eq!(up(&[]).per(), 1);
    assert_eq!(up(&["--agents-per-process", "4"]).per(), 4);
}
