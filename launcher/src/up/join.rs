//! `fleet up --join`: a machine that runs some of a run's agents, the run's router, simulator,
//! tender-service and chaos proxy being elsewhere. It supervises its own agents as a whole
//! fleet's launcher does (restart policies, the progress line, the exit codes) and follows the
//! run through its simulator: it waits for it (bounded), and ends when the run has reached its
//! horizon and the simulator is gone (exit 0), or when the simulator went away before (exit 1).
//! It never commands the run: its session is the observer's.

use super::supervise::{StopSignals, child_failed};
use super::{Supervisor, UpArgs, UpOutcome};
use anyhow::{Result, anyhow, bail};
use formation_bus::{Bus, BusArgs, SessionMode};
use formation_core::SimClock;
use formation_core::messages::codec::decode_json;
use formation_core::messages::keys;
use formation_core::messages::state::SimProgress;
use indicatif::ProgressBar;
use std::collections::HashSet;
use std::time::{Duration, Instant};

/// How long after the horizon the joined agents may keep running while the simulator writes
/// its outputs and the run's launcher stops it (its token going away ends the join sooner).
const AFTER_HORIZON: Duration = Duration::from_secs(60);

/// Supervises the joined agents until the run ends, stops them, and says how it went.
#[allow(clippy::too_many_arguments)]
pub(super) async fn finish(
    a: &UpArgs,
    s: &formation_core::scenario::Scenario,
    local: &[usize],
    bus_args: &BusArgs,
    mut sup: Supervisor,
    restarts: &mut crate::restart::Restarts,
    bar: &ProgressBar,
    started: Instant,
) -> Result<UpOutcome> {
    let result = follow(a, s, local, bus_args, &mut sup, restarts, bar).await;
    bar.finish_and_clear();
    let killed = sup.stop_all(Duration::from_secs_f64(a.grace_s));
    if !killed.is_empty() {
        tracing::warn!(?killed, "children did not stop on SIGTERM within the grace period and were killed");
    }
    let pids = sup.pids();
    drop(sup);
    let wall_s = started.elapsed().as_secs_f64();
    let summary = serde_json::json!({
        "joined": a.join,
        "run_id": a.run_id,
        "agents": formation_core::Ids(local.to_vec()).to_string(),
        "outcome": match &result { Ok(t) => format!("the run reached its horizon (t = {t:.3} s)"), Err(e) => format!("{e:#}") },
        "exit_code": result.as_ref().err().map_or(0, crate::exit_code),
        "restarts": restarts.to_json(),
        "wall_time_s": wall_s,
    });
    std::fs::write(a.out.join("join.json"), serde_json::to_vec_pretty(&summary)?)?;
    let t = result?;
    if !a.json {
        println!(
            "joined run {} with agents {}: the run reached its horizon (t = {t:.3} s) in {wall_s:.1} s; logs in {}",
            a.run_id.as_deref().unwrap_or("?"),
            formation_core::Ids(local.to_vec()),
            a.out.join("logs").display()
        );
    }
    Ok(UpOutcome { out: a.out.clone(), pids, wall_s })
}

/// Follows the run: returns the sim time reached when it ended at its horizon.
async fn follow(
    a: &UpArgs,
    s: &formation_core::scenario::Scenario,
    local: &[usize],
    bus_args: &BusArgs,
    sup: &mut Supervisor,
    restarts: &mut crate::restart::Restarts,
    bar: &ProgressBar,
) -> Result<f64> {
    let mut stop = StopSignals::new()?;
    let bus = Bus::open(bus_args, SessionMode::Client).await?;
    let p = bus.prefix().to_string();
    let sim_token = keys::alive(&p, keys::role::SIMULATOR, 0);
    let mut need: HashSet<String> = local.iter().map(|&i| keys::alive(&p, keys::role::AGENT, i)).collect();
    need.insert(sim_token.clone());
    let (ltx, mut lrx) = tokio::sync::mpsc::unbounded_channel();
    let _alive = bus
        .watch_alive(&keys::all_alive(&p), formation_bus::token_loss_grace(a.mode), move |s| {
            let _ = ltx.send((s.key, s.put));
        })
        .await?;
    let (ptx, mut prx) = tokio::sync::mpsc::unbounded_channel();
    let _progress = bus
        .subscribe(&keys::sim_progress(&p), move |s| {
            if let Ok(m) = decode_json::<SimProgress>(&s.payload) {
                let _ = ptx.send(m);
            }
        })
        .await?;
    let endpoint = a.join.as_deref().unwrap_or("?");
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(a.startup_timeout_s);
    let mut poll = tokio::time::interval(Duration::from_millis(50));
    let total = need.len();
    bar.set_message(format!("waiting for run {} on {endpoint}", a.run_id.as_deref().unwrap_or("?")));
    while !need.is_empty() {
        tokio::select! {
            sig = stop.recv() => return Err(sig.stopped("while joining the run")),
            _ = tokio::time::sleep_until(deadline) => {
                if need.contains(&sim_token) {
                    bail!(
                        "no simulator of prefix `{p}` on {endpoint} within {} s: is the run started (fleet up --agents \
                         ... on its machine), and are the endpoint, --prefix and the network right?",
                        a.startup_timeout_s
                    );
                }
                let mut m: Vec<_> = need.iter().cloned().collect();
                m.sort();
                bail!("the joined agents did not come alive within {} s: missing {}", a.startup_timeout_s, m.join(", "));
            }
            _ = poll.tick() => if let Some((name, st)) = sup.poll() {
                return Err(child_failed(sup, &name, &st, "while joining the run"));
            },
            ev = lrx.recv() => match ev {
                Some((key, true)) => {
                    need.remove(&key);
                    bar.set_message(format!("{} of {total} liveliness tokens up", total - need.len()));
                }
                Some((_, false)) => {}
                None => bail!("liveliness subscription closed"),
            },
        }
    }
    tracing::info!(agents = %formation_core::Ids(local.to_vec()), run_id = ?a.run_id, "joined the run");
    let period = s.sim.control_period;
    let horizon = s.sim.horizon;
    let mut done: Option<tokio::time::Instant> = None;
    let mut sim_t = 0.0;
    loop {
        let after = done.map_or_else(|| tokio::time::Instant::now() + Duration::from_secs(3600), |d| d + AFTER_HORIZON);
        tokio::select! {
            sig = stop.recv() => return Err(sig.stopped("joined agents stopped")),
            _ = tokio::time::sleep_until(after) => {
                tracing::info!("the run reached its horizon {} s ago; its simulator is still up: ending the join", AFTER_HORIZON.as_secs());
                return Ok(sim_t);
            }
            _ = poll.tick() => {
                for child in restarts.due() {
                    let pid = sup.restart(&child, "after its back-off")?;
                    tracing::info!(%child, pid, restarts = restarts.total(), "restarted");
                }
                if let Some((name, st)) = sup.poll() {
                    use crate::restart::Decision;
                    if done.is_some() {
                        return Err(child_failed(sup, &name, &st, "after the horizon"));
                    }
                    let status = crate::children::describe(&st);
                    match restarts.died(&name, !st.success(), &status, sim_t) {
                        Decision::Restart { backoff, count } => {
                            tracing::warn!(
                                child = %name, %status, sim_time_s = sim_t, restart = count,
                                backoff_ms = backoff.as_millis() as u64, "child died: restarting it (--restart on-failure)"
                            );
                            continue;
                        }
                        Decision::LimitReached { count } => {
                            return Err(child_failed(sup, &name, &st, "before the horizon").context(format!(
                                "child {name} died {count} times within {} s, more than --restart-limit {}",
                                a.restart_window_s, a.restart_limit
                            )));
                        }
                        Decision::Stop => return Err(child_failed(sup, &name, &st, "before the horizon")),
                    }
                }
            }
            m = prx.recv() => if let Some(m) = m {
                bar.set_position(m.tick);
                sim_t = SimClock::new(period).time(m.tick);
                bar.set_message(format!("t = {sim_t:.2} / {horizon} s (joined)"));
                if m.done && done.is_none() {
                    done = Some(tokio::time::Instant::now());
                }
            },
            ev = lrx.recv() => match ev {
                Some((key, false)) if key == sim_token => match done {
                    Some(_) => return Ok(sim_t),
                    None => {
                        // A router failover hides a token's loss for a moment; a simulator that
                        // is gone stays gone.
                        let back = bus.alive_tokens(&sim_token, Duration::from_secs(2)).await.unwrap_or_default();
                        if back.is_empty() {
                            return Err(anyhow!(
                                "the run's simulator went away at t = {sim_t:.3} s, before the horizon {horizon} s \
                                 (its launcher's outputs say why)"
                            ));
                        }
                    }
                },
                Some(_) => {}
                None => bail!("liveliness subscription closed"),
            },
        }
    }
}
