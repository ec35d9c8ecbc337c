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
//! [`ActuatorWatchdog`](crate::scenario::ActuatorWatchdog)): at step 3 a robot whose held torque answers a measurement older than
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
use crate::scenario::{ControllerLoss, Scenario};
use nalgebra::Vector2;
use watchdog::Watchdog;
pub use watchdog::WatchdogCounts;

mod end;
mod watchdog;
pub use end::{Observer, TickEnd};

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

/// The plant, its links and the torques it holds.
#[derive(Debug, Clone)]
pub struct PlantTick {
    plant: Plant,
    links: Option<PlantLinks>,
    clock: SimClock,
    /// The scenario's ticks (the horizon).
    ticks: u64,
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
            ticks: s.sim.ticks as u64,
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
mod tests;
