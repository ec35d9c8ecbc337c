//! Sensor and actuator faults (`channel = "sensor" | "actuator"`), tick by tick: the plant's
//! side of the chaos layer, run by the `simulator` process (lockstep) and the in-process twin.
//!
//! - sensor link plant -> agent i: the sample the agent receives at tick k carries the
//!   measurement of tick k - d (d = delay rounded to control periods); a lost sample is
//!   replaced by the last measurement delivered, so **the agent holds its last measurement**;
//! - actuator link agent i -> plant: the torque applied over [t_k, t_k+1) is the one computed at
//!   tick k - d; a lost one leaves the previous torque in place, so **the plant holds the last
//!   torque**.
//!
//! A link never goes back in time (a shorter delay after a longer one keeps the newer value),
//! and before anything was delivered on a link its first value goes through. Draws come from
//! the plan's seed, one stream per link ((0, i) for sensors, (i, 0) for actuators).

use super::engine::Engine;
use super::plan::{Channel, ChaosPlan};
use crate::control::Measurement;
use crate::ids::{RobotId, SimClock};
use nalgebra::Vector2;
use std::collections::VecDeque;

/// Values of one link by tick, and the last one delivered.
#[derive(Debug, Clone)]
struct Line<T: Copy> {
    history: VecDeque<(u64, T)>,
    delivered: Option<(u64, T)>,
}

impl<T: Copy> Line<T> {
    fn new() -> Self {
        Self { history: VecDeque::new(), delivered: None }
    }

    /// Records the value of tick k and returns what the far end gets with `lag` ticks of delay
    /// (None = lost).
    fn pass(&mut self, k: u64, value: T, lag: Option<u64>, keep: usize) -> T {
        self.history.push_back((k, value));
        while self.history.len() > keep {
            self.history.pop_front();
        }
        let Some(lag) = lag else {
            return self.delivered.map_or(value, |d| d.1);
        };
        let target = k.saturating_sub(lag);
        let pick = self.history.iter().find(|(t, _)| *t >= target).copied().unwrap_or((k, value));
        match self.delivered {
            Some(d) if d.0 >= pick.0 => d.1,
            _ => {
                self.delivered = Some(pick);
                pick.1
            }
        }
    }
}

/// The sensor and actuator links of every robot.
#[derive(Debug, Clone)]
pub struct PlantLinks {
    clock: SimClock,
    keep: usize,
    sensor: Engine,
    actuator: Engine,
    sensed: Vec<Line<Measurement>>,
    torques: Vec<Line<Vector2<f64>>>,
}

impl PlantLinks {
    /// For a plan with sensor or actuator faults (None without any).
    pub fn new(plan: &ChaosPlan, n: usize, period: f64) -> Option<Self> {
        if !plan.has_plant_faults() {
            return None;
        }
        // History long enough for the longest delay the plan can draw (60 s cap per fault).
        let longest: f64 = plan
            .faults
            .iter()
            .filter(|f| f.channel != Channel::Agents)
            .map(|f| match f.effect {
                super::plan::Effect::Delay { fixed_s, jitter_s, .. } => fixed_s + 6.0 * jitter_s,
                _ => 0.0,
            })
            .sum();
        Some(Self {
            clock: SimClock::new(period),
            keep: (longest / period).ceil() as usize + 2,
            sensor: Engine::for_channel(plan.clone(), Channel::Sensor),
            actuator: Engine::for_channel(plan.clone(), Channel::Actuator),
            sensed: (0..n).map(|_| Line::new()).collect(),
            torques: (0..n).map(|_| Line::new()).collect(),
        })
    }

    fn lag(engine: &mut Engine, from: usize, to: usize, t: f64, clock: SimClock) -> Option<u64> {
        let v = engine.decide(from, to, t, 1.0);
        (v.copies > 0).then(|| clock.periods(v.delay_s))
    }

    /// What robot `i` (0-based) measures at tick k, given its true state.
    pub fn sense(&mut self, k: u64, i: usize, truth: Measurement) -> Measurement {
        let robot = RobotId::from_index(i).get();
        let lag = Self::lag(&mut self.sensor, 0, robot, self.clock.time(k), self.clock);
        self.sensed[i].pass(k, truth, lag, self.keep)
    }

    /// The torque the plant applies to robot `i` over tick k, given the one computed for it.
    pub fn actuate(&mut self, k: u64, i: usize, computed: Vector2<f64>) -> Vector2<f64> {
        let robot = RobotId::from_index(i).get();
        let lag = Self::lag(&mut self.actuator, robot, 0, self.clock.time(k), self.clock);
        self.torques[i].pass(k, computed, lag, self.keep)
    }

    /// Counters of the sensor links (from 0) and actuator links (to 0).
    pub fn counters(&self) -> impl Iterator<Item = &super::engine::LinkCounters> {
        self.sensor.counters().chain(self.actuator.counters())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::faults::plan::ChaosPlan;

    /// A plan as a scenario's `[chaos]` section (where plant faults belong).
    fn scenario_plan(text: &str) -> ChaosPlan {
        ChaosPlan::from_file(&toml::from_str(text).unwrap(), 2, "chaos.").unwrap()
    }

    fn links(text: &str) -> PlantLinks {
        PlantLinks::new(&scenario_plan(text), 2, 1e-3).unwrap()
    }

    fn m(x: f64) -> Measurement {
        Measurement { q: Vector2::new(x, 0.0), dq: Vector2::zeros() }
    }

    #[test]
    fn a_delayed_sensor_delivers_the_measurement_of_d_ticks_ago() {
        let mut l = links("[[fault]]\nkind = \"delay\"\nfixed_ms = 3\nchannel = \"sensor\"\nagents = [2]");
        let got: Vec<f64> = (0..8).map(|k| l.sense(k, 1, m(k as f64)).q[0]).collect();
        assert_eq!(got, vec![0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0]);
        assert_eq!(l.sense(8, 0, m(8.0)).q[0], 8.0, "robot 1's sensor is not hit");
    }

    #[test]
    fn a_lost_torque_leaves_the_last_one_applied() {
        let mut l = links("[[fault]]\nkind = \"partition\"\nchannel = \"actuator\"\nfrom_s = 0.002\nuntil_s = 0.005");
        let got: Vec<f64> = (0..7).map(|k| l.actuate(k, 0, Vector2::new(k as f64, 0.0))[0]).collect();
        assert_eq!(got, vec![0.0, 1.0, 1.0, 1.0, 1.0, 5.0, 6.0]);
        let c: Vec<_> = l.counters().collect();
        assert_eq!(c[0].dropped, 3);
        assert_eq!((c[0].from, c[0].to), (1, 0));
    }

    #[test]
    fn agent_faults_do_not_touch_the_plant_links() {
        let plan = scenario_plan("[[fault]]\nkind = \"loss\"\nrate = 1.0");
        assert!(PlantLinks::new(&plan, 2, 1e-3).is_none());
        let mut e = Engine::new(scenario_plan("[[fault]]\nkind = \"loss\"\nrate = 1.0\nchannel = \"sensor\""));
        assert_eq!(e.decide(1, 2, 0.0, 1.0).copies, 1, "the agents' engine ignores sensor faults");
    }
}
