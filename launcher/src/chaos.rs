//! `fleet chaos apply | clear | state | probe | sweep | kill | pause | resume | crash | start`.

use crate::children::Supervisor;
use crate::cli::{ChaosAction, ChaosApplyArgs, ChaosArgs, ChaosProbeArgs, ChaosSweepArgs, ToolBus};
use crate::nemesis::{Action, Request};
use anyhow::{Context, Result, bail};
use formation_bus::{Bus, BusArgs, SessionMode};
use formation_core::faults::{ChaosFile, ChaosPlan, FaultFile};
use formation_core::messages::agent_to_agent::{Bundle, SharedData};
use formation_core::messages::{WireMessage, keys};
use formation_core::network::Timeline;
use formation_core::scenario::{ScenarioFile, generate, validate};
use formation_sim::RunOptions;
use indicatif::ProgressBar;
use plotters::prelude::*;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Runs one `fleet chaos` command.
pub async fn run(a: ChaosArgs) -> Result<()> {
    match a.action {
        ChaosAction::Apply(a) => apply(a).await,
        ChaosAction::Clear(b) => query_print(&b, keys::chaos_clear, None, "clear", false).await,
        ChaosAction::State(st) => query_print(&st.bus, keys::chaos_state, None, "state", st.json).await,
        ChaosAction::Probe(a) => probe(a).await,
        ChaosAction::Sweep(a) => sweep(a),
        ChaosAction::Kill(n) => nemesis(&n.bus, Request::new(Action::Kill, n.process)).await,
        ChaosAction::Pause(n) => {
            let past_lease = n.for_s.is_none_or(|w| w > formation_core::faults::MAX_PAUSE_S);
            if past_lease {
                let how_long = n.for_s.map_or_else(|| "until `fleet chaos resume`".into(), |w| format!("for {w} s"));
                eprintln!(
                    "note: {} is paused {how_long}; past Zenoh's 10 s lease the router drops its session and the \
                     fleet goes on without it (a planned pause takes at most {} s so that it replays in process); \
                     an agent rejoins the run when it wakes",
                    n.process,
                    formation_core::faults::MAX_PAUSE_S
                );
            }
            nemesis(&n.bus, Request { for_s: n.for_s, ..Request::new(Action::Pause, n.process) }).await
        }
        ChaosAction::Resume(n) => nemesis(&n.bus, Request::new(Action::Resume, n.process)).await,
        ChaosAction::Crash(n) => nemesis(&n.bus, Request::new(Action::Crash, n.process)).await,
        ChaosAction::Start(n) => {
            nemesis(&n.bus, Request { recover: n.recover, ..Request::new(Action::Start, n.process) }).await
        }
    }
}

/// `fleet chaos kill|pause|resume`: a query to the launcher's nemesis.
async fn nemesis(b: &ToolBus, req: Request) -> Result<()> {
    query_print(b, keys::nemesis, Some(serde_json::to_vec(&req)?), "nemesis", false).await
}

async fn query_print(
    b: &ToolBus,
    key: fn(&str) -> String,
    payload: Option<Vec<u8>>,
    what: &str,
    json: bool,
) -> Result<()> {
    let bus = Bus::open(&b.bus_args(), SessionMode::Client).await?;
    let key = key(bus.prefix());
    let replies = bus.get(&key, payload, Duration::from_secs(5)).await?;
    let Some(r) = replies.into_iter().next() else {
        // The nemesis is the launcher's (its claim token exists only on a shared router), the
        // rest the proxy's.
        let (token, server) = match what {
            "nemesis" => (keys::all_alive(bus.prefix()), "a fleet"),
            _ => (keys::alive(bus.prefix(), keys::role::CHAOS, 0), "the chaos proxy"),
        };
        let why = crate::tools::silence(&bus, b, &key, &token, server).await;
        bus.close().await;
        return Err(why);
    };
    bus.close().await;
    let body: serde_json::Value = serde_json::from_slice(&r.payload)
        .unwrap_or_else(|_| serde_json::Value::String(String::from_utf8_lossy(&r.payload).into_owned()));
    if !r.ok {
        let reason = body.get("error").and_then(|e| e.as_str()).map(String::from).unwrap_or_else(|| body.to_string());
        bail!("{what} refused: {reason}");
    }
    crate::tools::print_state(&body, json)
}

async fn apply(a: ChaosApplyArgs) -> Result<()> {
    let text = std::fs::read_to_string(&a.plan).with_context(|| format!("reading {}", a.plan.display()))?;
    // Parse here too, so a typo is reported without a fleet; the proxy checks it again
    // against the fleet's size.
    toml::from_str::<ChaosFile>(&text).with_context(|| format!("invalid fault plan {}", a.plan.display()))?;
    query_print(&a.bus, keys::chaos_plan, Some(text.into_bytes()), "plan", false).await
}

/// What `fleet chaos probe` measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ProbeReport {
    /// Messages sent through the proxy.
    pub sent: usize,
    /// Distinct messages received.
    pub received: usize,
    /// Extra copies received.
    pub duplicates: usize,
    /// Received after a later-sent one.
    pub out_of_order: usize,
    /// 1 - received / sent.
    pub loss_rate: f64,
    /// 99 % Wilson interval of the loss rate.
    pub loss_ci99: [f64; 2],
    /// Proxy path one-way latency (ms): mean, p50, p99, min, max.
    pub proxy_ms: LatencyStats,
    /// Direct path (same router, no proxy) one-way latency (ms).
    pub direct_ms: LatencyStats,
    /// Proxy's own processing time per message (µs), from `chaos/state`.
    pub processing_us: serde_json::Value,
    /// How late the proxy's delay line handed delayed messages on after their due instant
    /// (µs), from `chaos/state`: the machine's wake-up latency during the probe.
    pub delay_line_late_us: serde_json::Value,
    /// The plan the proxy ran.
    pub plan: serde_json::Value,
}

/// Latency summary.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct LatencyStats {
    /// Mean.
    pub mean: f64,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// Samples.
    pub n: usize,
}

fn stats(mut v: Vec<f64>) -> LatencyStats {
    if v.is_empty() {
        return LatencyStats::default();
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    LatencyStats {
        mean: v.iter().sum::<f64>() / v.len() as f64,
        p50: q(0.5),
        p99: q(0.99),
        min: v[0],
        max: v[v.len() - 1],
        n: v.len(),
    }
}

/// Wilson score interval for k successes out of n at z.
pub fn wilson(k: usize, n: usize, z: f64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (nf, p) = (n as f64, k as f64 / n as f64);
    let d = 1.0 + z * z / nf;
    let c = (p + z * z / (2.0 * nf)) / d;
    let h = z * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt() / d;
    [(c - h).max(0.0), (c + h).min(1.0)]
}

async fn probe(a: ChaosProbeArgs) -> Result<()> {
    if !(a.rate_hz.is_finite() && a.rate_hz > 0.0) || a.samples == 0 {
        bail!("--rate-hz must be positive and --samples at least 1");
    }
    let period = 1e-3;
    let horizon = ((a.samples as f64 + 1000.0) * period).ceil();
    let mut file: ScenarioFile = generate(3, horizon);
    file.name = "chaos-probe".into();
    if let Some(p) = &a.plan {
        file.chaos = Some(crate::sim::read_plan(p)?);
    }
    let s = validate(file.clone()).context("probe scenario with this plan")?;
    let tl = Timeline::new(&s);
    let (from, to) = (
        formation_core::RobotId::from_index(0),
        tl.phases[0].out[0].first().map(|&(i, _)| i).context("robot 1 has no listener")?,
    );
    let dir = std::env::temp_dir().join(format!("fleet-probe-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let scenario_path = dir.join("scenario.toml");
    std::fs::write(&scenario_path, toml::to_string(&file)?)?;
    let bin_dir = match &a.bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()?.parent().map(Path::to_path_buf).context("locating the fleet binary")?,
    };
    let chaos_bin = crate::up::sibling_binary(&bin_dir, "chaos")?;
    let endpoint = format!("tcp/127.0.0.1:{}", crate::up::free_port()?);
    let mut sup = Supervisor::new(&dir.join("logs"), ProgressBar::hidden(), true)?;
    let result = probe_with(&a, &mut sup, &chaos_bin, &endpoint, &scenario_path, (from, to), &s.chaos).await;
    sup.stop_all(Duration::from_secs(2));
    drop(sup);
    let report = result?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_probe(&report);
    }
    Ok(())
}

fn print_probe(r: &ProbeReport) {
    println!("chaos probe: {} messages sent 1 -> receiver through the proxy", r.sent);
    println!(
        "  received {} ({} duplicates, {} out of order); loss {:.4} (99 % CI {:.4}..{:.4})",
        r.received, r.duplicates, r.out_of_order, r.loss_rate, r.loss_ci99[0], r.loss_ci99[1]
    );
    let l = |name: &str, s: &LatencyStats| {
        println!(
            "  {name:<7} one-way ms: mean {:.3} p50 {:.3} p99 {:.3} min {:.3} max {:.3} (n = {})",
            s.mean, s.p50, s.p99, s.min, s.max, s.n
        )
    };
    l("proxy", &r.proxy_ms);
    l("direct", &r.direct_ms);
    println!(
        "  proxy path - direct path: p50 {:.1} µs (one extra router hop + the proxy)",
        (r.proxy_ms.p50 - r.direct_ms.p50) * 1e3
    );
    println!("  proxy processing per message (µs): {}", r.processing_us);
    println!("  delay line, late after the due instant (µs): {}", r.delay_line_late_us);
}

async fn probe_with(
    a: &ChaosProbeArgs,
    sup: &mut Supervisor,
    chaos_bin: &Path,
    endpoint: &str,
    scenario: &Path,
    (from, to): (formation_core::RobotId, formation_core::RobotId),
    plan: &ChaosPlan,
) -> Result<ProbeReport> {
    let fleet = std::env::current_exe()?;
    let prefix = format!("probe{}", std::process::id());
    // The probe's traffic carries a run id like a fleet's, so it measures the same path.
    let run_id = Some(formation_bus::new_run_id());
    let wait_router = |sup: &mut Supervisor| match crate::up::tcp_addr(endpoint) {
        Some(addr) => crate::up::wait_port(addr, Duration::from_secs(15), sup),
        None => Ok(()),
    };
    let bus = if a.proxy_hosts_router {
        BusArgs {
            listen: vec![endpoint.into()],
            session_mode: Some(SessionMode::Router),
            prefix: prefix.clone(),
            run_id: run_id.clone(),
            ..Default::default()
        }
    } else {
        // The proxy is a client: the router must accept connections before it starts (a
        // client session fails when nothing listens).
        sup.spawn("router", &fleet, &crate::cli::RouterArgs::on(endpoint).to_args())?;
        wait_router(sup)?;
        BusArgs { run_id: run_id.clone(), ..BusArgs::client(endpoint, &prefix) }
    };
    let proxy = chaos::relay::Args::new(bus, scenario.to_path_buf(), formation_bus::Mode::Realtime);
    sup.spawn("chaos", chaos_bin, &formation_bus::ToArgs::to_args(&proxy))?;
    wait_router(sup)?;
    let bus_args = BusArgs { run_id, ..BusArgs::client(endpoint, &prefix) };
    let tx = Bus::open(&bus_args, SessionMode::Client).await?;
    let rx = Bus::open(&bus_args, SessionMode::Client).await?;
    let shutdown = formation_bus::CancellationToken::new();
    tx.wait_alive(&[keys::alive(&prefix, keys::role::CHAOS, 0)], Duration::from_secs(30), &shutdown)
        .await
        .context("waiting for the chaos proxy")?;
    let n = a.samples;
    let sent_at: Arc<Mutex<Vec<Option<Instant>>>> = Arc::new(Mutex::new(vec![None; 2 * n]));
    let arrivals: Arc<Mutex<Vec<(u64, Instant)>>> = Arc::new(Mutex::new(Vec::with_capacity(2 * n)));
    let arr = arrivals.clone();
    let _sub = rx
        .subscribe(&keys::inbox(&prefix, to.get()), move |sample| {
            let now = Instant::now();
            if let Ok(b) = Bundle::decode(&sample.payload, 3)
                && let Ok(mut g) = arr.lock()
            {
                g.extend(b.items.iter().filter(|it| it.from == from).map(|it| (it.tick, now)));
            }
        })
        .await?;
    let direct_key = format!("{prefix}/probe/direct");
    let darr: Arc<Mutex<Vec<(u64, Instant)>>> = Arc::new(Mutex::new(Vec::with_capacity(n)));
    let d2 = darr.clone();
    let _dsub = rx
        .subscribe(&direct_key, move |sample| {
            let now = Instant::now();
            if let Ok(m) = SharedData::decode(&sample.payload)
                && let Ok(mut g) = d2.lock()
            {
                g.push((m.tick, now));
            }
        })
        .await?;
    let shared = tx.publisher(&keys::shared(&prefix, from.get()), Some(SharedData::SCHEMA)).await?;
    let direct = tx.publisher(&direct_key, Some(SharedData::SCHEMA)).await?;
    tokio::time::sleep(Duration::from_millis(300)).await; // let both subscriptions propagate
    let gap = Duration::from_secs_f64(1.0 / a.rate_hz);
    let start = Instant::now();
    // Proxy path ticks 0..n, direct path ticks n..2n, interleaved in time.
    for k in 0..n {
        let due = start + gap * k as u32;
        tokio::time::sleep_until(due.into()).await;
        let m = SharedData { robot: from, tick: k as u64, seq: k as u64, data: Default::default() };
        if let Ok(mut g) = sent_at.lock() {
            g[k] = Some(Instant::now());
        }
        shared.put(m.encode()).await?;
        let d = SharedData { robot: from, tick: (n + k) as u64, seq: (n + k) as u64, data: Default::default() };
        if let Ok(mut g) = sent_at.lock() {
            g[n + k] = Some(Instant::now());
        }
        direct.put(d.encode()).await?;
    }
    // Wait for stragglers: the longest configured delay plus a margin.
    let longest = plan
        .faults
        .iter()
        .map(|f| match f.effect {
            formation_core::faults::Effect::Delay { fixed_s, jitter_s, .. } => fixed_s + 4.0 * jitter_s,
            formation_core::faults::Effect::Reorder { gap_s, .. } => gap_s,
            _ => 0.0,
        })
        .sum::<f64>();
    tokio::time::sleep(Duration::from_secs_f64(0.5 + longest)).await;
    let st = tx.get(&keys::chaos_state(&prefix), None, Duration::from_secs(5)).await?;
    let state: serde_json::Value =
        st.into_iter().find(|r| r.ok).map(|r| serde_json::from_slice(&r.payload)).transpose()?.unwrap_or_default();
    tx.close().await;
    rx.close().await;
    let sent_at = sent_at.lock().map(|g| g.clone()).unwrap_or_default();
    let arrivals = arrivals.lock().map(|g| g.clone()).unwrap_or_default();
    let darr = darr.lock().map(|g| g.clone()).unwrap_or_default();
    let mut seen = vec![false; n];
    let (mut dup, mut ooo, mut newest) = (0, 0, None::<u64>);
    let mut proxy = Vec::with_capacity(n);
    for &(tick, at) in &arrivals {
        let k = tick as usize;
        if k >= n {
            continue;
        }
        if seen[k] {
            dup += 1;
            continue;
        }
        seen[k] = true;
        if newest.is_some_and(|m| tick < m) {
            ooo += 1;
        }
        newest = Some(newest.map_or(tick, |m| m.max(tick)));
        if let Some(s) = sent_at[k] {
            proxy.push((at - s).as_secs_f64() * 1e3);
        }
    }
    let direct_ms: Vec<f64> = darr
        .iter()
        .filter_map(|&(tick, at)| sent_at.get(tick as usize).copied().flatten().map(|s| (at - s).as_secs_f64() * 1e3))
        .collect();
    let received = seen.iter().filter(|&&x| x).count();
    Ok(ProbeReport {
        sent: n,
        received,
        duplicates: dup,
        out_of_order: ooo,
        loss_rate: 1.0 - received as f64 / n as f64,
        loss_ci99: wilson(n - received, n, 2.576),
        proxy_ms: stats(proxy),
        direct_ms: stats(direct_ms),
        processing_us: state.get("processing_us").cloned().unwrap_or_default(),
        delay_line_late_us: state.get("delay_line_late_us").cloned().unwrap_or_default(),
        plan: serde_json::to_value(plan)?,
    })
}

/// One grid point of the sweep.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SweepPoint {
    /// Fixed delay (ms).
    pub delay_ms: f64,
    /// Loss rate.
    pub loss: f64,
    /// Formation error at T (rad).
    pub final_error: f64,
    /// Largest formation error after the faults cleared (the whole run without --until-s).
    pub peak_error_after_clear: f64,
    /// final_error < tolerance.
    pub converged: bool,
}

fn sweep(a: ChaosSweepArgs) -> Result<()> {
    if let Some(u) = a.until_s
        && !(u > 0.0 && u < a.horizon)
    {
        bail!("--until-s {u} must be in (0, --horizon {}) so the fleet has time to recover", a.horizon);
    }
    let (base, shown) = crate::paper::file_or(a.scenario.as_deref(), "h4-g1-ft")?;
    let mut base = base.with_horizon(a.horizon);
    if let Some(t) = a.neighbour_timeout_s {
        base.simulation.neighbour_timeout_s = t;
    }
    let timeout = validate(base.clone()).with_context(|| format!("invalid scenario {shown}"))?.sim.neighbour_timeout;
    let mut grid = Vec::new();
    for &d in &a.delays_ms {
        for &l in &a.losses {
            grid.push((d, l));
        }
    }
    let jobs = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let bar = ProgressBar::new(grid.len() as u64);
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<SweepPoint>>>> = Mutex::new((0..grid.len()).map(|_| None).collect());
    std::thread::scope(|sc| {
        for _ in 0..jobs.min(grid.len()) {
            sc.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(d, l)) = grid.get(k) else { break };
                    let r = sweep_point(&base, &a, d, l);
                    if let Ok(mut g) = results.lock() {
                        g[k] = Some(r);
                    }
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish_and_clear();
    let points: Vec<SweepPoint> =
        results.into_inner().unwrap_or_default().into_iter().flatten().collect::<Result<Vec<_>>>()?;
    std::fs::create_dir_all(&a.out)?;
    let mut csv = String::from("delay_ms,loss,final_error,peak_error_after_clear,converged\n");
    for p in &points {
        csv.push_str(&format!(
            "{},{},{:e},{:e},{}\n",
            p.delay_ms, p.loss, p.final_error, p.peak_error_after_clear, p.converged
        ));
    }
    std::fs::write(a.out.join("sweep.csv"), csv)?;
    let md = sweep_markdown(&a, &points, timeout);
    std::fs::write(a.out.join("sweep.md"), &md)?;
    let drew = formation_sim::output::plots::font_ready() && draw_heatmap(&a, &points, &a.out).is_ok();
    println!("{md}");
    println!(
        "-> {}/sweep.csv, sweep.md{}",
        a.out.display(),
        if drew { ", heatmap.png, heatmap.svg" } else { " (no font: heat-map skipped)" }
    );
    Ok(())
}

fn sweep_point(base: &ScenarioFile, a: &ChaosSweepArgs, delay_ms: f64, loss: f64) -> Result<SweepPoint> {
    let mut f = base.clone();
    let mut faults = Vec::new();
    if delay_ms > 0.0 {
        faults.push(FaultFile {
            kind: "delay".into(),
            until_s: a.until_s,
            fixed_ms: Some(delay_ms),
            jitter_ms: Some(delay_ms * a.jitter_fraction),
            ..Default::default()
        });
    }
    if loss > 0.0 {
        faults.push(FaultFile { kind: "loss".into(), until_s: a.until_s, rate: Some(loss), ..Default::default() });
    }
    f.chaos = Some(ChaosFile { seed: a.seed, fault: faults, switch: Vec::new(), process: Vec::new() });
    // Keep the relay path even for the fault-free corner, so every point runs the same code.
    f.simulation.neighbour_data = "previous-tick".into();
    let s = validate(f).with_context(|| format!("grid point delay {delay_ms} ms, loss {loss}"))?;
    let rec = if s.chaos.is_transparent() {
        formation_sim::inprocess::run_relayed(&s, &RunOptions { settling_history: false, ..Default::default() })
    } else {
        formation_sim::run(&s, &RunOptions { settling_history: false, ..Default::default() })
    };
    let peak = rec
        .times
        .iter()
        .zip(&rec.formation_error)
        .filter(|(t, _)| **t >= a.until_s.unwrap_or(0.0))
        .map(|(_, e)| *e)
        .fold(0.0, |m: f64, e| if e.is_nan() || m.is_nan() { f64::NAN } else { m.max(e) });
    let fe = rec.formation_error_final;
    Ok(SweepPoint { delay_ms, loss, final_error: fe, peak_error_after_clear: peak, converged: fe < a.tolerance })
}

fn sweep_markdown(a: &ChaosSweepArgs, points: &[SweepPoint], timeout_s: f64) -> String {
    let mut md = format!(
        "Final formation error (rad) at T = {} s of `{}` (silence timeout {} s), faults on every link {} \
         (delay d ± {:.0} % d uniform, independent loss), seed {}; **bold** = above the tolerance {:.0e}.\n\n",
        a.horizon,
        a.scenario
            .as_ref()
            .map_or_else(|| "scenarios/paper/h4-g1-ft.toml (built in)".into(), |p| p.display().to_string()),
        timeout_s,
        match a.until_s {
            Some(u) => format!("from 0 to {u} s"),
            None => "for the whole run".into(),
        },
        a.jitter_fraction * 100.0,
        a.seed,
        a.tolerance
    );
    md.push_str("| delay \\ loss |");
    for l in &a.losses {
        md.push_str(&format!(" {l} |"));
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(a.losses.len()));
    md.push('\n');
    for &d in &a.delays_ms {
        md.push_str(&format!("| {d} ms |"));
        for &l in &a.losses {
            match points.iter().find(|p| p.delay_ms == d && p.loss == l) {
                Some(p) if p.converged => md.push_str(&format!(" {:.1e} |", p.final_error)),
                Some(p) => md.push_str(&format!(" **{:.1e}** |", p.final_error)),
                None => md.push_str(" - |"),
            }
        }
        md.push('\n');
    }
    let max_delay = a
        .delays_ms
        .iter()
        .copied()
        .filter(|&d| points.iter().any(|p| p.delay_ms == d && p.loss == 0.0 && p.converged))
        .fold(f64::NAN, f64::max);
    let max_loss = a
        .losses
        .iter()
        .copied()
        .filter(|&l| points.iter().any(|p| p.loss == l && p.delay_ms == 0.0 && p.converged))
        .fold(f64::NAN, f64::max);
    md.push_str(&format!(
        "\nMargins: largest delay that converges without loss: {max_delay} ms; largest loss that converges \
         without delay: {max_loss}; {} of {} grid points converge.\n",
        points.iter().filter(|p| p.converged).count(),
        points.len()
    ));
    md
}

fn draw_heatmap(a: &ChaosSweepArgs, points: &[SweepPoint], dir: &Path) -> Result<()> {
    struct Heat<'a>(&'a ChaosSweepArgs, &'a [SweepPoint]);
    impl formation_sim::output::plots::Figure for Heat<'_> {
        fn draw<DB: DrawingBackend>(
            &self,
            root: &DrawingArea<DB, plotters::coord::Shift>,
        ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
            let (a, points) = (self.0, self.1);
            root.fill(&WHITE)?;
            let (nx, ny) = (a.losses.len(), a.delays_ms.len());
            let mut chart = ChartBuilder::on(root)
                .caption(
                    format!("log10 final formation error (rad), framed: above {:.0e} rad", a.tolerance),
                    ("sans-serif", 22),
                )
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..nx as f64, 0.0..ny as f64)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .disable_x_axis()
                .disable_y_axis()
                .x_desc("independent loss rate")
                .y_desc("delay (ms, ±25 % uniform jitter)")
                .draw()?;
            // Row and column headers at the cell centres (the mesh labels would sit on edges).
            let font = ("sans-serif", 15).into_font();
            for (ix, l) in a.losses.iter().enumerate() {
                let (px, py) = chart.backend_coord(&(ix as f64 + 0.4, 0.0));
                root.draw(&Text::new(format!("{l}"), (px, py + 8), font.clone()))?;
            }
            for (iy, d) in a.delays_ms.iter().enumerate() {
                let (px, py) = chart.backend_coord(&(0.0, iy as f64 + 0.5));
                root.draw(&Text::new(format!("{d}"), (px - 45, py - 7), font.clone()))?;
            }
            for (iy, &d) in a.delays_ms.iter().enumerate() {
                for (ix, &l) in a.losses.iter().enumerate() {
                    let Some(p) = points.iter().find(|p| p.delay_ms == d && p.loss == l) else { continue };
                    let lg = if p.final_error.is_finite() { p.final_error.max(1e-12).log10() } else { 3.0 };
                    // 1e-6 rad (green) .. 1 rad (red); NaN/inf drawn as black.
                    let color = if p.final_error.is_finite() {
                        crate::sweep::plot::colour(lg)
                    } else {
                        HSLColor(0.0, 0.0, 0.0)
                    };
                    let (x0, y0) = (ix as f64, iy as f64);
                    chart.draw_series(std::iter::once(Rectangle::new(
                        [(x0, y0), (x0 + 1.0, y0 + 1.0)],
                        color.filled(),
                    )))?;
                    let label = if p.final_error.is_finite() { format!("{lg:.1}") } else { "div".into() };
                    chart.draw_series(std::iter::once(Text::new(
                        label,
                        (x0 + 0.3, y0 + 0.6),
                        ("sans-serif", 14).into_font().color(&WHITE),
                    )))?;
                    if !p.converged {
                        chart.draw_series(std::iter::once(Rectangle::new(
                            [(x0 + 0.02, y0 + 0.02), (x0 + 0.98, y0 + 0.98)],
                            BLACK.stroke_width(2),
                        )))?;
                    }
                }
            }
            Ok(())
        }
    }
    formation_sim::output::plots::save(&Heat(a, points), dir, "heatmap", (900, 650))
}
