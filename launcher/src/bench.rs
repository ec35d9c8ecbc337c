//! `fleet bench`: wall time of one paper scenario and simulated seconds per wall second for
//! generated fleets, on each thread count asked for (`--threads`, the sampled loop's robots
//! spread over them: [`formation_sim::parallel`]), run in the release profile.

use crate::cli::BenchArgs;
use anyhow::{Context, Result, bail};
use formation_core::scenario::{generate, validate};
use formation_sim::RunOptions;

/// Whether two runs of one scenario recorded the same states, torques and errors, bit for bit.
fn identical(a: &formation_sim::Recording, b: &formation_sim::Recording) -> bool {
    let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let rows = |r: &formation_sim::Recording| {
        r.rows
            .iter()
            .flat_map(|s| [s.q[0], s.q[1], s.dq[0], s.dq[1], s.tau[0], s.tau[1], s.theta_hat_norm])
            .collect::<Vec<_>>()
    };
    bits(&a.formation_error) == bits(&b.formation_error) && bits(&rows(a)) == bits(&rows(b)) && a.steps == b.steps
}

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
    if a.threads.is_empty() || a.threads.contains(&0) {
        bail!("--threads: list thread counts of at least 1, e.g. 1,2");
    }
    println!(
        "\n| robots | threads | simulated s | wall s | sim-s per wall-s | ns per robot-tick | speed-up | identical to {} thread(s) |\n|---:|---:|---:|---:|---:|---:|---:|---|",
        a.threads[0]
    );
    for &n in &a.robots {
        let file = generate(n, a.sim_seconds);
        let s = validate(file).context("generated scenario")?;
        let mut first: Option<formation_sim::Recording> = None;
        for &threads in &a.threads {
            let opts = RunOptions { settling_history: false, threads, ..Default::default() };
            let rec = formation_sim::run(&s, &opts);
            let ratio = s.sim.horizon / rec.wall_time_s;
            let (speedup, same) = match &first {
                None => ("1.00".to_string(), "—".to_string()),
                Some(f) => (format!("{:.2}", f.wall_time_s / rec.wall_time_s), identical(f, &rec).to_string()),
            };
            println!(
                "| {n} | {} | {} | {:.3} | {ratio:.2} | {:.0} | {speedup} | {same} |",
                rec.threads,
                s.sim.horizon,
                rec.wall_time_s,
                rec.wall_time_s * 1e9 / (s.sim.ticks * n) as f64
            );
            if first.is_none() {
                first = Some(rec);
            }
        }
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
