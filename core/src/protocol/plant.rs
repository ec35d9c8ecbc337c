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

use crate::control::Measurement;
use crate::faults::PlantLinks;
use crate::faults::engine::LinkCounters;
use crate::ids::{RobotId, SimClock};
use crate::messages::agent_to_sim::TorqueCommand;
use crate::messages::sim_to_agent::SensorSample;
use crate::plant::{ArmState, Divergence, Plant};
use crate::scenario::Scenario;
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
        }
    }

    /// Every arm's true state now.
    pub fn arms(&self) -> &[ArmState] {
        &self.plant.arms
    }

    /// Accepted integration steps so far.
    pub fn steps(&self) -> u64 {
        self.plant.steps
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
        let i = cmd.robot.index();
        if self.held_tick[i].is_some_and(|h| cmd.tick <= h) {
            return Offered::Late;
        }
        self.held_tick[i] = Some(cmd.tick);
        self.held_tau[i] = cmd.tau;
        self.held_b[i] = cmd.b;
        self.held_theta_norm[i] = cmd.theta_hat_norm;
        Offered::Held
    }

    /// Step 2 (in process): robot `i`'s (0-based) commanded torque for the current tick.
    #[inline]
    pub fn command(&mut self, i: usize, tau: Vector2<f64>) {
        self.held_tau[i] = tau;
    }

    /// Step 3: the torque each arm gets over tick k (actuator links, then the torque limit).
    pub fn actuate(&mut self, k: u64) -> &[Vector2<f64>] {
        for (i, (a, t)) in self.applied.iter_mut().zip(&self.held_tau).enumerate() {
            let t = match &mut self.links {
                Some(l) => l.actuate(k, i, *t),
                None => *t,
            };
            *a = self.plant.applied(&t);
        }
        &self.applied
    }

    /// Step 4: one control period of every arm under its applied torque.
    pub fn advance(&mut self) {
        for (i, a) in self.applied.iter().enumerate() {
            self.plant.advance_arm(i, a, self.clock.period);
        }
    }

    /// The first arm out of the finite numbers or [`crate::plant::STATE_BOUND`], at tick k
    /// (call after [`Self::advance`] with k + 1). The plant never publishes such a state.
    pub fn check(&self, k: u64) -> Option<Divergence> {
        self.plant.check(self.clock.time(k))
    }

    /// Real time: `fraction` of a control period of arm `i` under its applied torque.
    pub fn advance_span(&mut self, i: usize, fraction: f64) {
        let a = self.applied[i];
        self.plant.advance_arm_span(i, &a, fraction * self.clock.period);
    }

    /// Real time: arm `i` takes its newly held torque from now on (within the tick; the
    /// actuator links are a lockstep feature, so only the torque limit applies).
    pub fn reapply(&mut self, i: usize) {
        self.applied[i] = self.plant.applied(&self.held_tau[i]);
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
