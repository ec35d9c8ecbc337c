//! Simulator -> agent: one robot's measured state at a tick.

use super::codec::{DecodeError, Reader, WireMessage, Writer};
use crate::ids::RobotId;
use nalgebra::Vector2;

/// `{p}/agent/{i}/sensor`, schema `formation/sensor/v1`, 64 bytes:
/// header, robot u32, tick u64, seq u64, t f64 (s), q 2×f64 (rad), dq 2×f64 (rad/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSample {
    /// Robot number (1-based).
    pub robot: RobotId,
    /// Tick k of the simulator.
    pub tick: u64,
    /// Sequence number of the simulator for this robot.
    pub seq: u64,
    /// Sim time t_k (s).
    pub t: f64,
    /// q_i(t_k) (rad).
    pub q: Vector2<f64>,
    /// q̇_i(t_k) (rad/s).
    pub dq: Vector2<f64>,
}

impl WireMessage for SensorSample {
    const KIND: u8 = 1;
    const SIZE: usize = 64;
    const SCHEMA: &'static str = "formation/sensor/v1";
    fn write(&self, w: &mut Writer<'_>) {
        w.u32(self.robot.get() as u32);
        w.u64(self.tick);
        w.u64(self.seq);
        w.f64(self.t);
        w.v2(&self.q);
        w.v2(&self.dq);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            robot: r.robot("robot")?,
            tick: r.u64(),
            seq: r.u64(),
            t: r.f64("t")?,
            q: r.v2("q")?,
            dq: r.v2("dq")?,
        })
    }
}
