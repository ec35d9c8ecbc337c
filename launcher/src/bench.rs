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
    Ok(())
}
