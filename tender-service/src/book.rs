//! The tender book: the schedule B(t) and the signal J(t) of the scenario, plus the awards
//! accepted at runtime. Pure logic (no I/O), so every rule is unit-tested.
//!
//! An award `{robots, from_s, until_s = horizon, b = 1}` is accepted when the scenario has a
//! tracking signal, `from_s` lies at least `min_lead_s` after the latest sim time the service
//! has heard of (agents must receive it before it starts), and the schedule with the award
//! added still validates (robots in range, no overlap for any robot, nothing past the horizon).
//! Otherwise it is refused with the reason.

use formation_core::messages::tender::{AwardRequest, TenderState};
use formation_core::scenario::{TenderFile, TrackingFile, validate_tracking};

/// The schedule and its history.
#[derive(Debug, Clone)]
pub struct TenderBook {
    robots: usize,
    horizon: f64,
    tracking: Option<TrackingFile>,
    version: u64,
    seq: u64,
    now: f64,
    min_lead: f64,
    refused_progress: u64,
}

impl TenderBook {
    /// From the scenario's tracking section.
    pub fn new(robots: usize, horizon: f64, tracking: Option<TrackingFile>, min_lead: f64) -> Self {
        Self { robots, horizon, tracking, version: 1, seq: 0, now: 0.0, min_lead, refused_progress: 0 }
    }

    /// Advances the service's notion of sim time (never backwards).
    /// Sim time past the horizon (or not finite) is implausible: refused and counted, so a
    /// forged progress message cannot make every later award "too early".
    pub fn observe_time(&mut self, t: f64) {
        if !(t.is_finite() && t <= self.horizon * (1.0 + 1e-9)) {
            self.refused_progress += 1;
        } else if t > self.now {
            self.now = t;
        }
    }

    /// Latest sim time heard of.
    pub fn now(&self) -> f64 {
        self.now
    }

    /// Schedule version.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// The current tenders.
    pub fn tenders(&self) -> Vec<TenderFile> {
        self.tracking.as_ref().map(|t| t.tenders.clone()).unwrap_or_default()
    }

    /// Tries an award; on success the schedule version increases. `survives` is asked last,
    /// with the schedule the award would make: the service passes the scenario's dry run
    /// (`formation_sim::dry_run`), so a value within the bounds that the plant cannot take is
    /// refused too.
    pub fn award(
        &mut self,
        req: &AwardRequest,
        survives: impl FnOnce(&TrackingFile) -> Result<(), String>,
    ) -> Result<(), String> {
        let Some(tracking) = &self.tracking else {
            return Err("this scenario has no tracking signal ([tracking] section): nothing to award".into());
        };
        if !req.from_s.is_finite() {
            return Err(format!("from_s = {} is not a finite time", req.from_s));
        }
        let earliest = self.now + self.min_lead;
        if req.from_s < earliest {
            return Err(format!(
                "from_s = {} s is too early: sim time is already {:.3} s and an award must start at least {} s ahead (>= {:.3} s)",
                req.from_s, self.now, self.min_lead, earliest
            ));
        }
        let tender = TenderFile {
            from_s: req.from_s,
            until_s: req.until_s.unwrap_or(self.horizon),
            robots: req.robots.clone(),
            b: req.b.unwrap_or(1.0),
        };
        let mut candidate = tracking.clone();
        candidate.tenders.push(tender);
        validate_tracking(&candidate, self.robots, self.horizon).map_err(|e| e.to_string())?;
        survives(&candidate)?;
        self.tracking = Some(candidate);
        self.version += 1;
        Ok(())
    }

    /// The state message (`{p}/tender/state` and `{p}/tender/schedule`).
    pub fn state(&mut self) -> TenderState {
        self.seq += 1;
        let (b, j) = match &self.tracking {
            None => (vec![0.0; self.robots], None),
            Some(tf) => match validate_tracking(tf, self.robots, self.horizon) {
                Ok(t) => {
                    let j = t.signal.sample(self.now).j;
                    ((0..self.robots).map(|i| t.tenders.b(i, self.now)).collect(), Some([j[0], j[1]]))
                }
                Err(_) => (vec![0.0; self.robots], None),
            },
        };
        TenderState {
            version: self.version,
            seq: self.seq,
            t_s: self.now,
            horizon_s: self.horizon,
            robots: self.robots,
            tracking: self.tracking.clone(),
            b,
            j,
            refused_progress: self.refused_progress,
            stray: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_core::scenario::SignalFile;

    fn book() -> TenderBook {
        let tracking = TrackingFile {
            signal: SignalFile::PaperEq44 {},
            tenders: vec![TenderFile { from_s: 0.0, until_s: 15.0, robots: vec![1, 2, 3], b: 1.0 }],
        };
        TenderBook::new(8, 50.0, Some(tracking), 0.05)
    }

    fn req(robots: Vec<usize>, from_s: f64, until_s: Option<f64>) -> AwardRequest {
        AwardRequest { robots, from_s, until_s, b: None }
    }

    /// Issue 31, bug 4: an award within the bounds that the plant cannot take is refused by
    /// the survival check, and the schedule stays as it was.
    #[test]
    fn an_award_the_plant_cannot_take_is_refused_and_changes_nothing() {
        let mut b = book();
        b.observe_time(10.0);
        let e = b
            .award(&AwardRequest { b: Some(1000.0), ..req(vec![5], 12.0, None) }, |t| {
                assert_eq!(t.tenders.len(), 2, "the check sees the schedule with the award");
                Err("the plant diverges".into())
            })
            .unwrap_err();
        assert_eq!(e, "the plant diverges");
        assert_eq!(b.version(), 1);
        assert_eq!(b.tenders().len(), 1);
    }

    #[test]
    fn a_valid_award_changes_the_schedule_and_b() {
        let mut b = book();
        b.observe_time(10.0);
        b.award(&req(vec![5, 6], 12.0, Some(20.0)), |_| Ok(())).unwrap();
        assert_eq!(b.version(), 2);
        b.observe_time(13.0);
        let st = b.state();
        assert_eq!(st.b, vec![1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0]);
        assert_eq!(st.tracking.unwrap().tenders.len(), 2);
    }

    #[test]
    fn invalid_awards_are_refused_with_a_reason() {
        let mut b = book();
        b.observe_time(10.0);
        let e = b.award(&req(vec![2], 12.0, None), |_| Ok(())).unwrap_err();
        assert!(e.contains("robot 2 is already tendered"), "{e}");
        let e = b.award(&req(vec![9], 20.0, None), |_| Ok(())).unwrap_err();
        assert!(e.contains("robot 9 is out of range"), "{e}");
        let e = b.award(&req(vec![4], 9.0, None), |_| Ok(())).unwrap_err();
        assert!(e.contains("too early"), "{e}");
        let e = b.award(&req(vec![4], 20.0, Some(60.0)), |_| Ok(())).unwrap_err();
        assert!(e.contains("past the horizon"), "{e}");
        let e = b.award(&req(vec![4], f64::NAN, None), |_| Ok(())).unwrap_err();
        assert!(e.contains("finite"), "{e}");
        let e = b.award(&req(vec![], 20.0, None), |_| Ok(())).unwrap_err();
        assert!(e.contains("at least one robot"), "{e}");
        assert_eq!(b.version(), 1, "a refused award must not change the schedule");
        let mut none = TenderBook::new(8, 50.0, None, 0.05);
        assert!(none.award(&req(vec![1], 1.0, None), |_| Ok(())).unwrap_err().contains("no tracking signal"));
    }

    #[test]
    fn time_never_goes_backwards() {
        let mut b = book();
        b.observe_time(5.0);
        b.observe_time(3.0);
        b.observe_time(f64::NAN);
        assert_eq!(b.now(), 5.0);
    }

    #[test]
    fn progress_past_the_horizon_is_refused_and_counted() {
        let mut b = book();
        b.observe_time(1e300);
        b.observe_time(f64::INFINITY);
        assert_eq!(b.now(), 0.0, "a forged sim time must not move the clock");
        assert_eq!(b.state().refused_progress, 2);
        b.observe_time(2.0);
        assert_eq!(b.now(), 2.0);
    }
}
