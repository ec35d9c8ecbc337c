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

/// A list of distinct robots (an agent host's `--id`, a simulator's or relay's `--host`), in
/// the order given. Written as ranges where consecutive (`1-4,6`); [`Self::key_chunk`] is the
/// canonical (sorted) form that names an agent host in keys (`{p}/host/1-4/sensor`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ids(pub Vec<usize>);

fn ranges(ids: &[usize], f: &mut fmt::Formatter<'_>) -> fmt::Result {
    let mut k = 0;
    while k < ids.len() {
        let mut e = k;
        while e + 1 < ids.len() && ids[e + 1] == ids[e] + 1 {
            e += 1;
        }
        if k > 0 {
            f.write_str(",")?;
        }
        if e > k {
            write!(f, "{}-{}", ids[k], ids[e])?
        } else {
            write!(f, "{}", ids[k])?
        }
        k = e + 1;
    }
    Ok(())
}

impl fmt::Display for Ids {
    /// Ranges where they are consecutive: `1-4,6`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        ranges(&self.0, f)
    }
}

impl Ids {
    /// The canonical name of this set of robots in a key: sorted, ranges where consecutive
    /// (`3,1,2` and `1-3` are both `1-3`).
    pub fn key_chunk(&self) -> String {
        let mut v = self.0.clone();
        v.sort_unstable();
        struct Sorted<'a>(&'a [usize]);
        impl fmt::Display for Sorted<'_> {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                ranges(self.0, f)
            }
        }
        Sorted(&v).to_string()
    }

    /// True when robot `number` is in the list.
    pub fn contains(&self, number: usize) -> bool {
        self.0.contains(&number)
    }
}

impl std::str::FromStr for Ids {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        parse_ids(s)
    }
}

/// Parses a list of robots: `3`, `1-4`, `1,3,5-8` (robots from 1, each once).
pub fn parse_ids(s: &str) -> Result<Ids, String> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim) {
        let num = |x: &str| x.trim().parse::<usize>().map_err(|_| format!("`{x}` is not a robot number"));
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (num(a)?, num(b)?),
            None => (num(part)?, num(part)?),
        };
        if a == 0 || b < a {
            return Err(format!("`{part}`: robots are numbered from 1, ranges go up (e.g. 1-4)"));
        }
        if b - a >= 1 << 20 {
            return Err(format!("`{part}`: more robots than any fleet has"));
        }
        for i in a..=b {
            if out.contains(&i) {
                return Err(format!("robot {i} is given twice"));
            }
            out.push(i);
        }
    }
    Ok(Ids(out))
}

/// Checks the agent hosts of a fleet of `n` robots (a simulator's or relay's `--host`
/// flags): each names robots of 1..=n, and no robot is in two of them.
pub fn check_hosts(hosts: &[Ids], n: usize) -> Result<(), String> {
    let mut seen = vec![false; n];
    for h in hosts {
        if h.0.is_empty() {
            return Err("a host with no robot".into());
        }
        for &i in &h.0 {
            if i == 0 || i > n {
                return Err(format!("host {h}: robot {i} is not in the scenario (robots 1..={n})"));
            }
            if std::mem::replace(&mut seen[i - 1], true) {
                return Err(format!("host {h}: robot {i} is in another host too"));
            }
        }
    }
    Ok(())
}

/// True when robot `number` is in `chunk`, a list in the form of [`Ids`] (`1-4,6`), without
/// allocating (a host key's chunk, checked on every batch that arrives).
pub fn chunk_contains(chunk: &str, number: usize) -> bool {
    chunk.split(',').any(|part| {
        let num = |x: &str| x.parse::<usize>().ok();
        match part.split_once('-') {
            Some((a, b)) => matches!((num(a), num(b)), (Some(a), Some(b)) if (a..=b).contains(&number)),
            None => num(part) == Some(number),
        }
    })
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

    #[test]
    fn robot_lists_parse_print_and_refuse_what_is_not_one() {
        assert_eq!(parse_ids("3").unwrap(), Ids(vec![3]));
        assert_eq!(parse_ids("1-4").unwrap(), Ids(vec![1, 2, 3, 4]));
        let mixed = parse_ids("1,3,5-8").unwrap();
        assert_eq!(mixed, Ids(vec![1, 3, 5, 6, 7, 8]));
        assert_eq!(mixed.to_string(), "1,3,5-8");
        assert_eq!(parse_ids(&mixed.to_string()).unwrap(), mixed);
        assert!(parse_ids("0").unwrap_err().contains("from 1"));
        assert!(parse_ids("4-2").unwrap_err().contains("ranges go up"));
        assert!(parse_ids("1-3,2").unwrap_err().contains("robot 2 is given twice"));
        assert!(parse_ids("x").unwrap_err().contains("not a robot number"));
        assert!(parse_ids("1-99999999999").unwrap_err().contains("more robots"));
    }

    #[test]
    fn a_host_is_named_by_its_sorted_robots_and_membership_reads_the_name() {
        assert_eq!(parse_ids("3,1,2").unwrap().key_chunk(), "1-3");
        assert_eq!(parse_ids("8,1,2,5").unwrap().key_chunk(), "1-2,5,8");
        let chunk = parse_ids("1-4,9").unwrap().key_chunk();
        for (i, inside) in [(1, true), (4, true), (5, false), (9, true), (10, false), (0, false)] {
            assert_eq!(chunk_contains(&chunk, i), inside, "robot {i} in {chunk}");
        }
        assert!(!chunk_contains("x-y", 1) && !chunk_contains("", 1));
        let hosts = [parse_ids("1-4").unwrap(), parse_ids("5,6").unwrap()];
        assert!(check_hosts(&hosts, 6).is_ok());
        assert!(check_hosts(&hosts, 5).unwrap_err().contains("robot 6 is not in the scenario"));
        let twice = [parse_ids("1-4").unwrap(), parse_ids("4-5").unwrap()];
        assert!(check_hosts(&twice, 8).unwrap_err().contains("robot 4 is in another host"));
    }
}
