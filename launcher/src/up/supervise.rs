//! `fleet up`'s watch over a running fleet: the children, the liveliness tokens, the
//! simulator's progress, the nemesis requests, restarts and the stop signals, until the
//! simulator ends the run (or something ends it early).

use super::{Supervisor, UpArgs, describe};
use anyhow::{Context, Result, anyhow, bail};
use formation_bus::{Bus, BusArgs, SessionMode};
use formation_core::SimClock;
use formation_core::messages::codec::decode_json;
use formation_core::messages::keys;
use formation_core::messages::state::SimProgress;
use indicatif::ProgressBar;
use std::collections::HashSet;
use std::path::Path;
use std::time::Duration;

pub(super) fn child_failed(sup: &Supervisor, name: &str, st: &std::process::ExitStatus, when: &str) -> anyhow::Error {
    let tail = sup.tail(name);
    let last = if tail.is_empty() { String::new() } else { format!("; its last lines:\n  {}", tail.join("\n  ")) };
    anyhow!("child {name} exited {when} ({}){last}", describe(st))
}

pub(super) async fn supervise(
    a: &UpArgs,
    s: &formation_core::scenario::Scenario,
    bus_args: &BusArgs,
    sup: &mut Supervisor,
    restarts: &mut crate::restart::Restarts,
    bar: &ProgressBar,
    kernel: Option<&mut crate::lab::faults::KernelChaos>,
) -> Result<()> {
    let bus = Bus::open(bus_args, SessionMode::Client).await?;
    let result = supervise_on(&bus, a, s, sup, restarts, bar, kernel).await;
    // Closed here, bounded: when the simulator hosted the router over QUIC, the session's
    // implicit close waited 10 s for the dead router (every secure fleet routed by the
    // simulator ended 10 s late, measured 2026-12-25).
    bus.close().await;
    result
}

async fn supervise_on(
    bus: &Bus,
    a: &UpArgs,
    s: &formation_core::scenario::Scenario,
    sup: &mut Supervisor,
    restarts: &mut crate::restart::Restarts,
    bar: &ProgressBar,
    mut kernel: Option<&mut crate::lab::faults::KernelChaos>,
) -> Result<()> {
    let mut stop = StopSignals::new()?;
    let p = bus.prefix().to_string();
    let mut need: HashSet<String> = (1..=s.len()).map(|i| keys::alive(&p, keys::role::AGENT, i)).collect();
    for (role, id) in [(keys::role::SIMULATOR, 0), (keys::role::CHAOS, 0), (keys::role::TENDER, 0)] {
        need.insert(keys::alive(&p, role, id));
    }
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
    // The process nemesis (`fleet chaos kill|pause|resume`): queries are handed to this loop,
    // which owns the children, and answered once it acted.
    type Answer = tokio::sync::oneshot::Sender<Result<serde_json::Value, String>>;
    let (ntx, mut nrx) = tokio::sync::mpsc::unbounded_channel::<(Result<crate::nemesis::Request, String>, Answer)>();
    let tasks = formation_bus::Tasks::new(formation_bus::CancellationToken::new());
    let ignored = std::sync::Arc::new(formation_bus::Throttle::new());
    let _nemesis = formation_bus::serve_command(bus, &keys::nemesis(&p), &tasks, ignored, move |q| {
        let ntx = ntx.clone();
        async move {
            let req = match q.payload().filter(|b| !b.is_empty()) {
                None => Err("a nemesis query takes a JSON payload {action, process, for_s?}".to_string()),
                Some(b) => serde_json::from_slice::<crate::nemesis::Request>(&b)
                    .map_err(|e| format!("invalid nemesis request: {e}")),
            };
            let (tx, rx) = tokio::sync::oneshot::channel();
            if ntx.send((req, tx)).is_err() {
                return q.reply_error("the launcher is stopping").await;
            }
            match rx.await {
                Ok(Ok(v)) => q.reply_json(&v).await,
                Ok(Err(e)) => q.reply_error(&e).await,
                Err(_) => q.reply_error("the launcher is stopping").await,
            }
        }
    })
    .await?;
    let mut resumes = crate::nemesis::Resumes::default();
    let mut crashed = crate::nemesis::Crashed::default();
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(a.startup_timeout_s);
    let mut poll = tokio::time::interval(Duration::from_millis(50));
    let total = need.len();
    while !need.is_empty() {
        tokio::select! {
            sig = stop.recv() => return Err(sig.stopped("while the fleet was starting")),
            _ = tokio::time::sleep_until(deadline) => {
                let mut m: Vec<_> = need.iter().cloned().collect();
                m.sort();
                bail!("the fleet did not come alive within {} s: missing {}", a.startup_timeout_s, m.join(", "));
            }
            _ = poll.tick() => if let Some((name, st)) = sup.poll() {
                return Err(child_failed(sup, &name, &st, "while the fleet was starting"));
            },
            ev = lrx.recv() => match ev {
                Some((key, true)) => {
                    need.remove(&key);
                    bar.set_message(format!("{} of {total} liveliness tokens up", total - need.len()));
                }
                Some((key, false)) => tracing::warn!(%key, "liveliness token withdrawn during start-up"),
                None => bail!("liveliness subscription closed"),
            },
        }
    }
    // One token per robot (a host of K robots holds K) and one per service; the processes are
    // the children started (the routers among them).
    tracing::info!(processes = sup.pids().len(), tokens = total, "fleet alive");
    // metrics.json `fleet.cpu`: what each process spends from here to its end.
    sup.mark_cpu();
    let period = s.sim.control_period;
    let horizon = s.sim.horizon;
    let mut done = false;
    let mut sim_t = 0.0;
    loop {
        tokio::select! {
            sig = stop.recv() => return Err(sig.stopped("fleet stopped")),
            n = nrx.recv() => if let Some((req, answer)) = n {
                let mut fleet = crate::nemesis::Fleet {
                    robots: s.len(),
                    per: a.per(),
                    sup: &mut *sup,
                    restarts: &mut *restarts,
                    resumes: &mut resumes,
                    crashed: &mut crashed,
                    recover: a.recover,
                };
                let r = req.and_then(|req| crate::nemesis::act(req, &mut fleet, sim_t));
                let _ = answer.send(r);
            },
            _ = poll.tick() => {
                for child in resumes.take_due() {
                    match sup.signal(&child, nix::sys::signal::Signal::SIGCONT) {
                        Ok(pid) => tracing::warn!(%child, pid, "nemesis: pause over, resumed (SIGCONT)"),
                        Err(e) => tracing::warn!(%child, err = %e, "nemesis: resuming after the pause"),
                    }
                }
                for child in restarts.due() {
                    let pid = sup.restart(&child, "after its back-off")?;
                    tracing::info!(%child, pid, restarts = restarts.total(), "restarted");
                }
                if let Some((name, st)) = sup.poll() {
                    if name == "simulator" && st.code() == Some(i32::from(formation_bus::EXIT_DIVERGED)) {
                        return Err(diverged(&a.out));
                    }
                    if name == "simulator" && st.code() == Some(i32::from(formation_bus::EXIT_REFLEX)) {
                        return Err(reflex(&a.out));
                    }
                    if name == "simulator" && st.success() {
                        if !done {
                            tracing::warn!("the simulator ended before announcing the horizon");
                        }
                        return Ok(());
                    }
                    if crashed.contains(&name) {
                        tracing::warn!(child = %name, status = %describe(&st), sim_time_s = sim_t, "child down as asked (crash): it stays down until a start");
                        continue;
                    }
                    if !done && name != "simulator" {
                        use crate::restart::Decision;
                        let status = describe(&st);
                        match restarts.died(&name, !st.success(), &status, sim_t) {
                            Decision::Restart { backoff, count } => {
                                tracing::warn!(
                                    child = %name, %status, sim_time_s = sim_t, restart = count,
                                    backoff_ms = backoff.as_millis() as u64,
                                    "child died: restarting it (--restart on-failure)"
                                );
                                continue;
                            }
                            Decision::LimitReached { count } => {
                                let e = child_failed(sup, &name, &st, "before the horizon");
                                return Err(e.context(format!(
                                    "child {name} died {count} times within {} s, more than --restart-limit {}: the fleet stops",
                                    a.restart_window_s, a.restart_limit
                                )));
                            }
                            Decision::Stop => {}
                        }
                    }
                    return Err(child_failed(sup, &name, &st, if done { "after the horizon" } else { "before the horizon" }));
                }
            }
            m = prx.recv() => if let Some(m) = m {
                bar.set_position(m.tick);
                sim_t = SimClock::new(period).time(m.tick);
                let r = match restarts.total() {
                    0 => String::new(),
                    n => format!(" · {n} restart(s)"),
                };
                bar.set_message(format!("t = {sim_t:.2} / {horizon} s{r}"));
                done |= m.done;
                // Kernel faults follow the plan's timeline by the simulator's progress (every
                // 100 ms of wall time).
                if let Some(k) = kernel.as_deref_mut() {
                    k.at(sim_t);
                }
            },
            ev = lrx.recv() => if let Some((key, false)) = ev {
                // A process whose token goes away is dying (or done); its exit is reported by
                // the poll, with its status.
                if done { tracing::debug!(%key, "liveliness withdrawn") } else { tracing::warn!(%key, "liveliness lost") }
            },
        }
    }
}

/// SIGINT, SIGTERM and SIGHUP to `fleet up`: each stops the fleet and sets the exit code.
pub(super) struct StopSignals {
    int: tokio::signal::unix::Signal,
    term: tokio::signal::unix::Signal,
    hup: tokio::signal::unix::Signal,
}

/// Which signal arrived.
pub(super) struct Stopped {
    name: &'static str,
    number: u8,
}

impl Stopped {
    /// The error that ends `fleet up` with 128 + the signal's number.
    pub(super) fn stopped(&self, what: &str) -> anyhow::Error {
        anyhow::Error::new(crate::ExitWith {
            code: 128 + self.number,
            message: format!("interrupted ({}): {what}", self.name),
        })
    }
}

impl StopSignals {
    pub(super) fn new() -> Result<Self> {
        use tokio::signal::unix::{SignalKind, signal};
        Ok(Self {
            int: signal(SignalKind::interrupt()).context("listening for SIGINT")?,
            term: signal(SignalKind::terminate()).context("listening for SIGTERM")?,
            hup: signal(SignalKind::hangup()).context("listening for SIGHUP")?,
        })
    }

    pub(super) async fn recv(&mut self) -> Stopped {
        tokio::select! {
            _ = self.int.recv() => Stopped { name: "Ctrl-C, SIGINT", number: 2 },
            _ = self.term.recv() => Stopped { name: "SIGTERM", number: 15 },
            _ = self.hup.recv() => Stopped { name: "SIGHUP", number: 1 },
        }
    }
}

/// The error of a run the plant's reflex ended, from the simulator's metrics.json.
pub(super) fn reflex(out: &Path) -> anyhow::Error {
    let m = crate::outputs::read_metrics(out);
    let what = m.as_ref().and_then(|m| m["reflex"].as_str().map(str::to_string));
    let at = m.as_ref().and_then(|m| m["ended_at_s"].as_f64()).map_or("?".into(), |t| format!("{t}"));
    crate::ExitWith::reflex(format!(
        "the REFLEX stopped the fleet at t = {at} s: {}; outputs up to then in {}",
        what.as_deref().unwrap_or("(no metrics.json)"),
        out.display()
    ))
}

/// The error of a diverged run, from the simulator's metrics.json.
pub(super) fn diverged(out: &Path) -> anyhow::Error {
    let m = crate::outputs::read_metrics(out);
    let d = m.as_ref().map(|m| &m["divergence"]);
    let what = match d {
        Some(d) if d.is_object() => {
            format!("at t = {} s, robot {}: {}", d["t_s"], d["robot"], d["what"].as_str().unwrap_or("?"))
        }
        _ => "(no metrics.json)".into(),
    };
    crate::ExitWith::diverged(format!("the run DIVERGED {what}; outputs up to then in {}", out.display()))
}
