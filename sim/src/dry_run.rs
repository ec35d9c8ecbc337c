//! Whether a scenario's plant survives its schedule: the in-process run of the lockstep fleet's
//! information pattern (previous-tick), without figures. A tender value within the plausible
//! range can still ask for a reference the law cannot follow on these arms (h4-g2-b2: b = 2
//! converges, b = 3 diverges within 0.1 s; b = 1000 within 2 ms), so the tender-service runs
//! this before it accepts an award and `fleet check` before it says ok: a bound that admits a
//! value the plant cannot take is no bound.
//!
//! The dry run starts from the scenario's initial state, not from the fleet's state when an
//! award arrives: for a lockstep fleet without faults that is the run itself; under faults
//! it is the nominal run.

use crate::RunOptions;
use crate::record::End;
use formation_core::plant::Divergence;
use formation_core::scenario::{NeighbourPattern, Scenario};

/// Most robot-ticks a dry run may take (about a second of one core in a release build): a
/// larger scenario is not dry-run ([`DryRun::TooLarge`]).
pub const MAX_ROBOT_TICKS: u64 = 4_000_000;

/// What a dry run found.
#[derive(Debug, Clone, PartialEq)]
pub enum DryRun {
    /// The plant stayed within its bounds to the horizon.
    Survives,
    /// It left them: when, which robot, what.
    Diverges(Divergence),
    /// Not run: robots × ticks above [`MAX_ROBOT_TICKS`].
    TooLarge(u64),
}

/// Runs `s` in process with the previous-tick pattern (the lockstep fleet's) to its horizon.
pub fn dry_run(s: &Scenario) -> DryRun {
    let work = s.len() as u64 * s.sim.ticks as u64;
    if work > MAX_ROBOT_TICKS {
        return DryRun::TooLarge(work);
    }
    let mut s = s.clone();
    s.sim.neighbour_pattern = NeighbourPattern::PreviousTick;
    let opts = RunOptions { settling_history: false, threads: 1, ..Default::default() };
    match crate::run(&s, &opts).end {
        Some(End::Diverged(d)) => DryRun::Diverges(d),
        _ => DryRun::Survives,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_core::scenario::ScenarioFile;

    fn b2_with(b: f64) -> Scenario {
        let text = include_str!("../../scenarios/paper/h4-g2-b2.toml");
        let mut f = ScenarioFile::parse(text).unwrap();
        for t in &mut f.tracking.as_mut().unwrap().tenders {
            t.b = b;
        }
        formation_core::scenario::validate(f).unwrap()
    }

    #[test]
    fn a_tender_value_the_plant_cannot_take_is_found_and_one_it_can_is_not() {
        assert_eq!(dry_run(&b2_with(1.0)), DryRun::Survives);
        assert_eq!(dry_run(&b2_with(2.0)), DryRun::Survives);
        let DryRun::Diverges(d) = dry_run(&b2_with(1000.0)) else { panic!("b = 1000 must diverge") };
        assert!(d.t_s < 0.01, "{d:?}");
        assert!(matches!(dry_run(&b2_with(3.0)), DryRun::Diverges(_)));
    }
}
