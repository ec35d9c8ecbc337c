//! The actuator watchdog of a real-time plant ([`ActuatorWatchdog`]): the reflex that brakes
//! a robot whose torques come too late, and stops the run when the whole fleet stands braked.

use super::PlantTick;
use crate::scenario::ActuatorWatchdog;
use nalgebra::Vector2;

/// The armed watchdog, in ticks, and what it did.
#[derive(Debug, Clone)]
pub(super) struct Watchdog {
    /// A held torque answering tick h is stale at tick k when k - h > after.
    pub(super) after: u64,
    pub(super) damping: Vector2<f64>,
    /// Robots braked over the current tick.
    pub(super) braked: Vec<bool>,
    /// Per robot: times the brake engaged, ticks braked.
    pub(super) engaged: Vec<u64>,
    pub(super) ticks: Vec<u64>,
    /// Torques refused as stale.
    pub(super) stale: u64,
    /// Consecutive ticks without a fresh torque after which a robot is braked (0: never),
    /// per robot the last tick whose own torque came within it, and the times the brake
    /// engaged on this limit alone.
    pub(super) missed_limit: u64,
    pub(super) last_fresh: Vec<Option<u64>>,
    pub(super) by_missed: Vec<u64>,
    /// The tick under way (the last [`PlantTick::actuate`]).
    pub(super) tick: u64,
    /// Every robot braked since this tick (None: some robot is not); the run stops after
    /// `stop_after` such ticks.
    pub(super) all_since: Option<u64>,
    pub(super) stop_after: u64,
}

impl Watchdog {
    /// Robot i at tick k, holding the torque for tick `held`: (past the age limit, past the
    /// missed-ticks limit).
    pub(super) fn limits(&self, i: usize, held: Option<u64>, k: u64) -> (bool, bool) {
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

impl PlantTick {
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
}
