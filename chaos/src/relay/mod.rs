//! The relay process, the chaos proxy: every agent-to-agent message crosses it. It subscribes
//! to every robot's shared data, routes it along the graph in force, passes each message of
//! each directed link through the fault engine of the plan in force, and delivers one
//! [`Bundle`] per receiver. Agents are Zenoh clients of the router, so they cannot reach each
//! other except through here.
//!
//! - lockstep: [`LockstepRelay`] (formation-core) routes tick by tick once every robot's data
//!   of the tick is in; delays are in sim time, quantised to control periods; a failing run
//!   replays bit for bit from its seed. The relay waits for the data of every live agent (a
//!   paused one only slows the run); a robot whose agent is gone (its liveliness token went
//!   away) is not waited for, and one that comes back is waited for from the first tick it
//!   sends again. Data of a tick already routed (an agent answering the simulator's
//!   re-request) makes the relay send that agent's newest bundle again, in case it was lost.
//!   If a tick stays incomplete for `--tick-deadline-ms` while later data waits, it is routed
//!   without the missing robots (a guard; logged and counted).
//! - realtime: each message is routed on arrival; delays are wall-clock, served by a delay
//!   line thread.
//!
//! At runtime `{p}/chaos/plan` (a query whose payload is a plan file) replaces the plan and
//! `{p}/chaos/clear` removes every fault; `{p}/chaos/state` reports the plan, the active
//! faults, the topology and per-link counters.

use crate::delay_line::DelayLine;
use anyhow::Result;
use formation_bus::{
    Bus, BusArgs, BusError, CancellationToken, ModeArgs, QueryRequest, SessionMode, Tasks, Throttle, serve_command,
    serve_json,
};
use formation_core::faults::{ChaosPlan, Engine};
use formation_core::messages::agent_to_agent::{Bundle, SharedData};
use formation_core::messages::batch::{self, BUNDLE_BATCH, BatchWriter, Entries, SHARED_BATCH};
use formation_core::messages::state::{Mode, RelayState};
use formation_core::messages::{DecodeError, WireMessage, keys};
use formation_core::network::{LockstepRelay, Timeline};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

mod routing;
use routing::{Core, HostOut, Router};

/// Default of `--tick-deadline-ms`: a minute (a hang guard).
pub const TICK_DEADLINE_MS: u64 = 60_000;

/// Flags of the `chaos` process (the relay / chaos proxy).
#[derive(Debug, Clone, PartialEq, clap::Parser)]
#[command(
    name = "chaos",
    version,
    about = "The chaos proxy every agent-to-agent message crosses: owns the topology (and its scheduled \
             switches), applies the fault plan (delay, loss, duplication, reordering, partitions) per \
             directed link, and delivers each robot's in-neighbour data in one bundle per tick."
)]
pub struct Args {
    /// Zenoh connection.
    #[command(flatten)]
    pub bus: BusArgs,
    /// Scenario file (topology, its switches, the timing and the `[chaos]` plan).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Timing mode.
    #[command(flatten)]
    pub timing: ModeArgs,
    /// Override the seed of the scenario's fault plan.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Lockstep: route a tick without its missing robots after this long (ms) while later
    /// data waits (a guard: lost messages are recovered by re-requests, dead agents are not
    /// waited for).
    #[arg(long, default_value_t = TICK_DEADLINE_MS)]
    pub tick_deadline_ms: u64,
    /// An agent host to batch for (repeat the flag for each: `--host 1-4 --host 5-8`): the
    /// bundles of its robots from one routing step go out in one message on
    /// `{p}/host/{LIST}/inbox` (`formation/bundle-batch/v1`) instead of on each robot's inbox
    /// (which then carries only re-sends).
    #[arg(long = "host", value_name = "LIST", value_parser = formation_core::ids::parse_ids)]
    pub hosts: Vec<formation_core::Ids>,
}

impl Args {
    /// The proxy for `scenario` on `bus` in `mode`, every other flag at its default.
    pub fn new(bus: BusArgs, scenario: PathBuf, mode: Mode) -> Self {
        Self {
            bus,
            scenario,
            timing: ModeArgs { mode },
            seed: None,
            tick_deadline_ms: TICK_DEADLINE_MS,
            hosts: Vec::new(),
        }
    }
}

impl formation_bus::ToArgs for Args {
    fn to_args(&self) -> Vec<String> {
        use formation_bus::{push_flag, push_opt};
        let mut a = self.bus.to_args();
        push_flag(&mut a, "scenario", self.scenario.display());
        a.extend(self.timing.to_args());
        push_opt(&mut a, "seed", self.seed);
        push_flag(&mut a, "tick-deadline-ms", self.tick_deadline_ms);
        for h in &self.hosts {
            push_flag(&mut a, "host", h);
        }
        a
    }
}

/// Checks a shared-data sample: it decodes and its robot is the robot of its key.
/// Also refuses data of a tick after the horizon (`ticks`), which nobody can have computed:
/// taken, a forged tick of 10^12 would move the proxy's clock, and so its topology, to the end.
pub fn decode_shared(prefix: &str, key: &str, payload: &[u8], n: usize, ticks: u64) -> Result<SharedData, DecodeError> {
    let m = SharedData::decode(payload)?;
    if keys::robot_of(prefix, key) != Some(m.robot) {
        return Err(DecodeError::Range { field: "robot", reason: format!("robot {} on key {key}", m.robot) });
    }
    plausible_shared(m, n, ticks)
}

/// The checks of shared data that do not depend on its key: a robot of the fleet, seq = tick,
/// a tick within the horizon.
fn plausible_shared(m: SharedData, n: usize, ticks: u64) -> Result<SharedData, DecodeError> {
    if m.robot.get() > n {
        return Err(DecodeError::Range { field: "robot", reason: format!("robot {} of a fleet of {n}", m.robot) });
    }
    if m.seq != m.tick {
        return Err(DecodeError::Range { field: "seq", reason: format!("seq {} is not the tick {}", m.seq, m.tick) });
    }
    if m.tick > ticks {
        return Err(DecodeError::Range {
            field: "tick",
            reason: format!("tick {} is after the horizon ({ticks})", m.tick),
        });
    }
    Ok(m)
}

/// Checks a sample of `{p}/host/{set}/shared` (a [`SHARED_BATCH`]): every entry is shared data
/// as [`decode_shared`] checks it, of a robot of `{set}`. Returns the entries, each of which
/// then decodes.
pub fn decode_shared_batch<'a>(
    prefix: &str,
    key: &str,
    payload: &'a [u8],
    n: usize,
    ticks: u64,
) -> Result<Entries<'a>, DecodeError> {
    let Some(set) = keys::host_of(prefix, key) else {
        return Err(DecodeError::Range { field: "key", reason: format!("{key} is not a host's key") });
    };
    let entries = batch::entries(payload, SHARED_BATCH)?;
    for e in entries {
        let m = SharedData::decode(e)?;
        if !formation_core::ids::chunk_contains(set, m.robot.get()) {
            return Err(DecodeError::Range {
                field: "robot",
                reason: format!("robot {} in a batch on {key}", m.robot),
            });
        }
        plausible_shared(m, n, ticks)?;
    }
    Ok(entries)
}

/// Runs the relay until shutdown.
pub async fn run(args: Args, shutdown: CancellationToken) -> Result<()> {
    let s = formation_bus::load_scenario(&args.scenario)?;
    let mode = args.timing.mode();
    let n = s.len();
    let mut plan = s.chaos.clone();
    if let Some(seed) = args.seed {
        plan.seed = seed;
    }
    let timeline = Timeline::new(&s);
    let mut bus = Bus::open(&args.bus, SessionMode::Client).await?;
    bus.set_express(false);
    bus.set_droppable(mode == formation_bus::Mode::Realtime);
    let p = bus.prefix().to_string();
    let mut inbox = Vec::with_capacity(n);
    for i in 1..=n {
        inbox.push(bus.publisher(&keys::inbox(&p, i), Some(Bundle::SCHEMA)).await?);
    }
    let inbox = Arc::new(inbox);
    formation_core::ids::check_hosts(&args.hosts, n).map_err(|e| anyhow::anyhow!("--host: {e}"))?;
    let (mut hosts, mut host_of) = (Vec::with_capacity(args.hosts.len()), vec![None; n]);
    for (h, set) in args.hosts.iter().enumerate() {
        set.0.iter().for_each(|&i| host_of[i - 1] = Some(h));
        let publisher = bus.publisher(&keys::host_inbox(&p, set), Some(BUNDLE_BATCH.schema)).await?;
        hosts.push(HostOut { publisher, writer: BatchWriter::new(BUNDLE_BATCH) });
    }
    let faults = plan.faults.len();
    let seed = plan.seed;
    let engine = Engine::new(plan);
    let router = match mode {
        Mode::Lockstep => Router::Lockstep(Box::new(LockstepRelay::new(
            n,
            s.sim.control_period,
            s.sim.ticks as u64,
            timeline.clone(),
            engine,
        ))),
        Mode::Realtime => Router::Realtime { timeline: timeline.clone(), engine: Box::new(engine), seq: vec![0; n] },
    };
    let delay_line = Arc::new(DelayLine::new()?);
    let core = Arc::new(Mutex::new(Core {
        router,
        period: s.sim.control_period,
        t: 0.0,
        inbox: inbox.clone(),
        hosts,
        host_of,
        bundles: Vec::with_capacity(2 * n),
        released: Vec::with_capacity(2 * n),
        routed: Vec::with_capacity(n),
        delay_line: delay_line.clone(),
        duplicate_offers: 0,
        out_of_window: 0,
        forced_ticks: 0,
        publish_errors: Throttle::new(),
        plan_version: 1,
        waiting_since: None,
        processing: hdrhistogram::Histogram::new_with_bounds(1, 10_000_000, 3)?,
        gone: vec![false; n],
        last_bundle: vec![None; n],
        last_resend: vec![None; n],
        resent_bundles: 0,
    }));
    let line = {
        let (dl, ib, stop) = (delay_line.clone(), inbox.clone(), shutdown.clone());
        std::thread::Builder::new().name("delay-line".into()).spawn(move || dl.serve(&ib, &stop))?
    };

    let malformed = Arc::new(Throttle::new());
    let (pfx, bad, c) = (p.clone(), malformed.clone(), core.clone());
    // Routing runs inside the Zenoh callback: no thread hop on the agents' critical path.
    let ticks = s.sim.ticks as u64;
    let _sub = bus
        .subscribe(&keys::all_shared(&p), move |sample| {
            match decode_shared(&pfx, &sample.key, &sample.payload, n, ticks) {
                Ok(m) => lock(&c).on_shared([m]),
                Err(e) => {
                    if let Some(k) = bad.hit() {
                        tracing::warn!(key = %sample.key, err = %e, dropped = k, "dropped malformed shared data");
                    }
                }
            }
        })
        .await?;
    // Every agent host's shared-data batches (each entry checked as on its robot's own key,
    // and against the host key's robots; a batch is refused whole).
    let (pfx, bad, c) = (p.clone(), malformed.clone(), core.clone());
    let _host_sub = bus
        .subscribe(&keys::all_host_shared(&p), move |sample| {
            let entries = match decode_shared_batch(&pfx, &sample.key, &sample.payload, n, ticks) {
                Ok(e) => e,
                Err(e) => {
                    if let Some(k) = bad.hit() {
                        tracing::warn!(key = %sample.key, err = %e, dropped = k, "dropped malformed shared-data batch");
                    }
                    return;
                }
            };
            let check = |e: &[u8]| SharedData::decode(e).ok();
            lock(&c).on_shared(entries.filter_map(check));
        })
        .await?;

    let (c, pfx) = (core.clone(), p.clone());
    let _alive = bus
        .watch_alive(&keys::alive_agents(&p), formation_bus::token_loss_grace(mode), move |s| {
            if mode == Mode::Lockstep
                && let Some(r) = keys::agent_of_alive(&pfx, &s.key).filter(|r| r.get() <= n)
            {
                lock(&c).on_alive(r.index(), s.put);
            }
        })
        .await?;

    let tasks = Tasks::new(shutdown.child_token());
    let (c, bad, stray) = (core.clone(), malformed.clone(), bus.stray());
    let _state_q = serve_json(&bus, &keys::chaos_state(&p), &tasks, move || {
        Some(RelayState { stray: stray.total(), ..lock(&c).state(mode, bad.count()) })
    })
    .await?;
    let c = core.clone();
    // Commands act only on a query for exactly their key: `get('fleet/**')` changes nothing.
    let ignored = Arc::new(Throttle::new());
    let _plan_q = serve_command(&bus, &keys::chaos_plan(&p), &tasks, ignored.clone(), move |q| {
        let c = c.clone();
        async move { on_plan_query(&c, &q, n).await }
    })
    .await?;
    let c = core.clone();
    let _clear_q = serve_command(&bus, &keys::chaos_clear(&p), &tasks, ignored, move |q| {
        let c = c.clone();
        async move {
            if q.payload().is_some_and(|b| !b.is_empty()) {
                return q.reply_error("chaos/clear takes no payload (use chaos/plan to apply a plan)").await;
            }
            let reply = {
                let mut g = lock(&c);
                let seed = g.engine().plan().seed;
                g.engine_mut().set_plan(ChaosPlan { seed, faults: Vec::new(), kernel: Vec::new() });
                g.plan_version += 1;
                tracing::info!(t = g.t, "fault plan cleared: the relay is transparent");
                serde_json::json!({ "ok": true, "plan_version": g.plan_version, "t": g.t })
            };
            q.reply_json(&reply).await
        }
    })
    .await?;
    let mut topo_queryables = Vec::with_capacity(n);
    for robot in formation_core::RobotId::all(n) {
        let tables = timeline.tables(robot);
        let key = keys::chaos_topology(&p, robot.get());
        topo_queryables.push(serve_json(&bus, &key, &tasks, move || Some(tables.clone())).await?);
    }
    let _token = bus.token(&keys::alive(&p, keys::role::CHAOS, 0)).await?;
    tracing::info!(robots = n, graphs = timeline.phases.len(), faults, seed, mode = mode.as_str(), "chaos proxy ready");

    let deadline = Duration::from_millis(args.tick_deadline_ms);
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = tick.tick() => lock(&core).check_deadline(deadline),
        }
    }
    drop(_sub);
    delay_line.wake_all();
    let _ = line.join();
    tasks.shutdown(Duration::from_secs(2)).await;
    bus.close().await;
    Ok(())
}

async fn on_plan_query(core: &Mutex<Core>, q: &QueryRequest, n: usize) -> Result<(), BusError> {
    match q.payload().filter(|b| !b.is_empty()) {
        None => {
            let plan = lock(core).engine().plan().clone();
            q.reply_json(&serde_json::json!({ "ok": true, "plan": plan_json(&plan) })).await
        }
        Some(bytes) => {
            let parsed = std::str::from_utf8(&bytes)
                .map_err(|e| format!("the plan is not UTF-8 text: {e}"))
                .and_then(|text| ChaosPlan::from_toml(text, n).map_err(|e| e.to_string()));
            match parsed {
                Ok(plan) => {
                    let reply = {
                        let mut g = lock(core);
                        tracing::info!(t = g.t, faults = plan.faults.len(), seed = plan.seed, "fault plan applied");
                        let json = plan_json(&plan);
                        g.engine_mut().set_plan(plan);
                        g.plan_version += 1;
                        serde_json::json!({ "ok": true, "plan_version": g.plan_version, "t": g.t, "plan": json })
                    };
                    q.reply_json(&reply).await
                }
                Err(e) => {
                    tracing::warn!(err = %e, "refused a fault plan");
                    q.reply_error(&format!("invalid fault plan: {e}")).await
                }
            }
        }
    }
}

fn plan_json(plan: &ChaosPlan) -> serde_json::Value {
    serde_json::json!({
        "seed": plan.seed,
        "faults": plan.faults.iter().map(|f| serde_json::json!({
            "channel": f.channel,
            "from_s": f.from_s,
            "until_s": f.until_s.is_finite().then_some(f.until_s),
            "scope": f.scope,
            "effect": f.effect,
        })).collect::<Vec<_>>(),
    })
}

fn lock(core: &Mutex<Core>) -> std::sync::MutexGuard<'_, Core> {
    core.lock().unwrap_or_else(|p| p.into_inner())
}

#[cfg(test)]
mod args_tests {
    use super::*;
    use clap::Parser;
    use formation_bus::ToArgs;

    #[test]
    fn shared_data_whose_seq_is_not_its_tick_or_past_the_horizon_is_refused() {
        use formation_core::RobotId;
        let key = keys::shared("fleet", 2);
        let msg = |tick, seq| SharedData { robot: RobotId::of(2), tick, seq, data: Default::default() }.encode();
        assert!(decode_shared("fleet", &key, &msg(5, 5), 8, 100).is_ok());
        let err = decode_shared("fleet", &key, &msg(5, 1 << 62), 8, 100).unwrap_err();
        assert!(err.to_string().contains("seq"), "{err}");
        let err = decode_shared("fleet", &key, &msg(1_000_000_000_000, 1_000_000_000_000), 8, 100).unwrap_err();
        assert!(err.to_string().contains("horizon"), "{err}");
        assert!(decode_shared("fleet", &keys::shared("fleet", 3), &msg(5, 5), 8, 100).is_err(), "robot of the key");
    }

    #[test]
    fn a_shared_batch_is_taken_only_whole_and_only_for_its_hosts_robots() {
        use formation_core::RobotId;
        let batch = |entries: &[(usize, u64, u64)]| {
            let mut w = BatchWriter::new(SHARED_BATCH);
            for &(i, tick, seq) in entries {
                w.push(&SharedData { robot: RobotId::of(i), tick, seq, data: Default::default() });
            }
            w.finish()
        };
        let key = "fleet/host/1-2/shared";
        let good = batch(&[(1, 5, 5), (2, 5, 5)]);
        let got: Vec<usize> = decode_shared_batch("fleet", key, &good, 8, 100)
            .unwrap()
            .map(|e| SharedData::decode(e).unwrap().robot.get())
            .collect();
        assert_eq!(got, [1, 2]);
        for (key, payload) in [
            (key, batch(&[(1, 5, 5), (3, 5, 5)])),  // robot 3 is not the host's
            (key, batch(&[(1, 5, 5), (2, 5, 6)])),  // seq is not the tick
            (key, batch(&[(1, 500, 500)])),         // past the horizon
            ("fleet/agent/1/shared", good.clone()), // not a host key
            (key, SharedData { robot: RobotId::of(1), tick: 5, seq: 5, data: Default::default() }.encode()),
        ] {
            assert!(decode_shared_batch("fleet", key, &payload, 8, 100).is_err(), "{key}");
        }
    }

    #[test]
    fn flags_round_trip_through_to_args() {
        let mut a = Args::new(BusArgs::client("tcp/127.0.0.1:7447", "p1"), "s.toml".into(), Mode::Realtime);
        a.seed = Some(99);
        a.hosts = vec![formation_core::Ids(vec![1, 2]), formation_core::Ids(vec![4, 3])];
        let argv = std::iter::once("chaos".to_string()).chain(a.to_args());
        assert_eq!(Args::try_parse_from(argv).unwrap(), a);
        let d = Args::try_parse_from(["chaos", "--scenario", "s.toml"]).unwrap();
        assert_eq!(Args::new(BusArgs::default(), "s.toml".into(), Mode::Lockstep), d, "defaults agree");
    }
}
