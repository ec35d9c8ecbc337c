//! The plant's side of the wire: each tick's sensor samples out, on each robot's key or, for
//! the robots of an agent host named by `--host`, in one sensor batch on the host's key; and
//! the commands in, from each robot's torque key or from any host's torque batch.

use anyhow::Result;
use formation_bus::{Bus, Publisher};
use formation_core::Ids;
use formation_core::messages::agent_to_sim::Command;
use formation_core::messages::batch::{self, BatchWriter, SENSOR_BATCH, TORQUE_BATCH};
use formation_core::messages::sim_to_agent::SensorSample;
use formation_core::messages::{DecodeError, WireMessage, keys};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

/// Checks a sample of `{p}/agent/{i}/torque`: it decodes (a torque or a brake) and the robot
/// in it is the robot of its key and of the fleet.
pub fn decode_command(prefix: &str, key: &str, payload: &[u8], n: usize) -> Result<Command, DecodeError> {
    let cmd = Command::decode(payload)?;
    let robot = cmd.robot();
    if keys::robot_of(prefix, key) != Some(robot) || robot.get() > n {
        return Err(DecodeError::Range { field: "robot", reason: format!("robot {robot} on key {key}") });
    }
    check_b(cmd)
}

fn check_b(cmd: Command) -> Result<Command, DecodeError> {
    if let Command::Torque(t) = &cmd
        && !(t.b.is_finite() && t.b >= 0.0)
    {
        return Err(DecodeError::Range { field: "b", reason: format!("{}", t.b) });
    }
    Ok(cmd)
}

/// Checks a sample of `{p}/host/{set}/torque` (a [`TORQUE_BATCH`]): every entry is a command
/// as [`decode_command`] checks it, of a robot of `{set}` and of the fleet. Only when every
/// entry is good are they handed to `each`, in order (a batch is refused whole).
pub fn decode_command_batch(
    prefix: &str,
    key: &str,
    payload: &[u8],
    n: usize,
    mut each: impl FnMut(Command),
) -> Result<usize, DecodeError> {
    let Some(set) = keys::host_of(prefix, key) else {
        return Err(DecodeError::Range { field: "key", reason: format!("{key} is not a host's key") });
    };
    let entries = batch::entries(payload, TORQUE_BATCH)?;
    let check = |e: &[u8]| {
        let cmd = check_b(Command::decode(e)?)?;
        let robot = cmd.robot().get();
        if robot > n || !formation_core::ids::chunk_contains(set, robot) {
            return Err(DecodeError::Range { field: "robot", reason: format!("robot {robot} in a batch on {key}") });
        }
        Ok(cmd)
    };
    for e in entries {
        check(e)?;
    }
    let mut count = 0;
    for e in entries {
        each(check(e)?);
        count += 1;
    }
    Ok(count)
}

/// What went over the host batches (metrics.json `fleet.batches`).
#[derive(Debug, Default)]
pub(crate) struct BatchCounts {
    /// Sensor batches published.
    pub sensor_batches: AtomicU64,
    /// Torque batches taken, and the commands in them.
    pub torque_batches: AtomicU64,
    pub batched_commands: AtomicU64,
}

impl BatchCounts {
    pub(crate) fn json(&self, hosts: usize) -> serde_json::Value {
        serde_json::json!({
            "hosts": hosts,
            "sensor_batches_sent": self.sensor_batches.load(Relaxed),
            "torque_batches_taken": self.torque_batches.load(Relaxed),
            "commands_in_torque_batches": self.batched_commands.load(Relaxed),
        })
    }
}

/// Where each robot's sensor samples go.
pub(crate) struct SensorOut {
    pub(crate) counts: Arc<BatchCounts>,
    per_robot: Vec<Publisher>,
    /// Per host: its robots (0-based) and its batch key's publisher.
    hosts: Vec<(Vec<usize>, Publisher)>,
    batched: Vec<bool>,
    writer: BatchWriter,
}

impl SensorOut {
    /// Declares the publishers of `n` robots and of the `hosts` (checked before).
    pub(crate) async fn declare(bus: &Bus, n: usize, hosts: &[Ids]) -> Result<Self> {
        let p = bus.prefix().to_string();
        let mut per_robot = Vec::with_capacity(n);
        for i in 1..=n {
            per_robot.push(bus.publisher(&keys::sensor(&p, i), Some(SensorSample::SCHEMA)).await?);
        }
        let mut batched = vec![false; n];
        let mut out = Vec::with_capacity(hosts.len());
        for h in hosts {
            let robots: Vec<usize> = h.0.iter().map(|&i| i - 1).collect();
            for &i in &robots {
                batched[i] = true;
            }
            out.push((robots, bus.publisher(&keys::host_sensor(&p, h), Some(SENSOR_BATCH.schema)).await?));
        }
        Ok(Self { counts: Arc::default(), per_robot, hosts: out, batched, writer: BatchWriter::new(SENSOR_BATCH) })
    }

    /// One tick's samples (index i = robot i + 1): one batch per host, every other robot's
    /// sample on its own key.
    pub(crate) fn publish_tick(&mut self, samples: &[SensorSample]) -> Result<()> {
        for (i, m) in samples.iter().enumerate() {
            if !self.batched[i] {
                self.per_robot[i].put_blocking(m.encode())?;
            }
        }
        for (robots, publisher) in &self.hosts {
            self.writer.clear();
            for &i in robots {
                self.writer.push(&samples[i]);
            }
            publisher.put_blocking(self.writer.finish())?;
            self.counts.sensor_batches.fetch_add(1, Relaxed);
        }
        Ok(())
    }

    /// Robot `i`'s (0-based) sample again (a re-request, an agent back): on its own key,
    /// where a host listens too.
    pub(crate) fn publish_one(&self, i: usize, m: &SensorSample) -> Result<()> {
        Ok(self.per_robot[i].put_blocking(m.encode())?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_core::RobotId;
    use formation_core::messages::agent_to_sim::TorqueCommand;
    use nalgebra::Vector2;

    fn torque(i: usize, b: f64) -> TorqueCommand {
        TorqueCommand { robot: RobotId::of(i), tick: 3, seq: 3, tau: Vector2::new(1.0, 2.0), theta_hat_norm: 1.0, b }
    }

    fn batch_of(cmds: &[TorqueCommand]) -> Vec<u8> {
        let mut w = BatchWriter::new(TORQUE_BATCH);
        cmds.iter().for_each(|c| w.push(c));
        w.finish()
    }

    #[test]
    fn a_host_batch_is_taken_only_for_the_robots_of_its_key() {
        let good = batch_of(&[torque(1, 0.0), torque(2, 0.5)]);
        let mut got = Vec::new();
        assert_eq!(decode_command_batch("p", "p/host/1-2/torque", &good, 4, |c| got.push(c.robot().get())), Ok(2));
        assert_eq!(got, [1, 2]);
        // A robot of another host, of no robot of the fleet, a bad b: the whole batch is refused.
        let mut none = 0;
        for (key, payload, n) in [
            ("p/host/1/torque", good.clone(), 4),
            ("p/host/1-2/torque", good.clone(), 1),
            ("p/host/1-2/torque", batch_of(&[torque(1, 0.0), torque(2, f64::INFINITY)]), 4),
            ("p/agent/1/torque", good.clone(), 4),
            ("p/host/1-2/torque", torque(1, 0.0).encode(), 4),
        ] {
            assert!(decode_command_batch("p", key, &payload, n, |_| none += 1).is_err(), "{key}");
        }
        assert_eq!(none, 0, "nothing of a refused batch reaches the plant");
    }
}
