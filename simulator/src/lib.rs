//! The plant as a fleet process: publishes each robot's measured state, takes each robot's
//! torque, owns simulation time, and writes the run's outputs when the horizon is reached.
//!
//! Timing (docs/timing.md):
//! - **lockstep**: tick k is published, then the simulator waits until it holds the torque for
//!   tick k of every agent that is alive (its liveliness token is there): a paused agent only
//!   slows the run. A robot whose agent is gone gets `faults.on_controller_loss` (its torque
//!   held, or zero) and is not waited for; an agent that comes back is sent the tick's sample
//!   and rejoins. A sample whose torque has not come after `--resend-ms` is sent again (the
//!   agent answers with the same messages: a sample, torque or bundle lost on the way is
//!   recovered without changing the run). `--lockstep-deadline-ms` bounds the wait for a live
//!   agent that answers nothing (then its previous torque is held and a miss is counted).
//! - **realtime**: tick k is published at wall time k·T_c / rate; the simulator integrates at
//!   `deadline_fraction` of the period with the newest torque it holds for each robot (a torque
//!   for tick k that is not there yet counts as a miss and the previous one is held).
//!
//! The plant's tick itself is [`formation_core::protocol::PlantTick`] (the same code as the
//! in-process runs); this process only publishes its sensor samples, hands it the torques that
//! arrive, and keeps time. The hot loop runs on its own OS thread with blocking channel waits,
//! which have microsecond resolution (Tokio timers have a millisecond granularity, too coarse
//! for a 1 kHz plant).

use anyhow::{Context, Result, bail};
use formation_bus::{Bus, CancellationToken, Publisher, SessionMode, Tasks, Throttle};
use formation_core::ids::{RobotId, SimClock};
use formation_core::messages::agent_to_agent::SharedData;
use formation_core::messages::agent_to_sim::{BrakeCommand, Command, TorqueCommand};
use formation_core::messages::batch;
use formation_core::messages::checkpoint::Checkpoint;
use formation_core::messages::state::{Mode, SimProgress, SimState};
use formation_core::messages::{DecodeError, WireMessage, keys};
use formation_core::protocol::PlantTick;
use formation_core::scenario::Scenario;
use formation_sim::output;
use formation_sim::record::{End, Recorder};
use hdrhistogram::Histogram;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

mod args;
mod controllers;
mod latency;
mod planned;
mod wire;
pub use args::{Args, LOCKSTEP_DEADLINE_MS, RESEND_MS, SETTLE_S};
use controllers::{Controllers, watch_brakes};
use latency::{LatencyBook, RING};
pub use wire::{decode_command, decode_command_batch};

/// What reaches the plant thread.
enum Inbound {
    /// A torque and when it arrived.
    Torque(TorqueCommand, Instant),
    /// An agent's brake command (its measurement is stale) and when it arrived.
    Brake(BrakeCommand, Instant),
    /// Robot i's (0-based) agent appeared (true) or went away (false).
    Alive(usize, bool),
    /// Robot i's (0-based) shared data of a tick was seen (robots with a planned crash).
    Shared(usize, u64),
}

/// Hands a checked command to the plant loop, stamped with its arrival.
fn inbound(tx: &std::sync::mpsc::Sender<Inbound>, cmd: Command, at: Instant) {
    let _ = tx.send(match cmd {
        Command::Torque(c) => Inbound::Torque(c, at),
        Command::Brake(c) => Inbound::Brake(c, at),
    });
}

/// Runs the plant process until the horizon (then writes the outputs) or a shutdown.
pub async fn run(args: Args, shutdown: CancellationToken) -> Result<RunEnd> {
    let s = formation_bus::load_scenario(&args.scenario)?;
    if !(args.rate.is_finite() && args.rate > 0.0) {
        bail!("--rate {}: must be a positive number", args.rate);
    }
    if !(args.deadline_fraction > 0.0 && args.deadline_fraction <= 1.0) {
        bail!("--deadline-fraction {}: must lie in (0, 1]", args.deadline_fraction);
    }
    if !(args.lockstep_deadline_ms.is_finite() && args.lockstep_deadline_ms > 0.0) {
        bail!("--lockstep-deadline-ms {}: must be positive", args.lockstep_deadline_ms);
    }
    if !(args.resend_ms.is_finite() && args.resend_ms > 0.0) {
        bail!("--resend-ms {}: must be positive", args.resend_ms);
    }
    let mode = args.timing.mode();
    if mode == Mode::Realtime && s.chaos.has_plant_faults() {
        bail!(
            "chaos: sensor and actuator faults (channel = \"sensor\" / \"actuator\") run in lockstep only; \
             in realtime use agent-link faults"
        );
    }
    let n = s.len();
    let mut bus = Bus::open(&args.bus, SessionMode::Client).await?;
    bus.set_express(false);
    bus.set_droppable(mode == formation_bus::Mode::Realtime);
    let p = bus.prefix().to_string();
    formation_core::ids::check_hosts(&args.hosts, n).map_err(|e| anyhow::anyhow!("--host: {e}"))?;
    let mut sensors = wire::SensorOut::declare(&bus, n, &args.hosts).await?;
    let progress = bus.publisher(&keys::sim_progress(&p), None).await?;

    let dropped = Arc::new(Throttle::new());
    let (tx, rx) = std::sync::mpsc::channel::<Inbound>();
    let (pfx, drop_count, tx_alive, tx_shared) = (p.clone(), dropped.clone(), tx.clone(), tx.clone());
    let (pfx_b, drop_b, tx_b, counts) = (p.clone(), dropped.clone(), tx.clone(), sensors.counts.clone());
    let batch_counts = counts.clone();
    let _torques = bus
        .subscribe(&keys::all_torques(&p), move |sample| match decode_command(&pfx, &sample.key, &sample.payload, n) {
            Ok(cmd) => inbound(&tx, cmd, Instant::now()),
            Err(e) => {
                if let Some(c) = drop_count.hit() {
                    tracing::warn!(key = %sample.key, err = %e, dropped = c, "dropped malformed torque");
                }
            }
        })
        .await?;
    // Every agent host's torque batches, whatever `--host` says (the robots of a batch are
    // checked against its key).
    let _host_torques = bus
        .subscribe(&keys::all_host_torques(&p), move |sample| {
            let at = Instant::now();
            match decode_command_batch(&pfx_b, &sample.key, &sample.payload, n, |cmd| inbound(&tx_b, cmd, at)) {
                Ok(m) => {
                    counts.torque_batches.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    counts.batched_commands.fetch_add(m as u64, std::sync::atomic::Ordering::Relaxed);
                }
                Err(e) => {
                    if let Some(c) = drop_b.hit() {
                        tracing::warn!(key = %sample.key, err = %e, dropped = c, "dropped malformed torque batch");
                    }
                }
            }
        })
        .await?;
    // Which controllers are alive: a dead agent is not waited for (lockstep) and its robot
    // gets `faults.on_controller_loss`.
    let pfx = p.clone();
    let _alive = bus
        .watch_alive(&keys::alive_agents(&p), formation_bus::token_loss_grace(mode), move |s| {
            if let Some(r) = keys::agent_of_alive(&pfx, &s.key).filter(|r| r.get() <= n) {
                let _ = tx_alive.send(Inbound::Alive(r.index(), s.put));
            }
        })
        .await?;

    // Planned crashes: the plant sees the crashing agents' shared data, to hold the boundary
    // until their messages of the tick before are out.
    let mut _shared = Vec::new();
    for r in planned::Planned::watched(&s.process_faults) {
        let tx = tx_shared.clone();
        _shared.push(
            bus.subscribe(&keys::shared(&p, r), move |sample| {
                if let Ok(d) = SharedData::decode(&sample.payload)
                    && d.robot.get() == r
                {
                    let _ = tx.send(Inbound::Shared(r - 1, d.tick));
                }
            })
            .await?,
        );
    }
    // ... and in the shared-data batches of agent hosts (entries of watched robots, on a key
    // whose robots include them).
    let watched = planned::Planned::watched(&s.process_faults);
    if !watched.is_empty() {
        let (tx, pfx) = (tx_shared.clone(), p.clone());
        _shared.push(
            bus.subscribe(&keys::all_host_shared(&p), move |sample| {
                let Some(set) = keys::host_of(&pfx, &sample.key) else { return };
                let Ok(entries) = batch::entries(&sample.payload, batch::SHARED_BATCH) else { return };
                for d in entries.filter_map(|e| SharedData::decode(e).ok()) {
                    let r = d.robot.get();
                    if watched.contains(&r) && formation_core::ids::chunk_contains(set, r) {
                        let _ = tx.send(Inbound::Shared(r - 1, d.tick));
                    }
                }
            })
            .await?,
        );
    }
    drop(tx_shared);
    let state = Arc::new(Mutex::new(SimState {
        scenario: s.name.clone(),
        t: 0.0,
        tick: 0,
        ticks: s.sim.ticks as u64,
        mode,
        rate: (mode == Mode::Realtime).then_some(args.rate),
        robots: n,
        deadline_misses: 0,
        missing_torques: 0,
        dropped_torques: 0,
        done: false,
        stray: 0,
        run_id: bus.run_id(),
        braked: Vec::new(),
        stalls: 0,
        lost: Vec::new(),
    }));
    let tasks = Tasks::new(shutdown.child_token());
    let (st, dr, stray) = (state.clone(), dropped.clone(), bus.stray());
    let _state_q = formation_bus::serve_json(&bus, &keys::sim_state(&p), &tasks, move || {
        let mut snapshot = st.lock().map(|g| g.clone()).ok()?;
        snapshot.dropped_torques = dr.count();
        snapshot.stray = stray.total();
        Some(snapshot)
    })
    .await?;
    // The checkpoint store: the newest controller state of each robot, kept here (it outlives
    // any agent's process) and served on the same key, for an agent that restarts.
    let store: Arc<Vec<Mutex<Option<Checkpoint>>>> = Arc::new((0..n).map(|_| Mutex::new(None)).collect());
    let (st_in, pfx, bad, ticks) = (store.clone(), p.clone(), Arc::new(Throttle::new()), s.sim.ticks as u64);
    let _checkpoints = bus
        .subscribe(&keys::all_checkpoints(&p), move |sample| {
            let robot = keys::robot_of(&pfx, &sample.key).filter(|r| r.get() <= n);
            let checked =
                robot.ok_or_else(|| DecodeError::Range { field: "robot", reason: sample.key.clone() }).and_then(|r| {
                    let c: Checkpoint = formation_core::messages::codec::decode_json(&sample.payload)?;
                    c.check(r, ticks).map(|()| c)
                });
            match checked {
                Ok(c) => {
                    if let Ok(mut slot) = st_in[c.robot.index()].lock() {
                        *slot = Some(c);
                    }
                }
                Err(e) => {
                    if let Some(k) = bad.hit() {
                        tracing::warn!(key = %sample.key, err = %e, dropped = k, "dropped an invalid checkpoint");
                    }
                }
            }
        })
        .await?;
    let mut _checkpoint_q = Vec::with_capacity(n);
    for i in 0..n {
        let st = store.clone();
        let key = keys::checkpoint(&p, i + 1);
        _checkpoint_q
            .push(formation_bus::serve_json(&bus, &key, &tasks, move || st[i].lock().ok().and_then(|g| *g)).await?);
    }
    let _token = bus.token(&keys::alive(&p, keys::role::SIMULATOR, 0)).await?;
    let mut need: Vec<String> = (1..=n).map(|i| keys::alive(&p, keys::role::AGENT, i)).collect();
    need.push(keys::alive(&p, keys::role::CHAOS, 0));
    need.push(keys::alive(&p, keys::role::TENDER, 0));
    tracing::info!(robots = n, mode = mode.as_str(), "waiting for the fleet");
    bus.wait_alive(&need, Duration::from_secs_f64(args.wait_fleet_s), &shutdown)
        .await
        .context("waiting for the fleet")?;
    let (calls_tx, mut calls_rx) = tokio::sync::mpsc::unbounded_channel();
    let calls = if s.process_faults.is_empty() {
        None
    } else {
        planned::probe(&bus).await?;
        tracing::info!(faults = s.process_faults.len(), "planned process faults: fleet up's nemesis answers");
        Some(calls_tx)
    };
    tracing::info!(ticks = s.sim.ticks, horizon_s = s.sim.horizon, "fleet alive: running");

    let timing = Timing {
        mode,
        rate: args.rate,
        lockstep_deadline: Duration::from_secs_f64(args.lockstep_deadline_ms * 1e-3),
        resend: Duration::from_secs_f64(args.resend_ms * 1e-3),
        deadline_fraction: args.deadline_fraction,
        // Whole ticks of the settle phase (real time only).
        settle_ticks: if mode == Mode::Realtime {
            ((args.settle_s / s.sim.control_period).round() as u64).min(s.sim.ticks as u64)
        } else {
            0
        },
        planned: planned::Planned::new(&s, mode, calls, store.clone()),
    };
    let (done_tx, done_rx) = tokio::sync::oneshot::channel();
    let (s2, st2, sd) = (s.clone(), state.clone(), shutdown.clone());
    std::thread::Builder::new()
        .name("plant".into())
        .spawn(move || {
            let r = run_loop(&s2, timing, &mut sensors, &progress, &rx, &st2, &sd);
            let _ = done_tx.send(r);
        })
        .context("starting the plant thread")?;
    // The plant thread's requests to the nemesis (planned process faults) are served here.
    let out = planned::serve(&bus, &mut calls_rx, done_rx).await??;

    let mut metrics = serde_json::to_value(out.rec.metrics(&s))?;
    // The information pattern the fleet ran, not the file's `simulation.neighbour_data` (which
    // only an in-process run follows): lockstep agents use their neighbours' data of the tick
    // before (the in-process `previous-tick` run, bit for bit); real-time agents the newest
    // data that has reached them.
    metrics["neighbour_data"] = match mode {
        Mode::Lockstep => "previous-tick".into(),
        Mode::Realtime => "newest-received".into(),
    };
    metrics["fleet"] = serde_json::json!({
        "mode": mode.as_str(),
        "rate": (mode == Mode::Realtime).then_some(args.rate),
        "deadline_misses": out.misses,
        "missing_torques": out.missing,
        "late_torques": out.late,
        "dropped_torques": dropped.count(),
        "batches": batch_counts.json(args.hosts.len()),
        "sensor_to_torque_latency_us": {
            "samples": out.latency.len(),
            "p50": out.latency.value_at_quantile(0.5),
            "p99": out.latency.value_at_quantile(0.99),
            "max": out.latency.max(),
        },
        "overruns": out.overruns,
        "sensor_publish_us": {
            "p50": out.publish.value_at_quantile(0.5),
            "p99": out.publish.value_at_quantile(0.99),
            "max": out.publish.max(),
        },
        "ticks_per_wall_second": s.sim.ticks as f64 / out.rec.wall_time_s,
        "ticks_per_running_second": s.sim.ticks as f64 / (out.rec.wall_time_s - out.stalled_s).max(1e-9),
        "stalls": { "count": out.stalls, "wall_s": out.stalled_s },
        "settle": { "ticks": out.settle.0, "wall_s": out.settle.1 },
        "resent_samples": out.controllers.resent,
        "agent_brakes": {
            "stale_measurement_s": s.stale_measurement_s,
            "commands": out.brake_commands,
            "ignored_in_lockstep": out.controllers.lockstep_brakes,
        },
        "planned": out.planned,
        "controller_loss": {
            "policy": s.controller_loss.as_str(),
            "losses": out.controllers.losses,
            "returns": out.controllers.returns,
            "lost_ticks": out.controllers.lost_ticks,
        },
        "watchdog": out.watchdog.map(|w| serde_json::json!({
            "after_s": s.watchdog.after_s,
            "after_ticks": w.after_ticks,
            "brake_damping": [s.watchdog.damping[0], s.watchdog.damping[1]],
            "engaged": w.engaged,
            "braked_ticks": w.braked_ticks,
            "stale_torques": w.stale_torques,
            "max_missed_ticks": w.missed_ticks_limit,
            "engaged_on_missed": w.engaged_on_missed,
            "reflex_stop_s": s.watchdog.stop_after_s,
            "stop_after_ticks": w.stop_after_ticks,
        })),
        "run_id": bus.run_id(),
        "stray": bus.stray().per_key(),
    });
    if !out.plant_links.is_empty() {
        metrics["plant_links"] = serde_json::to_value(&out.plant_links)?;
    }
    // What the network did: the proxy's plan and per-link counters, and every agent's view
    // (not when the fleet is being stopped: the outputs must be written before the grace
    // period ends, and the others are stopping too).
    let stopping = matches!(out.rec.end, Some(End::Aborted(_)));
    let query_wait = if stopping { Duration::from_millis(1) } else { Duration::from_secs(2) };
    let p = bus.prefix().to_string();
    let json_replies = |replies: Vec<formation_bus::Reply>| -> Vec<serde_json::Value> {
        replies.into_iter().filter(|r| r.ok).filter_map(|r| serde_json::from_slice(&r.payload).ok()).collect()
    };
    match bus.get(&keys::chaos_state(&p), None, query_wait).await {
        Ok(r) => metrics["chaos"] = json_replies(r).into_iter().next().unwrap_or_default(),
        Err(e) => tracing::warn!(err = %e, "reading chaos/state for metrics.json"),
    }
    match bus.get(&keys::tender_state(&p), None, query_wait).await {
        Ok(r) => metrics["tender"] = json_replies(r).into_iter().next().unwrap_or_default(),
        Err(e) => tracing::warn!(err = %e, "reading tender/state for metrics.json"),
    }
    match bus.get(&keys::all_agent_states(&p), None, query_wait).await {
        Ok(r) => {
            let mut agents = json_replies(r);
            agents.sort_by_key(|a| a["id"].as_u64());
            metrics["agents"] = agents
                .iter()
                .map(|a| {
                    serde_json::json!({
                        "id": a["id"],
                        "topology_version": a["topology_version"],
                        "counters": a["counters"],
                        "recovered_from": a["recovered_from"],
                    })
                })
                .collect();
        }
        Err(e) => tracing::warn!(err = %e, "reading agent states for metrics.json"),
    }
    // Stray samples (another run's id, or none) dropped by every process that answered.
    let stray_of = |v: &serde_json::Value| v.as_u64().unwrap_or(0);
    let agents_stray: u64 =
        metrics["agents"].as_array().map(|a| a.iter().map(|x| stray_of(&x["counters"]["stray"])).sum()).unwrap_or(0);
    metrics["fleet"]["stray_total"] =
        (bus.stray().total() + stray_of(&metrics["chaos"]["stray"]) + agents_stray).into();
    tracing::info!(
        formation_error_final = out.rec.formation_error_final,
        misses = out.misses,
        p50_us = out.latency.value_at_quantile(0.5),
        p99_us = out.latency.value_at_quantile(0.99),
        wall_s = out.rec.wall_time_s,
        outcome = out.rec.outcome(),
        "run ended"
    );
    if let Some(dir) = &args.out {
        // A stopped run skips the figures: the CSV, metrics.json and report.md come first.
        output::write_run(dir, &s, &out.rec, &metrics, !args.no_figures && !stopping)?;
        tracing::info!(out = %dir.display(), outcome = out.rec.outcome(), "outputs written");
    }
    tasks.shutdown(Duration::from_secs(2)).await;
    bus.close().await;
    Ok(match out.rec.end {
        None => RunEnd::Complete,
        Some(End::Diverged(_)) => RunEnd::Diverged,
        Some(End::Reflex(_)) => RunEnd::Reflex,
        Some(End::Aborted(_)) => RunEnd::Aborted,
    })
}

/// How the plant's run ended (the process's exit code says it: docs/outputs.md "Outcomes, exit codes and refusals").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunEnd {
    /// The horizon was reached.
    Complete,
    /// The plant left the finite numbers or the state bound; outputs say when and where.
    Diverged,
    /// Real time: every robot stood braked by the plant's reflex for `faults.reflex_stop_s`.
    Reflex,
    /// Stopped early by a signal; outputs hold the run up to then.
    Aborted,
}

struct Timing {
    mode: Mode,
    rate: f64,
    lockstep_deadline: Duration,
    resend: Duration,
    deadline_fraction: f64,
    /// Real time: ticks [0, settle_ticks) wait for every live agent's torque (`--settle-s`).
    settle_ticks: u64,
    planned: planned::Planned,
}

/// Real time, settle phase: how long a tick waits for its torques at most.
const SETTLE_WAIT: Duration = Duration::from_secs(1);

struct LoopOut {
    rec: formation_sim::Recording,
    misses: u64,
    missing: u64,
    late: u64,
    /// Realtime ticks whose sensor data went out after their own deadline (the plant loop was
    /// behind the wall clock).
    overruns: u64,
    latency: Histogram<u64>,
    /// Time to publish one tick's sensor samples (µs).
    publish: Histogram<u64>,
    /// Counters of the sensor (0 -> i) and actuator (i -> 0) links under chaos.
    plant_links: Vec<formation_core::messages::state::LinkCounters>,
    /// Real time: stalls longer than the watchdog after which the loop resumed at the wall
    /// clock, and the wall time they took.
    stalls: u64,
    stalled_s: f64,
    /// Real time: the settle phase's ticks and wall time.
    settle: (u64, f64),
    /// Real time: what the actuator watchdog did.
    watchdog: Option<formation_core::protocol::WatchdogCounts>,
    /// Real time: the agents' brake commands the plant took, per robot.
    brake_commands: Vec<u64>,
    controllers: Controllers,
    /// The planned process faults carried out.
    planned: Vec<serde_json::Value>,
}

/// Stopped early (a signal, or the launcher stopping the fleet): keep what the run has, up to
/// the state at t_k, and say so in the outputs.
fn abort_at(rec: &mut Recorder, plant: &PlantTick, s: &Scenario, k: u64, b: &mut [f64]) {
    let t = SimClock::new(s.sim.control_period).time(k);
    let j = s.reference_at(t, b);
    rec.aborted(format!("stopped by a shutdown signal at tick {k} of {} (t = {t} s)", s.sim.ticks));
    rec.observe(k as usize, plant.arms(), None, |i| plant.held_theta_norm(i), plant.held_b(), &j);
}

/// Real time: robot i's new command, taken `into` its tick of `period`, acts from its arrival:
/// the arm runs with the old one up to there (`done` is the fraction of the tick already run).
fn apply_from(plant: &mut PlantTick, i: usize, into: Duration, period: Duration, done: &mut f64) {
    let f = into.div_duration_f64(period).clamp(0.0, 1.0);
    plant.advance_span(i, f - *done);
    *done = f;
    plant.reapply(i);
}

/// Drives the plant's tick ([`PlantTick`]): publish the sensor samples, collect torques until
/// the tick's deadline (lockstep: every torque or the wall-clock deadline; realtime: the end
/// of the wall period, applying each torque from its arrival), record, advance.
fn run_loop(
    s: &Scenario,
    mut timing: Timing,
    sensors: &mut wire::SensorOut,
    progress: &Publisher,
    rx: &Receiver<Inbound>,
    state: &Mutex<SimState>,
    shutdown: &CancellationToken,
) -> Result<LoopOut> {
    let n = s.len();
    let planned = &mut timing.planned;
    let clock = SimClock::new(s.sim.control_period);
    let wall_period = Duration::from_secs_f64(clock.period / timing.rate);
    let mut plant = PlantTick::new(s);
    let realtime = timing.mode == Mode::Realtime;
    if realtime {
        plant.arm_watchdog(&s.watchdog);
    }
    // Real time: a loop this far behind the wall clock (a SIGSTOP, a starved process) resumes
    // at the wall clock instead of running the missed ticks in a burst (the watchdog time is
    // validated to be at least one control period).
    let stall_after = Duration::from_secs_f64(
        s.watchdog.after_s.max(formation_core::scenario::ActuatorWatchdog::STALL_AFTER_S) / timing.rate,
    );
    let (mut stalls, mut stalled) = (0u64, Duration::ZERO);
    let mut settled = Duration::ZERO;
    let mut braked = vec![false; n];
    let brake_log = Throttle::new();
    let mut rec = Recorder::new(s, true);
    let mut ctl = Controllers::new(n);
    let mut fresh = vec![false; n];
    let mut done_frac = vec![0.0f64; n];
    let mut b_sched = vec![0.0; n];
    let mut book = LatencyBook {
        sent: [(u64::MAX, Instant::now()); RING as usize],
        hist: Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).context("latency histogram")?,
        late: 0,
    };
    let (mut misses, mut missing, mut overruns) = (0u64, 0u64, 0u64);
    let missed_log = Throttle::new();
    let mut publish = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).context("publish histogram")?;
    let mut progress_seq = 0u64;
    let mut last_progress = Instant::now();
    let start = Instant::now();
    // Tick k's wall slot starts at anchor + k periods; a stall moves the anchor.
    let mut anchor = start;
    let ticks = s.sim.ticks as u64;
    for k in 0..=ticks {
        if shutdown.is_cancelled() {
            abort_at(&mut rec, &plant, s, k, &mut b_sched);
            break;
        }
        let t = clock.time(k);
        let settling = k < timing.settle_ticks;
        if realtime && (settling || k == timing.settle_ticks) && k > 0 {
            // Settling, a tick waits for its torques: being behind is no stall. The real-time
            // clock starts anew when it ends.
            let at = anchor + wall_period.mul_f64(k as f64);
            if Instant::now() > at {
                anchor = Instant::now() - wall_period.mul_f64(k as f64);
            }
            if k == timing.settle_ticks {
                settled = start.elapsed();
                tracing::info!(
                    ticks = k,
                    wall_s = settled.as_secs_f64(),
                    "settled: the real-time clock starts (torques from here on are applied as they arrive)"
                );
            }
        }
        if realtime {
            let at = anchor + wall_period.mul_f64(k as f64);
            let now = Instant::now();
            if at > now {
                std::thread::sleep(at - now);
            } else if now - at > stall_after {
                let behind = now - at;
                anchor += behind;
                stalls += 1;
                stalled += behind;
                tracing::warn!(
                    tick = k,
                    behind_ms = behind.as_secs_f64() * 1e3,
                    stalls,
                    "the plant loop stalled: resuming at the wall clock, the missed ticks are not run in a burst"
                );
            }
        }
        // Planned process faults of this boundary (at the horizon only a start, whose agent
        // answers the final sample as in the twin).
        let mut lp = planned::Loop { plant: &mut plant, ctl: &mut ctl, book: &mut book, rx, shutdown };
        planned.at_boundary(k, &mut lp)?;
        let publish_start = Instant::now();
        if realtime && publish_start > anchor + wall_period.mul_f64(k as f64 + timing.deadline_fraction) {
            overruns += 1;
        }
        sensors.publish_tick(plant.sense(k))?;
        let sent = Instant::now();
        book.sent[(k % RING) as usize] = (k, sent);
        publish.saturating_record((sent - publish_start).as_micros().max(1) as u64);
        if timing.mode == Mode::Lockstep || settling {
            let deadline = sent + if settling { SETTLE_WAIT } else { timing.lockstep_deadline };
            let mut resend_at = sent + timing.resend;
            fresh.iter_mut().for_each(|f| *f = false);
            // Torques of tick k still awaited from live agents.
            let mut awaited = ctl.alive.iter().filter(|a| **a).count();
            while awaited > 0 {
                let now = Instant::now();
                if now >= deadline || shutdown.is_cancelled() {
                    break;
                }
                if now >= resend_at {
                    // A re-request: the sample again to every live agent still awaited.
                    for i in (0..n).filter(|&i| !fresh[i] && ctl.alive[i]) {
                        sensors.publish_one(i, &plant.sensed()[i])?;
                        ctl.resent += 1;
                    }
                    resend_at = now + timing.resend;
                }
                // Waits in slices so a shutdown is seen within 50 ms, not at the deadline.
                let wait = (deadline.min(resend_at) - now).min(Duration::from_millis(50));
                match rx.recv_timeout(wait) {
                    Ok(Inbound::Torque(cmd, at)) => {
                        let i = cmd.robot.index();
                        if cmd.tick == k && !fresh[i] {
                            fresh[i] = true;
                            if ctl.alive[i] {
                                awaited -= 1;
                            }
                        }
                        book.offer(&mut plant, &cmd, at, k + 1);
                    }
                    Ok(Inbound::Brake(cmd, _)) => {
                        ctl.brake(&mut plant, &cmd, k, false);
                    }
                    Ok(Inbound::Shared(i, tick)) => planned.saw_shared(i, tick),
                    Ok(Inbound::Alive(i, up)) => {
                        if ctl.change(&mut plant, s.controller_loss, i, up, k) && !fresh[i] {
                            sensors.publish_one(i, &plant.sensed()[i])?;
                        }
                        awaited = (0..n).filter(|&i| !fresh[i] && ctl.alive[i]).count();
                    }
                    Err(RecvTimeoutError::Timeout) => continue,
                    Err(RecvTimeoutError::Disconnected) => bail!("the torque subscription closed"),
                }
            }
            if shutdown.is_cancelled() {
                abort_at(&mut rec, &plant, s, k, &mut b_sched);
                break;
            }
            for i in (0..n).filter(|&i| !fresh[i] && !ctl.alive[i]) {
                ctl.lost_ticks[i] += 1;
            }
            if awaited > 0 {
                misses += 1;
                missing += awaited as u64;
                let who: Vec<usize> =
                    (0..n).filter(|&i| !fresh[i] && ctl.alive[i]).map(|i| RobotId::from_index(i).get()).collect();
                tracing::warn!(tick = k, missing = ?who, misses, "torques of live agents missing at the deadline: holding the previous ones");
            }
        }
        let j = s.reference_at(t, &mut b_sched);
        if k == ticks {
            rec.observe(k as usize, plant.arms(), None, |i| plant.held_theta_norm(i), plant.held_b(), &j);
            break;
        }
        plant.actuate(k);
        if realtime {
            watch_brakes(&plant, &mut braked, k, &brake_log, s.watchdog.after_s);
            if plant.fleet_stopped(k) {
                let why = format!(
                    "every robot stood braked by the plant's reflex for {} s (faults.reflex_stop_s): the torques came \
                     too late (older than {} s, or {} ticks in a row without one for its own tick); {misses} of {k} \
                     ticks had missed a torque",
                    s.watchdog.stop_after_s, s.watchdog.after_s, s.watchdog.missed_ticks
                );
                tracing::error!(tick = k, t_s = t, "the reflex stopped the fleet: run ended (outcome reflex)");
                rec.reflex(why);
                rec.observe(k as usize, plant.arms(), None, |i| plant.held_theta_norm(i), plant.held_b(), &j);
                break;
            }
        }
        rec.observe(k as usize, plant.arms(), Some(plant.applied()), |i| plant.held_theta_norm(i), plant.held_b(), &j);
        if timing.mode == Mode::Realtime && !settling {
            // Real time: like a real robot, the plant applies each torque from the moment it
            // arrives: arm i is integrated with its previous torque up to the arrival (as a
            // fraction of the wall period) and with the new one after it. A robot with no
            // torque for tick k by the end of the period holds its previous one (a miss).
            let tick_start = anchor + wall_period.mul_f64(k as f64);
            let tick_end = anchor + wall_period.mul_f64(k as f64 + 1.0);
            done_frac.iter_mut().for_each(|f| *f = 0.0);
            fresh.iter_mut().for_each(|f| *f = false);
            loop {
                let now = Instant::now();
                if now >= tick_end {
                    break;
                }
                match rx.recv_timeout(tick_end - now) {
                    Ok(Inbound::Shared(i, tick)) => planned.saw_shared(i, tick),
                    Ok(Inbound::Alive(i, up)) => {
                        ctl.change(&mut plant, s.controller_loss, i, up, k);
                    }
                    Ok(Inbound::Torque(cmd, at)) => {
                        let i = cmd.robot.index();
                        if cmd.tick == k {
                            fresh[i] = true;
                        }
                        if book.offer(&mut plant, &cmd, at, k + 1) {
                            apply_from(
                                &mut plant,
                                i,
                                at.saturating_duration_since(tick_start),
                                wall_period,
                                &mut done_frac[i],
                            );
                        }
                    }
                    Ok(Inbound::Brake(cmd, at)) => {
                        // Braked from its arrival on, like a fresh torque.
                        let i = cmd.robot.index();
                        if ctl.brake(&mut plant, &cmd, k, true) {
                            apply_from(
                                &mut plant,
                                i,
                                at.saturating_duration_since(tick_start),
                                wall_period,
                                &mut done_frac[i],
                            );
                        }
                    }
                    Err(RecvTimeoutError::Timeout) => break,
                    Err(RecvTimeoutError::Disconnected) => bail!("the torque subscription closed"),
                }
            }
            for (i, f) in done_frac.iter().enumerate() {
                plant.advance_span(i, 1.0 - f);
            }
            // A robot whose agent is gone ran this tick without its controller (issue 31: the
            // real-time branch never counted it, so `lost_ticks` read 0 with `losses` 1).
            for i in (0..n).filter(|&i| !fresh[i] && !ctl.alive[i]) {
                ctl.lost_ticks[i] += 1;
            }
            let missed = fresh.iter().filter(|f| !**f).count();
            if missed > 0 {
                misses += 1;
                missing += missed as u64;
                if missed_log.hit().is_some() {
                    tracing::warn!(
                        tick = k,
                        missed,
                        misses,
                        "torques of tick k did not arrive within the period: held"
                    );
                }
            }
        } else {
            plant.advance();
        }
        if let Some(d) = plant.check(k + 1) {
            // Diverged: the non-finite state is recorded, never published.
            tracing::error!(t_s = d.t_s, robot = d.robot.get(), what = %d.what, "the plant diverged: run stopped");
            let j = s.reference_at(clock.time(k + 1), &mut b_sched);
            rec.diverged(d);
            rec.observe(k as usize + 1, plant.arms(), None, |i| plant.held_theta_norm(i), plant.held_b(), &j);
            break;
        }
        if let Ok(mut st) = state.lock() {
            st.t = t;
            st.tick = k;
            st.deadline_misses = misses;
            st.missing_torques = missing;
            if realtime {
                st.stalls = stalls;
                st.braked.clear();
                st.braked.extend((0..n).filter(|&i| plant.braked(i)).map(|i| i + 1));
            }
            st.lost.clear();
            st.lost.extend((0..n).filter(|&i| !ctl.alive[i]).map(|i| i + 1));
        }
        if last_progress.elapsed() >= Duration::from_millis(100) {
            last_progress = Instant::now();
            progress_seq += 1;
            let msg = SimProgress {
                tick: k,
                t_s: t,
                horizon_s: s.sim.horizon,
                done: false,
                seq: progress_seq,
                formation_error: rec.last_formation_error().filter(|e| e.is_finite()),
            };
            progress.put_json_blocking(&msg)?;
        }
    }
    let rec = rec.finish(plant.steps(), start.elapsed().as_secs_f64());
    // The last state recorded: T for a complete run, earlier for a diverged or stopped one.
    let t_end = rec.times.last().copied().unwrap_or(0.0);
    let (k_end, complete) = (clock.periods(t_end), rec.end.is_none());
    if let Ok(mut st) = state.lock() {
        st.t = t_end;
        st.tick = k_end;
        st.done = complete;
    }
    progress_seq += 1;
    let last = SimProgress {
        tick: k_end,
        t_s: t_end,
        horizon_s: s.sim.horizon,
        done: complete,
        seq: progress_seq,
        formation_error: rec.formation_error.last().copied().filter(|e| e.is_finite()),
    };
    if let Err(e) = progress.put_json_blocking(&last) {
        tracing::warn!(err = %e, "publishing the last progress message");
    }
    Ok(LoopOut {
        rec,
        misses,
        missing,
        late: book.late,
        overruns,
        stalls,
        stalled_s: stalled.as_secs_f64(),
        settle: (timing.settle_ticks.min(ticks), settled.as_secs_f64()),
        watchdog: plant.watchdog_counts(),
        brake_commands: plant.brake_commands().to_vec(),
        controllers: ctl,
        planned: std::mem::take(&mut planned.done),
        latency: book.hist,
        publish,
        plant_links: plant.link_counters(),
    })
}
