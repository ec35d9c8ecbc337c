//! One robot's machine inside an agent process and where its outputs go: the events the Zenoh
//! callbacks feed it, its publishers (or its host's batches, `--batch`), and the drive of the
//! machine (poll, publish what it emits).

use formation_bus::{Publisher, Throttle};
use formation_core::messages::WireMessage;
use formation_core::messages::agent_to_agent::Bundle;
use formation_core::messages::batch::BatchWriter;
use formation_core::messages::sim_to_agent::SensorSample;
use formation_core::messages::tender::TenderState;
use formation_core::protocol::{AgentMachine, Output, Schedule};
use std::sync::{Arc, Mutex};
use std::time::Instant;

pub(super) enum Event {
    /// A sample and its clock age on arrival (s, by its Zenoh timestamp).
    Sensor(SensorSample, Option<f64>),
    Inbox(Bundle),
    Schedule(Box<TenderState>),
}

/// An agent host's pending output (`--batch`): the commands (torques, brakes) and the shared
/// data its robots' machines emitted while one event was handled, published as one batch
/// each when it ends (the commands first: the plant waits for them; in the order emitted;
/// under the lock, so two batches never overtake each other).
pub(super) struct HostBatch {
    pub(super) pending: Mutex<(BatchWriter, BatchWriter)>,
    pub(super) publisher: Publisher,
    pub(super) shared: Publisher,
    pub(super) errors: Throttle,
}

impl HostBatch {
    pub(super) fn lock(&self) -> std::sync::MutexGuard<'_, (BatchWriter, BatchWriter)> {
        self.pending.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub(super) fn flush(&self) {
        let mut g = self.lock();
        let (commands, shared) = &mut *g;
        for (w, to) in [(commands, &self.publisher), (shared, &self.shared)] {
            if !w.is_empty()
                && let Err(e) = to.put_blocking(w.finish())
                && let Some(c) = self.errors.hit()
            {
                tracing::warn!(key = to.key(), err = %e, errors = c, "publishing failed");
            }
        }
    }
}

/// The machine and where its outputs go.
pub(super) struct Node {
    /// The host's batches (commands, shared data), if the host batches (`--batch`).
    pub(super) batch: Option<Arc<HostBatch>>,
    pub(super) machine: Mutex<AgentMachine>,
    pub(super) torque: Publisher,
    pub(super) brake: Publisher,
    pub(super) shared: Publisher,
    pub(super) checkpoint: Publisher,
    pub(super) malformed: Throttle,
    pub(super) publish_errors: Throttle,
    pub(super) refused: Throttle,
}

impl Node {
    pub(super) fn lock(&self) -> std::sync::MutexGuard<'_, AgentMachine> {
        // A panic inside the law would poison the lock; the state is still consistent enough
        // to keep serving (and the panic was logged), so recover the guard.
        self.machine.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub(super) fn on_event(&self, ev: Event) {
        let now = Instant::now();
        let mut m = self.lock();
        match ev {
            Event::Sensor(sample, age) => m.on_measurement(sample, now, age),
            Event::Inbox(b) => m.on_bundle(b),
            Event::Schedule(st) => match m.on_schedule(&st) {
                Schedule::Installed(version) => {
                    tracing::info!(robot = m.step().id().get(), version, "tender schedule installed")
                }
                Schedule::Invalid(e) => tracing::warn!(err = %e, "ignoring an invalid tender schedule"),
                Schedule::Old => {}
            },
        }
        self.poll(&mut m, now);
    }

    /// Sends the host's pending batches (after an event that may have served several robots;
    /// nothing without `--batch`).
    pub(super) fn flush(&self) {
        if let Some(b) = &self.batch {
            b.flush();
        }
    }

    pub(super) fn drive(&self, now: Instant) {
        let mut m = self.lock();
        self.poll(&mut m, now);
    }

    pub(super) fn poll(&self, m: &mut AgentMachine, now: Instant) {
        let robot = m.step().id().get();
        m.poll(now, &mut |o| match o {
            Output::Shared(d) => match &self.batch {
                Some(b) => b.lock().1.push(&d),
                None => self.publish(&self.shared, d.encode()),
            },
            Output::Torque(c) => match &self.batch {
                Some(b) => b.lock().0.push(&c),
                None => self.publish(&self.torque, c.encode()),
            },
            Output::Checkpoint(c) => match serde_json::to_vec(&c) {
                Ok(bytes) => self.publish(&self.checkpoint, bytes),
                Err(e) => tracing::warn!(err = %e, "encoding a checkpoint"),
            },
            Output::Brake { cmd, first } => {
                if first {
                    tracing::warn!(
                        robot,
                        tick = cmd.tick,
                        age_ms = cmd.age_s * 1e3,
                        "no new measurement: commanding the robot's brake until one comes"
                    );
                }
                match &self.batch {
                    Some(b) => b.lock().0.push(&cmd),
                    None => self.publish(&self.brake, cmd.encode()),
                }
            }
            Output::LateBundle { tick } => {
                tracing::warn!(robot, tick, "the relay's bundle for this tick missing at the deadline")
            }
            Output::Refused { tick, why, count } => {
                if self.refused.hit().is_some() {
                    tracing::warn!(robot, tick, refused = count, "{why}: holding the previous torque");
                }
            }
        });
    }

    pub(super) fn publish(&self, to: &Publisher, bytes: Vec<u8>) {
        if let Err(e) = to.put_blocking(bytes)
            && let Some(c) = self.publish_errors.hit()
        {
            tracing::warn!(key = to.key(), err = %e, errors = c, "publishing failed");
        }
    }
}
