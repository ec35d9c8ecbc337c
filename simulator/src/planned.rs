//! Planned process faults (`[[chaos.process]]`): at the tick boundary of each, the plant
//! thread asks `fleet up`'s nemesis (`{p}/launcher/nemesis`) to act and, in lockstep, holds
//! the boundary until the effect is in, so an agent's outage covers exactly the ticks
//! [k, k + d) and the run equals the in-process twin:
//! - **crash** of agent i at k: first wait until agent i's messages of tick k - 1 are out (its
//!   shared data seen on the router, and the checkpoint the twin resumes from in the store),
//!   then `crash` (SIGKILL, the agent stays down), then wait until its liveliness token is
//!   gone (the plant applies `faults.on_controller_loss`);
//! - **start** at k + d: `start` (with the fault's `recover`), then wait until its token is
//!   back and the relay waits for its data again (`chaos/state` no longer lists it absent);
//! - **router crash**: `kill` (`fleet up` starts it again after its back-off);
//! - **pause**: `pause` for the fault's wall seconds (the reply comes once the stopped process
//!   is signalled; a lockstep run then only waits).
//!
//! In real time the requests go out at the tick without holding it (the outage is then as
//! long as the wall clock makes it).

use super::Inbound;
use super::controllers::Controllers;
use super::latency::LatencyBook;
use anyhow::{Context, Result, bail};
use formation_bus::{Bus, CancellationToken};
use formation_core::faults::process::{Boundary, agent_outages, boundary, newest_checkpoint};
use formation_core::faults::{AgentOutage, Process, ProcessAction, ProcessFault};
use formation_core::messages::checkpoint::Checkpoint;
use formation_core::messages::keys;
use formation_core::messages::state::Mode;
use formation_core::protocol::PlantTick;
use formation_core::scenario::{ControllerLoss, Scenario};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long a lockstep boundary waits for each effect before the run stops, naming it.
const EFFECT_WAIT: Duration = Duration::from_secs(30);

/// A request for the nemesis and where its outcome goes.
pub(crate) struct Call {
    payload: serde_json::Value,
    /// Lockstep: the robot whose death (true: a crash) or return (false: a start) the relay
    /// must have seen before the answer counts.
    relay_sees: Option<(usize, bool)>,
    timeout: Duration,
    /// A router's kill: its answer may die with the router that carries it.
    lossy: bool,
    reply: std::sync::mpsc::Sender<Result<(), String>>,
}

/// What the plant loop lends a boundary: the plant, the controllers, the latency book (torques
/// that come meanwhile are offered), the inbound messages and the shutdown.
pub(crate) struct Loop<'a> {
    pub plant: &'a mut PlantTick,
    pub ctl: &'a mut Controllers,
    pub book: &'a mut LatencyBook,
    pub rx: &'a Receiver<Inbound>,
    pub shutdown: &'a CancellationToken,
}

/// The plan and the way to the nemesis.
pub(crate) struct Planned {
    faults: Vec<ProcessFault>,
    outages: Vec<AgentOutage>,
    every: u64,
    mode: Mode,
    policy: ControllerLoss,
    calls: Option<tokio::sync::mpsc::UnboundedSender<Call>>,
    store: Arc<Vec<Mutex<Option<Checkpoint>>>>,
    /// Per robot: the newest tick of its shared data seen.
    shared: Vec<Option<u64>>,
    /// Per robot: its planned crash found it down already (so its start is skipped too).
    skipped: Vec<bool>,
    /// Every fault carried out, for metrics.json (`fleet.planned`): its tick, process,
    /// action, the wall time from the request to the launcher's answer (`acted_ms`) and, in
    /// lockstep, to the effect seen by the plant (`seen_ms`: the token gone or back).
    pub done: Vec<serde_json::Value>,
}

impl Planned {
    pub fn new(
        s: &Scenario,
        mode: Mode,
        calls: Option<tokio::sync::mpsc::UnboundedSender<Call>>,
        store: Arc<Vec<Mutex<Option<Checkpoint>>>>,
    ) -> Self {
        let (faults, every, n, policy) = (s.process_faults.clone(), s.checkpoint_every, s.len(), s.controller_loss);
        let outages = agent_outages(&faults).collect();
        Self {
            faults,
            outages,
            every,
            mode,
            policy,
            calls,
            store,
            shared: vec![None; n],
            skipped: vec![false; n],
            done: Vec::new(),
        }
    }

    /// The robots whose shared data the plant must see (their agent crashes at some point).
    pub fn watched(faults: &[ProcessFault]) -> Vec<usize> {
        let mut v: Vec<usize> = agent_outages(faults).map(|o| o.robot).collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// Robot i's (0-based) shared data of `tick` was seen.
    pub fn saw_shared(&mut self, i: usize, tick: u64) {
        self.shared[i] = Some(self.shared[i].map_or(tick, |t| t.max(tick)));
    }

    /// Carries out every fault due at the boundary of tick k (see the module doc).
    pub fn at_boundary(&mut self, k: u64, lp: &mut Loop<'_>) -> Result<()> {
        let lockstep = self.mode == Mode::Lockstep;
        // No allocation on a boundary without events (every tick).
        let mut events = boundary(&self.faults, k).peekable();
        if events.peek().is_none() {
            return Ok(());
        }
        let events: Vec<Boundary> = events.collect();
        for e in events {
            let started = Instant::now();
            match e {
                Boundary::Start(o) if std::mem::take(&mut self.skipped[o.robot - 1]) => {
                    tracing::warn!(tick = k, robot = o.robot, "planned start skipped: its crash found the agent down");
                }
                Boundary::Start(o) => {
                    let i = o.robot - 1;
                    let payload = serde_json::json!({
                        "action": "start", "process": format!("agent/{}", o.robot), "recover": o.recover.as_str(),
                    });
                    let acted = self.call(payload, lockstep.then_some((o.robot, false)), lockstep, lp.shutdown)?;
                    let seen = if lockstep {
                        self.wait(lp, k, "its liveliness token back", |_, c| c.alive[i])?;
                        Some(ms(started.elapsed()))
                    } else {
                        None
                    };
                    tracing::warn!(tick = k, robot = o.robot, recover = o.recover.as_str(), acted_ms = acted, seen_ms = ?seen, held = lockstep, "planned start");
                    self.done.push(serde_json::json!({
                        "at_tick": k, "process": format!("agent/{}", o.robot), "action": "start",
                        "recover": o.recover.as_str(), "acted_ms": acted, "seen_ms": seen,
                    }));
                }
                Boundary::Fault(f) => self.fault(f, k, lockstep, lp)?,
            }
        }
        Ok(())
    }

    /// One fault of tick k (see the module doc).
    fn fault(&mut self, f: ProcessFault, k: u64, lockstep: bool, lp: &mut Loop<'_>) -> Result<()> {
        let started = Instant::now();
        let name = f.process.name();
        let (action, payload) = match (f.process, f.action) {
            (Process::Agent(r), ProcessAction::Crash { .. }) => {
                let i = r - 1;
                if lockstep {
                    // Everything agent i sent for tick k - 1 is out before it dies.
                    let c = newest_checkpoint(&self.outages, r, self.every, k);
                    let store = self.store.clone();
                    self.wait(lp, k, "its messages of the previous tick", |p, _| {
                        p.shared[i].is_some_and(|t| t + 1 >= k)
                            && c.is_none_or(|c| {
                                store[i].lock().ok().and_then(|g| g.map(|x| x.tick)).is_some_and(|t| t >= c)
                            })
                    })
                    .with_context(|| {
                        format!(
                            "before the planned crash of agent/{r} (checkpoint of tick {c:?} expected: does the \
                                 agent's --checkpoint-every differ from faults.checkpoint_every {}?)",
                            self.every
                        )
                    })?;
                }
                ("crash", serde_json::json!({ "action": "crash", "process": name }))
            }
            (_, ProcessAction::Crash { .. }) => ("kill", serde_json::json!({ "action": "kill", "process": name })),
            (_, ProcessAction::Pause { wall_s }) => {
                ("pause", serde_json::json!({ "action": "pause", "process": name, "for_s": wall_s }))
            }
        };
        // A router's kill is not waited for: the answer may travel through that router (the
        // lockstep run does not depend on it; fleet up starts it again after its back-off).
        let router = matches!(f.process, Process::Router(_));
        // A crash counts once the relay routes without the agent too, so that a restart's
        // token, back within the relay's liveliness grace, is a return there as well.
        let relay_sees = match f.process {
            Process::Agent(r) if lockstep && action == "crash" => Some((r, true)),
            _ => None,
        };
        let acted = self.call(payload, relay_sees, lockstep && !router, lp.shutdown)?;
        let seen = match (f.process, f.action, lockstep) {
            (Process::Agent(r), ProcessAction::Crash { .. }, true) => {
                let i = r - 1;
                self.wait(lp, k, "its liveliness token gone", |_, c| !c.alive[i])?;
                Some(ms(started.elapsed()))
            }
            _ => None,
        };
        tracing::warn!(tick = k, process = %name, action, held = lockstep, acted_ms = acted, seen_ms = ?seen, "planned process fault");
        self.done.push(serde_json::json!({
            "at_tick": k, "process": name, "action": action, "acted_ms": acted, "seen_ms": seen,
        }));
        Ok(())
    }

    /// Sends one request; `hold`: waits for the answer (ms it took), else returns at once.
    fn call(
        &self,
        payload: serde_json::Value,
        relay_sees: Option<(usize, bool)>,
        hold: bool,
        shutdown: &CancellationToken,
    ) -> Result<f64> {
        let Some(calls) = &self.calls else { bail!("planned process faults need fleet up's nemesis") };
        let started = Instant::now();
        let timeout = EFFECT_WAIT + Duration::from_secs_f64(payload["for_s"].as_f64().unwrap_or(0.0));
        let (tx, reply) = std::sync::mpsc::channel();
        let what = payload.to_string();
        let lossy = payload["process"].as_str().is_some_and(|p| p.starts_with("router")) && !hold;
        calls
            .send(Call { payload, relay_sees, timeout, lossy, reply: tx })
            .map_err(|_| anyhow::anyhow!("the nemesis link closed"))?;
        if !hold {
            return Ok(0.0);
        }
        // In slices, so that a shutdown is seen within 50 ms.
        let deadline = started + timeout + Duration::from_secs(1);
        loop {
            match reply.recv_timeout(Duration::from_millis(50)) {
                Ok(Ok(())) => return Ok(ms(started.elapsed())),
                Ok(Err(e)) => bail!("planned process fault {what}: {e}"),
                Err(_) if shutdown.is_cancelled() => bail!("stopped while waiting for the answer to {what}"),
                Err(_) if Instant::now() >= deadline => {
                    bail!("planned process fault {what}: no answer from fleet up within {timeout:?}")
                }
                Err(_) => {}
            }
        }
    }

    /// Lockstep: takes inbound messages until `done` holds (bounded by [`EFFECT_WAIT`]).
    fn wait(
        &mut self,
        lp: &mut Loop<'_>,
        k: u64,
        what: &str,
        done: impl Fn(&Self, &Controllers) -> bool,
    ) -> Result<()> {
        let deadline = Instant::now() + EFFECT_WAIT;
        while !done(self, lp.ctl) {
            if lp.shutdown.is_cancelled() {
                bail!("stopped while waiting for {what}");
            }
            let now = Instant::now();
            if now >= deadline {
                bail!("tick {k}: {what} did not come within {EFFECT_WAIT:?}");
            }
            match lp.rx.recv_timeout((deadline - now).min(Duration::from_millis(50))) {
                Ok(Inbound::Alive(i, up)) => {
                    lp.ctl.change(lp.plant, self.policy, i, up, k);
                }
                Ok(Inbound::Shared(i, tick)) => self.saw_shared(i, tick),
                // Torques of earlier ticks (ticks before k were sensed).
                Ok(Inbound::Torque(cmd, at)) => {
                    lp.book.offer(lp.plant, &cmd, at, k);
                }
                Ok(Inbound::Brake(cmd, _)) => {
                    lp.ctl.brake(lp.plant, &cmd, k, false);
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => bail!("the torque subscription closed"),
            }
        }
        Ok(())
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Serves the plant thread's requests on `bus` until `done` resolves: each is a query to
/// `{p}/launcher/nemesis`; a start is answered once the relay no longer lists its robot absent.
pub(crate) async fn serve<T>(
    bus: &Bus,
    calls: &mut tokio::sync::mpsc::UnboundedReceiver<Call>,
    done: tokio::sync::oneshot::Receiver<T>,
) -> Result<T> {
    let p = bus.prefix().to_string();
    tokio::pin!(done);
    loop {
        tokio::select! {
            r = &mut done => return r.context("the plant thread ended without a result"),
            Some(c) = calls.recv() => {
                let out = ask(bus, &p, &c).await;
                match &out {
                    Err(e) if c.lossy => tracing::info!(err = %e, request = %c.payload, "planned kill of a router: its answer did not come back (it may have gone with the router)"),
                    Err(e) => tracing::error!(err = %e, request = %c.payload, "planned process fault"),
                    Ok(()) => {}
                }
                let _ = c.reply.send(out);
            }
        }
    }
}

async fn ask(bus: &Bus, p: &str, c: &Call) -> Result<(), String> {
    let payload = serde_json::to_vec(&c.payload).map_err(|e| e.to_string())?;
    let replies = bus.get(&keys::nemesis(p), Some(payload), c.timeout).await.map_err(|e| e.to_string())?;
    let Some(r) = replies.into_iter().next() else {
        return Err(format!("no answer on {} (planned process faults need fleet up)", keys::nemesis(p)));
    };
    if !r.ok {
        return Err(String::from_utf8_lossy(&r.payload).into_owned());
    }
    let Some((robot, gone)) = c.relay_sees else { return Ok(()) };
    // The relay must route without a crashed agent, and wait for a restarted agent's data
    // again before that data comes.
    let deadline = tokio::time::Instant::now() + EFFECT_WAIT;
    loop {
        let replies = bus.get(&keys::chaos_state(p), None, Duration::from_secs(2)).await.map_err(|e| e.to_string())?;
        let absent = replies
            .iter()
            .filter(|r| r.ok)
            .filter_map(|r| serde_json::from_slice::<serde_json::Value>(&r.payload).ok())
            .next()
            .map(|v| v["absent"].as_array().is_some_and(|a| a.iter().any(|x| x.as_u64() == Some(robot as u64))));
        if absent == Some(gone) {
            return Ok(());
        }
        if tokio::time::Instant::now() >= deadline {
            let (is, what) = if gone { ("does not list", "crash") } else { ("still lists", "start") };
            return Err(format!("the relay {is} robot {robot} absent {EFFECT_WAIT:?} after its {what}"));
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Checks before the run that `fleet up`'s nemesis answers (any answer: it is there).
pub(crate) async fn probe(bus: &Bus) -> Result<()> {
    let key = keys::nemesis(bus.prefix());
    for _ in 0..10 {
        if !bus.get(&key, None, Duration::from_secs(1)).await?.is_empty() {
            return Ok(());
        }
    }
    bail!(
        "the scenario plans process faults ([[chaos.process]]), which fleet up carries out: nothing answered on \
         {key} within 10 s (start the fleet with fleet up)"
    )
}
