//! Unit tests of the plant's tick.

use super::*;
use crate::scenario::ActuatorWatchdog;

fn scenario() -> Scenario {
    super::super::paper_h1()
}

fn torque(robot: usize, tick: u64, tau: f64) -> TorqueCommand {
    TorqueCommand {
        robot: RobotId::of(robot),
        tick,
        seq: tick,
        tau: Vector2::new(tau, 0.0),
        theta_hat_norm: 1.0,
        b: 0.0,
    }
}

#[test]
fn the_newest_torque_is_held_and_none_from_the_future() {
    let mut p = PlantTick::new(&scenario());
    assert_eq!(p.sense(0).len(), 8);
    assert_eq!(p.offer(&torque(1, 0, 2.0), 1), Offered::Held);
    assert_eq!(p.offer(&torque(1, 0, 3.0), 1), Offered::Late);
    assert_eq!(p.offer(&torque(1, 1, 4.0), 1), Offered::Future);
    assert_eq!(p.actuate(0)[0], Vector2::new(2.0, 0.0));
    // Robot 2 sent nothing: it holds its previous (zero) torque.
    assert_eq!(p.applied()[1], Vector2::zeros());
}

#[test]
fn a_lost_controller_holds_its_torque_or_zero_until_a_new_one_comes() {
    let mut p = PlantTick::new(&scenario());
    p.sense(0);
    p.offer(&torque(1, 0, 2.0), 1);
    p.offer(&torque(2, 0, 3.0), 1);
    p.controller_lost(0, ControllerLoss::Hold);
    p.controller_lost(1, ControllerLoss::Zero);
    p.sense(1);
    assert_eq!(&p.actuate(1)[..2], &[Vector2::new(2.0, 0.0), Vector2::zeros()]);
    assert_eq!(p.sensed()[1].tick, 1);
    // The controller is back: its next torque is taken as usual.
    assert_eq!(p.offer(&torque(2, 1, 5.0), 2), Offered::Held);
    assert_eq!(p.actuate(1)[1], Vector2::new(5.0, 0.0));
}

#[test]
fn an_agents_brake_supersedes_the_torque_of_its_tick_and_the_next_torque_releases_it() {
    let s = scenario();
    let mut p = PlantTick::new(&s);
    p.arm_watchdog(&s.watchdog);
    let brake = |tick| BrakeCommand { robot: RobotId::of(1), tick, seq: 100 + tick, age_s: 0.2 };
    p.sense(0);
    p.offer(&torque(1, 0, 200.0), 1);
    p.actuate(0);
    p.advance();
    p.sense(1);
    assert_eq!(p.offer_brake(&brake(1), 1), Offered::Future, "a measurement not taken yet");
    assert_eq!(p.offer_brake(&brake(0), 2), Offered::Held, "supersedes the torque of tick 0");
    assert_eq!(p.offer_brake(&brake(0), 2), Offered::Late, "taken once");
    assert_eq!(p.offer(&torque(1, 0, 300.0), 2), Offered::Late, "the brake wins its own tick");
    let dq = p.arms()[0].dq;
    assert!(dq.norm() > 0.0);
    let d = s.watchdog.damping;
    assert_eq!(p.actuate(1)[0], -d.component_mul(&dq), "τ = -D q̇, opposing the motion");
    assert_eq!(p.applied()[1], Vector2::zeros(), "robot 2 holds its own (zero) torque");
    let mut braked = p.clone();
    braked.advance();
    let mut free = p.clone();
    free.asked_brake[0] = false;
    free.advance();
    assert!(braked.arms()[0].dq.norm() < free.arms()[0].dq.norm(), "the brake slows the arm");
    // A brake is never stale: an agent waking from a long pause may still stop its robot.
    for k in 2..40 {
        p.sense(k);
    }
    assert_eq!(p.offer_brake(&brake(0), 40), Offered::Late, "already braked for tick 0");
    assert_eq!(p.offer_brake(&brake(5), 40), Offered::Held, "older than the watchdog, still taken");
    assert_eq!(p.brake_commands()[0], 2);
    // The next torque for a newer tick releases it.
    assert_eq!(p.offer(&torque(1, 39, 1.0), 40), Offered::Held);
    assert_eq!(p.actuate(39)[0], Vector2::new(1.0, 0.0));
    assert_eq!(p.offer_brake(&brake(38), 40), Offered::Late, "an older brake never undoes a newer torque");
}

#[test]
fn a_lost_controller_under_brake_gets_the_damping_torque_until_its_next_torque() {
    let s = scenario();
    let mut p = PlantTick::new(&s);
    p.sense(0);
    p.offer(&torque(1, 0, 200.0), 1);
    p.actuate(0);
    p.advance();
    p.controller_lost(0, ControllerLoss::Brake);
    p.sense(1);
    let dq = p.arms()[0].dq;
    assert!(dq.norm() > 0.0, "the held torque moved the arm");
    let d = s.watchdog.damping;
    assert_eq!(p.actuate(1)[0], -d.component_mul(&dq), "τ = -D q̇, opposing the motion");
    let mut braked = p.clone();
    braked.advance();
    let mut held = p.clone();
    held.lost_brake[0] = false;
    held.actuate(1);
    held.advance();
    let (b, h) = (braked.arms()[0].dq.norm(), held.arms()[0].dq.norm());
    assert!(b < h, "the brake slows the arm the held torque drives: {b} vs {h}");
    assert_eq!(p.offer(&torque(1, 1, 5.0), 2), Offered::Held);
    assert_eq!(p.actuate(1)[0], Vector2::new(5.0, 0.0), "released by the next torque");
}

fn watchdog(after_s: f64) -> ActuatorWatchdog {
    ActuatorWatchdog { after_s, damping: Vector2::new(50.0, 40.0), missed_ticks: 0, stop_after_s: 1.0 }
}

#[test]
fn the_reflex_brakes_a_robot_whose_torques_never_answer_its_own_tick_and_only_a_fresh_one_releases_it() {
    let s = scenario();
    let mut p = PlantTick::new(&s);
    // 1 kHz: an age limit of 5 ticks, and at most 3 ticks in a row without a fresh torque.
    p.arm_watchdog(&ActuatorWatchdog { missed_ticks: 3, ..watchdog(0.005) });
    // Robot 1 answers every tick within it (fresh); robot 2 always one tick late: its
    // torques are never stale by age, but none is for its own tick.
    for k in 0..8u64 {
        p.sense(k);
        if k > 0 {
            assert_eq!(p.offer(&torque(2, k - 1, 1.0), k + 1), Offered::Held);
        }
        p.actuate(k);
        let missed = k; // ticks 0..k-1 went without robot 2's own torque
        assert_eq!(p.braked(1), missed >= 3, "tick {k}: robot 2 braked after 3 ticks without a fresh torque");
        if k > 0 {
            // A late torque within the tick releases an age brake, not this one.
            p.reapply(1);
            assert_eq!(p.braked(1), missed >= 3, "tick {k}: a late torque does not release the reflex");
        }
        assert_eq!(p.offer(&torque(1, k, 2.0), k + 1), Offered::Held);
        p.reapply(0);
        assert!(!p.braked(0), "robot 1 answers every tick in time");
        p.advance();
    }
    let c = p.watchdog_counts().unwrap();
    assert_eq!((c.engaged[1], c.engaged_on_missed[1], c.braked_ticks[1]), (1, 1, 5), "{c:?}");
    assert_eq!(c.missed_ticks_limit, 3);
    // Its torque for tick 8, within tick 8, releases it.
    p.sense(8);
    p.actuate(8);
    assert!(p.braked(1));
    assert_eq!(p.offer(&torque(2, 8, 1.0), 9), Offered::Held);
    p.reapply(1);
    assert!(!p.braked(1), "a fresh torque releases the reflex");
    assert_eq!(p.applied()[1], Vector2::new(1.0, 0.0));
}

#[test]
fn the_fleet_stops_when_every_robot_has_been_braked_for_the_stop_time() {
    let s = scenario();
    let mut p = PlantTick::new(&s);
    // 1 kHz: an age limit of 2 ticks, the stop after 5 ticks of a fully braked fleet.
    p.arm_watchdog(&ActuatorWatchdog { stop_after_s: 0.005, ..watchdog(0.002) });
    let all = |p: &PlantTick| (0..8).all(|i| p.braked(i));
    let mut first_all = None;
    for k in 0..12u64 {
        p.sense(k);
        if k == 0 {
            // Every robot answers tick 0 in time, then nothing comes.
            for r in 1..=8 {
                assert_eq!(p.offer(&torque(r, 0, 0.0), 1), Offered::Held);
            }
        }
        p.actuate(k);
        if all(&p) && first_all.is_none() {
            first_all = Some(k);
        }
        let stopped = first_all.is_some_and(|f| k - f >= 5);
        assert_eq!(p.fleet_stopped(k), stopped, "tick {k} (every robot braked from tick {first_all:?})");
        p.advance();
    }
    // Braked from tick 3 (tick 0's torques are 3 > 2 ticks old), so stopped from tick 8.
    assert_eq!(first_all, Some(3));
    assert!(p.fleet_stopped(11));
    // One robot's fresh torque is not a stopped fleet any more.
    p.sense(12);
    p.actuate(12);
    assert_eq!(p.offer(&torque(4, 12, 0.0), 13), Offered::Held);
    p.reapply(3);
    assert!(!p.fleet_stopped(12));
    p.advance();
    p.sense(13);
    p.actuate(13);
    assert!(!p.fleet_stopped(13), "the count starts again from the fleet's next fully braked tick");
}

#[test]
fn the_watchdog_brakes_a_robot_whose_torque_is_stale_and_a_fresh_torque_releases_it() {
    let s = scenario();
    let mut p = PlantTick::new(&s);
    // 1 kHz: 5 ms = 5 ticks.
    p.arm_watchdog(&watchdog(0.005));
    for k in 0..5 {
        p.sense(k);
        if k > 0 {
            // Robot 1 answers every tick; robot 2 never.
            assert_eq!(p.offer(&torque(1, k - 1, 2.0), k + 1), Offered::Held);
        }
        p.actuate(k);
        assert!(!p.braked(1), "robot 2 is not braked within 5 ticks of its last possible torque (tick {k})");
        p.advance();
    }
    // Tick 5: robot 2's newest (none, as if tick -1) is 6 ticks old: braked; robot 1 is fresh.
    p.sense(5);
    assert_eq!(p.offer(&torque(1, 4, 2.0), 6), Offered::Held);
    let dq = p.arms()[1].dq;
    assert!(dq.norm() > 0.0, "gravity moved robot 2");
    p.actuate(5);
    assert!(p.braked(1) && !p.braked(0));
    let tau = p.applied()[1];
    assert_eq!(tau, Vector2::new(-50.0 * dq[0], -40.0 * dq[1]), "the brake is -D q̇, per joint");
    assert!(tau.dot(&dq) < 0.0, "the brake opposes the motion");
    p.advance();
    p.sense(6);
    p.actuate(6);
    assert!(p.braked(1));
    // At tick 6 a torque for tick 0 (6 ticks old) is refused as stale; one for tick 4
    // releases the brake.
    assert_eq!(p.offer(&torque(2, 0, 1.0), 7), Offered::Stale);
    assert_eq!(p.offer(&torque(2, 4, 1.0), 7), Offered::Held);
    p.reapply(1);
    assert!(!p.braked(1));
    assert_eq!(p.applied()[1], Vector2::new(1.0, 0.0));
    let c = p.watchdog_counts().unwrap();
    assert_eq!((c.after_ticks, c.engaged[1], c.braked_ticks[1], c.stale_torques), (5, 1, 2, 1));
    assert_eq!((c.engaged[0], c.braked_ticks[0]), (0, 0));
}

#[test]
fn a_braked_arm_slows_down_where_a_held_torque_or_none_would_not() {
    let s = scenario();
    let run = |brake: bool| {
        let mut p = PlantTick::new(&s);
        if brake {
            p.arm_watchdog(&watchdog(0.001));
        }
        for k in 0..2000 {
            p.sense(k);
            p.actuate(k);
            p.advance();
        }
        p.arms()[0].dq.norm()
    };
    let (braked, free) = (run(true), run(false));
    println!("|q̇| of robot 1 after 2 s: braked {braked:.3} rad/s, zero torque {free:.3} rad/s");
    assert!(braked < 0.5 * free, "braked {braked} against {free}");
    assert!(braked.is_finite());
}

#[test]
fn an_unarmed_plant_steps_exactly_as_the_plain_integration() {
    // Lockstep and the in-process runs never arm the watchdog: advance() is the plant's
    // own step, bit for bit, whatever the held torques' age.
    let s = scenario();
    let mut p = PlantTick::new(&s);
    let mut plain = crate::plant::Plant::new(&s);
    for k in 0..50 {
        p.sense(k);
        p.command(0, Vector2::new(3.0, -1.0));
        let tau: Vec<_> = p.actuate(k).to_vec();
        p.advance();
        for (i, t) in tau.iter().enumerate() {
            plain.advance_arm(i, t, s.sim.control_period);
        }
    }
    assert!(p.watchdog_counts().is_none());
    assert_eq!(p.arms(), &plain.arms[..]);
}

#[test]
fn sensing_reports_tick_time_and_state_and_advancing_moves_the_arms() {
    let s = scenario();
    let mut p = PlantTick::new(&s);
    let m = p.sense(3)[2];
    assert_eq!((m.robot.get(), m.tick, m.t), (3, 3, 3.0 * s.sim.control_period));
    assert_eq!(m.q, s.robots[2].q0);
    p.actuate(0);
    p.advance();
    // Under zero torque gravity moves the arms.
    assert!(p.arms().iter().zip(&s.robots).any(|(a, r)| a.q != r.q0 || a.dq != r.dq0));
}
