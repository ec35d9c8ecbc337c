//! Which agents are alive for the plant loop, what their losses did, and the commands they
//! send on their torque keys (a torque, or in real time the brake).

use formation_bus::Throttle;
use formation_core::messages::agent_to_sim::BrakeCommand;
use formation_core::protocol::{Offered, PlantTick};
use formation_core::scenario::ControllerLoss;

/// Which controllers are alive, and what their losses did (index i = robot i + 1).
pub(crate) struct Controllers {
    pub alive: Vec<bool>,
    /// Times each agent went away, and came back.
    pub losses: Vec<u64>,
    pub returns: Vec<u64>,
    /// Ticks each robot ran without its controller (lockstep: not waited for).
    pub lost_ticks: Vec<u64>,
    /// Sensor samples sent again (lockstep re-requests).
    pub resent: u64,
    /// Brake commands that came while the plant waited for every torque (lockstep, or real
    /// time's settle phase): ignored, the plant waits for the torque.
    pub lockstep_brakes: u64,
    brake_log: Throttle,
}

impl Controllers {
    pub fn new(n: usize) -> Self {
        // The run starts once every agent is alive (`wait_alive`).
        Self {
            alive: vec![true; n],
            losses: vec![0; n],
            returns: vec![0; n],
            lost_ticks: vec![0; n],
            resent: 0,
            lockstep_brakes: 0,
            brake_log: Throttle::new(),
        }
    }

    /// An agent's brake command at tick k. Paced by arrivals (real time): offered to the
    /// plant, true when taken (the caller brakes the arm from its arrival on). While the plant
    /// waits for every torque (lockstep, real time's settle phase): ignored and counted (the
    /// fleet's lockstep agents never send one: they know the plant waits for them).
    pub fn brake(&mut self, plant: &mut PlantTick, cmd: &BrakeCommand, k: u64, paced: bool) -> bool {
        let robot = cmd.robot.get();
        if !paced {
            self.lockstep_brakes += 1;
            if self.brake_log.hit().is_some() {
                tracing::warn!(tick = k, robot, "a brake command while the plant waits for every torque: ignored");
            }
            return false;
        }
        let taken = plant.offer_brake(cmd, k + 1) == Offered::Held;
        if taken && self.brake_log.hit().is_some() {
            tracing::warn!(
                tick = k,
                robot,
                measurement_tick = cmd.tick,
                age_ms = cmd.age_s * 1e3,
                "the agent's measurement is stale: it commands the brake"
            );
        }
        taken
    }

    /// Robot i's agent appeared or went away at tick k: applies the loss policy to the plant.
    /// True when it is back (the caller sends it the tick's sample).
    pub fn change(&mut self, plant: &mut PlantTick, policy: ControllerLoss, i: usize, up: bool, k: u64) -> bool {
        if self.alive[i] == up {
            return false;
        }
        self.alive[i] = up;
        let robot = i + 1;
        if up {
            self.returns[i] += 1;
            tracing::info!(tick = k, robot, "the agent is back: it rejoins at this tick");
        } else {
            self.losses[i] += 1;
            plant.controller_lost(i, policy);
            tracing::warn!(
                tick = k,
                robot,
                policy = policy.as_str(),
                "the agent is gone (its liveliness token went away): not waiting for it"
            );
        }
        up
    }
}

/// Logs the robots the plant's reflex (actuator watchdog) starts or stops braking at tick k
/// (throttled).
pub(crate) fn watch_brakes(plant: &PlantTick, was: &mut [bool], k: u64, log: &Throttle, after_s: f64) {
    for (i, w) in was.iter_mut().enumerate() {
        let now = plant.braked(i);
        if now != *w && log.hit().is_some() {
            let robot = i + 1;
            if now {
                tracing::warn!(
                    tick = k,
                    robot,
                    after_s,
                    "its torques come too late (none for a recent measurement, or none for its own tick for \
                     faults.max_missed_ticks): the reflex brakes robot"
                );
            } else {
                tracing::info!(tick = k, robot, "a fresh torque arrived: brake released");
            }
        }
        *w = now;
    }
}
