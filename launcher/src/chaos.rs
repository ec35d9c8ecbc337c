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
use indicatif::ProgressBar;
use std::path::Path;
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
    let chaos_bin = crate::net::sibling_binary(&bin_dir, "chaos")?;
    let endpoint = format!("tcp/127.0.0.1:{}", crate::net::free_port()?);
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
    let wait_router = |sup: &mut Supervisor| match crate::net::tcp_addr(endpoint) {
        Some(addr) => crate::net::wait_port(addr, Duration::from_secs(15), sup),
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

/// `fleet chaos sweep`: a preset of `fleet sweep` (one implementation, the same outputs). The
/// scenario with its `[chaos]` replaced by two faults on every link for the whole run (or
/// until `--until-s`): `chaos.fault.0` a delay d ± `--jitter-fraction` × d uniform, and
/// `chaos.fault.1` an independent loss; neighbour data previous-tick, so every point, the
/// fault-free corner too, runs the relay's rules as the lockstep fleet does. That scenario is
/// written to OUT/base.toml and swept over `chaos.fault.0.fixed_ms` (`--delays-ms`) and
/// `chaos.fault.1.rate` (`--losses`), `chaos.fault.0.jitter_ms` following the delay.
fn sweep(a: ChaosSweepArgs) -> Result<()> {
    if let Some(u) = a.until_s
        && !(u > 0.0 && u < a.horizon)
    {
        bail!("--until-s {u} must be in (0, --horizon {}) so the fleet has time to recover", a.horizon);
    }
    if a.delays_ms.is_empty() || a.losses.is_empty() {
        bail!("--delays-ms and --losses: at least one value each");
    }
    let (base, shown) = crate::paper::file_or(a.scenario.as_deref(), "h4-g1-ft")?;
    let mut base = base.with_horizon(a.horizon);
    if let Some(t) = a.neighbour_timeout_s {
        base.simulation.neighbour_timeout_s = t;
    }
    base.simulation.neighbour_data = "previous-tick".into();
    let delay = FaultFile {
        kind: "delay".into(),
        until_s: a.until_s,
        fixed_ms: Some(0.0),
        jitter_ms: Some(0.0),
        ..Default::default()
    };
    let loss = FaultFile { kind: "loss".into(), until_s: a.until_s, rate: Some(0.0), ..Default::default() };
    base.chaos = Some(ChaosFile { seed: a.seed, fault: vec![delay, loss], switch: Vec::new(), process: Vec::new() });
    let timeout = validate(base.clone()).with_context(|| format!("invalid scenario {shown}"))?.sim.neighbour_timeout;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let base_path = a.out.join("base.toml");
    let text = format!(
        "# `fleet chaos sweep` of {shown}: [chaos] replaced by the sweep's two faults, previous-tick neighbour \
         data.\n{}",
        toml::to_string(&base)?
    );
    std::fs::write(&base_path, text).with_context(|| format!("writing {}", base_path.display()))?;
    let list = |v: &[f64]| v.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(",");
    let (delay_path, loss_path) = ("chaos.fault.0.fixed_ms", "chaos.fault.1.rate");
    let args = crate::cli::SweepArgs {
        scenario: base_path,
        params: vec![format!("{delay_path}={}", list(&a.delays_ms)), format!("{loss_path}={}", list(&a.losses))],
        tolerance: a.tolerance,
        horizon: None,
        axes: vec![loss_path.into(), delay_path.into()],
        out: a.out.clone(),
        jobs: a.jobs,
        no_figures: false,
        derived: vec![crate::sweep::Derived {
            path: "chaos.fault.0.jitter_ms".into(),
            factor: a.jitter_fraction,
            of: delay_path.into(),
        }],
    };
    let points = crate::sweep::run(&args)?;
    let value = |p: &crate::sweep::Point, i: usize| p.values[i].parse::<f64>().unwrap_or(f64::NAN);
    let ok = |p: &crate::sweep::Point| p.status == crate::sweep::Status::Ok;
    let largest = |i: usize, other: usize| {
        points.iter().filter(|p| ok(p) && value(p, other) == 0.0).map(|p| value(p, i)).fold(f64::NAN, f64::max)
    };
    let shown_or = |x: f64, unit: &str| if x.is_nan() { "none of the grid".to_string() } else { format!("{x}{unit}") };
    let margins = format!(
        "Margins of {shown} (silence timeout {timeout} s, faults on every link {}, delay d ± {:.0} % d uniform, \
         seed {}, tolerance {:e} rad): largest delay that converges without loss: {}; largest loss that converges \
         without delay: {}; {} of {} grid points converge.",
        a.until_s.map_or_else(|| "for the whole run".into(), |u| format!("from 0 to {u} s")),
        a.jitter_fraction * 100.0,
        a.seed,
        a.tolerance,
        shown_or(largest(0, 1), " ms"),
        shown_or(largest(1, 0), ""),
        points.iter().filter(|p| ok(p)).count(),
        points.len()
    );
    let report = a.out.join("report.md");
    let mut md = std::fs::read_to_string(&report).unwrap_or_default();
    md.push_str(&format!("\n{margins}\n"));
    std::fs::write(&report, md)?;
    println!("{margins}");
    Ok(())
}
