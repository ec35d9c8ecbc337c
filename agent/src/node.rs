//! One robot's controller as a process. It knows only its own sensor data, what the relay
//! forwards from its in-neighbours, and what the tender-service says; its law is
//! [`formation_core::control::AgentController`], the same code the in-process simulator runs.
//!
//! Per sensor sample of tick k (t_k = k·T_c):
//! 1. publish its shared data (r̄, dr̄, s̄)(t_k) to the relay;
//! 2. lockstep: wait (bounded by `--neighbour-wait-ms`) until it holds every in-neighbour's data
//!    of tick k-1 (tick 0 at k = 0), then use exactly that; realtime: use the newest data held;
//! 3. drop from the sums a neighbour whose newest data is older than `--neighbour-timeout-s`
//!    of sim time (its last value is held until then);
//! 4. run the law once, publish τ_i for tick k. At the final tick (T) it reports b and ‖θ̂‖
//!    with τ = 0 and does not adapt, so the recorded final state matches the in-process run.

use crate::neighbours::{Accept, Neighbours};
use anyhow::{Context, Result, bail};
use formation_bus::{Bus, BusArgs, CancellationToken, Publisher, SessionMode};
use formation_core::control::{AgentController, Measurement, NeighbourData, Reference};
use formation_core::messages::agent_to_agent::{Forwarded, InNeighbours, SharedData};
use formation_core::messages::agent_to_sim::TorqueCommand;
use formation_core::messages::codec::decode_json;
use formation_core::messages::sim_to_agent::SensorSample;
use formation_core::messages::state::{AgentState, Counters, Mode, NeighbourView};
use formation_core::messages::tender::TenderState;
use formation_core::messages::{DecodeError, WireMessage, keys};
use formation_core::scenario::{Scenario, Tracking, validate_tracking};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Flags of the `agent` process.
#[derive(Debug, clap::Parser)]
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
    /// Timing mode (must match the simulator's).
    #[arg(long, default_value = "lockstep", value_parser = ["lockstep", "realtime"])]
    pub mode: String,
    /// Lockstep: how long to wait for the in-neighbours' data of tick k-1 (ms).
    #[arg(long, default_value_t = 2000.0)]
    pub neighbour_wait_ms: f64,
    /// Stop using a neighbour whose newest data is older than this (sim seconds).
    #[arg(long, default_value_t = 0.5)]
    pub neighbour_timeout_s: f64,
    /// How long to wait for the relay and the tender-service at start-up (s).
    #[arg(long, default_value_t = 60.0)]
    pub wait_s: f64,
}

enum Event {
    Sensor(SensorSample),
    Inbox(Forwarded),
    Table(InNeighbours),
    Schedule(Box<TenderState>),
}

#[derive(Default)]
struct Atomics {
    dropped_malformed: AtomicU64,
}

/// Runs the agent until shutdown.
pub async fn run(args: Args, shutdown: CancellationToken) -> Result<()> {
    let text =
        std::fs::read_to_string(&args.scenario).with_context(|| format!("reading {}", args.scenario.display()))?;
    let s = Scenario::from_toml(&text).with_context(|| format!("invalid scenario {}", args.scenario.display()))?;
    let n = s.len();
    if !(1..=n).contains(&args.id) {
        bail!("--id {}: the scenario has robots 1..={n}", args.id);
    }
    if !(args.neighbour_timeout_s.is_finite() && args.neighbour_timeout_s > 0.0) {
        bail!("--neighbour-timeout-s {}: must be positive", args.neighbour_timeout_s);
    }
    let id = args.id;
    let mode = if args.mode == "realtime" { Mode::Realtime } else { Mode::Lockstep };
    let bus = Bus::open(&args.bus, SessionMode::Client).await?;
    let p = bus.prefix().to_string();
    let atomics = Arc::new(Atomics::default());
    let (tx, rx) = std::sync::mpsc::channel::<Event>();

    let _sensor = subscribe(&bus, &keys::sensor(&p, id), tx.clone(), atomics.clone(), move |b| {
        let m = SensorSample::decode(b)?;
        if m.robot != id {
            return Err(DecodeError::Range { field: "robot", reason: format!("{} on robot {id}'s key", m.robot) });
        }
        Ok(Event::Sensor(m))
    })
    .await?;
    let _inbox = subscribe(&bus, &keys::inbox(&p, id), tx.clone(), atomics.clone(), move |b| {
        let f = Forwarded::decode(b)?;
        if f.to != id || f.from > n {
            return Err(DecodeError::Range {
                field: "to/from",
                reason: format!("{} -> {} on robot {id}'s inbox", f.from, f.to),
            });
        }
        Ok(Event::Inbox(f))
    })
    .await?;
    let _table = subscribe(&bus, &keys::agent_topology(&p, id), tx.clone(), atomics.clone(), move |b| {
        let t: InNeighbours = decode_json(b)?;
        t.validate(n)?;
        if t.robot != id {
            return Err(DecodeError::Range { field: "robot", reason: format!("table for {}", t.robot) });
        }
        Ok(Event::Table(t))
    })
    .await?;
    let _schedule = subscribe(&bus, &keys::tender_schedule(&p), tx.clone(), atomics.clone(), |b| {
        Ok(Event::Schedule(Box::new(decode_json::<TenderState>(b)?)))
    })
    .await?;

    let wait = Duration::from_secs_f64(args.wait_s);
    bus.wait_alive(&[keys::alive(&p, keys::role::CHAOS, 0), keys::alive(&p, keys::role::TENDER, 0)], wait, &shutdown)
        .await
        .context("waiting for the relay and the tender-service")?;
    let tables: Vec<InNeighbours> = bus.get_json(&keys::chaos_topology(&p, id), wait, &shutdown).await?;
    for t in tables {
        t.validate(n).context("topology table from the relay")?;
        let _ = tx.send(Event::Table(t));
    }
    let tender: TenderState = bus.get_json(&keys::tender_state(&p), wait, &shutdown).await?;
    let _ = tx.send(Event::Schedule(Box::new(tender)));

    let torque = bus.publisher(&keys::torque(&p, id), Some(TorqueCommand::SCHEMA)).await?;
    let shared = bus.publisher(&keys::shared(&p, id), Some(SharedData::SCHEMA)).await?;
    let robot = &s.robots[id - 1];
    let snapshot = Arc::new(Mutex::new(AgentState {
        id,
        t: 0.0,
        tick: 0,
        mode,
        q: robot.q0.into(),
        dq: robot.dq0.into(),
        s: [0.0; 2],
        epsilon: [0.0; 2],
        xi: [0.0; 2],
        theta_hat: robot.theta_hat0.as_slice().try_into().expect("θ̂ has 5 entries"),
        tau: [0.0; 2],
        b: 0.0,
        topology_version: 0,
        neighbors: Vec::new(),
        counters: Counters::default(),
    }));
    let (_q, mut queries) = bus.queryable(&keys::agent_state(&p, id)).await?;
    let (snap, at) = (snapshot.clone(), atomics.clone());
    tokio::spawn(async move {
        while let Some(q) = queries.recv().await {
            let st = snap.lock().map(|g| {
                let mut st = g.clone();
                st.counters.dropped_malformed = at.dropped_malformed.load(Ordering::Relaxed);
                st
            });
            let r = match st.ok() {
                Some(st) => q.reply_json(&st).await,
                None => q.reply_error("state unavailable").await,
            };
            if let Err(e) = r {
                tracing::warn!(err = %e, "replying to a state query");
            }
        }
    });
    let _token = bus.token(&keys::alive(&p, keys::role::AGENT, id)).await?;
    tracing::info!(robot = id, mode = mode.as_str(), "agent ready");

    let ctl = AgentController::new(robot.h, robot.gains, s.protocol, robot.theta_hat0);
    let cfg = LoopConfig {
        id,
        n,
        mode,
        period: s.sim.control_period,
        ticks: s.sim.ticks as u64,
        horizon: s.sim.horizon,
        wait: Duration::from_secs_f64(args.neighbour_wait_ms * 1e-3),
        timeout_s: args.neighbour_timeout_s,
    };
    let (done_tx, done_rx) = tokio::sync::oneshot::channel();
    let sd = shutdown.clone();
    std::thread::Builder::new()
        .name(format!("agent-{id}"))
        .spawn(move || {
            let r = Loop::new(cfg, ctl).run(&rx, &torque, &shared, &snapshot, &sd);
            let _ = done_tx.send(r);
        })
        .context("starting the control thread")?;
    let r = done_rx.await.context("the control thread ended without a result")?;
    bus.close().await;
    r
}

async fn subscribe<F>(
    bus: &Bus,
    key: &str,
    tx: Sender<Event>,
    at: Arc<Atomics>,
    decode: F,
) -> Result<formation_bus::WatchedSub>
where
    F: Fn(&[u8]) -> Result<Event, DecodeError> + Send + Sync + 'static,
{
    let tx = Mutex::new(tx);
    Ok(bus
        .subscribe(key, move |sample| match decode(&sample.payload) {
            Ok(ev) => {
                if let Ok(tx) = tx.lock() {
                    let _ = tx.send(ev);
                }
            }
            Err(e) => {
                let c = at.dropped_malformed.fetch_add(1, Ordering::Relaxed);
                if c < 10 || c.is_power_of_two() {
                    tracing::warn!(key = %sample.key, err = %e, dropped = c + 1, "dropped malformed sample");
                }
            }
        })
        .await?)
}

struct LoopConfig {
    id: usize,
    n: usize,
    mode: Mode,
    period: f64,
    ticks: u64,
    horizon: f64,
    wait: Duration,
    timeout_s: f64,
}

struct Loop {
    cfg: LoopConfig,
    ctl: AgentController,
    nb: Neighbours,
    tracking: Option<Tracking>,
    tender_version: Option<u64>,
    last_tick: Option<u64>,
    counters: Counters,
    torque_seq: u64,
    pending: std::collections::VecDeque<SensorSample>,
    used: Vec<(f64, NeighbourData)>,
}

impl Loop {
    fn new(cfg: LoopConfig, ctl: AgentController) -> Self {
        let n = cfg.n;
        Self {
            cfg,
            ctl,
            nb: Neighbours::new(n),
            tracking: None,
            tender_version: None,
            last_tick: None,
            counters: Counters::default(),
            torque_seq: 0,
            pending: Default::default(),
            used: Vec::with_capacity(n),
        }
    }

    fn handle(&mut self, ev: Event) {
        match ev {
            Event::Sensor(m) => self.pending.push_back(m),
            Event::Inbox(f) => match self.nb.accept(&f) {
                Accept::Ok => self.counters.received += 1,
                Accept::Duplicate => self.counters.duplicates += 1,
                Accept::Stale => self.counters.stale += 1,
            },
            Event::Table(t) => {
                if self.nb.set_table(t) {
                    tracing::debug!(robot = self.cfg.id, "topology table installed");
                }
            }
            Event::Schedule(st) => self.set_schedule(*st),
        }
    }

    fn set_schedule(&mut self, st: TenderState) {
        if self.tender_version.is_some_and(|v| st.version <= v) {
            return;
        }
        let tracking = match &st.tracking {
            None => None,
            Some(tf) => match validate_tracking(tf, self.cfg.n, self.cfg.horizon) {
                Ok(t) => Some(t),
                Err(e) => {
                    tracing::warn!(err = %e, "ignoring an invalid tender schedule");
                    self.counters.dropped_malformed += 1;
                    return;
                }
            },
        };
        tracing::info!(robot = self.cfg.id, version = st.version, "tender schedule installed");
        self.tracking = tracking;
        self.tender_version = Some(st.version);
    }

    fn reference(&self, t: f64) -> Reference {
        match &self.tracking {
            None => Reference::default(),
            Some(tr) => {
                let j = tr.signal.sample(t);
                Reference { b: tr.tenders.b(self.cfg.id - 1, t), j: j.j, dj: j.dj, ddj: j.ddj }
            }
        }
    }

    fn run(
        mut self,
        rx: &Receiver<Event>,
        torque: &Publisher,
        shared: &Publisher,
        snapshot: &Mutex<AgentState>,
        shutdown: &CancellationToken,
    ) -> Result<()> {
        loop {
            if shutdown.is_cancelled() {
                return Ok(());
            }
            let Some(m) = self.pending.pop_front() else {
                match rx.recv_timeout(Duration::from_millis(100)) {
                    Ok(ev) => self.handle(ev),
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => bail!("input channel closed"),
                }
                continue;
            };
            if self.last_tick.is_some_and(|k| m.tick <= k) || m.tick > self.cfg.ticks {
                self.counters.stale += 1;
                continue;
            }
            self.last_tick = Some(m.tick);
            self.tick(m, rx, torque, shared, snapshot, shutdown)?;
        }
    }

    fn tick(
        &mut self,
        m: SensorSample,
        rx: &Receiver<Event>,
        torque: &Publisher,
        shared: &Publisher,
        snapshot: &Mutex<AgentState>,
        shutdown: &CancellationToken,
    ) -> Result<()> {
        let k = m.tick;
        // The same t_k as the in-process run (not the float in the message).
        let t = k as f64 * self.cfg.period;
        let meas = Measurement { q: m.q, dq: m.dq };
        let r = self.reference(t);
        let own = self.ctl.share(&meas, &r);
        shared.put_blocking(SharedData { robot: self.cfg.id, tick: k, seq: k, data: own }.encode())?;
        if k == self.cfg.ticks {
            let msg = TorqueCommand {
                robot: self.cfg.id,
                tick: k,
                seq: self.next_seq(),
                tau: nalgebra::Vector2::zeros(),
                theta_hat_norm: self.ctl.theta_hat.norm(),
                b: r.b,
            };
            torque.put_blocking(msg.encode())?;
            return Ok(());
        }
        let target = match self.cfg.mode {
            Mode::Lockstep => Some(k.saturating_sub(1)),
            Mode::Realtime => None,
        };
        if let Some(target) = target {
            self.wait_for(target, t, rx, shutdown);
        }
        self.used.clear();
        let mut late = false;
        if let Some(table) = self.nb.table_at(t) {
            for e in &table.edges {
                match self.nb.newest(e.from, target) {
                    Some(h) => {
                        if target.is_some_and(|tg| h.tick < tg) {
                            late = true;
                        }
                        let age = t - h.tick as f64 * self.cfg.period;
                        if age <= self.cfg.timeout_s {
                            self.used.push((e.weight, h.data));
                        } else {
                            late = true;
                        }
                    }
                    None => late = true,
                }
            }
        }
        if late {
            self.counters.late_neighbour_data += 1;
        }
        let out = self.ctl.step(&meas, &r, self.used.iter().map(|(w, d)| (*w, d)), self.cfg.period);
        let msg = TorqueCommand {
            robot: self.cfg.id,
            tick: k,
            seq: self.next_seq(),
            tau: out.tau,
            theta_hat_norm: self.ctl.theta_hat.norm(),
            b: r.b,
        };
        torque.put_blocking(msg.encode())?;
        if let Ok(mut st) = snapshot.lock() {
            st.t = t;
            st.tick = k;
            st.q = m.q.into();
            st.dq = m.dq.into();
            st.s = own.s_bar.into();
            st.epsilon = out.epsilon.into();
            st.xi = out.xi.into();
            st.theta_hat.copy_from_slice(self.ctl.theta_hat.as_slice());
            st.tau = out.tau.into();
            st.b = r.b;
            let dm = st.counters.dropped_malformed;
            st.counters = self.counters.clone();
            st.counters.dropped_malformed = dm;
            st.neighbors.clear();
            if let Some(table) = self.nb.table_at(t) {
                st.topology_version = table.version;
                for e in &table.edges {
                    let h = self.nb.newest(e.from, None);
                    st.neighbors.push(NeighbourView {
                        id: e.from,
                        weight: e.weight,
                        last_tick: h.map(|h| h.tick),
                        age_s: h.map(|h| t - h.tick as f64 * self.cfg.period),
                        received: self.nb.received(e.from),
                    });
                }
            }
        }
        Ok(())
    }

    /// Lockstep: handle events until every in-neighbour's data of tick `target` is held, or
    /// the wait deadline passes.
    fn wait_for(&mut self, target: u64, t: f64, rx: &Receiver<Event>, shutdown: &CancellationToken) {
        let deadline = Instant::now() + self.cfg.wait;
        loop {
            let ready = match self.nb.table_at(t) {
                None => false,
                Some(table) => {
                    table.edges.iter().all(|e| self.nb.newest(e.from, None).is_some_and(|h| h.tick >= target))
                }
            };
            if ready || shutdown.is_cancelled() {
                return;
            }
            let now = Instant::now();
            if now >= deadline {
                tracing::warn!(
                    robot = self.cfg.id,
                    tick = target + 1,
                    "neighbour data of the previous tick missing at the deadline"
                );
                return;
            }
            match rx.recv_timeout(deadline - now) {
                Ok(Event::Sensor(m)) => self.pending.push_back(m),
                Ok(ev) => self.handle(ev),
                Err(_) => return,
            }
        }
    }

    fn next_seq(&mut self) -> u64 {
        self.torque_seq += 1;
        self.torque_seq
    }
}
