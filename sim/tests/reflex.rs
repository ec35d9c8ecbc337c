//! The plant's reflex against controllers that fall behind (docs/timing.md "Real-time safety"): the paper's
//! law driven through [`PlantTick`] the way the real-time simulator drives it, with every torque
//! arriving `d` ticks after its measurement (a starved or overloaded controller). With the
//! former 50 ms age limit the plant held those torques and ran away; with the reflex's
//! defaults it brakes the robots, their state stays finite, and the whole fleet standing braked
//! for `faults.reflex_stop_s` (5 s) ends the run (outcome `reflex`).

#![allow(clippy::unwrap_used)]

use formation_core::control::{Measurement, NeighbourData, Reference};
use formation_core::ids::{RobotId, SimClock};
use formation_core::messages::agent_to_sim::TorqueCommand;
use formation_core::protocol::{AgentStep, PlantTick};
use formation_core::scenario::{ActuatorWatchdog, Scenario};
use std::collections::VecDeque;

fn h1() -> Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/paper/h1-g1-ft.toml");
    Scenario::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// How a run of `ticks` with every torque `delay` ticks late ended.
#[derive(Debug, PartialEq)]
enum End {
    Horizon,
    Diverged(f64),
    /// The fleet stood braked for the stop time, at this tick.
    Reflex(u64),
}

/// The law on `s` with the plant armed with `w`, each torque offered `delay` ticks after its
/// tick (held until then, as the real-time plant holds the newest it has).
fn late_controllers(s: &Scenario, w: &ActuatorWatchdog, delay: u64, ticks: u64) -> (End, Vec<u64>) {
    let n = s.len();
    let clock = SimClock::new(s.sim.control_period);
    let mut plant = PlantTick::new(s);
    plant.arm_watchdog(w);
    let mut steps: Vec<AgentStep> = RobotId::all(n).map(|id| AgentStep::new(s, id, false)).collect();
    let mut b = vec![0.0; n];
    let mut shared = vec![NeighbourData::default(); n];
    let mut queue: VecDeque<Vec<TorqueCommand>> = VecDeque::new();
    for k in 0..ticks {
        let j = s.reference_at(clock.time(k), &mut b);
        let samples = plant.sense(k).to_vec();
        let meas: Vec<Measurement> = samples.iter().map(|x| Measurement { q: x.q, dq: x.dq }).collect();
        let r = |i: usize| Reference { b: b[i], j: j.j, dj: j.dj, ddj: j.ddj };
        for i in 0..n {
            shared[i] = steps[i].share(k, &meas[i], &r(i)).data;
        }
        let graph = &s.topology_at(clock.time(k)).graph;
        let cmds: Vec<TorqueCommand> = (0..n)
            .map(|i| {
                let nbrs = graph.in_neighbours(i).iter().map(|&(jx, a)| (a, &shared[jx]));
                let tau = steps[i].step(&meas[i], &r(i), nbrs).out.tau;
                TorqueCommand { robot: RobotId::from_index(i), tick: k, seq: k, tau, theta_hat_norm: 0.0, b: b[i] }
            })
            .collect();
        queue.push_back(cmds);
        if queue.len() as u64 > delay {
            for c in queue.pop_front().unwrap() {
                plant.offer(&c, k + 1);
            }
        }
        plant.actuate(k);
        if plant.fleet_stopped(k) {
            return (End::Reflex(k), plant.watchdog_counts().unwrap().braked_ticks);
        }
        plant.advance();
        if let Some(d) = plant.check(k + 1) {
            return (End::Diverged(d.t_s), plant.watchdog_counts().unwrap().braked_ticks);
        }
    }
    (End::Horizon, plant.watchdog_counts().unwrap().braked_ticks)
}

#[test]
fn torques_20_ticks_late_run_away_under_the_former_age_limit_and_the_reflex_stops_the_fleet_instead() {
    let s = h1();
    // Before: 50 ms, no missed-ticks limit. A torque 20 ms old is never stale: the plant
    // holds each one and diverges within half a second (as `fleet sim` does with a 20 ms
    // actuator delay: 0.317 s).
    let former = ActuatorWatchdog { after_s: 0.05, missed_ticks: 0, ..s.watchdog };
    let (end, braked) = late_controllers(&s, &former, 20, 1500);
    assert!(matches!(end, End::Diverged(t) if t < 1.0), "{end:?}");
    assert!(braked.iter().all(|&b| b == 0), "never braked: {braked:?}");
    // The defaults: every robot braked, finite, and the fleet stopped after 5 s of that:
    // braked from tick 5 (no torque yet counts as one for tick -1, 6 > 5 ticks old), every
    // later torque refused as too old.
    assert_eq!((s.watchdog.after_s, s.watchdog.stop_after_s), (0.005, 5.0));
    let (end, braked) = late_controllers(&s, &s.watchdog, 20, 6000);
    assert_eq!(end, End::Reflex(5005), "braked ticks {braked:?}");
    // On time (each torque within its own tick), the reflex never engages.
    let (end, braked) = late_controllers(&s, &s.watchdog, 0, 1500);
    assert_eq!(end, End::Horizon);
    assert!(braked.iter().all(|&b| b == 0), "{braked:?}");
}

#[test]
fn torques_3_ticks_late_pass_the_age_limit_and_are_braked_by_the_missed_ticks_limit() {
    // 3 ticks late is within the 5 ms age limit, but no torque ever comes for its own tick:
    // with `max_missed_ticks = 50` every robot is braked after 50 such ticks, and the fleet
    // stops (here after 1 s of that). So is a fleet always one tick late (a controller slower than the
    // control period).
    let s = h1();
    let strict = ActuatorWatchdog { missed_ticks: 50, stop_after_s: 1.0, ..s.watchdog };
    for late in [1, 3] {
        let (end, braked) = late_controllers(&s, &strict, late, 3000);
        assert_eq!(end, End::Reflex(1050), "{late} ticks late: {braked:?}");
    }
    // Without the missed-ticks limit (the default) the law runs 3 ticks late unbraked.
    assert_eq!(s.watchdog.missed_ticks, 0);
    let (end, braked) = late_controllers(&s, &s.watchdog, 3, 1500);
    assert_eq!(end, End::Horizon);
    assert!(braked.iter().all(|&b| b == 0), "{braked:?}");
}
