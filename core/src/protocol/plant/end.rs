//! The end of a tick, written once: every runner (the `simulator` process, the in-process run,
//! the in-process twin, `fleet report`'s re-run) offers a tick's torques its own way, then calls
//! [`PlantTick::end_tick`], which records and advances in the one order they share. A runner
//! differs only in how the arms advance over the period (whole, on threads, or in real-time
//! spans as torques arrive), which it passes in.

use super::PlantTick;
use crate::plant::Divergence;

/// What a runner records at the end of a tick (its recorder).
pub trait Observer {
    /// The state at t_k = k·T_c: the arms as they are ([`PlantTick::arms`]) and, when `applied`,
    /// the torques they get over [t_k, t_{k+1}) ([`PlantTick::applied`]); without, the last
    /// state of the run.
    fn observe(&mut self, k: u64, plant: &PlantTick, applied: bool);
}

/// How [`PlantTick::end_tick`] ended tick k.
#[derive(Debug, Clone, PartialEq)]
pub enum TickEnd {
    /// Tick k + 1 follows.
    Next,
    /// k was the horizon: the final state is recorded; the run is complete.
    Horizon,
    /// The state at t_{k+1} left the finite numbers or the state bound: it is recorded as the
    /// last state, never to be published (an outcome, not a success).
    Diverged(Divergence),
    /// Real time: the whole fleet has stood braked by the reflex for its stop time
    /// ([`PlantTick::fleet_stopped`]); the state at t_k is recorded as the last.
    Reflex,
}

impl TickEnd {
    /// Whether the run goes on.
    pub fn next(&self) -> bool {
        *self == TickEnd::Next
    }
}

impl PlantTick {
    /// Ends tick k, its torques offered:
    /// 1. at the horizon (k = the scenario's ticks) observes the final state: [`TickEnd::Horizon`];
    /// 2. actuates ([`Self::actuate`]); if the reflex has stopped the fleet, observes the state as
    ///    the last: [`TickEnd::Reflex`] (never without the real-time watchdog);
    /// 3. observes the state with the torques applied;
    /// 4. `advance`s the arms over the period: [`Self::advance`], [`Self::advance_parts`] on
    ///    threads, or [`Self::advance_span`]s as torques arrive within it (an error of `advance`
    ///    ends the tick there, and is returned);
    /// 5. checks the state at t_{k+1}: out of bounds, observes it as the last:
    ///    [`TickEnd::Diverged`]; else [`TickEnd::Next`].
    pub fn end_tick<E>(
        &mut self,
        k: u64,
        obs: &mut impl Observer,
        advance: impl FnOnce(&mut Self) -> Result<(), E>,
    ) -> Result<TickEnd, E> {
        if k >= self.ticks {
            obs.observe(k, self, false);
            return Ok(TickEnd::Horizon);
        }
        self.actuate(k);
        if self.fleet_stopped(k) {
            obs.observe(k, self, false);
            return Ok(TickEnd::Reflex);
        }
        obs.observe(k, self, true);
        advance(self)?;
        if let Some(d) = self.check(k + 1) {
            obs.observe(k + 1, self, false);
            return Ok(TickEnd::Diverged(d));
        }
        Ok(TickEnd::Next)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;
    use std::convert::Infallible;

    /// Observations as (k, applied, q of robot 1).
    #[derive(Default)]
    struct Log(Vec<(u64, bool, f64)>);

    impl Observer for Log {
        fn observe(&mut self, k: u64, plant: &PlantTick, applied: bool) {
            self.0.push((k, applied, plant.arms()[0].q[0]));
        }
    }

    fn whole(p: &mut PlantTick) -> Result<(), Infallible> {
        p.advance();
        Ok(())
    }

    #[test]
    fn a_tick_observes_the_state_before_it_advances_and_the_horizon_observes_the_last() {
        let s = crate::protocol::paper_h1();
        let mut p = PlantTick::new(&s);
        let q0 = p.arms()[0].q[0];
        let mut log = Log::default();
        p.sense(0);
        p.command(0, Vector2::new(50.0, 0.0));
        assert_eq!(p.end_tick(0, &mut log, whole), Ok(TickEnd::Next));
        assert_eq!(log.0, vec![(0, true, q0)], "the state at t_0, with the torque it gets");
        assert!(p.arms()[0].q[0] != q0, "then the arm advanced under it");
        let ticks = s.sim.ticks as u64;
        let mut called = false;
        let end = p.end_tick(ticks, &mut log, |_| -> Result<(), Infallible> {
            called = true;
            Ok(())
        });
        assert_eq!(end, Ok(TickEnd::Horizon));
        assert!(!called, "the horizon does not advance");
        assert_eq!(log.0.last().map(|o| (o.0, o.1)), Some((ticks, false)));
    }

    #[test]
    fn a_divergence_observes_the_state_found_as_the_last_and_an_advance_error_ends_the_tick() {
        let s = crate::protocol::paper_h1();
        let mut p = PlantTick::new(&s);
        let mut log = Log::default();
        p.sense(0);
        let end = p.end_tick(0, &mut log, |p| -> Result<(), Infallible> {
            p.advance();
            p.plant.arms[0].q[0] = f64::NAN;
            Ok(())
        });
        let Ok(TickEnd::Diverged(d)) = end else { panic!("{end:?}") };
        assert_eq!(d.robot.get(), 1);
        assert_eq!(log.0.len(), 2);
        assert_eq!((log.0[1].0, log.0[1].1), (1, false), "the state at t_1 as found");
        assert!(log.0[1].2.is_nan());
        let mut p = PlantTick::new(&s);
        let end = p.end_tick(0, &mut Log::default(), |_| Err("the link closed"));
        assert_eq!(end, Err("the link closed"));
    }

    #[test]
    fn the_reflex_ends_the_run_at_the_tick_the_fleet_has_stood_braked_long_enough() {
        let s = crate::protocol::paper_h1();
        let mut p = PlantTick::new(&s);
        p.arm_watchdog(&s.watchdog);
        let mut log = Log::default();
        // No torque ever comes: every robot is braked from tick 0 on.
        let mut k = 0;
        let end = loop {
            p.sense(k);
            let end = p.end_tick(k, &mut log, whole).expect("infallible");
            if !end.next() {
                break end;
            }
            k += 1;
            assert!(k < s.sim.ticks as u64, "the reflex never stopped the fleet");
        };
        assert_eq!(end, TickEnd::Reflex);
        assert!(p.fleet_stopped(k));
        assert!(k > 0 && !p.fleet_stopped(k - 1), "it stops at the first such tick");
        assert_eq!(log.0.last().map(|o| (o.0, o.1)), Some((k, false)), "the state at t_k is the last");
        assert!(log.0[..log.0.len() - 1].iter().all(|o| o.1));
    }
}
