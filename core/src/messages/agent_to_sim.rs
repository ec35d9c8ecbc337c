//! Agent -> simulator: the command of its robot's drive, on `{p}/agent/{i}/torque`: the torque
//! for one tick ([`TorqueCommand`]) or, in real time, the brake when the agent's measurement is
//! stale ([`BrakeCommand`]). Receivers tell the two apart by the kind byte ([`Command::decode`]).

use super::codec::{DecodeError, Reader, WireMessage, Writer};
use crate::ids::RobotId;
use nalgebra::Vector2;

/// `{p}/agent/{i}/torque`, schema `formation/torque/v1`, 56 bytes:
/// header, robot u32, tick u64 (of the sensor sample it answers), seq u64, tau 2×f64 (N·m),
/// theta_hat_norm f64, b f64 (the tender element the agent applied).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueCommand {
    /// Robot number.
    pub robot: RobotId,
    /// The sensor tick this torque answers.
    pub tick: u64,
    /// Agent's sequence number.
    pub seq: u64,
    /// τ_i (N·m).
    pub tau: Vector2<f64>,
    /// ‖θ̂_i‖ after the update (diagnostics).
    pub theta_hat_norm: f64,
    /// b_i(t_k) the agent used.
    pub b: f64,
}

impl WireMessage for TorqueCommand {
    const KIND: u8 = 2;
    const SIZE: usize = 56;
    const SCHEMA: &'static str = "formation/torque/v1";
    fn write(&self, w: &mut Writer<'_>) {
        w.u32(self.robot.get() as u32);
        w.u64(self.tick);
        w.u64(self.seq);
        w.v2(&self.tau);
        w.f64(self.theta_hat_norm);
        w.f64(self.b);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            robot: r.robot("robot")?,
            tick: r.u64(),
            seq: r.u64(),
            tau: r.v2("tau")?,
            theta_hat_norm: r.f64("theta_hat_norm")?,
            b: r.f64("b")?,
        })
    }
}

/// `{p}/agent/{i}/torque`, schema `formation/brake/v1`, 32 bytes: header, robot u32, tick u64
/// (the newest sensor tick the agent had), seq u64 (the torque sequence: brakes and torques
/// are numbered together), age_s f64 (how old that measurement was, wall seconds).
///
/// The agent's safe command on a stale measurement (real time only): brake the robot, τ = -D q̇
/// per joint with the plant's `plant.brake_damping`, until a torque for a newer tick comes.
/// The damping law is evaluated by the drive, the only place with the current q̇ (the agent's
/// velocity is as old as its measurement). A brake for tick h supersedes the torque for h.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrakeCommand {
    /// Robot number.
    pub robot: RobotId,
    /// The newest sensor tick the agent had when it gave up on it.
    pub tick: u64,
    /// Agent's sequence number (shared with its torques).
    pub seq: u64,
    /// Age of that measurement when the brake was sent (wall s, >= 0).
    pub age_s: f64,
}

impl WireMessage for BrakeCommand {
    const KIND: u8 = 6;
    const SIZE: usize = 32;
    const SCHEMA: &'static str = "formation/brake/v1";
    fn write(&self, w: &mut Writer<'_>) {
        w.u32(self.robot.get() as u32);
        w.u64(self.tick);
        w.u64(self.seq);
        w.f64(self.age_s);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        let (robot, tick, seq, age_s) = (r.robot("robot")?, r.u64(), r.u64(), r.f64("age_s")?);
        if age_s < 0.0 {
            return Err(DecodeError::Range { field: "age_s", reason: format!("{age_s}: an age is >= 0") });
        }
        Ok(Self { robot, tick, seq, age_s })
    }
}

/// What a drive's command key carries: a torque or a brake.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// `formation/torque/v1`.
    Torque(TorqueCommand),
    /// `formation/brake/v1`.
    Brake(BrakeCommand),
}

impl Command {
    /// Decodes either kind (by the header's kind byte; anything else is refused).
    pub fn decode(bytes: &[u8]) -> Result<Self, DecodeError> {
        match bytes.get(2) {
            Some(&BrakeCommand::KIND) => BrakeCommand::decode(bytes).map(Self::Brake),
            _ => TorqueCommand::decode(bytes).map(Self::Torque),
        }
    }

    /// The robot it commands.
    pub fn robot(&self) -> RobotId {
        match self {
            Self::Torque(c) => c.robot,
            Self::Brake(c) => c.robot,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_brake_round_trips_and_is_told_from_a_torque() {
        let b = BrakeCommand { robot: RobotId::of(4), tick: 70, seq: 71, age_s: 0.25 };
        let bytes = b.encode();
        assert_eq!(bytes.len(), BrakeCommand::SIZE);
        assert_eq!(Command::decode(&bytes).unwrap(), Command::Brake(b));
        let t = TorqueCommand {
            robot: RobotId::of(4),
            tick: 70,
            seq: 70,
            tau: Vector2::new(1.0, -1.0),
            theta_hat_norm: 2.0,
            b: 0.0,
        };
        assert_eq!(Command::decode(&t.encode()).unwrap(), Command::Torque(t));
        assert!(TorqueCommand::decode(&bytes).is_err(), "a brake is not a torque");
    }

    #[test]
    fn malformed_brakes_are_refused() {
        let good = BrakeCommand { robot: RobotId::of(1), tick: 0, seq: 0, age_s: 0.1 }.encode();
        assert!(matches!(Command::decode(&good[..31]), Err(DecodeError::Length { .. })));
        let mut neg = good.clone();
        neg[24..32].copy_from_slice(&(-1.0f64).to_le_bytes());
        assert!(matches!(Command::decode(&neg), Err(DecodeError::Range { field: "age_s", .. })));
        let mut nan = good.clone();
        nan[24..32].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(matches!(Command::decode(&nan), Err(DecodeError::NonFinite(_))));
        let mut zero = good.clone();
        zero[4..8].copy_from_slice(&0u32.to_le_bytes());
        assert!(Command::decode(&zero).is_err());
        assert!(Command::decode(&[]).is_err());
        let mut other = good;
        other[2] = 9;
        assert!(Command::decode(&other).is_err());
    }
}
