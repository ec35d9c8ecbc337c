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
//! The plant's tick itself is [`formation_core::protocol::PlantTick`], ended by
//! [`PlantTick::end_tick`](formation_core::protocol::PlantTick::end_tick) (the same code as the
//! in-process runs); this process only publishes its sensor samples, gathers the torques that
//! arrive (the lockstep wait or the real-time window) and keeps time. The hot loop runs on its own OS thread with blocking channel waits,
//! which have microsecond resolution (Tokio timers have a millisecond granularity, too coarse
//! for a 1 kHz plant).

use anyhow::{Context, Result, bail};
use formation_bus::{Bus, CancellationToken, SessionMode, Tasks, Throttle};
use formation_core::messages::agent_to_agent::SharedData;
use formation_core::messages::agent_to_sim::{BrakeCommand, Command, TorqueCommand};
use formation_core::messages::batch;
use formation_core::messages::checkpoint::Checkpoint;
use formation_core::messages::state::{Mode, SimState};
use formation_core::messages::{DecodeError, WireMessage, keys};
use formation_sim::output;
use formation_sim::record::End;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

mod args;
mod controllers;
mod latency;
mod planned;
mod plant_loop;
mod wire;
pub use args::{Args, LOCKSTEP_DEADLINE_MS, RESEND_MS, SETTLE_S};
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

    let timing = plant_loop::Timing {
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
            let io = plant_loop::Io { sensors: &mut sensors, progress: &progress, rx: &rx, state: &st2, shutdown: &sd };
            let r = plant_loop::run_loop(&s2, timing, io);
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
