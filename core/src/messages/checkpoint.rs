//! `{p}/agent/{i}/checkpoint` (JSON): the controller state an agent needs to resume after its
//! process is restarted. The agent puts one every `--checkpoint-every` ticks; the simulator
//! keeps the newest of each robot (in memory: it survives any agent's process, not the
//! simulator's, whose end ends the run) and answers queries on the same key.

use crate::ids::RobotId;
use crate::messages::DecodeError;
use serde::{Deserialize, Serialize};

/// One robot's controller state after the step of `tick`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoint {
    /// Robot number.
    pub robot: RobotId,
    /// The tick whose step produced this state (θ̂ and s̄ are those at t_{k+1}).
    pub tick: u64,
    /// θ̂_i.
    pub theta_hat: [f64; 5],
    /// s̄_i (rad·s).
    pub s_bar: [f64; 2],
    /// The torque last sent (N·m): held again if the first step after resuming is refused.
    pub tau: [f64; 2],
    /// Sequence number of the last torque message.
    pub torque_seq: u64,
    /// Version of the tender schedule in use (None: none installed yet).
    pub tender_version: Option<u64>,
}

impl Checkpoint {
    /// Checks a checkpoint read from the network for robot `robot` of a run of `ticks` ticks:
    /// its robot, a tick inside the run, finite numbers.
    pub fn check(&self, robot: RobotId, ticks: u64) -> Result<(), DecodeError> {
        let range = |field: &'static str, reason: String| Err(DecodeError::Range { field, reason });
        if self.robot != robot {
            return range("robot", format!("checkpoint of robot {} for robot {robot}", self.robot));
        }
        if self.tick > ticks {
            return range("tick", format!("tick {} is after the horizon ({ticks})", self.tick));
        }
        let finite = self.theta_hat.iter().chain(&self.s_bar).chain(&self.tau).all(|x| x.is_finite());
        if !finite {
            return range("theta_hat/s_bar/tau", "not finite".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_of_another_robot_a_later_tick_or_non_finite_is_refused() {
        let c = Checkpoint {
            robot: RobotId::of(3),
            tick: 10,
            theta_hat: [1.0; 5],
            s_bar: [0.1, -0.1],
            tau: [2.0, 3.0],
            torque_seq: 11,
            tender_version: Some(1),
        };
        assert!(c.check(RobotId::of(3), 100).is_ok());
        let text = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<Checkpoint>(&text).unwrap(), c);
        assert!(c.check(RobotId::of(4), 100).unwrap_err().to_string().contains("robot"));
        assert!(c.check(RobotId::of(3), 5).unwrap_err().to_string().contains("horizon"));
        let bad = Checkpoint { s_bar: [f64::NAN, 0.0], ..c };
        assert!(bad.check(RobotId::of(3), 100).is_err());
    }
}
