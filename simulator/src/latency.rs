//! Sensor-to-torque latency: the send time of each recent tick's sample and the histogram.

use formation_core::messages::agent_to_sim::TorqueCommand;
use formation_core::protocol::{Offered, PlantTick};
use hdrhistogram::Histogram;
use std::time::Instant;

/// Sensor send times kept to measure sensor-to-torque latency.
pub(crate) const RING: u64 = 64;

/// Sensor send times (to measure sensor-to-torque latency) and the latency figures.
pub(crate) struct LatencyBook {
    pub sent: [(u64, Instant); RING as usize],
    pub hist: Histogram<u64>,
    /// Torques older than the one held when they arrived.
    pub late: u64,
}

impl LatencyBook {
    /// Offers a received torque to the plant (answering a tick before `before`) and records
    /// its latency; true when the plant now holds it.
    pub fn offer(&mut self, plant: &mut PlantTick, cmd: &TorqueCommand, at: Instant, before: u64) -> bool {
        let held = match plant.offer(cmd, before) {
            Offered::Future | Offered::Stale => return false,
            Offered::Late => {
                self.late += 1;
                false
            }
            Offered::Held => true,
        };
        let (tick, sent) = self.sent[(cmd.tick % RING) as usize];
        if tick == cmd.tick {
            self.hist.saturating_record(at.saturating_duration_since(sent).as_micros().max(1) as u64);
        }
        held
    }
}
