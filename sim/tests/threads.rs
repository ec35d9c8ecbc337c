//! A large generated fleet on 1, 2 and 3 threads: the same run bit for bit (the in-process
//! loop spreads each tick's robots over threads: `formation_sim::parallel`).

#![allow(clippy::unwrap_used)]

use formation_core::scenario::{generate, validate};
use formation_sim::{Recording, RunOptions};

fn bits(r: &Recording) -> Vec<u64> {
    let rows = r.rows.iter().flat_map(|s| [s.q[0], s.q[1], s.dq[0], s.dq[1], s.tau[0], s.tau[1], s.theta_hat_norm]);
    rows.chain(r.formation_error.iter().copied()).map(f64::to_bits).collect()
}

#[test]
fn a_300_robot_fleet_runs_the_same_on_any_number_of_threads() {
    let mut file = generate(300, 0.4);
    file.simulation.record_every_s = 0.01;
    let s = validate(file).unwrap();
    let run = |threads| formation_sim::run(&s, &RunOptions { settling_history: true, threads, ..Default::default() });
    let one = run(1);
    assert_eq!(one.threads, 1);
    assert!(one.end.is_none(), "the generated fleet stays finite: {:?}", one.end);
    assert!(one.formation_error.len() >= 40);
    // The formation error moves: a run that did nothing would compare equal too.
    assert!(one.formation_error_final < 0.9 * one.formation_error[0]);
    for threads in [2, 3, 0] {
        let r = run(threads);
        if threads != 0 {
            assert_eq!(r.threads, threads);
        }
        assert!(bits(&r) == bits(&one), "{threads} threads: a different run");
        assert_eq!(r.steps, one.steps);
        assert_eq!(r.settling_time_s, one.settling_time_s);
        assert_eq!(r.max_abs_torque, one.max_abs_torque);
    }
}
