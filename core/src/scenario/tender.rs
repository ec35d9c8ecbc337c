//! The tender matrix B(t) = diag(b_i(t)) as a schedule of phases (Section 3.2, ERRATA 5, 11).

/// One phase of the schedule: robots (0-based) with b_i = `b` during [from, until).
#[derive(Debug, Clone, PartialEq)]
pub struct TenderPhase {
    /// Start (s), inclusive.
    pub from: f64,
    /// End (s), exclusive.
    pub until: f64,
    /// Tracking robots (0-based indices).
    pub robots: Vec<usize>,
    /// b_i for those robots.
    pub b: f64,
}

/// B(t) for all robots. Validated so that the phases of one robot never overlap.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TenderSchedule {
    /// The phases, sorted by start.
    pub phases: Vec<TenderPhase>,
}

impl TenderSchedule {
    /// b_i(t) for robot `i` (0-based): the value of the phase that holds t, else 0.
    pub fn b(&self, i: usize, t: f64) -> f64 {
        self.phases.iter().find(|p| p.from <= t && t < p.until && p.robots.contains(&i)).map_or(0.0, |p| p.b)
    }

    /// Fills `out[i] = b_i(t)` for every robot, without allocating.
    pub fn fill(&self, t: f64, out: &mut [f64]) {
        out.iter_mut().for_each(|b| *b = 0.0);
        for p in self.phases.iter().filter(|p| p.from <= t && t < p.until) {
            for &i in &p.robots {
                out[i] = p.b;
            }
        }
    }

    /// The times in [0, horizon] at which B(t) may change, sorted, with 0 and the horizon:
    /// consecutive pairs are the tender phases used by the tracking metrics.
    pub fn boundaries(&self, horizon: f64) -> Vec<f64> {
        let mut t: Vec<f64> = vec![0.0, horizon];
        for p in &self.phases {
            t.push(p.from);
            t.push(p.until.min(horizon));
        }
        t.sort_by(f64::total_cmp);
        t.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b1() -> TenderSchedule {
        // ERRATA 11, B1: robots 2, 3 in [0, 15), robots 3, 4 in [15, 30).
        TenderSchedule {
            phases: vec![
                TenderPhase { from: 0.0, until: 15.0, robots: vec![1, 2], b: 1.0 },
                TenderPhase { from: 15.0, until: 30.0, robots: vec![2, 3], b: 1.0 },
            ],
        }
    }

    #[test]
    fn b_follows_phases_with_half_open_intervals() {
        let s = b1();
        assert_eq!(s.b(1, 0.0), 1.0);
        assert_eq!(s.b(1, 15.0), 0.0);
        assert_eq!(s.b(2, 14.99), 1.0);
        assert_eq!(s.b(2, 15.0), 1.0);
        assert_eq!(s.b(3, 15.0), 1.0);
        assert_eq!(s.b(3, 30.0), 0.0);
        assert_eq!(s.b(0, 5.0), 0.0);
        let mut out = vec![9.0; 8];
        s.fill(20.0, &mut out);
        assert_eq!(out, vec![0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn boundaries_cover_the_horizon() {
        assert_eq!(b1().boundaries(50.0), vec![0.0, 15.0, 30.0, 50.0]);
        assert_eq!(TenderSchedule::default().boundaries(10.0), vec![0.0, 10.0]);
    }
}
