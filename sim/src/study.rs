//! Sampled against continuous: what sampling does to the paper's law.
//!
//! [`q_difference`] measures two recordings of one scenario against each other at their common
//! record times; [`sampling_study`] runs a scenario with the continuous controller and with the
//! sampled one at several control periods over a window from t = 0, and gives for each period
//! the largest difference in q from the continuous run (the transient, where sampling matters
//! most) and its curve over time.

use crate::inprocess::{RunOptions, run};
use crate::record::Recording;
use formation_core::scenario::{ConfigError, ScenarioFile, validate};
use serde::Serialize;

/// max over robots and joints of |q_a − q_b| at each common record time, as (t, difference).
/// Times are matched to 1e-9 s; a row present in one recording only is skipped.
pub fn q_difference(a: &Recording, b: &Recording) -> Vec<(f64, f64)> {
    let n = a.n.min(b.n);
    let (mut i, mut j) = (0, 0);
    let mut out = Vec::with_capacity(a.times.len().min(b.times.len()));
    while i < a.times.len() && j < b.times.len() {
        let (ta, tb) = (a.times[i], b.times[j]);
        if (ta - tb).abs() <= 1e-9 * ta.abs().max(1.0) {
            let d = (0..n)
                .flat_map(|r| {
                    let (x, y) = (a.at(i, r), b.at(j, r));
                    [(x.q[0] - y.q[0]).abs(), (x.q[1] - y.q[1]).abs()]
                })
                // NaN-propagating: a diverged run is not "0 rad from" anything.
                .fold(0.0, |m: f64, d| if d.is_nan() || m.is_nan() { f64::NAN } else { m.max(d) });
            out.push((ta, d));
            i += 1;
            j += 1;
        } else if ta < tb {
            i += 1;
        } else {
            j += 1;
        }
    }
    out
}

/// The largest difference of a [`q_difference`] curve over t <= `until` (s), and when.
pub fn max_until(curve: &[(f64, f64)], until: f64) -> Option<(f64, f64)> {
    let mut best: Option<(f64, f64)> = None; // (difference, t)
    for &(t, d) in curve.iter().filter(|(t, _)| *t <= until + 1e-12) {
        match best {
            Some((bd, _)) if bd.is_nan() || !(d.is_nan() || d > bd) => {}
            _ => best = Some((d, t)),
        }
    }
    best
}

/// One control period of a [`SamplingStudy`].
#[derive(Debug, Clone, Serialize)]
pub struct StudyRow {
    /// Control period of the sampled run (s); the plant steps once per period (RK4 at dt = T).
    pub control_period_s: f64,
    /// max |q_sampled − q_continuous| over [0, 1] s (rad).
    pub max_q_difference_first_s: f64,
    /// max |q_sampled − q_continuous| over the window (rad) ...
    pub max_q_difference: f64,
    /// ... reached at this time (s).
    pub at_s: f64,
    /// Formation error of the sampled run at the end of the window (rad).
    pub formation_error_end: f64,
    /// The difference over time, (t, rad), every record time.
    #[serde(skip)]
    pub curve: Vec<(f64, f64)>,
}

/// The sampling study of one scenario.
#[derive(Debug, Clone, Serialize)]
pub struct SamplingStudy {
    /// Scenario name.
    pub scenario: String,
    /// The window [0, window_s] compared (s).
    pub window_s: f64,
    /// Record period of every run (s): the largest control period.
    pub record_every_s: f64,
    /// Formation error of the continuous run at the end of the window (rad).
    pub continuous_formation_error_end: f64,
    /// Wall time of the continuous run (s).
    pub continuous_wall_s: f64,
    /// One row per control period, in the order given.
    pub rows: Vec<StudyRow>,
}

impl SamplingStudy {
    /// How much the largest difference falls from each period to the next (ratio of
    /// consecutive `max_q_difference_first_s`): ≈ the ratio of the periods for a first-order
    /// effect of sampling.
    pub fn ratios(&self) -> Vec<f64> {
        self.rows.windows(2).map(|w| w[0].max_q_difference_first_s / w[1].max_q_difference_first_s).collect()
    }
}

/// Runs `file` over [0, window] with the continuous controller and with the sampled controller
/// at each of `periods` (s), every run recorded at the largest period, and compares each
/// sampled run with the continuous one. Each period must divide the largest.
pub fn sampling_study(file: &ScenarioFile, periods: &[f64], window: f64) -> Result<SamplingStudy, ConfigError> {
    let record = periods.iter().copied().fold(0.0, f64::max);
    let mut base = file.clone().with_horizon(window);
    base.simulation.record_every_s = record;
    let mut cont = base.clone();
    cont.simulation.controller = "continuous".into();
    cont.simulation.control_period_s = record;
    cont.simulation.dt_s = record.min(base.simulation.dt_s);
    let cs = validate(cont)?;
    let quiet = RunOptions::default();
    let c = run(&cs, &quiet);
    let mut rows = Vec::with_capacity(periods.len());
    for &p in periods {
        let mut f = base.clone();
        f.simulation.controller = "sampled".into();
        f.simulation.control_period_s = p;
        f.simulation.dt_s = p;
        let ss = validate(f)?;
        let r = run(&ss, &quiet);
        let curve = q_difference(&r, &c);
        let (first, _) = max_until(&curve, 1.0).unwrap_or((f64::NAN, 0.0));
        let (max, at) = max_until(&curve, window).unwrap_or((f64::NAN, 0.0));
        rows.push(StudyRow {
            control_period_s: p,
            max_q_difference_first_s: first,
            max_q_difference: max,
            at_s: at,
            formation_error_end: r.formation_error_final,
            curve,
        });
    }
    Ok(SamplingStudy {
        scenario: file.name.clone(),
        window_s: window,
        record_every_s: record,
        continuous_formation_error_end: c.formation_error_final,
        continuous_wall_s: c.wall_time_s,
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_until_finds_the_peak_and_propagates_nan() {
        let c = [(0.0, 0.1), (0.5, 0.7), (1.0, 0.2), (2.0, 5.0)];
        assert_eq!(max_until(&c, 1.0), Some((0.7, 0.5)));
        assert_eq!(max_until(&c, 3.0), Some((5.0, 2.0)));
        let n = [(0.0, 0.1), (0.5, f64::NAN), (1.0, 0.2)];
        assert!(max_until(&n, 1.0).unwrap().0.is_nan());
        assert_eq!(max_until(&[], 1.0), None);
    }
}
