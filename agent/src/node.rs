//! One robot's controller as a process. It knows only its own sensor data, what the relay
//! forwards from its in-neighbours, and what the tender-service says; its law is
//! [`formation_core::control::AgentController`], the same code the in-process simulator runs.
//!
//! Per sensor sample of tick k (t_k = k·T_c):
//! 1. publish its shared data (r̄, dr̄, s̄)(t_k) to the relay;
//! 2. lockstep: wait (bounded by `--neighbour-wait-ms`) for the relay's bundle of consuming
//!    tick k (the in-neighbours' data of tick k-1, or tick 0 at k = 0, as the fault plan let
//!    it through), apply it and every earlier one; realtime: bundles are applied on arrival;
//! 3. use the newest data held from each in-neighbour of the bundle's table; drop from the
//!    sums a neighbour whose newest data is older than `simulation.neighbour_timeout_s` of sim
//!    time (`--neighbour-timeout-s` overrides it): its last value is held until then;
//! 4. run the law once, publish τ_i for tick k. At the final tick (T) it reports b and ‖θ̂‖
//!    with τ = 0 and does not adapt, so the recorded final state matches the in-process run.

use anyhow::{Context, Result, bail};
use formation_bus::{Bus, BusArgs, CancellationToken, ModeArgs, Publisher, SessionMode};
use formation_core::chaos::Inbox;
use formation_core::control::{AgentController, ControlOutput, Measurement, NeighbourData, Reference};
use formation_core::messages::agent_to_agent::{Bundle, SharedData};
use formation_core::messages::agent_to_sim::TorqueCommand;
use formation_core::messages::codec::decode_json;
use formation_core::messages::sim_to_agent::SensorSample;
use formation_core::messages::state::{AgentState, Counters, Mode, NeighbourView};
use formation_core::messages::tender::TenderState;
use formation_core::messages::{DecodeError, WireMessage, keys};
use formation_core::scenario::{Tracking, validate_tracking};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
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
    /// Timing mode.
    #[command(flatten)]
    pub timing: ModeArgs,
    /// Lockstep: how long to wait for the in-neighbours' data of tick k-1 (ms).
    #[arg(long, default_value_t = 2000.0, value_parser = formation_bus::positive)]
    pub neighbour_wait_ms: f64,
    /// Stop using a neighbour whose newest data is older than this (sim seconds); default:
    /// the scenario's `simulation.neighbour_timeout_s` (0.5 s unless set).
    #[arg(long, value_parser = formation_bus::positive)]
    pub neighbour_timeout_s: Option<f64>,
    /// How long to wait for the relay and the tender-service at start-up (s).
    #[arg(long, default_value_t = 60.0, value_parser = formation_bus::positive)]
    pub wait_s: f64,
}

enum Event {
    Sensor(SensorSample),
    Inbox(Bundle),
    Schedule(Box<TenderState>),
}

#[derive(Default)]
struct Atomics {
    dropped_malformed: AtomicU64,
}

/// Runs the agent until shutdown.
pub async fn run(args: Args, shutdown: CancellationToken) -> Result<()> {
    let s = formation_bus::load_scenario(&args.scenario)?;
    let n = s.len();
    if !(1..=n).contains(&args.id) {
        bail!("--id {}: the scenario has robots 1..={n}", args.id);
    }
    let timeout_s = args.neighbour_timeout_s.unwrap_or(s.sim.neighbour_timeout);
    if !(timeout_s.is_finite() && timeout_s > 0.0) {
        bail!("--neighbour-timeout-s {timeout_s}: must be a positive number of seconds");
    }
    let id = args.id;
    let mode = args.timing.mode();
    let mut bus = Bus::open(&args.bus, SessionMode::Client).await?;
    bus.set_express(false);
    let p = bus.prefix().to_string();
    let atomics = Arc::new(Atomics::default());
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
    let ctl = AgentController::new(robot.h, robot.gains, s.protocol, robot.theta_hat0);
    let cfg = LoopConfig {
        id,
        n,
        mode,
        period: s.sim.control_period,
        ticks: s.sim.ticks as u64,
        horizon: s.sim.horizon,
        wait: Duration::from_secs_f64(args.neighbour_wait_ms * 1e-3),
        timeout_s,
    };
    let core = Arc::new(Mutex::new(Loop::new(cfg, ctl, torque, shared, snapshot.clone())));

    let _sensor = subscribe(&bus, &keys::sensor(&p, id), core.clone(), atomics.clone(), move |b| {
        let m = SensorSample::decode(b)?;
        if m.robot != id {
            return Err(DecodeError::Range { field: "robot", reason: format!("{} on robot {id}'s key", m.robot) });
        }
        Ok(Event::Sensor(m))
    })
    .await?;
    let _inbox = subscribe(&bus, &keys::inbox(&p, id), core.clone(), atomics.clone(), move |b| {
        let bd = Bundle::decode(b, n)?;
        if bd.to != id {
            return Err(DecodeError::Range {
                field: "to",
                reason: format!("bundle for {} on robot {id}'s inbox", bd.to),
            });
        }
        Ok(Event::Inbox(bd))
    })
    .await?;
    let _schedule = subscribe(&bus, &keys::tender_schedule(&p), core.clone(), atomics.clone(), |b| {
        Ok(Event::Schedule(Box::new(decode_json::<TenderState>(b)?)))
    })
    .await?;

    let wait = Duration::from_secs_f64(args.wait_s);
    bus.wait_alive(&[keys::alive(&p, keys::role::CHAOS, 0), keys::alive(&p, keys::role::TENDER, 0)], wait, &shutdown)
        .await
        .context("waiting for the relay and the tender-service")?;
    let tender: TenderState = bus.get_json(&keys::tender_state(&p), wait, &shutdown).await?;
    lock(&core).on_event(Event::Schedule(Box::new(tender)));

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

    // The control law runs inside the Zenoh callbacks (lowest latency: no thread hop); this
    // watchdog only releases a lockstep tick whose neighbour data did not come in time.
    // 10 ms is fine-grained enough against a deadline of seconds, and keeps eight agents from
    // waking a 2-core machine thousands of times a second.
    let mut watchdog = tokio::time::interval(Duration::from_millis(10));
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = watchdog.tick() => lock(&core).drive(Instant::now()),
        }
    }
    bus.close().await;
    Ok(())
}

fn lock(core: &Mutex<Loop>) -> std::sync::MutexGuard<'_, Loop> {
    // A panic inside the law would poison the lock; the state is still consistent enough to
    // keep serving (and the panic was logged), so recover the guard.
    core.lock().unwrap_or_else(|p| p.into_inner())
}

async fn subscribe<F>(
    bus: &Bus,
    key: &str,
    core: Arc<Mutex<Loop>>,
    at: Arc<Atomics>,
    decode: F,
) -> Result<formation_bus::WatchedSub>
where
    F: Fn(&[u8]) -> Result<Event, DecodeError> + Send + Sync + 'static,
{
    Ok(bus
        .subscribe(key, move |sample| match decode(&sample.payload) {
            Ok(ev) => lock(&core).on_event(ev),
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

/// The agent's whole state, driven by events (each under the one lock).
struct Loop {
    cfg: LoopConfig,
    ctl: AgentController,
    nb: Inbox,
    tracking: Option<Tracking>,
    tender_version: Option<u64>,
    last_tick: Option<u64>,
    counters: Counters,
    torque_seq: u64,
    /// Sensor samples not yet answered, with their arrival time (lockstep may wait) and
    /// whether their shared data went out.
    pending: std::collections::VecDeque<(SensorSample, Instant, bool)>,
    used: Vec<(f64, NeighbourData)>,
    /// The last step the law accepted (its torque is held when a step is refused).
    last_out: ControlOutput,
    torque: Publisher,
    shared: Publisher,
    snapshot: Arc<Mutex<AgentState>>,
    publish_errors: u64,
}

impl Loop {
    fn new(
        cfg: LoopConfig,
        ctl: AgentController,
        torque: Publisher,
        shared: Publisher,
        snapshot: Arc<Mutex<AgentState>>,
    ) -> Self {
        let n = cfg.n;
        Self {
            cfg,
            ctl,
            nb: Inbox::new(n),
            tracking: None,
            tender_version: None,
            last_tick: None,
            counters: Counters::default(),
            torque_seq: 0,
            pending: Default::default(),
            last_out: ControlOutput::default(),
            used: Vec::with_capacity(n),
            torque,
            shared,
            snapshot,
            publish_errors: 0,
        }
    }

    fn on_event(&mut self, ev: Event) {
        match ev {
            Event::Sensor(m) => {
                let newest = self.pending.back().map(|(p, _, _)| p.tick).or(self.last_tick);
                if newest.is_some_and(|k| m.tick <= k) || m.tick > self.cfg.ticks {
                    self.counters.stale += 1;
                    return;
                }
                self.pending.push_back((m, Instant::now(), false));
            }
            Event::Inbox(b) => match self.cfg.mode {
                Mode::Lockstep => {
                    if !self.nb.stash(b) {
                        self.counters.stale += 1;
                    }
                }
                Mode::Realtime => self.nb.apply(&b),
            },
            Event::Schedule(st) => self.set_schedule(*st),
        }
        self.drive(Instant::now());
    }

    fn publish(&mut self, shared: bool, bytes: Vec<u8>) {
        let r = if shared { self.shared.put_blocking(bytes) } else { self.torque.put_blocking(bytes) };
        if let Err(e) = r {
            self.publish_errors += 1;
            if self.publish_errors < 10 || self.publish_errors.is_power_of_two() {
                tracing::warn!(err = %e, errors = self.publish_errors, "publishing failed");
            }
        }
    }

    /// Answers every pending sensor sample whose information pattern is satisfied (lockstep:
    /// neighbours' data of tick k-1 held, or the wait deadline passed; realtime: at once).
    fn drive(&mut self, now: Instant) {
        while let Some(&(m, arrived, shared_sent)) = self.pending.front() {
            // Tick 0 needs the neighbours' tick-0 data, so its shared data goes out before the
            // wait; later ticks use tick k-1 data, so their shared data goes out right after the
            // torque, off the simulator's critical path. Either way it leaves once every earlier
            // tick is answered, so s̄ is up to date.
            if !shared_sent && m.tick == 0 {
                self.send_shared(&m);
                if let Some(front) = self.pending.front_mut() {
                    front.2 = true;
                }
            }
            let lockstep = self.cfg.mode == Mode::Lockstep;
            if lockstep && m.tick < self.cfg.ticks && !self.nb.has(m.tick) {
                if now < arrived + self.cfg.wait {
                    return;
                }
                tracing::warn!(
                    robot = self.cfg.id,
                    tick = m.tick,
                    "the relay's bundle for this tick missing at the deadline"
                );
                self.counters.late_neighbour_data += 1;
            }
            self.pending.pop_front();
            self.last_tick = Some(m.tick);
            // s̄ of tick k is the integral up to t_k: share it before the step advances it.
            let t = m.tick as f64 * self.cfg.period;
            let own = self.ctl.share(&Measurement { q: m.q, dq: m.dq }, &self.reference(t));
            if lockstep {
                self.nb.apply_through(m.tick);
            }
            self.tick(m);
            if !shared_sent && m.tick != 0 {
                let msg = SharedData { robot: self.cfg.id, tick: m.tick, seq: m.tick, data: own };
                self.publish(true, msg.encode());
            }
        }
    }

    fn send_shared(&mut self, m: &SensorSample) {
        let t = m.tick as f64 * self.cfg.period;
        let own = self.ctl.share(&Measurement { q: m.q, dq: m.dq }, &self.reference(t));
        let msg = SharedData { robot: self.cfg.id, tick: m.tick, seq: m.tick, data: own };
        self.publish(true, msg.encode());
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

    fn tick(&mut self, m: SensorSample) {
        let k = m.tick;
        // The same t_k as the in-process run (not the float in the message).
        let t = k as f64 * self.cfg.period;
        let meas = Measurement { q: m.q, dq: m.dq };
        let r = self.reference(t);
        if k == self.cfg.ticks {
            let msg = TorqueCommand {
                robot: self.cfg.id,
                tick: k,
                seq: self.next_seq(),
                tau: nalgebra::Vector2::zeros(),
                theta_hat_norm: self.ctl.theta_hat.norm(),
                b: r.b,
            };
            self.publish(false, msg.encode());
            return;
        }
        let missing = self.nb.select(t, self.cfg.period, self.cfg.timeout_s, &mut self.used);
        if missing > 0 {
            self.counters.silent_neighbours += 1;
        }
        let out = match self.ctl.step(&meas, &r, self.used.iter().map(|(w, d)| (*w, d)), self.cfg.period) {
            Ok(out) => {
                self.last_out = out;
                out
            }
            Err(e) => {
                // Nothing non-finite reaches the arm or stays in θ̂ / s̄: hold the last torque.
                self.counters.refused_steps += 1;
                let n = self.counters.refused_steps;
                if n <= 10 || n.is_power_of_two() {
                    tracing::warn!(robot = self.cfg.id, tick = k, refused = n, "{e}: holding the previous torque");
                }
                self.last_out
            }
        };
        let msg = TorqueCommand {
            robot: self.cfg.id,
            tick: k,
            seq: self.next_seq(),
            tau: out.tau,
            theta_hat_norm: self.ctl.theta_hat.norm(),
            b: r.b,
        };
        self.publish(false, msg.encode());
        let own_s = self.ctl.s_bar;
        if let Ok(mut st) = self.snapshot.lock() {
            st.t = t;
            st.tick = k;
            st.q = m.q.into();
            st.dq = m.dq.into();
            st.s = own_s.into();
            st.epsilon = out.epsilon.into();
            st.xi = out.xi.into();
            st.theta_hat.copy_from_slice(self.ctl.theta_hat.as_slice());
            st.tau = out.tau.into();
            st.b = r.b;
            let dm = st.counters.dropped_malformed;
            let tot = self.nb.totals();
            st.counters = self.counters.clone();
            st.counters.received = tot.received;
            st.counters.duplicates = tot.duplicates;
            st.counters.stale += tot.stale;
            st.counters.dropped_malformed = dm;
            st.topology_version = self.nb.topology_version();
            st.neighbors.clear();
            for e in self.nb.edges() {
                let h = self.nb.newest(e.from);
                let age = h.map(|h| t - h.tick as f64 * self.cfg.period);
                st.neighbors.push(NeighbourView {
                    id: e.from,
                    weight: e.weight,
                    last_tick: h.map(|h| h.tick),
                    age_s: age,
                    used: age.is_some_and(|a| a <= self.cfg.timeout_s + 1e-12),
                    received: self.nb.sender(e.from).received,
                    duplicates: self.nb.sender(e.from).duplicates,
                    stale: self.nb.sender(e.from).stale,
                });
            }
        }
    }

    fn next_seq(&mut self) -> u64 {
        self.torque_seq += 1;
        self.torque_seq
    }
}
