//! One robot's tick, written once: [`AgentStep`] (the law with its reference, the order of
//! sharing and the refused-step hold) and [`AgentMachine`] (the agent's whole event-driven
//! protocol around it: sensor samples, the relay's bundles, the tender schedule, the lockstep
//! information pattern). The `agent` process and the in-process twin of the fleet drive an
//! [`AgentMachine`]; the fast in-process run drives [`AgentStep`] with its neighbours' data
//! from the relay's in-neighbour tables. Time is an argument ([`Instant`] for the lockstep wait), never
//! read inside, so the same code runs in a process, in a simulator loop and in tests.
//!
//! Per sensor sample of tick k (t_k = k·T_c), in this order:
//! 1. tick 0 only: share (r̄, dr̄, s̄)(t_0) before waiting (tick 0 consumes tick-0 data);
//! 2. lockstep: wait until the relay's bundle of consuming tick k is in (or the wait deadline
//!    passed: counted in `late_neighbour_data`), then apply every bundle up to tick k;
//!    realtime: bundles were applied on arrival;
//! 3. take each in-neighbour's newest data unless it is older than the silence timeout;
//! 4. run the law once: a step that leaves the finite numbers is refused and the previous
//!    torque is sent again; emit τ_i for tick k;
//! 5. ticks after 0: share (r̄, dr̄, s̄)(t_k), computed *before* the step advanced s̄, right
//!    after the torque (off the plant's critical path).
//!
//! At the final tick (T) the machine reports b and ‖θ̂‖ with τ = 0 and does not adapt, so the
//! recorded final state matches the in-process run.
//!
//! Real time, between samples: when the newest measurement is older than
//! `cfg.stale_after` (no sample came: the simulator paused, the sensor path cut), [`AgentMachine::poll`]
//! commands the robot's brake ([`BrakeCommand`], again every `stale_after` while it lasts:
//! real-time publishers may drop); the next sample's torque releases it. Never in lockstep,
//! where the simulator waits for the torque instead, and never after the final tick.
//! A sample that is already older than `stale_after` when it arrives (its age from its Zenoh
//! timestamp, [`AgentMachine::on_measurement`]) is not used at all: after a pause of the agent
//! its queued samples come in a burst, the plant has moved on (it refuses their torques), and
//! stepping the law through them would adapt θ̂ over seconds of a braked robot (measured: a
//! 5 s stop took ‖θ̂‖ from 32 to 390 in the first tick and the plant to NaN). Only s̄ = ∫ r̄ dt
//! takes them in: the formation error they measured was real.

use crate::control::{ControlOutput, Measurement, NeighbourData, NonFiniteStep, Reference};
use crate::ids::RobotId;
use crate::messages::agent_to_agent::{Bundle, SharedData};
use crate::messages::agent_to_sim::{BrakeCommand, TorqueCommand};
use crate::messages::checkpoint::Checkpoint;
use crate::messages::sim_to_agent::SensorSample;
use crate::messages::state::{AgentState, Counters, Mode, NeighbourView};
use crate::messages::tender::TenderState;
use crate::network::{Inbox, Timeline};
use crate::scenario::{Scenario, Tracking};
use nalgebra::Vector2;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

mod step;
pub use step::{AgentStep, Schedule, Stepped};

/// One message an [`AgentMachine`] wants sent, or something it wants logged.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Publish on `{p}/agent/{i}/shared`.
    Shared(SharedData),
    /// Publish on `{p}/agent/{i}/torque`.
    Torque(TorqueCommand),
    /// Lockstep: the bundle of this tick was not in at the wait deadline; the tick ran with
    /// the data held.
    LateBundle {
        /// The tick.
        tick: u64,
    },
    /// Put on `{p}/agent/{i}/checkpoint`: the controller state to resume from (every
    /// `checkpoint_every` ticks, after the tick's other messages).
    Checkpoint(Checkpoint),
    /// Real time: the newest measurement is older than `cfg.stale_after`: publish this brake
    /// on `{p}/agent/{i}/torque` (again every `stale_after` while no sample comes).
    Brake {
        /// The command.
        cmd: BrakeCommand,
        /// Whether this brake starts a stale spell (log it), or repeats one.
        first: bool,
    },
    /// The law's step was refused; the previous torque was sent again.
    Refused {
        /// The tick.
        tick: u64,
        /// Why.
        why: NonFiniteStep,
        /// Steps refused so far.
        count: u64,
    },
}

/// The last tick's values, for the state queryable.
#[derive(Debug, Clone, Copy)]
struct Last {
    t: f64,
    tick: u64,
    m: Measurement,
    out: ControlOutput,
    b: f64,
}

/// Settings of an [`AgentMachine`].
#[derive(Debug, Clone, Copy)]
pub struct MachineConfig {
    /// Lockstep or realtime.
    pub mode: Mode,
    /// Lockstep: how long a sensor sample waits for its tick's bundle.
    pub wait: Duration,
    /// Drop a neighbour whose newest data is older than this (sim s).
    pub timeout_s: f64,
    /// Emit a [`Output::Checkpoint`] after every this many ticks (0: never).
    pub checkpoint_every: u64,
    /// Real time: command the brake when the newest measurement is older than this (wall
    /// time: the scenario's `faults.stale_measurement_s` over the fleet's rate); None never
    /// (lockstep).
    pub stale_after: Option<Duration>,
}

/// The agent's whole protocol as a state machine: events in ([`Self::on_sensor`],
/// [`Self::on_bundle`], [`Self::on_schedule`]), messages out ([`Self::poll`]).
#[derive(Debug, Clone)]
pub struct AgentMachine {
    step: AgentStep,
    cfg: MachineConfig,
    ticks: u64,
    inbox: Inbox,
    /// The scenario's topology timeline: every bundle's table must be one of its tables.
    timeline: Timeline,
    /// How far ahead of the next expected tick a sensor sample may be (1: exactly the next).
    max_ahead: u64,
    last_tick: Option<u64>,
    /// Sensor samples not yet answered, with their arrival time (lockstep may wait) and
    /// whether their shared data went out.
    pending: VecDeque<(SensorSample, Instant, bool)>,
    used: Vec<(f64, NeighbourData)>,
    counters: Counters,
    last: Last,
    /// Lockstep: whether the relay is alive (its liveliness token is there). The relay waits
    /// for every live agent's data, so a bundle is waited for as long as the relay lives
    /// (bounded by `cfg.wait`); without a relay a tick goes ahead with the data held.
    relay_alive: bool,
    /// This agent joins a run under way ([`Self::rejoin`]): its next sample may be of any
    /// later tick, and (lockstep) that tick goes ahead without waiting for a bundle.
    rejoin: bool,
    join_tick: Option<u64>,
    /// Lockstep: the newest sample came again (a re-request): send the last messages again.
    resend: bool,
    last_shared: Option<SharedData>,
    last_torque: Option<TorqueCommand>,
    /// The tick of the checkpoint this agent resumed from, if it did.
    recovered_from: Option<u64>,
    /// Real time: when the newest sample arrived, and when the last brake went out (None: the
    /// measurement is fresh).
    sample_at: Option<Instant>,
    brake_at: Option<Instant>,
    /// Real time: the newest tick skipped as stale on arrival, since when (arrival) samples
    /// have been skipped without a break, and the floor of the samples' clock ages (s, and
    /// when it was set; cancels a constant offset between the stamping router's clock and ours).
    skipped: Option<u64>,
    skipping_since: Option<Instant>,
    age_floor: Option<(f64, Instant)>,
}

/// How fast the floor of the clock ages rises (s per s): follows a drifting clock offset
/// (NTP slews at most 0.5 ms/s) but not a backlog, which comes within milliseconds.
const AGE_FLOOR_RISE: f64 = 1e-3;

impl AgentMachine {
    /// Robot `id` of `s` at t = 0 (refusing non-finite steps).
    pub fn new(s: &Scenario, id: RobotId, cfg: MachineConfig) -> Self {
        let n = s.len();
        let r = &s.robots[id.index()];
        Self {
            step: AgentStep::new(s, id, true),
            cfg,
            ticks: s.sim.ticks as u64,
            inbox: Inbox::new(n),
            timeline: Timeline::new(s),
            // Lockstep: the simulator publishes every tick in order, so only the next tick is
            // plausible. Realtime: samples may be lost, but not a second's worth.
            max_ahead: match cfg.mode {
                Mode::Lockstep => 1,
                Mode::Realtime => (1.0 / s.sim.control_period).ceil().max(1.0) as u64,
            },
            last_tick: None,
            pending: VecDeque::new(),
            used: Vec::with_capacity(n),
            counters: Counters::default(),
            last: Last {
                t: 0.0,
                tick: 0,
                m: Measurement { q: r.q0, dq: r.dq0 },
                out: ControlOutput::default(),
                b: 0.0,
            },
            relay_alive: true,
            rejoin: false,
            join_tick: None,
            resend: false,
            last_shared: None,
            last_torque: None,
            recovered_from: None,
            sample_at: None,
            brake_at: None,
            skipped: None,
            skipping_since: None,
            age_floor: None,
        }
    }

    /// Resumes the law from a checkpoint (checked by the caller with [`Checkpoint::check`]);
    /// call with [`Self::rejoin`], before the first sample.
    pub fn restore(&mut self, c: &Checkpoint) {
        self.step.restore(c);
        self.recovered_from = Some(c.tick);
    }

    /// Lockstep: the relay's liveliness changed. While it is gone, a tick whose bundle is not
    /// in goes ahead at once with the data held (counted in `late_neighbour_data`).
    pub fn set_relay_alive(&mut self, alive: bool) {
        self.relay_alive = alive;
    }

    /// This agent joins a run under way (it was restarted, started late, or its connection
    /// was lost for a while): its next sensor sample may be of any later tick up to the
    /// horizon (not only the next one, or within a second of it in real time), and in
    /// lockstep that tick runs at once with the neighbour data held (the bundle of a tick
    /// routed before this agent listened may or may not have come: it is dropped either way,
    /// so the join is the same whatever the timing); samples still pending are dropped.
    /// Later ticks keep the usual pattern.
    pub fn rejoin(&mut self) {
        self.rejoin = true;
    }

    /// True when the run is at `run_tick` by the simulator's own account (its `sim/state`
    /// queryable, not a sample) and that is further ahead of this agent than a sensor sample
    /// may be: the agent lost the run without seeing the simulator go (its process was paused
    /// past Zenoh's lease, the router dropped its session, and it came back with every sample
    /// refused as implausible), so it must [`Self::rejoin`]. False while a rejoin is pending
    /// and for a tick past the horizon. The same rule as a sample's plausibility: a forged
    /// sample far ahead does not move it, only the simulator's answer does.
    pub fn lost_the_run(&self, run_tick: u64) -> bool {
        !self.rejoin && run_tick <= self.ticks && run_tick >= self.next_tick() + self.max_ahead
    }

    /// The law's part.
    pub fn step(&self) -> &AgentStep {
        &self.step
    }

    /// Installs the scenario's own tracking (in-process twin; the process gets it from the
    /// tender-service).
    pub fn set_tracking(&mut self, tracking: Option<Tracking>) {
        self.step.set_tracking(tracking);
    }

    /// Counters kept by the machine (the process adds its decode failures).
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// A sensor sample arrived at `now`. Older than one held: stale. Past the horizon, or
    /// further ahead of the next expected tick than the mode allows: implausible (a forged or
    /// corrupt tick would otherwise make every genuine sample look stale for the rest of the
    /// run).
    ///
    /// Lockstep: the newest sample again is a re-request of the simulator (its torque, or a
    /// message the tick waits for, was lost): the next [`Self::poll`] sends the last shared
    /// data again, and the torque of that tick if it was computed (idempotent: the same
    /// messages, which the simulator and the relay take once).
    pub fn on_sensor(&mut self, m: SensorSample, now: Instant) {
        self.on_measurement(m, now, None);
    }

    /// [`Self::on_sensor`] with the sample's clock age on arrival, `clock_age_s` = our clock
    /// minus its Zenoh timestamp (s; may be negative across machines; None without one).
    /// Real time: ages are taken against their own recent floor (a constant clock offset
    /// cancels), and a sample older than `cfg.stale_after` by that measure is skipped and
    /// counted `stale_on_arrival` (module doc); the brake's timer runs from the measurement's
    /// time, not its arrival.
    pub fn on_measurement(&mut self, m: SensorSample, now: Instant, clock_age_s: Option<f64>) {
        let newest = self.newest_sample();
        if self.cfg.mode == Mode::Lockstep && newest == Some(m.tick) {
            self.counters.rerequests += 1;
            self.resend = true;
            return;
        }
        if newest.is_some_and(|k| m.tick <= k) {
            self.counters.stale += 1;
            return;
        }
        let joining = self.rejoin;
        if m.tick > self.ticks || (!joining && m.tick >= self.next_tick() + self.max_ahead) {
            self.counters.implausible_sensor += 1;
            return;
        }
        let mut age = Duration::ZERO;
        if let (Some(after), Some(raw)) = (self.cfg.stale_after, clock_age_s.filter(|a| a.is_finite())) {
            let risen = |(f, at): (f64, Instant)| f + AGE_FLOOR_RISE * now.saturating_duration_since(at).as_secs_f64();
            // Samples skipped for longer than twice the timeout came at their pace, not in a
            // burst: a stepped clock, not a backlog. Take the new offset.
            let stepped = self.skipping_since.is_some_and(|t| now.saturating_duration_since(t) > 2 * after);
            let floor = match self.age_floor {
                Some(f) if !stepped => risen(f).min(raw),
                _ => raw,
            };
            self.age_floor = Some((floor, now));
            age = Duration::try_from_secs_f64(raw - floor).unwrap_or(Duration::MAX);
            if age > after {
                self.counters.stale_on_arrival += 1;
                self.skipped = Some(m.tick);
                self.skipping_since.get_or_insert(now);
                let r = self.step.reference(self.step.clock.time(m.tick));
                self.step.integrate_only(&Measurement { q: m.q, dq: m.dq }, &r);
                return;
            }
            self.skipping_since = None;
        }
        if joining {
            self.rejoin = false;
            self.pending.clear();
            if m.tick > 0 {
                self.join_tick = Some(m.tick);
            }
        }
        self.pending.push_back((m, now, false));
        self.sample_at = Some(now.checked_sub(age).unwrap_or(now));
        self.brake_at = None;
    }

    /// The newest sensor tick received (answered, pending, or skipped as stale on arrival).
    fn newest_sample(&self) -> Option<u64> {
        self.pending.back().map(|(p, _, _)| p.tick).or(self.last_tick).max(self.skipped)
    }

    /// The sensor tick expected next.
    fn next_tick(&self) -> u64 {
        self.newest_sample().map_or(0, |k| k + 1)
    }

    /// A bundle of the relay arrived: lockstep stashes it until its tick, realtime applies it.
    /// One whose topology version or table is not the scenario's, that carries an item whose
    /// seq is not its tick, or data from after the bundle's tick (lockstep) or further ahead of
    /// this agent than a sensor sample may be (realtime: its age would be negative), is
    /// refused whole as implausible.
    pub fn on_bundle(&mut self, b: Bundle) {
        let known = self
            .timeline
            .phases
            .iter()
            .any(|p| p.version == b.topology_version && p.inn[self.step.id.index()] == b.edges);
        let lockstep = self.cfg.mode == Mode::Lockstep;
        let ahead = self.next_tick() + self.max_ahead;
        let implausible = |it: &crate::messages::agent_to_agent::Item| {
            it.seq != it.tick || if lockstep { it.tick > b.tick } else { it.tick >= ahead }
        };
        if !known || b.items.iter().any(implausible) {
            self.counters.implausible_bundles += 1;
            return;
        }
        match self.cfg.mode {
            Mode::Lockstep => {
                if !self.inbox.stash(b) {
                    self.counters.stale += 1;
                }
            }
            Mode::Realtime => self.inbox.apply(&b),
        }
    }

    /// A tender schedule arrived (an invalid one is counted as malformed).
    pub fn on_schedule(&mut self, st: &TenderState) -> Schedule {
        let r = self.step.set_schedule(st);
        if matches!(r, Schedule::Invalid(_)) {
            self.counters.dropped_malformed += 1;
        }
        r
    }

    /// Answers every pending sensor sample whose information pattern is satisfied (lockstep:
    /// its tick's bundle held, or `cfg.wait` passed since it arrived; realtime: at once),
    /// handing each message to `emit` in the order it must be sent.
    pub fn poll(&mut self, now: Instant, emit: &mut impl FnMut(Output)) {
        self.answer(now, emit);
        self.brake_if_stale(now, emit);
    }

    /// Real time: the brake on a stale measurement (see the module doc).
    fn brake_if_stale(&mut self, now: Instant, emit: &mut impl FnMut(Output)) {
        let (Some(after), Some(at), Some(h)) = (self.cfg.stale_after, self.sample_at, self.last_tick) else {
            return;
        };
        let age = now.saturating_duration_since(at);
        let ended = h.max(self.skipped.unwrap_or(0)) >= self.ticks;
        if ended || age <= after || self.brake_at.is_some_and(|b| now < b + after) {
            return;
        }
        let first = self.brake_at.is_none();
        if first {
            self.counters.safe_stops += 1;
        }
        self.counters.brake_commands += 1;
        self.brake_at = Some(now);
        self.step.torque_seq += 1;
        let cmd = BrakeCommand { robot: self.step.id, tick: h, seq: self.step.torque_seq, age_s: age.as_secs_f64() };
        emit(Output::Brake { cmd, first });
    }

    fn answer(&mut self, now: Instant, emit: &mut impl FnMut(Output)) {
        let lockstep = self.cfg.mode == Mode::Lockstep;
        if std::mem::take(&mut self.resend) {
            if let Some(d) = self.last_shared {
                emit(Output::Shared(d));
            }
            if self.pending.is_empty()
                && let Some(c) = self.last_torque
            {
                emit(Output::Torque(c));
            }
        }
        while let Some(&(m, arrived, shared_sent)) = self.pending.front() {
            let k = m.tick;
            let t = self.step.clock.time(k);
            let meas = Measurement { q: m.q, dq: m.dq };
            if !shared_sent && k == 0 {
                let d = self.step.share(k, &meas, &self.step.reference(t));
                self.last_shared = Some(d);
                emit(Output::Shared(d));
                if let Some(front) = self.pending.front_mut() {
                    front.2 = true;
                }
            }
            if lockstep && k < self.ticks && !self.inbox.has(k) && self.join_tick != Some(k) {
                if self.relay_alive && now < arrived + self.cfg.wait {
                    return;
                }
                self.counters.late_neighbour_data += 1;
                emit(Output::LateBundle { tick: k });
            }
            self.pending.pop_front();
            self.last_tick = Some(k);
            let r = self.step.reference(t);
            // s̄ of tick k is the integral up to t_k: share it before the step advances it.
            let own = self.step.share(k, &meas, &r);
            if lockstep && self.join_tick == Some(k) {
                // The bundle of the join tick may or may not have come before this agent
                // listened: dropped either way, so a rejoin does not depend on timing.
                self.inbox.skip_through(k);
            } else if lockstep {
                self.inbox.apply_through(k);
            }
            if k == self.ticks {
                let c = self.step.torque(k, Vector2::zeros(), &r);
                self.last_torque = Some(c);
                emit(Output::Torque(c));
            } else {
                self.tick(k, t, &meas, &r, emit);
            }
            if !shared_sent && k != 0 {
                self.last_shared = Some(own);
                emit(Output::Shared(own));
            }
            let every = self.cfg.checkpoint_every;
            if every > 0 && k < self.ticks && (k + 1) % every == 0 {
                emit(Output::Checkpoint(self.step.checkpoint(k)));
            }
        }
    }

    fn tick(&mut self, k: u64, t: f64, meas: &Measurement, r: &Reference, emit: &mut impl FnMut(Output)) {
        let missing = self.inbox.select(t, self.step.clock.period, self.cfg.timeout_s, &mut self.used);
        if missing > 0 {
            self.counters.silent_neighbours += 1;
        }
        let st = self.step.step(meas, r, self.used.iter().map(|(w, d)| (*w, d)));
        if let Some(why) = st.refused {
            self.counters.refused_steps += 1;
            emit(Output::Refused { tick: k, why, count: self.counters.refused_steps });
        }
        let c = self.step.torque(k, st.out.tau, r);
        self.last_torque = Some(c);
        emit(Output::Torque(c));
        self.last = Last { t, tick: k, m: *meas, out: st.out, b: r.b };
    }

    /// The agent's state as `{p}/agent/{i}/state` serves it (built on demand, off the tick).
    pub fn state(&self) -> AgentState {
        let l = &self.last;
        let ctl = self.step.controller();
        let tot = self.inbox.totals();
        let mut counters = self.counters.clone();
        counters.received = tot.received;
        counters.duplicates = tot.duplicates;
        counters.stale += tot.stale;
        let neighbors = self
            .inbox
            .edges()
            .iter()
            .map(|e| {
                let h = self.inbox.newest(e.from);
                let age = h.map(|h| l.t - self.step.clock.time(h.tick));
                let c = self.inbox.sender(e.from);
                NeighbourView {
                    id: e.from,
                    weight: e.weight,
                    last_tick: h.map(|h| h.tick),
                    age_s: age,
                    used: age.is_some_and(|a| a <= self.cfg.timeout_s + 1e-12),
                    received: c.received,
                    duplicates: c.duplicates,
                    stale: c.stale,
                }
            })
            .collect();
        AgentState {
            id: self.step.id,
            t: l.t,
            tick: l.tick,
            mode: self.cfg.mode,
            q: l.m.q.into(),
            dq: l.m.dq.into(),
            s: ctl.s_bar.into(),
            epsilon: l.out.epsilon.into(),
            xi: l.out.xi.into(),
            theta_hat: ctl.theta_hat.as_slice().try_into().expect("θ̂ has 5 entries"),
            tau: l.out.tau.into(),
            b: l.b,
            topology_version: self.inbox.topology_version(),
            neighbors,
            counters,
            recovered_from: self.recovered_from,
            braking: self.brake_at.is_some(),
        }
    }
}

#[cfg(test)]
mod tests;
