//! `fleet bench`: wall time of one paper scenario and simulated seconds per wall second for
//! generated fleets. Single-threaded by construction (one core), run in the release profile.

use crate::cli::BenchArgs;
use anyhow::{Context, Result, bail};
use formation_core::scenario::{generate, validate};
use formation_sim::RunOptions;

/// `fleet bench`.
pub fn run(a: BenchArgs) -> Result<()> {
    if cfg!(debug_assertions) {
        tracing::warn!(
            "this is a debug build: figures are not representative; use `cargo run --release -p launcher -- bench`"
        );
    }
    if a.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let s = crate::load_scenario(&a.scenario)?;
    let mut walls = Vec::with_capacity(a.repeat);
    for _ in 0..a.repeat {
        let rec = formation_sim::run(&s, &RunOptions::default());
        walls.push(rec.wall_time_s);
    }
    walls.sort_by(f64::total_cmp);
    let median = walls[walls.len() / 2];
    println!(
        "paper scenario {} ({} robots, {} s at control period {} s, {} ticks): median wall {:.1} ms, min {:.1} ms over {} runs ({:.0} ns per robot-tick)",
        s.name,
        s.len(),
        s.sim.horizon,
        s.sim.control_period,
        s.sim.ticks,
        median * 1e3,
        walls[0] * 1e3,
        a.repeat,
        median * 1e9 / (s.sim.ticks * s.len()) as f64
    );
    println!("\n| robots | simulated s | wall s | sim-s per wall-s | ns per robot-tick |\n|---:|---:|---:|---:|---:|");
    for &n in &a.robots {
        let file = generate(n, a.sim_seconds);
        let s = validate(file).context("generated scenario")?;
        let opts = RunOptions { settling_history: false, ..Default::default() };
        let rec = formation_sim::run(&s, &opts);
        let ratio = s.sim.horizon / rec.wall_time_s;
        println!(
            "| {n} | {} | {:.3} | {ratio:.2} | {:.0} |",
            s.sim.horizon,
            rec.wall_time_s,
            rec.wall_time_s * 1e9 / (s.sim.ticks * n) as f64
        );
    }
    if a.recorder_messages > 0 {
        recorder(a.recorder_messages)?;
    }
    Ok(())
}

/// The flight recorder's writer alone: a lockstep tick's mix (sensor, torque, shared, bundle
/// per robot of 8) pushed through one sink as fast as it takes it, into a temporary file.
fn recorder(messages: u64) -> Result<()> {
    use crate::recording::{Entry, Header, Recorder, now_ns};
    use formation_core::RobotId;
    use formation_core::control::NeighbourData;
    use formation_core::messages::WireMessage;
    use formation_core::messages::agent_to_agent::{Bundle, InEdge, Item, SharedData};
    use formation_core::messages::agent_to_sim::TorqueCommand;
    use formation_core::messages::sim_to_agent::SensorSample;
    use nalgebra::Vector2;
    let dir = std::env::temp_dir().join(format!("fleet-bench-recorder-{}", std::process::id()));
    let path = dir.join("bench.mcap");
    let rec = Recorder::create(&path, Header::default())?;
    let sink = rec.sink();
    let start = std::time::Instant::now();
    let (mut sent, mut k) = (0u64, 0u64);
    let v = |x: f64| Vector2::new(x.sin(), x.cos());
    while sent < messages {
        let t = k as f64 * 2e-3;
        for i in 1..=8usize {
            let r = RobotId::of(i);
            let d = NeighbourData { r_bar: v(t + i as f64), dr_bar: v(t * 2.0), s_bar: v(t * 3.0) };
            let from = RobotId::of(i % 8 + 1);
            let msgs = [
                ("sensor", SensorSample { robot: r, tick: k, seq: k, t, q: v(t), dq: v(-t) }.encode()),
                ("torque", TorqueCommand { robot: r, tick: k, seq: k, tau: v(t), theta_hat_norm: t, b: 0.0 }.encode()),
                ("shared", SharedData { robot: r, tick: k, seq: k, data: d }.encode()),
                (
                    "inbox",
                    Bundle {
                        to: r,
                        tick: k,
                        seq: k,
                        topology_version: 1,
                        edges: vec![InEdge { from, weight: 1.0 }],
                        items: vec![Item { from, tick: k, seq: k, data: d }],
                    }
                    .encode(),
                ),
            ];
            for (what, payload) in msgs {
                sink.send(Entry {
                    key: format!("bench/agent/{i}/{what}"),
                    payload,
                    put: true,
                    log_ns: now_ns(),
                    publish_ns: None,
                    liveliness: false,
                });
                sent += 1;
            }
        }
        k += 1;
    }
    drop(sink);
    let s = rec.finish()?;
    let wall = start.elapsed().as_secs_f64();
    println!(
        "\nflight recorder: {} messages ({k} ticks of 8 robots) in {wall:.2} s = {:.0} messages/s, {:.0} lockstep ticks/s \
         of 8 robots (32 messages a tick); {:.2} MB on disk ({:.1} bytes a message, {:.2} MB of payload); {} queue-full waits",
        s.messages,
        s.messages as f64 / wall,
        k as f64 / wall,
        s.file_bytes as f64 / 1e6,
        s.file_bytes as f64 / s.messages as f64,
        s.payload_bytes as f64 / 1e6,
        s.queue_full_waits
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
