//! Agent -> simulator: the torque for one tick.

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
