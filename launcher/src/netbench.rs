//! `fleet net-bench`: the networked fleet's figures, each next to the network's own cost.
//!
//! 1. ping-pong: a 64-byte payload (the size of a sensor sample) through our router and back,
//!    between two client sessions whose echo path is the agents' own (Zenoh callback -> channel
//!    -> thread -> blocking put);
//! 2. the lockstep fleet on the scenario: ticks per wall second;
//! 3. the real-time fleet at each `--rates-hz` and `--agents-per-process`: sensor-to-torque
//!    latency p50 / p99 / max and the ticks missing a torque, each run right after the
//!    machine's own floor at that period (`fleet hiccup`: its pauses, the deadline misses of a
//!    paced loop with no network, and of the same tick handed to a second thread and back),
//!    and the ratio of the two.
//!
//! A lockstep tick has two dependent routed messages (sensor: simulator -> router -> agent,
//! torque: agent -> router -> simulator), i.e. one ping-pong round trip; the neighbours' data
//! of tick k-1 travels agent -> router -> relay -> router -> agent in parallel and has a whole
//! tick to arrive. So a tick is reported as a multiple of one round trip.

use crate::children::Supervisor;
use crate::cli::{NetBenchArgs, Security, Topology, UpArgs};
use anyhow::{Context, Result};
use formation_bus::{Bus, BusArgs, SessionMode};
use hdrhistogram::Histogram;
use indicatif::{ProgressBar, ProgressDrawTarget};
use std::time::{Duration, Instant};

/// One fleet run of the bench.
struct Row {
    mode: formation_bus::Mode,
    /// Lab hosts the run crossed (none: loopback).
    lab: Option<u16>,
    rate_hz: f64,
    per_process: u32,
    topology: Topology,
    secure: Security,
    metrics: serde_json::Value,
    floor: Option<crate::hiccup::HiccupReport>,
}

/// The scenario `file` with the control period set to 1/`rate_hz`, its plant step no longer
/// than that (the arm's integration is physics, not the control rate: 1 ms stays 1 ms at
/// 250 Hz) and the recording period rounded up to a whole number of periods.
fn at_rate(mut file: formation_core::scenario::ScenarioFile, rate_hz: f64) -> formation_core::scenario::ScenarioFile {
    let period = 1.0 / rate_hz;
    // The largest step of at most the scenario's that divides the period into whole steps.
    let steps = (period / file.simulation.dt_s - 1e-9).ceil().max(1.0);
    file.simulation.dt_s = period / steps;
    file.simulation.control_period_s = period;
    file.simulation.record_every_s = period * (file.simulation.record_every_s / period - 1e-9).ceil().max(1.0);
    file
}

/// `fleet net-bench`.
pub async fn run(a: NetBenchArgs) -> Result<()> {
    if cfg!(debug_assertions) {
        tracing::warn!("debug build: use `cargo run --release -p launcher -- net-bench`");
    }
    let base = crate::load_scenario(&a.scenario)?;
    let native_hz = 1.0 / base.file.simulation.control_period_s;
    let rtt = ping_pong(&a).await?;
    println!(
        "ping-pong through the router, 64 B, {} round trips: p50 {} µs, p99 {} µs, max {} µs",
        rtt.len(),
        rtt.value_at_quantile(0.5),
        rtt.value_at_quantile(0.99),
        rtt.max()
    );
    let first_k = a.agents_per_process.first().copied().unwrap_or(1);
    // With --lab-hosts every run is made twice, on loopback then over the lab, one right
    // after the other: the lab's cost is a ratio to a baseline measured beside it.
    let nets: Vec<Option<u16>> = match a.lab_hosts {
        Some(n) => vec![None, Some(n)],
        None => vec![None],
    };
    let topologies = match (a.topologies.is_empty(), a.sim_hosts_router, a.proxy_hosts_router) {
        (false, _, _) => a.topologies.clone(),
        (true, true, _) => vec![Topology::SimRouter],
        (true, _, true) => vec![Topology::ProxyRouter],
        (true, false, false) => vec![Topology::Router],
    };
    let mut plan = Vec::new();
    for &net in &nets {
        plan.push((formation_bus::Mode::Lockstep, native_hz, first_k, net, topologies[0], Security::Plain, 1));
    }
    for pass in 1..=a.passes {
        for &hz in &a.rates_hz {
            for &k in &a.agents_per_process {
                for &t in &topologies {
                    for &sec in &a.security {
                        for &net in &nets {
                            plan.push((formation_bus::Mode::Realtime, hz, k, net, t, sec, pass));
                        }
                    }
                }
            }
        }
    }
    let mut rows = Vec::new();
    for (mode, hz, k, lab, topology, secure, pass) in plan {
        let mut name = format!("{mode}-{hz}hz-k{k}-{}", topology.as_str());
        match secure {
            Security::Plain => {}
            Security::Quic => name.push_str("-quic"),
            Security::Tls => name.push_str("-tls"),
            Security::Secure => name.push_str("-secure"),
        }
        if let Some(n) = lab {
            name.push_str(&format!("-lab{n}"));
        }
        if a.passes > 1 {
            name.push_str(&format!("-p{pass}"));
        }
        let out = a.out.join(&name);
        std::fs::create_dir_all(&out)?;
        let scenario = out.join("bench-scenario.toml");
        std::fs::write(&scenario, toml::to_string(&at_rate(base.file.clone(), hz))?)?;
        let floor = match (mode, a.hiccup_s > 0.0) {
            (formation_bus::Mode::Realtime, true) => {
                let h = crate::cli::HiccupArgs {
                    seconds: a.hiccup_s,
                    threads: None,
                    gap_us: 50,
                    period_us: (1e6 / hz).round() as u64,
                    work_us: 100,
                    chain_threads: 2,
                    json: false,
                };
                let r = tokio::task::spawn_blocking(move || crate::hiccup::measure(&h)).await??;
                Some(r)
            }
            _ => None,
        };
        let horizon = match mode {
            formation_bus::Mode::Realtime => a.realtime_horizon.unwrap_or(a.horizon),
            formation_bus::Mode::Lockstep => a.horizon,
        };
        let up = UpArgs {
            scenario: Some(scenario),
            mode,
            rate: 1.0,
            out: out.clone(),
            // QUIC without TLS is Zenoh's reliable UDP link (`?rel=1`).
            listen: match (secure, lab) {
                (Security::Quic, None) => Some(format!("udp/127.0.0.1:{}?rel=1", crate::net::free_udp_port()?)),
                _ => None,
            },
            connect: None,
            routers: 1,
            prefix: format!("bench{}", name.replace(['-', '.'], "")),
            run_id: None,
            overrides: crate::cli::RunOverrides { horizon: Some(horizon), ..Default::default() },
            proxy_hosts_router: topology == Topology::ProxyRouter,
            sim_hosts_router: topology == Topology::SimRouter,
            zenoh_runtime: a.zenoh_runtime.clone(),
            no_figures: true,
            record: None,
            view: None,
            startup_timeout_s: 60.0,
            grace_s: 3.0,
            lockstep_deadline_ms: simulator::LOCKSTEP_DEADLINE_MS,
            settle_s: simulator::SETTLE_S,
            restart: crate::restart::RestartPolicy::Never,
            restart_role: Vec::new(),
            restart_limit: 5,
            recover: formation_core::faults::Recovery::Checkpoint,
            restart_window_s: 60.0,
            agents_per_process: Some(k),
            per_robot_wire: a.per_robot_wire,
            bin_dir: None,
            quiet: true,
            json: false,
            secure: matches!(secure, Security::Tls | Security::Secure),
            certs: None,
            insecure: false,
            without_access_control: secure == Security::Tls,
            lab_hosts: lab,
            lab_mtu: 1500,
            lab: None,
            lab_routers: a.lab_routers,
            lab_transport: crate::cli::LabTransport::Tcp,
            agents: None,
            join: None,
        };
        // A run that fails (a diverged law at a rate it was not tuned for) is a row too.
        if let Err(e) = crate::up::run(up).await {
            tracing::warn!(run = %name, "{e:#}");
        }
        let metrics = crate::outputs::read_metrics(&out).unwrap_or_default();
        rows.push(Row { mode, lab, rate_hz: hz, per_process: k, topology, secure, metrics, floor });
    }
    let rtt50 = rtt.value_at_quantile(0.5) as f64;
    println!(
        "\n| run | network | router | TLS | rate (Hz) | K | ticks | ticks/s | µs per tick | × ping-pong p50 | sensor→torque p50 / p99 / max (µs) | ticks missing a torque | floor: paced-loop misses, wake-up p99 (µs) | misses ÷ floor | chain floor (2 threads): misses, back p99 (µs) | misses ÷ chain floor | CPU per tick (µs): all, simulator, agents | outcome | formation error at T |"
    );
    println!("|---|---|---|---|---:|---:|---:|---:|---:|---:|---|---:|---|---:|---|---:|---|---|---:|");
    for r in &rows {
        let m = &r.metrics;
        // A run that diverged or stopped early ran the ticks up to its end.
        let planned = m["ticks"].as_f64().unwrap_or(f64::NAN);
        let ran =
            (m["ended_at_s"].as_f64().unwrap_or(f64::NAN) / m["control_period_s"].as_f64().unwrap_or(f64::NAN)).round();
        let ticks = if ran.is_finite() { ran.min(planned) } else { planned };
        let wall = m["wall_time_s"].as_f64().unwrap_or(f64::NAN);
        let f = &m["fleet"];
        let lat = &f["sensor_to_torque_latency_us"];
        let us_tick = wall * 1e6 / ticks;
        let misses = f["deadline_misses"].as_f64().unwrap_or(f64::NAN);
        let share = misses / ticks;
        // At least one miss counted, so that a clean floor gives a bound.
        let over = |miss_share: f64, ticks: u64| format!("{:.1}", share / miss_share.max(1.0 / ticks.max(1) as f64));
        let (floor, ratio) = match &r.floor {
            Some(h) => (
                format!("{:.3} %, {}", h.paced.miss_share * 100.0, h.paced.wake_late_us[1]),
                over(h.paced.miss_share, h.paced.ticks),
            ),
            None => ("-".into(), "-".into()),
        };
        let (chain, chain_ratio) = match r.floor.as_ref().and_then(|h| h.chain.as_ref()) {
            Some(c) => (format!("{:.3} %, {}", c.miss_share * 100.0, c.round_trip_us[1]), over(c.miss_share, c.ticks)),
            None => ("-".into(), "-".into()),
        };
        let (misses, lat_s) = match r.mode {
            formation_bus::Mode::Realtime => (
                format!("{misses} ({:.2} %)", share * 100.0),
                format!("{} / {} / {}", lat["p50"], lat["p99"], lat["max"]),
            ),
            formation_bus::Mode::Lockstep => ("-".into(), "-".into()),
        };
        // fleet.cpu: each process's user + system time while the fleet ran.
        let cpu = &f["cpu"];
        let part = |pick: &dyn Fn(&str) -> bool| -> f64 {
            cpu["per_process_s"]
                .as_object()
                .map_or(f64::NAN, |o| o.iter().filter(|(n, _)| pick(n)).filter_map(|(_, v)| v.as_f64()).sum::<f64>())
        };
        let cpu_s = format!(
            "{:.0}, {:.0}, {:.0}",
            cpu["total_s"].as_f64().unwrap_or(f64::NAN) * 1e6 / ticks,
            part(&|n| n == "simulator") * 1e6 / ticks,
            part(&|n| n.starts_with("agent")) * 1e6 / ticks
        );
        println!(
            "| {} | {} | {} | {} | {} | {} | {ticks} | {:.0} | {us_tick:.0} | {:.1} | {lat_s} | {misses} | {floor} | {ratio} | {chain} | {chain_ratio} | {cpu_s} | {} | {:.3e} |",
            r.mode,
            r.lab.map_or_else(|| "loopback".to_string(), |n| format!("{} lab hosts", n + 1)),
            r.topology.as_str(),
            r.secure.as_str(),
            r.rate_hz,
            r.per_process,
            ticks / wall,
            us_tick / rtt50,
            match m["outcome"].as_str() {
                Some("ok") => "ok".to_string(),
                Some(o) => format!("{o} at {:.2} s", m["ended_at_s"].as_f64().unwrap_or(f64::NAN)),
                None => "no metrics".to_string(),
            },
            m["formation_error_final"].as_f64().unwrap_or(f64::NAN)
        );
    }
    // Each lab run against the loopback run made just before it, at the same rate and K.
    for pair in rows.windows(2) {
        let (l, n) = (&pair[0], &pair[1]);
        if l.lab.is_some() || n.lab.is_none() {
            continue;
        }
        let per_tick = |r: &Row| {
            r.metrics["wall_time_s"].as_f64().unwrap_or(f64::NAN) / r.metrics["ticks"].as_f64().unwrap_or(f64::NAN)
        };
        match n.mode {
            formation_bus::Mode::Lockstep => println!(
                "lockstep over {} lab hosts: {:.2} × the loopback cost per tick (measured one after the other)",
                n.lab.unwrap_or(0) + 1,
                per_tick(n) / per_tick(l)
            ),
            formation_bus::Mode::Realtime => {
                let miss = |r: &Row| r.metrics["fleet"]["deadline_misses"].as_f64().unwrap_or(f64::NAN);
                let p99 =
                    |r: &Row| r.metrics["fleet"]["sensor_to_torque_latency_us"]["p99"].as_f64().unwrap_or(f64::NAN);
                println!(
                    "real time at {} Hz, K = {}, over {} lab hosts: {} ticks missing a torque against {} on loopback, \
                     sensor-to-torque p99 {:.0} µs against {:.0} µs",
                    n.rate_hz,
                    n.per_process,
                    n.lab.unwrap_or(0) + 1,
                    miss(n),
                    miss(l),
                    p99(n),
                    p99(l)
                );
            }
        }
    }
    println!(
        "\nmisses ÷ floor: the share of the fleet's ticks missing a torque over the share of deadlines the paced loop \
         missed at the same period just before (at least one miss counted, so a clean floor gives a bound); \
         ÷ chain floor: the same over the loop whose tick a second thread must also run in time (simulator -> \
         controller -> simulator without the network)"
    );
    Ok(())
}

async fn ping_pong(a: &NetBenchArgs) -> Result<Histogram<u64>> {
    let port = crate::net::free_port()?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scenario_at_another_rate_keeps_its_law_and_validates() {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/paper/h4-g2-b2.toml")).unwrap();
        let s = formation_core::scenario::Scenario::from_toml(&text).unwrap();
        for hz in [1000.0, 250.0, 100.0] {
            let f = at_rate(s.file.clone(), hz);
            // The plant keeps its 1 ms step; the period is a whole number of them.
            assert!((f.simulation.dt_s - 1e-3).abs() < 1e-15, "{hz} Hz: dt {}", f.simulation.dt_s);
            assert_eq!(f.simulation.control_period_s, 1.0 / hz);
            let steps = f.simulation.control_period_s / f.simulation.dt_s;
            assert!((steps - steps.round()).abs() < 1e-9, "{hz} Hz: {steps} steps a period");
            let k = f.simulation.record_every_s * hz;
            assert!(
                (k - k.round()).abs() < 1e-9 && f.simulation.record_every_s >= s.file.simulation.record_every_s - 1e-12
            );
            assert_eq!(f.gains, s.file.gains, "the gains stay");
            let v = formation_core::scenario::validate(f).unwrap();
            assert_eq!(v.sim.ticks, (s.file.simulation.horizon_s * hz).round() as usize);
        }
    }
}
