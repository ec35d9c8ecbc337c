//! `fleet net-bench`: the networked fleet's figures, each next to the network's own cost.
//!
//! 0. the machine's own floor (`fleet hiccup`): its pauses, and the deadline misses of a paced
//!    1 kHz loop with no network;
//! 1. ping-pong: a 64-byte payload (the size of a sensor sample) through our router and back,
//!    between two client sessions whose echo path is the agents' own (Zenoh callback -> channel
//!    -> thread -> blocking put);
//! 2. the lockstep fleet on the scenario: ticks per wall second;
//! 3. the real-time fleet at rate 1 (1 kHz for the paper's period): sensor-to-torque latency
//!    p50 / p99 / max and deadline misses.
//!
//! A lockstep tick has two dependent routed messages (sensor: simulator -> router -> agent,
//! torque: agent -> router -> simulator), i.e. one ping-pong round trip; the neighbours' data
//! of tick k-1 travels agent -> router -> relay -> router -> agent in parallel and has a whole
//! tick to arrive. So a tick is reported as a multiple of one round trip.

use crate::children::Supervisor;
use crate::cli::{NetBenchArgs, UpArgs};
use anyhow::{Context, Result};
use formation_bus::{Bus, BusArgs, SessionMode};
use hdrhistogram::Histogram;
use indicatif::{ProgressBar, ProgressDrawTarget};
use std::time::{Duration, Instant};

/// `fleet net-bench`.
pub async fn run(a: NetBenchArgs) -> Result<()> {
    if cfg!(debug_assertions) {
        tracing::warn!("debug build: use `cargo run --release -p launcher -- net-bench`");
    }
    if a.hiccup_s > 0.0 {
        let h = crate::cli::HiccupArgs {
            seconds: a.hiccup_s,
            threads: None,
            gap_us: 50,
            period_us: 1000,
            work_us: 100,
            json: false,
        };
        let r = tokio::task::spawn_blocking(move || crate::hiccup::measure(&h)).await??;
        print!("the machine alone (fleet hiccup):\n{}", crate::hiccup::render(&r));
    }
    let rtt = ping_pong(&a).await?;
    println!(
        "ping-pong through the router, 64 B, {} round trips: p50 {} µs, p99 {} µs, max {} µs",
        rtt.len(),
        rtt.value_at_quantile(0.5),
        rtt.value_at_quantile(0.99),
        rtt.max()
    );
    let mut results = Vec::new();
    for (mode, name) in [(formation_bus::Mode::Lockstep, "lockstep"), (formation_bus::Mode::Realtime, "realtime")] {
        let out = a.out.join(name);
        let up = UpArgs {
            scenario: Some(a.scenario.clone()),
            mode,
            rate: 1.0,
            out: out.clone(),
            listen: None,
            connect: None,
            prefix: format!("bench{name}"),
            run_id: None,
            overrides: crate::cli::RunOverrides { horizon: Some(a.horizon), ..Default::default() },
            proxy_hosts_router: false,
            zenoh_runtime: a.zenoh_runtime.clone(),
            no_figures: true,
            record: None,
            view: None,
            startup_timeout_s: 60.0,
            grace_s: 3.0,
            lockstep_deadline_ms: simulator::LOCKSTEP_DEADLINE_MS,
            restart: crate::restart::RestartPolicy::Never,
            restart_role: Vec::new(),
            restart_limit: 5,
            recover: agent::node::Recover::Checkpoint,
            checkpoint_every: agent::node::CHECKPOINT_EVERY,
            restart_window_s: 60.0,
            agents_per_process: 1,
            bin_dir: None,
            quiet: true,
            json: false,
            secure: false,
            certs: None,
            insecure: false,
        };
        crate::up::run(up).await.with_context(|| format!("{mode} fleet run"))?;
        let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json"))?)?;
        results.push((mode, m));
    }
    let rtt50 = rtt.value_at_quantile(0.5) as f64;
    println!(
        "\n| run | ticks | wall (s) | ticks/s | µs per tick | × ping-pong p50 | latency p50 / p99 / max (µs) | deadline misses | formation error at T |"
    );
    println!("|---|---:|---:|---:|---:|---:|---|---:|---:|");
    for (mode, m) in &results {
        let ticks = m["ticks"].as_f64().unwrap_or(f64::NAN);
        let wall = m["wall_time_s"].as_f64().unwrap_or(f64::NAN);
        let f = &m["fleet"];
        let lat = &f["sensor_to_torque_latency_us"];
        let us_tick = wall * 1e6 / ticks;
        println!(
            "| {mode} | {ticks} | {wall:.2} | {:.0} | {us_tick:.0} | {:.1} | {} / {} / {} | {} | {:.3e} |",
            ticks / wall,
            us_tick / rtt50,
            lat["p50"],
            lat["p99"],
            lat["max"],
            f["deadline_misses"],
            m["formation_error_final"].as_f64().unwrap_or(f64::NAN)
        );
    }
    Ok(())
}

async fn ping_pong(a: &NetBenchArgs) -> Result<Histogram<u64>> {
    let port = crate::up::free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::hidden());
    let mut sup = Supervisor::new(&a.out.join("logs"), bar, true)?;
    sup.spawn("router", &std::env::current_exe()?, &["router".into(), "--listen".into(), endpoint.clone()])?;
    let addr = format!("127.0.0.1:{port}").parse()?;
    let deadline = Instant::now() + Duration::from_secs(10);
    while std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_err() {
        anyhow::ensure!(Instant::now() < deadline, "router did not start");
        std::thread::sleep(Duration::from_millis(50));
    }
    let args = BusArgs::client(&endpoint, "bench");
    let pinger = Bus::open(&args, SessionMode::Client).await?;
    let ponger = Bus::open(&args, SessionMode::Client).await?;
    let pong_pub = ponger.publisher("bench/pong", Some("bench/v1")).await?;
    let (etx, erx) = std::sync::mpsc::channel::<Vec<u8>>();
    let etx = std::sync::Mutex::new(etx);
    let _echo = ponger
        .subscribe("bench/ping", move |s| {
            if let Ok(t) = etx.lock() {
                let _ = t.send(s.payload);
            }
        })
        .await?;
    let echo_thread = std::thread::spawn(move || {
        while let Ok(p) = erx.recv_timeout(Duration::from_secs(5)) {
            if pong_pub.put_blocking(p).is_err() {
                break;
            }
        }
    });
    let ping_pub = pinger.publisher("bench/ping", Some("bench/v1")).await?;
    let (rtx, rrx) = std::sync::mpsc::channel::<()>();
    let rtx = std::sync::Mutex::new(rtx);
    let _back = pinger
        .subscribe("bench/pong", move |_| {
            if let Ok(t) = rtx.lock() {
                let _ = t.send(());
            }
        })
        .await?;
    // Let the declarations propagate: wait for the first echo.
    let warm = Instant::now() + Duration::from_secs(10);
    loop {
        ping_pub.put(vec![0u8; 64]).await?;
        if rrx.recv_timeout(Duration::from_millis(100)).is_ok() {
            break;
        }
        anyhow::ensure!(Instant::now() < warm, "no echo through the router");
    }
    let pings = a.pings;
    let h = tokio::task::spawn_blocking(move || -> Result<Histogram<u64>> {
        let mut h = Histogram::<u64>::new_with_bounds(1, 10_000_000, 3)?;
        while rrx.try_recv().is_ok() {}
        for _ in 0..pings {
            let t0 = Instant::now();
            ping_pub.put_blocking(vec![7u8; 64])?;
            rrx.recv_timeout(Duration::from_secs(2)).context("lost echo")?;
            h.saturating_record(t0.elapsed().as_micros().max(1) as u64);
        }
        Ok(h)
    })
    .await??;
    pinger.close().await;
    ponger.close().await;
    let _ = echo_thread.join();
    Ok(h)
}
