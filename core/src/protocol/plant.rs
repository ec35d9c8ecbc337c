//! The plant's tick, written once: sense -> sensor-link faults -> held torques -> actuator-link
//! faults and torque limit -> advance. The `simulator` process, the in-process run and the
//! in-process twin of the fleet drive one [`PlantTick`]; they differ only in how the torques
//! reach it (a network with deadlines, or the controllers in the same loop) and in timing.
//!
//! Per tick k:
//! 1. [`PlantTick::sense`]: every robot's sample of (q, q̇)(t_k), through its sensor link
//!    (which may deliver an older measurement, or repeat the last one);
//! 2. torques come in: [`PlantTick::offer`] (a torque message: newest wins, never one for a
//!    tick not sensed yet) or [`PlantTick::command`] (in process); a robot without a new one
//!    holds its previous torque;
//! 3. [`PlantTick::actuate`]: the torque each arm gets over [t_k, t_k+1), through its actuator
//!    link (an older torque, or the last one) and the torque limit;
//! 4. [`PlantTick::advance`]: one control period of every arm (or, in real time, spans of it
//!    with [`PlantTick::advance_span`] as torques arrive).
//!
//! In real time the simulator arms the actuator watchdog ([`PlantTick::arm_watchdog`],
//! [`ActuatorWatchdog`]): at step 3 a robot whose held torque answers a measurement older than
//! the watchdog's ticks is braked (τ = -D q̇ inside the integration) instead of holding it,
//! and a torque that old is refused at step 2 ([`Offered::Stale`]); the first torque for a
//! recent measurement releases the brake. Lockstep and the in-process runs never arm it.
//!
//! An agent whose own measurement went stale commands the brake itself
//! ([`PlantTick::offer_brake`], real time): the robot is braked the same way from the command's
//! arrival until a torque for a newer tick comes, whatever the watchdog says.

use crate::control::Measurement;
use crate::faults::PlantLinks;
use crate::faults::engine::LinkCounters;
use crate::ids::{RobotId, SimClock};
use crate::messages::agent_to_sim::{BrakeCommand, TorqueCommand};
use crate::messages::sim_to_agent::SensorSample;
use crate::plant::{ArmSpan, ArmState, Divergence, Plant};
use crate::scenario::{ActuatorWatchdog, ControllerLoss, Scenario};
use nalgebra::Vector2;

/// What [`PlantTick::offer`] did with a torque message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offered {
    /// Newer than the one held: now held.
    Held,
    /// Not newer than the one held (reordered or repeated): ignored.
    Late,
    /// Answers a tick that was not sensed yet: impossible unless forged; ignored.
    Future,
    /// Answers a measurement older than the armed watchdog allows: ignored (the robot stays
    /// braked, or keeps its newer torque).
    Stale,
}

/// The armed watchdog, in ticks, and what it did.
#[derive(Debug, Clone)]
struct Watchdog {
    /// A held torque answering tick h is stale at tick k when k - h > after.
    after: u64,
    damping: Vector2<f64>,
    /// Robots braked over the current tick.
    braked: Vec<bool>,
    /// Per robot: times the brake engaged, ticks braked.
    engaged: Vec<u64>,
    ticks: Vec<u64>,
    /// Torques refused as stale.
    stale: u64,
    /// Consecutive ticks without a fresh torque after which a robot is braked (0: never),
    /// per robot the last tick whose own torque came within it, and the times the brake
    /// engaged on this limit alone.
    missed_limit: u64,
    last_fresh: Vec<Option<u64>>,
    by_missed: Vec<u64>,
    /// The tick under way (the last [`PlantTick::actuate`]).
    tick: u64,
    /// Every robot braked since this tick (None: some robot is not); the run stops after
    /// `stop_after` such ticks.
    all_since: Option<u64>,
    stop_after: u64,
}

impl Watchdog {
    /// Robot i at tick k, holding the torque for tick `held`: (past the age limit, past the
    /// missed-ticks limit).
    fn limits(&self, i: usize, held: Option<u64>, k: u64) -> (bool, bool) {
        // Before any torque a robot has answered nothing: as if it answered tick -1.
        let age = held.map_or(k + 1, |h| k - h);
        // Ticks before k that went without their own torque since the last that had it.
        let missed = self.last_fresh[i].map_or(k, |f| k.saturating_sub(f + 1));
        (age > self.after, self.missed_limit > 0 && missed >= self.missed_limit)
    }
}

/// What the actuator watchdog did over a run, per robot (index i = robot i + 1).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WatchdogCounts {
    /// Watchdog period in ticks.
    pub after_ticks: u64,
    /// Times each robot's brake engaged.
    pub engaged: Vec<u64>,
    /// Ticks each robot spent braked (or part of, until its torque came).
    pub braked_ticks: Vec<u64>,
    /// Torques refused because their measurement was older than the watchdog.
    pub stale_torques: u64,
    /// The missed-ticks limit (0: none).
    pub missed_ticks_limit: u64,
    /// Times each robot's brake engaged on the missed-ticks limit alone (its torques came,
    /// but none for its own tick in time).
    pub engaged_on_missed: Vec<u64>,
    /// Ticks with the whole fleet braked after which the run stops.
    pub stop_after_ticks: u64,
}

/// The plant, its links and the torques it holds.
#[derive(Debug, Clone)]
pub struct PlantTick {
    plant: Plant,
    links: Option<PlantLinks>,
    clock: SimClock,
    /// Tick each held torque answers (None before the first).
    held_tick: Vec<Option<u64>>,
    held_tau: Vec<Vector2<f64>>,
    held_b: Vec<f64>,
    held_theta_norm: Vec<f64>,
    applied: Vec<Vector2<f64>>,
    samples: Vec<SensorSample>,
    watchdog: Option<Watchdog>,
    /// Robots braked because their controller is gone ([`ControllerLoss::Brake`]), until
    /// their next torque, and the brake's damping (`plant.brake_damping`).
    lost_brake: Vec<bool>,
    brake_damping: Vector2<f64>,
    /// Per robot over the current tick: the brake's damping if it is braked (scratch of
    /// [`Self::advance_parts`]).
    brake_now: Vec<Option<Vector2<f64>>>,
    /// Robots whose agent commanded the brake ([`Self::offer_brake`]), until its next torque;
    /// and per robot the brake commands taken.
    asked_brake: Vec<bool>,
    brake_commands: Vec<u64>,
}

impl PlantTick {
    /// The plant of `s` at t = 0, with the sensor/actuator faults of its `[chaos]`.
    pub fn new(s: &Scenario) -> Self {
        let n = s.len();
        let clock = SimClock::new(s.sim.control_period);
        Self {
            plant: Plant::new(s),
            links: PlantLinks::new(&s.chaos, n, clock.period),
            clock,
            held_tick: vec![None; n],
            held_tau: vec![Vector2::zeros(); n],
            held_b: vec![0.0; n],
            held_theta_norm: s.robots.iter().map(|r| r.theta_hat0.norm()).collect(),
            applied: vec![Vector2::zeros(); n],
            samples: Vec::with_capacity(n),
            watchdog: None,
            lost_brake: vec![false; n],
            brake_damping: s.watchdog.damping,
            brake_now: vec![None; n],
            asked_brake: vec![false; n],
            brake_commands: vec![0; n],
        }
    }

    /// Real time: arms the actuator watchdog `w` (its age rounded up to whole ticks, at least
    /// one: a torque for the previous tick is never stale).
    pub fn arm_watchdog(&mut self, w: &ActuatorWatchdog) {
        let n = self.held_tau.len();
        let ticks = |s: f64| ((s / self.clock.period) - 1e-9).ceil().max(1.0) as u64;
        self.watchdog = Some(Watchdog {
            after: ticks(w.after_s),
            damping: w.damping,
            braked: vec![false; n],
            engaged: vec![0; n],
            ticks: vec![0; n],
            stale: 0,
            missed_limit: w.missed_ticks,
            last_fresh: vec![None; n],
            by_missed: vec![0; n],
            tick: 0,
            all_since: None,
            stop_after: ticks(w.stop_after_s),
        });
    }

    /// What the watchdog did (None unless armed).
    pub fn watchdog_counts(&self) -> Option<WatchdogCounts> {
        self.watchdog.as_ref().map(|w| WatchdogCounts {
            after_ticks: w.after,
            engaged: w.engaged.clone(),
            braked_ticks: w.ticks.clone(),
            stale_torques: w.stale,
            missed_ticks_limit: w.missed_limit,
            engaged_on_missed: w.by_missed.clone(),
            stop_after_ticks: w.stop_after,
        })
    }

    /// Real time: whether every robot has been braked (by the reflex, a lost controller or
    /// its agent's command) for the reflex's stop time by tick `k`: the run ends `reflex`.
    pub fn fleet_stopped(&self, k: u64) -> bool {
        self.watchdog.as_ref().is_some_and(|w| w.all_since.is_some_and(|a| k - a >= w.stop_after))
    }

    /// Whether robot `i` (0-based) is braked over the current tick.
    pub fn braked(&self, i: usize) -> bool {
        self.watchdog.as_ref().is_some_and(|w| w.braked[i])
    }

    /// Every arm's true state now.
    pub fn arms(&self) -> &[ArmState] {
        &self.plant.arms
    }

    /// Accepted integration steps so far.
    pub fn steps(&self) -> u64 {
        self.plant.steps()
    }

    /// b_i of the torque each robot's plant holds (what the agent used).
    pub fn held_b(&self) -> &[f64] {
        &self.held_b
    }

    /// ‖θ̂_i‖ of the torque each robot's plant holds.
    pub fn held_theta_norm(&self, i: usize) -> f64 {
        self.held_theta_norm[i]
    }

    /// The torque each arm gets over the current tick (after [`Self::actuate`]).
    pub fn applied(&self) -> &[Vector2<f64>] {
        &self.applied
    }

    /// Counters of the sensor and actuator links (empty without plant faults).
    pub fn link_counters(&self) -> Vec<LinkCounters> {
        self.links.as_ref().map(|l| l.counters().cloned().collect()).unwrap_or_default()
    }

    /// Step 1: every robot's sensor sample of tick k, through its sensor link.
    pub fn sense(&mut self, k: u64) -> &[SensorSample] {
        let t = self.clock.time(k);
        self.samples.clear();
        for (i, a) in self.plant.arms.iter().enumerate() {
            let truth = Measurement { q: a.q, dq: a.dq };
            let m = match &mut self.links {
                Some(l) => l.sense(k, i, truth),
                None => truth,
            };
            self.samples.push(SensorSample { robot: RobotId::from_index(i), tick: k, seq: k, t, q: m.q, dq: m.dq });
        }
        &self.samples
    }

    /// Step 2 (fleet): a torque message (robot checked in 1..=n by the caller) for a tick
    /// before `before` (the ticks sensed so far). The newest wins; never back to an older one.
    pub fn offer(&mut self, cmd: &TorqueCommand, before: u64) -> Offered {
        if cmd.tick >= before {
            return Offered::Future;
        }
        if let Some(w) = &mut self.watchdog
            && before - 1 - cmd.tick > w.after
        {
            w.stale += 1;
            return Offered::Stale;
        }
        let i = cmd.robot.index();
        if self.held_tick[i].is_some_and(|h| cmd.tick <= h) {
            return Offered::Late;
        }
        self.held_tick[i] = Some(cmd.tick);
        if let Some(w) = &mut self.watchdog
            && cmd.tick + 1 == before
        {
            // The torque for the tick under way: fresh.
            w.last_fresh[i] = Some(cmd.tick);
        }
        self.lost_brake[i] = false;
        self.asked_brake[i] = false;
        self.held_tau[i] = cmd.tau;
        self.held_b[i] = cmd.b;
        self.held_theta_norm[i] = cmd.theta_hat_norm;
        Offered::Held
    }

    /// Step 2 (real-time fleet): robot i's agent commands the brake, its measurement of tick
    /// `cmd.tick` (before `before`) being stale. Taken unless a torque for a newer tick is held
    /// (it supersedes the torque for its own tick, and is never refused as stale: braking is
    /// always safe); the robot stays braked until a torque for a newer tick. Call
    /// [`Self::reapply`] to brake from now on within the tick.
    pub fn offer_brake(&mut self, cmd: &BrakeCommand, before: u64) -> Offered {
        if cmd.tick >= before {
            return Offered::Future;
        }
        let i = cmd.robot.index();
        if self.held_tick[i].is_some_and(|h| cmd.tick < h)
            || (self.asked_brake[i] && self.held_tick[i] == Some(cmd.tick))
        {
            return Offered::Late;
        }
        self.held_tick[i] = Some(cmd.tick);
        self.asked_brake[i] = true;
        self.brake_commands[i] += 1;
        Offered::Held
    }

    /// Per robot (index i = robot i + 1): the agent's brake commands taken.
    pub fn brake_commands(&self) -> &[u64] {
        &self.brake_commands
    }

    /// The sensor samples of the last [`Self::sense`] (to send one again).
    pub fn sensed(&self) -> &[SensorSample] {
        &self.samples
    }

    /// Robot `i`'s (0-based) controller is gone (its agent died), until its controller sends
    /// a new torque: [`ControllerLoss::Brake`] brakes it (τ = -D q̇ inside the integration, D
    /// = `plant.brake_damping`), [`ControllerLoss::Zero`] gives it zero torque,
    /// [`ControllerLoss::Hold`] keeps the torque it holds.
    pub fn controller_lost(&mut self, i: usize, policy: ControllerLoss) {
        match policy {
            ControllerLoss::Brake => self.lost_brake[i] = true,
            ControllerLoss::Zero => self.held_tau[i] = Vector2::zeros(),
            ControllerLoss::Hold => {}
        }
    }

    /// Whether robot `i` is braked over the current tick (by the watchdog, because its
    /// controller is gone, or because its agent commanded it).
    fn brakes(&self, i: usize) -> bool {
        self.lost_brake[i] || self.asked_brake[i] || self.watchdog.as_ref().is_some_and(|w| w.braked[i])
    }

    /// Step 2 (in process): robot `i`'s (0-based) commanded torque for the current tick.
    #[inline]
    pub fn command(&mut self, i: usize, tau: Vector2<f64>) {
        self.held_tau[i] = tau;
    }

    /// Step 3: the torque each arm gets over tick k (actuator links, then the torque limit;
    /// with the watchdog armed, the brake for a robot whose torque is stale).
    pub fn actuate(&mut self, k: u64) -> &[Vector2<f64>] {
        for (i, (a, t)) in self.applied.iter_mut().zip(&self.held_tau).enumerate() {
            let t = match &mut self.links {
                Some(l) => l.actuate(k, i, *t),
                None => *t,
            };
            *a = self.plant.applied(&t);
        }
        for i in (0..self.applied.len()).filter(|&i| self.lost_brake[i] || self.asked_brake[i]) {
            self.applied[i] = self.plant.brake_torque(i, &self.brake_damping);
        }
        if let Some(w) = &mut self.watchdog {
            w.tick = k;
            for i in 0..self.applied.len() {
                let (by_age, by_missed) = w.limits(i, self.held_tick[i], k);
                let stale = by_age || by_missed;
                if stale {
                    if !w.braked[i] {
                        w.engaged[i] += 1;
                        if !by_age {
                            w.by_missed[i] += 1;
                        }
                    }
                    w.ticks[i] += 1;
                    self.applied[i] = self.plant.brake_torque(i, &w.damping);
                }
                w.braked[i] = stale;
            }
            let all = (0..self.applied.len()).all(|i| self.lost_brake[i] || self.asked_brake[i] || w.braked[i]);
            w.all_since = if all { w.all_since.or(Some(k)) } else { None };
        }
        &self.applied
    }

    /// Step 4: one control period of every arm under its applied torque (or its brake).
    pub fn advance(&mut self) {
        self.advance_parts().advance();
    }

    /// Step 4 as parts for threads: every arm as one [`ArmSpan`], to split and advance on any
    /// threads (all of it, exactly once). Each arm's period depends on that arm alone, so the
    /// plant ends bit for bit where [`Self::advance`] takes it.
    pub fn advance_parts(&mut self) -> ArmSpan<'_> {
        for i in 0..self.brake_now.len() {
            self.brake_now[i] = self.brake_of(i);
        }
        self.plant.span(&self.applied, &self.brake_now, self.clock.period)
    }

    /// The damping robot `i` is braked with over the current tick, if it is braked.
    fn brake_of(&self, i: usize) -> Option<Vector2<f64>> {
        if !self.brakes(i) {
            return None;
        }
        Some(match &self.watchdog {
            Some(w) if w.braked[i] => w.damping,
            _ => self.brake_damping,
        })
    }

    /// The first arm out of the finite numbers or [`crate::plant::STATE_BOUND`], at tick k
    /// (call after [`Self::advance`] with k + 1). The plant never publishes such a state.
    pub fn check(&self, k: u64) -> Option<Divergence> {
        self.plant.check(self.clock.time(k))
    }

    /// Real time: `fraction` of a control period of arm `i` under its applied torque (or its
    /// brake). A whole period (`fraction` 1, unbraked) is exactly [`Self::advance`]'s step.
    pub fn advance_span(&mut self, i: usize, fraction: f64) {
        if let Some(d) = self.brake_of(i) {
            self.plant.advance_arm_braked(i, &d, fraction * self.clock.period);
        } else if fraction == 1.0 {
            let a = self.applied[i];
            self.plant.advance_arm(i, &a, self.clock.period);
        } else {
            let a = self.applied[i];
            self.plant.advance_arm_span(i, &a, fraction * self.clock.period);
        }
    }

    /// Real time: arm `i` takes its newly held torque from now on (within the tick; the
    /// actuator links are a lockstep feature, so only the torque limit applies). A fresh
    /// torque releases the brake.
    pub fn reapply(&mut self, i: usize) {
        self.applied[i] = self.plant.applied(&self.held_tau[i]);
        if let Some(w) = &mut self.watchdog {
            // A torque that is not fresh releases a brake of the age limit, not one of the
            // missed-ticks limit.
            let (by_age, by_missed) = w.limits(i, self.held_tick[i], w.tick);
            w.braked[i] = by_age || by_missed;
            if !self.brakes(i)
                && let Some(w) = &mut self.watchdog
            {
                w.all_since = None;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario() -> Scenario {
        super::super::paper_h1()
    }

    fn torque(robot: usize, tick: u64, tau: f64) -> TorqueCommand {
        TorqueCommand {
            robot: RobotId::of(robot),
            tick,
            seq: tick,
            tau: Vector2::new(tau, 0.0),
            theta_hat_norm: 1.0,
            b: 0.0,
        }
    }

    #[test]
    fn the_newest_torque_is_held_and_none_from_the_future() {
        let mut p = PlantTick::new(&scenario());
        assert_eq!(p.sense(0).len(), 8);
        assert_eq!(p.offer(&torque(1, 0, 2.0), 1), Offered::Held);
        assert_eq!(p.offer(&torque(1, 0, 3.0), 1), Offered::Late);
        assert_eq!(p.offer(&torque(1, 1, 4.0), 1), Offered::Future);
        assert_eq!(p.actuate(0)[0], Vector2::new(2.0, 0.0));
        // Robot 2 sent nothing: it holds its previous (zero) torque.
        assert_eq!(p.applied()[1], Vector2::zeros());
    }

    #[test]
    fn a_lost_controller_holds_its_torque_or_zero_until_a_new_one_comes() {
        let mut p = PlantTick::new(&scenario());
        p.sense(0);
        p.offer(&torque(1, 0, 2.0), 1);
        p.offer(&torque(2, 0, 3.0), 1);
        p.controller_lost(0, ControllerLoss::Hold);
        p.controller_lost(1, ControllerLoss::Zero);
        p.sense(1);
        assert_eq!(&p.actuate(1)[..2], &[Vector2::new(2.0, 0.0), Vector2::zeros()]);
        assert_eq!(p.sensed()[1].tick, 1);
        // The controller is back: its next torque is taken as usual.
        assert_eq!(p.offer(&torque(2, 1, 5.0), 2), Offered::Held);
        assert_eq!(p.actuate(1)[1], Vector2::new(5.0, 0.0));
    }

    #[test]
    fn an_agents_brake_supersedes_the_torque_of_its_tick_and_the_next_torque_releases_it() {
        let s = scenario();
        let mut p = PlantTick::new(&s);
        p.arm_watchdog(&s.watchdog);
        let brake = |tick| BrakeCommand { robot: RobotId::of(1), tick, seq: 100 + tick, age_s: 0.2 };
        p.sense(0);
        p.offer(&torque(1, 0, 200.0), 1);
        p.actuate(0);
        p.advance();
        p.sense(1);
        assert_eq!(p.offer_brake(&brake(1), 1), Offered::Future, "a measurement not taken yet");
        assert_eq!(p.offer_brake(&brake(0), 2), Offered::Held, "supersedes the torque of tick 0");
        assert_eq!(p.offer_brake(&brake(0), 2), Offered::Late, "taken once");
        assert_eq!(p.offer(&torque(1, 0, 300.0), 2), Offered::Late, "the brake wins its own tick");
        let dq = p.arms()[0].dq;
        assert!(dq.norm() > 0.0);
        let d = s.watchdog.damping;
        assert_eq!(p.actuate(1)[0], -d.component_mul(&dq), "τ = -D q̇, opposing the motion");
        assert_eq!(p.applied()[1], Vector2::zeros(), "robot 2 holds its own (zero) torque");
        let mut braked = p.clone();
        braked.advance();
        let mut free = p.clone();
        free.asked_brake[0] = false;
        free.advance();
        assert!(braked.arms()[0].dq.norm() < free.arms()[0].dq.norm(), "the brake slows the arm");
        // A brake is never stale: an agent waking from a long pause may still stop its robot.
        for k in 2..40 {
            p.sense(k);
        }
        assert_eq!(p.offer_brake(&brake(0), 40), Offered::Late, "already braked for tick 0");
        assert_eq!(p.offer_brake(&brake(5), 40), Offered::Held, "older than the watchdog, still taken");
        assert_eq!(p.brake_commands()[0], 2);
        // The next torque for a newer tick releases it.
        assert_eq!(p.offer(&torque(1, 39, 1.0), 40), Offered::Held);
        assert_eq!(p.actuate(39)[0], Vector2::new(1.0, 0.0));
        assert_eq!(p.offer_brake(&brake(38), 40), Offered::Late, "an older brake never undoes a newer torque");
    }

    #[test]
    fn a_lost_controller_under_brake_gets_the_damping_torque_until_its_next_torque() {
        let s = scenario();
        let mut p = PlantTick::new(&s);
        p.sense(0);
        p.offer(&torque(1, 0, 200.0), 1);
        p.actuate(0);
        p.advance();
        p.controller_lost(0, ControllerLoss::Brake);
        p.sense(1);
        let dq = p.arms()[0].dq;
        assert!(dq.norm() > 0.0, "the held torque moved the arm");
        let d = s.watchdog.damping;
        assert_eq!(p.actuate(1)[0], -d.component_mul(&dq), "τ = -D q̇, opposing the motion");
        let mut braked = p.clone();
        braked.advance();
        let mut held = p.clone();
        held.lost_brake[0] = false;
        held.actuate(1);
        held.advance();
        let (b, h) = (braked.arms()[0].dq.norm(), held.arms()[0].dq.norm());
        assert!(b < h, "the brake slows the arm the held torque drives: {b} vs {h}");
        assert_eq!(p.offer(&torque(1, 1, 5.0), 2), Offered::Held);
        assert_eq!(p.actuate(1)[0], Vector2::new(5.0, 0.0), "released by the next torque");
    }

    fn watchdog(after_s: f64) -> ActuatorWatchdog {
        ActuatorWatchdog { after_s, damping: Vector2::new(50.0, 40.0), missed_ticks: 0, stop_after_s: 1.0 }
    }

    #[test]
    fn the_reflex_brakes_a_robot_whose_torques_never_answer_its_own_tick_and_only_a_fresh_one_releases_it() {
        let s = scenario();
        let mut p = PlantTick::new(&s);
        // 1 kHz: an age limit of 5 ticks, and at most 3 ticks in a row without a fresh torque.
        p.arm_watchdog(&ActuatorWatchdog { missed_ticks: 3, ..watchdog(0.005) });
        // Robot 1 answers every tick within it (fresh); robot 2 always one tick late: its
        // torques are never stale by age, but none is for its own tick.
        for k in 0..8u64 {
            p.sense(k);
            if k > 0 {
                assert_eq!(p.offer(&torque(2, k - 1, 1.0), k + 1), Offered::Held);
            }
            p.actuate(k);
            let missed = k; // ticks 0..k-1 went without robot 2's own torque
            assert_eq!(p.braked(1), missed >= 3, "tick {k}: robot 2 braked after 3 ticks without a fresh torque");
            if k > 0 {
                // A late torque within the tick releases an age brake, not this one.
                p.reapply(1);
                assert_eq!(p.braked(1), missed >= 3, "tick {k}: a late torque does not release the reflex");
            }
            assert_eq!(p.offer(&torque(1, k, 2.0), k + 1), Offered::Held);
            p.reapply(0);
            assert!(!p.braked(0), "robot 1 answers every tick in time");
            p.advance();
        }
        let c = p.watchdog_counts().unwrap();
        assert_eq!((c.engaged[1], c.engaged_on_missed[1], c.braked_ticks[1]), (1, 1, 5), "{c:?}");
        assert_eq!(c.missed_ticks_limit, 3);
        // Its torque for tick 8, within tick 8, releases it.
        p.sense(8);
        p.actuate(8);
        assert!(p.braked(1));
        assert_eq!(p.offer(&torque(2, 8, 1.0), 9), Offered::Held);
        p.reapply(1);
        assert!(!p.braked(1), "a fresh torque releases the reflex");
        assert_eq!(p.applied()[1], Vector2::new(1.0, 0.0));
    }

    #[test]
    fn the_fleet_stops_when_every_robot_has_been_braked_for_the_stop_time() {
        let s = scenario();
        let mut p = PlantTick::new(&s);
        // 1 kHz: an age limit of 2 ticks, the stop after 5 ticks of a fully braked fleet.
        p.arm_watchdog(&ActuatorWatchdog { stop_after_s: 0.005, ..watchdog(0.002) });
        let all = |p: &PlantTick| (0..8).all(|i| p.braked(i));
        let mut first_all = None;
        for k in 0..12u64 {
            p.sense(k);
            if k == 0 {
                // Every robot answers tick 0 in time, then nothing comes.
                for r in 1..=8 {
                    assert_eq!(p.offer(&torque(r, 0, 0.0), 1), Offered::Held);
                }
            }
            p.actuate(k);
            if all(&p) && first_all.is_none() {
                first_all = Some(k);
            }
            let stopped = first_all.is_some_and(|f| k - f >= 5);
            assert_eq!(p.fleet_stopped(k), stopped, "tick {k} (every robot braked from tick {first_all:?})");
            p.advance();
        }
        // Braked from tick 3 (tick 0's torques are 3 > 2 ticks old), so stopped from tick 8.
        assert_eq!(first_all, Some(3));
        assert!(p.fleet_stopped(11));
        // One robot's fresh torque is not a stopped fleet any more.
        p.sense(12);
        p.actuate(12);
        assert_eq!(p.offer(&torque(4, 12, 0.0), 13), Offered::Held);
        p.reapply(3);
        assert!(!p.fleet_stopped(12));
        p.advance();
        p.sense(13);
        p.actuate(13);
        assert!(!p.fleet_stopped(13), "the count starts again from the fleet's next fully braked tick");
    }

    #[test]
    fn the_watchdog_brakes_a_robot_whose_torque_is_stale_and_a_fresh_torque_releases_it() {
        let s = scenario();
        let mut p = PlantTick::new(&s);
        // 1 kHz: 5 ms = 5 ticks.
        p.arm_watchdog(&watchdog(0.005));
        for k in 0..5 {
            p.sense(k);
            if k > 0 {
                // Robot 1 answers every tick; robot 2 never.
                assert_eq!(p.offer(&torque(1, k - 1, 2.0), k + 1), Offered::Held);
            }
            p.actuate(k);
            assert!(!p.braked(1), "robot 2 is not braked within 5 ticks of its last possible torque (tick {k})");
            p.advance();
        }
        // Tick 5: robot 2's newest (none, as if tick -1) is 6 ticks old: braked; robot 1 is fresh.
        p.sense(5);
        assert_eq!(p.offer(&torque(1, 4, 2.0), 6), Offered::Held);
        let dq = p.arms()[1].dq;
        assert!(dq.norm() > 0.0, "gravity moved robot 2");
        p.actuate(5);
        assert!(p.braked(1) && !p.braked(0));
        let tau = p.applied()[1];
        assert_eq!(tau, Vector2::new(-50.0 * dq[0], -40.0 * dq[1]), "the brake is -D q̇, per joint");
        assert!(tau.dot(&dq) < 0.0, "the brake opposes the motion");
        p.advance();
        p.sense(6);
        p.actuate(6);
        assert!(p.braked(1));
        // At tick 6 a torque for tick 0 (6 ticks old) is refused as stale; one for tick 4
        // releases the brake.
        assert_eq!(p.offer(&torque(2, 0, 1.0), 7), Offered::Stale);
        assert_eq!(p.offer(&torque(2, 4, 1.0), 7), Offered::Held);
        p.reapply(1);
        assert!(!p.braked(1));
        assert_eq!(p.applied()[1], Vector2::new(1.0, 0.0));
        let c = p.watchdog_counts().unwrap();
        assert_eq!((c.after_ticks, c.engaged[1], c.braked_ticks[1], c.stale_torques), (5, 1, 2, 1));
        assert_eq!((c.engaged[0], c.braked_ticks[0]), (0, 0));
    }

    #[test]
    fn a_braked_arm_slows_down_where_a_held_torque_or_none_would_not() {
        let s = scenario();
        let run = |brake: bool| {
            let mut p = PlantTick::new(&s);
            if brake {
                p.arm_watchdog(&watchdog(0.001));
            }
            for k in 0..2000 {
                p.sense(k);
                p.actuate(k);
                p.advance();
            }
            p.arms()[0].dq.norm()
        };
        let (braked, free) = (run(true), run(false));
        println!("|q̇| of robot 1 after 2 s: braked {braked:.3} rad/s, zero torque {free:.3} rad/s");
        assert!(braked < 0.5 * free, "braked {braked} against {free}");
        assert!(braked.is_finite());
    }

    #[test]
    fn an_unarmed_plant_steps_exactly_as_the_plain_integration() {
        // Lockstep and the in-process runs never arm the watchdog: advance() is the plant's
        // own step, bit for bit, whatever the held torques' age.
        let s = scenario();
        let mut p = PlantTick::new(&s);
        let mut plain = crate::plant::Plant::new(&s);
        for k in 0..50 {
            p.sense(k);
            p.command(0, Vector2::new(3.0, -1.0));
            let tau: Vec<_> = p.actuate(k).to_vec();
            p.advance();
            for (i, t) in tau.iter().enumerate() {
                plain.advance_arm(i, t, s.sim.control_period);
            }
        }
        assert!(p.watchdog_counts().is_none());
        assert_eq!(p.arms(), &plain.arms[..]);
    }

    #[test]
    fn sensing_reports_tick_time_and_state_and_advancing_moves_the_arms() {
        let s = scenario();
        let mut p = PlantTick::new(&s);
        let m = p.sense(3)[2];
        assert_eq!((m.robot.get(), m.tick, m.t), (3, 3, 3.0 * s.sim.control_period));
        assert_eq!(m.q, s.robots[2].q0);
        p.actuate(0);
        p.advance();
        // Under zero torque gravity moves the arms.
        assert!(p.arms().iter().zip(&s.robots).any(|(a, r)| a.q != r.q0 || a.dq != r.dq0));
    }
}
