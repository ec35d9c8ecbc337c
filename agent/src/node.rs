//! One robot's controller as a process: a thin driver of
//! [`formation_core::protocol::AgentMachine`], the agent's whole protocol (the same code the
//! in-process twin runs; its module doc gives the order of one tick). This file only decodes
//! what arrives (sensor samples, the relay's bundles, the tender schedule), feeds it to the
//! machine inside the Zenoh callback (no thread hop), publishes what the machine emits, serves
//! the state queryable and releases a lockstep tick whose bundle is late (a 10 ms watchdog).

use anyhow::{Context, Result, bail};
use formation_bus::{Bus, BusArgs, CancellationToken, ModeArgs, Publisher, SessionMode, Tasks, Throttle};
use formation_core::RobotId;
use formation_core::messages::agent_to_agent::{Bundle, SharedData};
use formation_core::messages::agent_to_sim::TorqueCommand;
use formation_core::messages::codec::decode_json;
use formation_core::messages::sim_to_agent::SensorSample;
use formation_core::messages::tender::TenderState;
use formation_core::messages::{DecodeError, WireMessage, keys};
use formation_core::protocol::{AgentMachine, MachineConfig, Output, Schedule};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Default of `--neighbour-wait-ms`.
pub const NEIGHBOUR_WAIT_MS: f64 = 2000.0;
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
    /// Robot number (1-based).
    #[arg(long)]
    pub id: usize,
    /// Scenario file (the agent reads only its own robot: h_i, gains, θ̂_i(0), and the timing).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Timing mode.
    #[command(flatten)]
    pub timing: ModeArgs,
    /// Lockstep: how long to wait for the in-neighbours' data of tick k-1 (ms).
    #[arg(long, default_value_t = NEIGHBOUR_WAIT_MS, value_parser = formation_bus::positive)]
    pub neighbour_wait_ms: f64,
    /// Stop using a neighbour whose newest data is older than this (sim seconds); default:
    /// the scenario's `simulation.neighbour_timeout_s` (0.5 s unless set).
    #[arg(long, value_parser = formation_bus::positive)]
    pub neighbour_timeout_s: Option<f64>,
    /// How long to wait for the relay and the tender-service at start-up (s).
    #[arg(long, default_value_t = WAIT_S, value_parser = formation_bus::positive)]
    pub wait_s: f64,
}

impl Args {
    /// Robot `id` of `scenario` on `bus` in `mode`, every other flag at its default.
    pub fn new(bus: BusArgs, scenario: PathBuf, id: usize, mode: formation_bus::Mode) -> Self {
        Self {
            bus,
            id,
            scenario,
            timing: ModeArgs { mode },
            neighbour_wait_ms: NEIGHBOUR_WAIT_MS,
            neighbour_timeout_s: None,
            wait_s: WAIT_S,
        }
    }
}

impl formation_bus::ToArgs for Args {
    fn to_args(&self) -> Vec<String> {
        use formation_bus::{push_flag, push_opt};
        let mut a = self.bus.to_args();
        push_flag(&mut a, "id", self.id);
        push_flag(&mut a, "scenario", self.scenario.display());
        a.extend(self.timing.to_args());
        push_flag(&mut a, "neighbour-wait-ms", self.neighbour_wait_ms);
        push_opt(&mut a, "neighbour-timeout-s", self.neighbour_timeout_s);
        push_flag(&mut a, "wait-s", self.wait_s);
        a
    }
}

enum Event {
    Sensor(SensorSample),
    Inbox(Bundle),
    Schedule(Box<TenderState>),
}

/// Runs the agent until shutdown.
pub async fn run(args: Args, shutdown: CancellationToken) -> Result<()> {
    let s = formation_bus::load_scenario(&args.scenario)?;
    let n = s.len();
    let Some(robot) = RobotId::checked(args.id, n) else {
        bail!("--id {}: the scenario has robots 1..={n}", args.id);
    };
    let timeout_s = args.neighbour_timeout_s.unwrap_or(s.sim.neighbour_timeout);
    if !(timeout_s.is_finite() && timeout_s > 0.0) {
        bail!("--neighbour-timeout-s {timeout_s}: must be a positive number of seconds");
    }
    let id = robot.get();
    let mode = args.timing.mode();
    let mut bus = Bus::open(&args.bus, SessionMode::Client).await?;
    bus.set_express(false);
    bus.set_droppable(mode == formation_bus::Mode::Realtime);
    let p = bus.prefix().to_string();
    let cfg = MachineConfig { mode, wait: Duration::from_secs_f64(args.neighbour_wait_ms * 1e-3), timeout_s };
    let node = Arc::new(Node {
        machine: Mutex::new(AgentMachine::new(&s, robot, cfg)),
        torque: bus.publisher(&keys::torque(&p, id), Some(TorqueCommand::SCHEMA)).await?,
        shared: bus.publisher(&keys::shared(&p, id), Some(SharedData::SCHEMA)).await?,
        malformed: Throttle::new(),
        publish_errors: Throttle::new(),
        refused: Throttle::new(),
    });

    let _sensor = subscribe(&bus, &keys::sensor(&p, id), node.clone(), move |b| {
        let m = SensorSample::decode(b)?;
        if m.robot != robot {
            return Err(DecodeError::Range { field: "robot", reason: format!("{} on robot {id}'s key", m.robot) });
        }
        Ok(Event::Sensor(m))
    })
    .await?;
    let _inbox = subscribe(&bus, &keys::inbox(&p, id), node.clone(), move |b| {
        let bd = Bundle::decode(b, n)?;
        if bd.to != robot {
            return Err(DecodeError::Range {
                field: "to",
                reason: format!("bundle for {} on robot {id}'s inbox", bd.to),
            });
        }
        Ok(Event::Inbox(bd))
    })
    .await?;
    let _schedule = subscribe(&bus, &keys::tender_schedule(&p), node.clone(), |b| {
        Ok(Event::Schedule(Box::new(decode_json::<TenderState>(b)?)))
    })
    .await?;

    let wait = Duration::from_secs_f64(args.wait_s);
    bus.wait_alive(&[keys::alive(&p, keys::role::CHAOS, 0), keys::alive(&p, keys::role::TENDER, 0)], wait, &shutdown)
        .await
        .context("waiting for the relay and the tender-service")?;
    let tender: TenderState = bus.get_json(&keys::tender_state(&p), wait, &shutdown).await?;
    node.on_event(Event::Schedule(Box::new(tender)));

    let tasks = Tasks::new(shutdown.child_token());
    let (st, stray) = (node.clone(), bus.stray());
    let _state_q = formation_bus::serve_json(&bus, &keys::agent_state(&p, id), &tasks, move || {
        let mut state = st.lock().state();
        state.counters.dropped_malformed += st.malformed.count();
        state.counters.stray = stray.total();
        Some(state)
    })
    .await?;
    let _token = bus.token(&keys::alive(&p, keys::role::AGENT, id)).await?;
    tracing::info!(robot = id, mode = mode.as_str(), "agent ready");

    // The control law runs inside the Zenoh callbacks (lowest latency: no thread hop); this
    // watchdog only releases a lockstep tick whose neighbour data did not come in time.
    // 10 ms is fine-grained enough against a deadline of seconds, and keeps eight agents from
    // waking a 2-core machine thousands of times a second.
    let mut watchdog = tokio::time::interval(Duration::from_millis(10));
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = watchdog.tick() => node.drive(Instant::now()),
        }
    }
    tasks.shutdown(Duration::from_secs(2)).await;
    bus.close().await;
    Ok(())
}

/// The machine and where its outputs go.
struct Node {
    machine: Mutex<AgentMachine>,
    torque: Publisher,
    shared: Publisher,
    malformed: Throttle,
    publish_errors: Throttle,
    refused: Throttle,
}

impl Node {
    fn lock(&self) -> std::sync::MutexGuard<'_, AgentMachine> {
        // A panic inside the law would poison the lock; the state is still consistent enough
        // to keep serving (and the panic was logged), so recover the guard.
        self.machine.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn on_event(&self, ev: Event) {
        let now = Instant::now();
        let mut m = self.lock();
        match ev {
            Event::Sensor(sample) => m.on_sensor(sample, now),
            Event::Inbox(b) => m.on_bundle(b),
            Event::Schedule(st) => match m.on_schedule(&st) {
                Schedule::Installed(version) => {
                    tracing::info!(robot = m.step().id().get(), version, "tender schedule installed")
                }
                Schedule::Invalid(e) => tracing::warn!(err = %e, "ignoring an invalid tender schedule"),
                Schedule::Old => {}
            },
        }
        self.poll(&mut m, now);
    }

    fn drive(&self, now: Instant) {
        let mut m = self.lock();
        self.poll(&mut m, now);
    }

    fn poll(&self, m: &mut AgentMachine, now: Instant) {
        let robot = m.step().id().get();
        m.poll(now, &mut |o| match o {
            Output::Shared(d) => self.publish(&self.shared, d.encode()),
            Output::Torque(c) => self.publish(&self.torque, c.encode()),
            Output::LateBundle { tick } => {
                tracing::warn!(robot, tick, "the relay's bundle for this tick missing at the deadline")
            }
            Output::Refused { tick, why, count } => {
                if self.refused.hit().is_some() {
                    tracing::warn!(robot, tick, refused = count, "{why}: holding the previous torque");
                }
            }
        });
    }

    fn publish(&self, to: &Publisher, bytes: Vec<u8>) {
        if let Err(e) = to.put_blocking(bytes)
            && let Some(c) = self.publish_errors.hit()
        {
            tracing::warn!(key = to.key(), err = %e, errors = c, "publishing failed");
        }
    }
}

async fn subscribe<F>(bus: &Bus, key: &str, node: Arc<Node>, decode: F) -> Result<formation_bus::WatchedSub>
where
    F: Fn(&[u8]) -> Result<Event, DecodeError> + Send + Sync + 'static,
{
    Ok(bus
        .subscribe(key, move |sample| match decode(&sample.payload) {
            Ok(ev) => node.on_event(ev),
            Err(e) => {
                if let Some(c) = node.malformed.hit() {
                    tracing::warn!(key = %sample.key, err = %e, dropped = c, "dropped malformed sample");
                }
            }
        })
        .await?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use formation_bus::ToArgs;

    #[test]
    fn flags_round_trip_through_to_args() {
        let mut a =
            Args::new(BusArgs::client("tcp/127.0.0.1:7447", "p1"), "s.toml".into(), 3, formation_bus::Mode::Realtime);
        a.neighbour_timeout_s = Some(0.25);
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
