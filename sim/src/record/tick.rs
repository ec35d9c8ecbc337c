//! The [`Recorder`] as the end of a tick's [`Observer`]: every runner records through
//! [`PlantTick::end_tick`] with one of these, so the rows, the last state and the way a run
//! ends are the same code in the `simulator` process, the in-process runs and `fleet report`.

use super::Recorder;
use formation_core::ids::SimClock;
use formation_core::protocol::{AgentStep, Observer, PlantTick, TickEnd};
use formation_core::scenario::{Scenario, SignalSample};

/// Where ‖θ̂_i‖ and b_i of a recorded row come from.
pub enum Theta<'a> {
    /// The torque each robot's plant holds (what its agent reported with it): the fleet,
    /// the in-process twin, a re-run of a recording.
    Held,
    /// The in-process controllers themselves, with b_i from the schedule (their plant is
    /// commanded torques alone).
    Steps(&'a [AgentStep]),
}

/// The recorder of a run at the end of one tick.
pub struct Observe<'a> {
    rec: &'a mut Recorder,
    s: &'a Scenario,
    /// Scratch for b_i(t_k) of the schedule.
    b: &'a mut [f64],
    theta: Theta<'a>,
    /// The reference at a tick the runner computed already (`b` holds its b_i).
    known: Option<(u64, SignalSample)>,
}

impl<'a> Observe<'a> {
    /// Records into `rec` for scenario `s`, `b` a scratch of one entry per robot.
    pub fn new(rec: &'a mut Recorder, s: &'a Scenario, b: &'a mut [f64], theta: Theta<'a>) -> Self {
        Self { rec, s, b, theta, known: None }
    }

    /// The same, with J(t_k) at tick k known (and b_i(t_k) in `b`): not computed again.
    pub fn at(mut self, k: u64, j: SignalSample) -> Self {
        self.known = Some((k, j));
        self
    }
}

impl Observer for Observe<'_> {
    fn observe(&mut self, k: u64, plant: &PlantTick, applied: bool) {
        let Self { rec, s, b, theta, known } = self;
        let j = match *known {
            Some((at, j)) if at == k => j,
            _ => s.reference_at(SimClock::new(s.sim.control_period).time(k), b),
        };
        let tau = applied.then(|| plant.applied());
        match theta {
            Theta::Held => rec.observe(k as usize, plant.arms(), tau, |i| plant.held_theta_norm(i), plant.held_b(), &j),
            Theta::Steps(steps) => {
                rec.observe(k as usize, plant.arms(), tau, |i| steps[i].controller().theta_hat.norm(), b, &j)
            }
        }
    }
}

impl Recorder {
    /// Records how [`PlantTick::end_tick`] ended a tick (a divergence, the reflex) and says
    /// whether the run goes on. A runner that knows why the reflex stopped the fleet records
    /// it first ([`Recorder::reflex`]); the first reason stays.
    pub fn ended(&mut self, end: TickEnd) -> bool {
        match end {
            TickEnd::Next => return true,
            TickEnd::Horizon => {}
            TickEnd::Diverged(d) => self.diverged(d),
            TickEnd::Reflex => {
                self.reflex("every robot stood braked by the plant's reflex for faults.reflex_stop_s".into())
            }
        }
        false
    }
}
