//! One robot's controller as a process: a thin driver of
//! [`formation_core::protocol::AgentMachine`], the agent's whole protocol (the same code the
//! in-process twin runs; its module doc gives the order of one tick). This file only decodes
//! what arrives (sensor samples, the relay's bundles, the tender schedule), feeds it to the
//! machine inside the Zenoh callback (no thread hop), publishes what the machine emits, serves
//! the state queryable and releases a lockstep tick whose bundle is late (a 10 ms watchdog).
//!
//! Liveliness: an agent started while the simulator is already alive (a restart, or one
//! started by hand) joins the run under way ([`AgentMachine::rejoin`]); one whose session saw
//! the simulator go and come back (its connection was lost) does the same. In lockstep it
//! waits for its bundle as long as the relay is alive.

use anyhow::{Context, Result, bail};
use formation_bus::{Bus, BusArgs, CancellationToken, ModeArgs, SessionMode, Tasks, Throttle};
use formation_core::RobotId;
use formation_core::faults::Recovery;
use formation_core::messages::agent_to_agent::{Bundle, SharedData};
use formation_core::messages::agent_to_sim::{BrakeCommand, TorqueCommand};
use formation_core::messages::batch::{self, BUNDLE_BATCH, BatchWriter, SENSOR_BATCH, SHARED_BATCH, TORQUE_BATCH};
use formation_core::messages::checkpoint::Checkpoint;
use formation_core::messages::codec::decode_json;
use formation_core::messages::sim_to_agent::SensorSample;
use formation_core::messages::state::SimState;
use formation_core::messages::tender::TenderState;
use formation_core::messages::{DecodeError, WireMessage, keys};
use formation_core::protocol::{AgentMachine, MachineConfig};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

mod drive;
use drive::{Event, HostBatch, Node};

/// Default of `--neighbour-wait-ms`: a minute (a hang guard: the relay waits for every live
/// agent, so a bundle is late only when the relay is stuck).
pub const NEIGHBOUR_WAIT_MS: f64 = 60_000.0;
/// Default of `--wait-s`.
pub const WAIT_S: f64 = 60.0;

/// Flags of the `agent` process.
#[derive(Debug, Clone, PartialEq, clap::Parser)]
#[command(
    name = "agent",
    version,
    about = "One robot's controller: the paper's adaptive finite-time law, fed by its own sensor \
             data, its in-neighbours' data (through the relay) and the tender-service."
)]
pub struct Args {
    /// Zenoh connection.
    #[command(flatten)]
    pub bus: BusArgs,
    /// The robot(s) whose controller this process runs (1-based): `3`, or a list and ranges
    /// (`1-4`, `1,3,5-8`) for an agent host, one Zenoh session and one thread for all of them;
    /// each robot keeps its own keys, state queryable and liveliness token.
    #[arg(long, alias = "ids", value_name = "LIST", value_parser = parse_ids)]
    pub id: Ids,
    /// Scenario file (the agent reads only its own robot: h_i, gains, θ̂_i(0), and the timing).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Timing mode.
    #[command(flatten)]
    pub timing: ModeArgs,
    /// Lockstep: how long to wait for the relay's bundle of a tick (the in-neighbours' data of
    /// tick k-1) while the relay is alive (ms); then the tick runs with the data held. The
    /// relay waits for every live agent, so this only ends the wait on a relay that is alive
    /// but stuck; without a relay the tick runs at once.
    #[arg(long, default_value_t = NEIGHBOUR_WAIT_MS, value_parser = formation_bus::positive)]
    pub neighbour_wait_ms: f64,
    /// Stop using a neighbour whose newest data is older than this (sim seconds); default:
    /// the scenario's `simulation.neighbour_timeout_s` (0.5 s unless set).
    #[arg(long, value_parser = formation_bus::positive)]
    pub neighbour_timeout_s: Option<f64>,
    /// How long to wait for the relay and the tender-service at start-up (s).
    #[arg(long, default_value_t = WAIT_S, value_parser = formation_bus::positive)]
    pub wait_s: f64,
    /// Put the controller state (θ̂, s̄, torque) on `{p}/agent/{i}/checkpoint` after every
    /// this many ticks (0: never); default: the scenario's `faults.checkpoint_every` (10).
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Joining a run under way (a restart): `checkpoint` resumes θ̂, s̄ and the torque from
    /// the newest checkpoint the simulator holds (cold if there is none); `cold` starts from
    /// the scenario's θ̂(0) and s̄ = 0.
    #[arg(long, value_name = "checkpoint|cold", default_value = "checkpoint")]
    pub recover: Recovery,
    /// Real time: the fleet's rate (the simulator's `--rate`: 1 = wall clock), to turn the
    /// scenario's `faults.stale_measurement_s` into wall time: a robot whose newest
    /// measurement is older than that gets this agent's brake command.
    #[arg(long, default_value_t = 1.0, value_parser = formation_bus::positive)]
    pub rate: f64,
    /// Send the commands (torques and brakes) and the shared data of this process's robots in
    /// batches, one message of each per event, on `{p}/host/{LIST}/torque`
    /// (`formation/torque-batch/v1`) and `{p}/host/{LIST}/shared` (`formation/shared-batch/v1`),
    /// instead of on each robot's own keys. Whatever this says, the agent takes its robots' samples and
    /// bundles both from their own keys and from the host's batches (`{p}/host/{LIST}/sensor`,
    /// `/inbox`), which the simulator and the relay send when told this host (`--host`).
    #[arg(long)]
    pub batch: bool,
}

pub use formation_core::ids::{Ids, parse_ids};

impl Args {
    /// Robot `id` of `scenario` on `bus` in `mode`, every other flag at its default.
    pub fn new(bus: BusArgs, scenario: PathBuf, id: usize, mode: formation_bus::Mode) -> Self {
        Self::host(bus, scenario, vec![id], mode)
    }

    /// An agent host of robots `ids` (see [`Self::new`]).
    pub fn host(bus: BusArgs, scenario: PathBuf, ids: Vec<usize>, mode: formation_bus::Mode) -> Self {
        Self {
            bus,
            id: Ids(ids),
            scenario,
            timing: ModeArgs { mode },
            neighbour_wait_ms: NEIGHBOUR_WAIT_MS,
            neighbour_timeout_s: None,
            wait_s: WAIT_S,
            checkpoint_every: None,
            recover: Recovery::Checkpoint,
            rate: 1.0,
            batch: false,
        }
    }
}

impl formation_bus::ToArgs for Args {
    fn to_args(&self) -> Vec<String> {
        use formation_bus::{push_flag, push_opt};
        let mut a = self.bus.to_args();
        push_flag(&mut a, "id", &self.id);
        push_flag(&mut a, "scenario", self.scenario.display());
        a.extend(self.timing.to_args());
        push_flag(&mut a, "neighbour-wait-ms", self.neighbour_wait_ms);
        push_opt(&mut a, "neighbour-timeout-s", self.neighbour_timeout_s);
        push_flag(&mut a, "wait-s", self.wait_s);
        push_opt(&mut a, "checkpoint-every", self.checkpoint_every);
        push_flag(&mut a, "recover", self.recover.as_str());
        push_flag(&mut a, "rate", self.rate);
        formation_bus::push_switch(&mut a, "batch", self.batch);
        a
    }
}

/// Runs the agent (one robot's controller, or a host of several) until shutdown.
pub async fn run(args: Args, shutdown: CancellationToken) -> Result<()> {
    let s = formation_bus::load_scenario(&args.scenario)?;
    let n = s.len();
    let mut robots = Vec::with_capacity(args.id.0.len());
    for &i in &args.id.0 {
        let Some(robot) = RobotId::checked(i, n) else {
            bail!("--id {}: robot {i} is not in the scenario (robots 1..={n})", args.id);
        };
        robots.push(robot);
    }
    if robots.is_empty() {
        bail!("--id: no robot given");
    }
    let timeout_s = args.neighbour_timeout_s.unwrap_or(s.sim.neighbour_timeout);
    if !(timeout_s.is_finite() && timeout_s > 0.0) {
        bail!("--neighbour-timeout-s {timeout_s}: must be a positive number of seconds");
    }
    let mode = args.timing.mode();
    let mut bus = Bus::open(&args.bus, SessionMode::Client).await?;
    bus.set_express(false);
    bus.set_droppable(mode == formation_bus::Mode::Realtime);
    let p = bus.prefix().to_string();
    let cfg = MachineConfig {
        mode,
        wait: Duration::from_secs_f64(args.neighbour_wait_ms * 1e-3),
        timeout_s,
        checkpoint_every: args.checkpoint_every.unwrap_or(s.checkpoint_every),
        stale_after: (mode == formation_bus::Mode::Realtime)
            .then(|| Duration::from_secs_f64(s.stale_measurement_s / args.rate)),
    };
    // The host's batches of commands and of shared data (`--batch`): one of each per event,
    // whatever robots it served.
    let batch = match args.batch {
        true => Some(Arc::new(HostBatch {
            pending: Mutex::new((BatchWriter::new(TORQUE_BATCH), BatchWriter::new(SHARED_BATCH))),
            publisher: bus.publisher(&keys::host_torque(&p, &args.id), Some(TORQUE_BATCH.schema)).await?,
            shared: bus.publisher(&keys::host_shared(&p, &args.id), Some(SHARED_BATCH.schema)).await?,
            errors: Throttle::new(),
        })),
        false => None,
    };
    let mut nodes = Vec::with_capacity(robots.len());
    for &robot in &robots {
        let id = robot.get();
        nodes.push(Arc::new(Node {
            batch: batch.clone(),
            machine: Mutex::new(AgentMachine::new(&s, robot, cfg)),
            torque: bus.publisher(&keys::torque(&p, id), Some(TorqueCommand::SCHEMA)).await?,
            // The brake goes on the torque key too (the drive's one command channel, in order).
            brake: bus.publisher(&keys::torque(&p, id), Some(BrakeCommand::SCHEMA)).await?,
            shared: bus.publisher(&keys::shared(&p, id), Some(SharedData::SCHEMA)).await?,
            checkpoint: bus.publisher(&keys::checkpoint(&p, id), None).await?,
            malformed: Throttle::new(),
            publish_errors: Throttle::new(),
            refused: Throttle::new(),
        }));
    }
    let nodes = Arc::new(nodes);

    // Joining a run under way: the simulator is alive and past tick 0 (at a first start it
    // waits for every agent at tick 0).
    let sim_alive = bus
        .alive_tokens(&keys::alive(&p, keys::role::SIMULATOR, 0), Duration::from_secs(2))
        .await
        .is_ok_and(|t| !t.is_empty());
    let under_way = sim_alive
        && bus.get(&keys::sim_state(&p), None, Duration::from_secs(2)).await.is_ok_and(|replies| {
            replies
                .iter()
                .filter(|r| r.ok)
                .filter_map(|r| decode_json::<SimState>(&r.payload).ok())
                .any(|st| st.tick > 0 || st.done)
        });
    if under_way {
        tracing::info!(robots = %args.id, "the simulator is running: joining the run under way");
        for (node, &robot) in nodes.iter().zip(&robots) {
            node.lock().rejoin();
            if args.recover == Recovery::Checkpoint {
                recover(&bus, node, robot, s.sim.ticks as u64).await;
            }
        }
    }
    let (watch_nodes, pfx, who) = (nodes.clone(), p.clone(), args.id.to_string());
    let relay_gone = match mode {
        formation_bus::Mode::Lockstep => "the relay is gone: lockstep ticks run with the data held",
        formation_bus::Mode::Realtime => "the relay is gone: the neighbours' data held ages out (neighbour timeout)",
    };
    let sim_gone = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let _services = bus
        .watch_alive(&keys::alive_services(&p), formation_bus::token_loss_grace(mode), move |s| {
            use std::sync::atomic::Ordering::Relaxed;
            if s.key == keys::alive(&pfx, keys::role::CHAOS, 0) {
                if !s.put {
                    // Also at every normal end (the fleet stops): information, not a warning.
                    tracing::info!(robots = %who, "{relay_gone}");
                }
                for node in watch_nodes.iter() {
                    node.lock().set_relay_alive(s.put);
                    node.drive(Instant::now());
                }
                watch_nodes[0].flush();
            } else if s.key == keys::alive(&pfx, keys::role::SIMULATOR, 0) {
                if !s.put {
                    sim_gone.store(true, Relaxed);
                } else if sim_gone.swap(false, Relaxed) {
                    tracing::warn!(robots = %who, "the simulator is back (the connection was lost): rejoining");
                    for node in watch_nodes.iter() {
                        node.lock().rejoin();
                    }
                }
            }
        })
        .await?;
    let mut subs = Vec::with_capacity(2 * robots.len() + 1);
    for (node, &robot) in nodes.iter().zip(&robots) {
        let id = robot.get();
        subs.push(
            subscribe(&bus, &keys::sensor(&p, id), node.clone(), move |sample| {
                let m = SensorSample::decode(&sample.payload)?;
                if m.robot != robot {
                    return Err(DecodeError::Range {
                        field: "robot",
                        reason: format!("{} on robot {id}'s key", m.robot),
                    });
                }
                Ok(Event::Sensor(m, sample.clock_age_s()))
            })
            .await?,
        );
        subs.push(
            subscribe(&bus, &keys::inbox(&p, id), node.clone(), move |sample| {
                let bd = Bundle::decode(&sample.payload, n)?;
                if bd.to != robot {
                    return Err(DecodeError::Range {
                        field: "to",
                        reason: format!("bundle for {} on robot {id}'s inbox", bd.to),
                    });
                }
                Ok(Event::Inbox(bd))
            })
            .await?,
        );
    }
    // The host's batches (only with --batch: the simulator and the relay send batches only to
    // the hosts `fleet up` names; unbatched, the router's access control has no rule for these
    // keys, and a subscription it refused made it log `ERROR Unknown subscriber` when the
    // agent closed, issue 31).
    if args.batch {
        // The host's batches (the simulator's samples, the relay's bundles), whichever robots of
        // the host they hold: every entry is checked as on its robot's own key, then each goes to
        // its robot's machine and the commands of the whole batch go out together.
        let mut slot = vec![None; n + 1];
        for (k, r) in robots.iter().enumerate() {
            slot[r.get()] = Some(k);
        }
        let (slot, host) = (Arc::new(slot), args.id.to_string());
        let (bn, bs, bh) = (nodes.clone(), slot.clone(), host.clone());
        subs.push(
            subscribe_batch(&bus, &keys::host_sensor(&p, &args.id), nodes.clone(), move |sample| {
                let entries = batch::entries(&sample.payload, SENSOR_BATCH)?;
                let of = |e: &[u8]| -> Result<(usize, SensorSample), DecodeError> {
                    let m = SensorSample::decode(e)?;
                    match bs.get(m.robot.get()).copied().flatten() {
                        Some(k) => Ok((k, m)),
                        None => Err(DecodeError::Range {
                            field: "robot",
                            reason: format!("{} in host {bh}'s batch", m.robot),
                        }),
                    }
                };
                for e in entries {
                    of(e)?;
                }
                let age = sample.clock_age_s();
                for e in entries {
                    let (k, m) = of(e)?;
                    bn[k].on_event(Event::Sensor(m, age));
                }
                Ok(())
            })
            .await?,
        );
        let (bn, bs) = (nodes.clone(), slot.clone());
        subs.push(
            subscribe_batch(&bus, &keys::host_inbox(&p, &args.id), nodes.clone(), move |sample| {
                let mut got = Vec::new();
                for e in batch::entries(&sample.payload, BUNDLE_BATCH)? {
                    let bd = Bundle::decode(e, n)?;
                    match bs.get(bd.to.get()).copied().flatten() {
                        Some(k) => got.push((k, bd)),
                        None => {
                            return Err(DecodeError::Range {
                                field: "to",
                                reason: format!("bundle for {} in host {host}'s batch", bd.to),
                            });
                        }
                    }
                }
                for (k, bd) in got {
                    bn[k].on_event(Event::Inbox(bd));
                }
                Ok(())
            })
            .await?,
        );
    }
    // One subscription to the schedule for every robot of the host.
    let sched_nodes = nodes.clone();
    let _schedule = bus
        .subscribe(&keys::tender_schedule(&p), move |sample| match decode_json::<TenderState>(&sample.payload) {
            Ok(st) => {
                for node in sched_nodes.iter() {
                    node.on_event(Event::Schedule(Box::new(st.clone())));
                }
                sched_nodes[0].flush();
            }
            Err(e) => {
                if let Some(c) = sched_nodes[0].malformed.hit() {
                    tracing::warn!(key = %sample.key, err = %e, dropped = c, "dropped malformed sample");
                }
            }
        })
        .await?;

    let wait = Duration::from_secs_f64(args.wait_s);
    bus.wait_alive(&[keys::alive(&p, keys::role::CHAOS, 0), keys::alive(&p, keys::role::TENDER, 0)], wait, &shutdown)
        .await
        .context("waiting for the relay and the tender-service")?;
    let tender: TenderState = bus.get_json(&keys::tender_state(&p), wait, &shutdown).await?;
    for node in nodes.iter() {
        node.on_event(Event::Schedule(Box::new(tender.clone())));
    }
    nodes[0].flush();

    let tasks = Tasks::new(shutdown.child_token());
    let mut served = Vec::with_capacity(2 * robots.len());
    for (node, &robot) in nodes.iter().zip(&robots) {
        let (st, stray) = (node.clone(), bus.stray());
        served.push(
            formation_bus::serve_json(&bus, &keys::agent_state(&p, robot.get()), &tasks, move || {
                let mut state = st.lock().state();
                state.counters.dropped_malformed += st.malformed.count();
                state.counters.stray = stray.total();
                Some(state)
            })
            .await?,
        );
    }
    let mut tokens = Vec::with_capacity(robots.len());
    for &robot in &robots {
        tokens.push(bus.token(&keys::alive(&p, keys::role::AGENT, robot.get())).await?);
    }
    tracing::info!(robots = %args.id, mode = mode.as_str(), "agent ready");

    // The control law runs inside the Zenoh callbacks (lowest latency: no thread hop); this
    // watchdog only releases a lockstep tick whose neighbour data did not come in time and, in
    // real time, commands the brake of a robot whose measurement went stale.
    // 10 ms is fine-grained enough against a deadline of seconds, and keeps eight agents from
    // waking a 2-core machine thousands of times a second.
    let mut watchdog = tokio::time::interval(Duration::from_millis(10));
    let mut behind = Behind::default();
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = watchdog.tick() => {
                let now = Instant::now();
                for node in nodes.iter() {
                    node.drive(now);
                }
                nodes[0].flush();
                if behind.should_ask(&nodes, now) {
                    rejoin_if_behind(&bus, &nodes, &robots, args.recover, s.sim.ticks as u64).await;
                }
            }
        }
    }
    drop((tokens, served, subs));
    tasks.shutdown(Duration::from_secs(2)).await;
    bus.close().await;
    Ok(())
}

/// Resumes the machine from the newest checkpoint of `robot` the simulator holds, if there is
/// a valid one (else the agent starts cold, and says so).
/// When to ask the simulator whether the run left this host behind: samples are being refused
/// as implausible (the sign of a process paused past Zenoh's lease: its session was dropped
/// and came back without it seeing the simulator go), at most once a second.
#[derive(Default)]
struct Behind {
    refused: u64,
    asked: Option<Instant>,
}

impl Behind {
    fn should_ask(&mut self, nodes: &[Arc<Node>], now: Instant) -> bool {
        let refused: u64 = nodes.iter().map(|n| n.lock().counters().implausible_sensor).sum();
        let due = self.asked.is_none_or(|t| now.saturating_duration_since(t) >= Duration::from_secs(1));
        if refused > self.refused && due {
            self.refused = refused;
            self.asked = Some(now);
            return true;
        }
        false
    }
}

/// Asks `sim/state` for the run's tick and makes every robot of the host that the run left
/// behind ([`AgentMachine::lost_the_run`]) rejoin it (from its checkpoint under
/// `--recover checkpoint`), as a restarted agent does. A forged sample far ahead cannot do
/// this: only the simulator's answer counts.
async fn rejoin_if_behind(bus: &Bus, nodes: &[Arc<Node>], robots: &[RobotId], recovery: Recovery, ticks: u64) {
    let Ok(replies) = bus.get(&keys::sim_state(bus.prefix()), None, Duration::from_secs(2)).await else {
        return;
    };
    let Some(run) = replies
        .iter()
        .filter(|r| r.ok)
        .filter_map(|r| decode_json::<SimState>(&r.payload).ok())
        .map(|st| st.tick)
        .max()
    else {
        return;
    };
    for (node, &robot) in nodes.iter().zip(robots) {
        let at = {
            let mut m = node.lock();
            if !m.lost_the_run(run) {
                continue;
            }
            m.rejoin();
            m.state().tick
        };
        tracing::warn!(
            robot = robot.get(),
            at,
            run,
            "the run is at tick {run}, this robot's controller at {at}: its connection was lost (paused past the lease?): rejoining"
        );
        if recovery == Recovery::Checkpoint {
            recover(bus, node, robot, ticks).await;
        }
    }
}

async fn recover(bus: &Bus, node: &Node, robot: RobotId, ticks: u64) {
    let key = keys::checkpoint(bus.prefix(), robot.get());
    let replies = match bus.get(&key, None, Duration::from_secs(2)).await {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!(err = %e, "asking for a checkpoint failed: starting cold");
            return;
        }
    };
    let found = replies.iter().filter(|r| r.ok).find_map(|r| {
        match decode_json::<Checkpoint>(&r.payload).and_then(|c| c.check(robot, ticks).map(|()| c)) {
            Ok(c) => Some(c),
            Err(e) => {
                tracing::warn!(err = %e, "ignoring an invalid checkpoint");
                None
            }
        }
    });
    match found {
        Some(c) => {
            node.lock().restore(&c);
            tracing::info!(
                robot = robot.get(),
                tick = c.tick,
                theta_hat_norm = c.theta_hat.iter().map(|x| x * x).sum::<f64>().sqrt(),
                "resuming from the checkpoint"
            );
        }
        None => tracing::warn!(robot = robot.get(), "no checkpoint held: starting cold (θ̂(0), s̄ = 0)"),
    }
}

async fn subscribe<F>(bus: &Bus, key: &str, node: Arc<Node>, decode: F) -> Result<formation_bus::WatchedSub>
where
    F: Fn(&formation_bus::Incoming) -> Result<Event, DecodeError> + Send + Sync + 'static,
{
    Ok(bus
        .subscribe(key, move |sample| match decode(&sample) {
            Ok(ev) => {
                node.on_event(ev);
                node.flush();
            }
            Err(e) => {
                if let Some(c) = node.malformed.hit() {
                    tracing::warn!(key = %sample.key, err = %e, dropped = c, "dropped malformed sample");
                }
            }
        })
        .await?)
}

/// Subscribes to a host batch key: `handle` checks the whole batch and hands each entry to
/// its robot's node; then the host's commands go out (a refused batch is counted on the
/// host's first robot, and reaches no machine).
async fn subscribe_batch<F>(
    bus: &Bus,
    key: &str,
    nodes: Arc<Vec<Arc<Node>>>,
    handle: F,
) -> Result<formation_bus::WatchedSub>
where
    F: Fn(&formation_bus::Incoming) -> Result<(), DecodeError> + Send + Sync + 'static,
{
    Ok(bus
        .subscribe(key, move |sample| {
            match handle(&sample) {
                Ok(()) => {}
                Err(e) => {
                    if let Some(c) = nodes[0].malformed.hit() {
                        tracing::warn!(key = %sample.key, err = %e, dropped = c, "dropped malformed batch");
                    }
                }
            }
            nodes[0].flush();
        })
        .await?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use formation_bus::{Mode, ToArgs};

    #[test]
    fn a_host_round_trips_through_to_args() {
        let host =
            Args::host(BusArgs::client("tcp/127.0.0.1:7447", "p1"), "s.toml".into(), vec![5, 6, 7], Mode::Lockstep);
        let argv = std::iter::once("agent".to_string()).chain(host.to_args());
        assert_eq!(Args::try_parse_from(argv).unwrap(), host);
    }

    #[test]
    fn flags_round_trip_through_to_args() {
        let mut a =
            Args::new(BusArgs::client("tcp/127.0.0.1:7447", "p1"), "s.toml".into(), 3, formation_bus::Mode::Realtime);
        a.neighbour_timeout_s = Some(0.25);
        (a.checkpoint_every, a.recover, a.rate, a.batch) = (Some(3), Recovery::Cold, 2.5, true);
        let argv = std::iter::once("agent".to_string()).chain(a.to_args());
        assert_eq!(Args::try_parse_from(argv).unwrap(), a);
        let d = Args::try_parse_from(["agent", "--id", "3", "--scenario", "s.toml"]).unwrap();
        assert_eq!(
            Args::new(BusArgs::default(), "s.toml".into(), 3, formation_bus::Mode::Lockstep),
            d,
            "defaults agree"
        );
    }
}
