//! Robot numbers and the control clock, each converted in one place.
//!
//! Robots are numbered from 1 in every file, message, key, log and error (as in the paper);
//! slices of per-robot state are indexed from 0. [`RobotId`] is the 1-based number;
//! [`RobotId::index`] and [`RobotId::from_index`] are the only conversions.
//!
//! Sim time is a whole number of control periods: t_k = k·T_c. [`SimClock::time`] is the one
//! place that multiplies, so every runner computes the bit-identical t_k from the same k.

use serde::{Deserialize, Serialize};
use std::fmt;

/// A robot's number, 1-based (robot 1 is the paper's agent 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct RobotId(usize);

impl RobotId {
    /// The robot at 0-based slot `index`.
    #[inline]
    pub const fn from_index(index: usize) -> Self {
        Self(index + 1)
    }

    /// Robot number `number` (1-based); None for 0.
    #[inline]
    pub const fn new(number: usize) -> Option<Self> {
        if number == 0 { None } else { Some(Self(number)) }
    }

    /// Robot number `number`, for literals in code and tests; panics on 0 (use [`Self::new`]
    /// or [`Self::checked`] for anything that comes from outside).
    #[inline]
    pub const fn of(number: usize) -> Self {
        assert!(number > 0, "robot numbers start at 1");
        Self(number)
    }

    /// Robot number `number` of a fleet of `n`; None unless 1 ≤ number ≤ n (for untrusted
    /// input: a message, a flag).
    #[inline]
    pub fn checked(number: usize, n: usize) -> Option<Self> {
        (1..=n).contains(&number).then_some(Self(number))
    }

    /// The 1-based number (for keys, files, messages).
    #[inline]
    pub const fn get(self) -> usize {
        self.0
    }

    /// The 0-based slot (for slices of per-robot state).
    #[inline]
    pub const fn index(self) -> usize {
        self.0 - 1
    }

    /// Robots 1..=n.
    pub fn all(n: usize) -> impl Iterator<Item = RobotId> + Clone {
        (1..=n).map(Self)
    }
}

impl fmt::Display for RobotId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

/// The control clock: tick k starts at t_k = k·T_c (s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimClock {
    /// T_c, the control period (s).
    pub period: f64,
}

impl SimClock {
    /// A clock with control period `period` (s).
    #[inline]
    pub const fn new(period: f64) -> Self {
        Self { period }
    }

    /// t_k = k·T_c (s), the same float for every runner.
    #[inline]
    pub fn time(self, k: u64) -> f64 {
        k as f64 * self.period
    }

    /// Whole control periods in `seconds` (rounded to the nearest: delays become ticks).
    #[inline]
    pub fn periods(self, seconds: f64) -> u64 {
        (seconds / self.period).round() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_numbers_and_slots_convert_both_ways() {
        let r = RobotId::from_index(0);
        assert_eq!((r.get(), r.index()), (1, 0));
        assert_eq!(RobotId::new(0), None);
        assert_eq!(RobotId::checked(9, 8), None);
        assert_eq!(RobotId::checked(8, 8).map(RobotId::index), Some(7));
        assert_eq!(RobotId::all(3).map(RobotId::get).collect::<Vec<_>>(), vec![1, 2, 3]);
        assert_eq!(serde_json::to_string(&r).unwrap(), "1");
        assert_eq!(r.to_string(), "1");
    }

    #[test]
    fn tick_times_are_k_times_the_period() {
        let c = SimClock::new(1e-3);
        assert_eq!(c.time(0), 0.0);
        assert_eq!(c.time(1500), 1500.0 * 1e-3);
        assert_eq!(c.periods(0.0204), 20);
    }
}
