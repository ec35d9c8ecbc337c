//! A tick's torques as they come in, the two ways a plant takes them: the lockstep wait (every
//! live agent's torque, or the deadline) and the real-time window (the wall period, each torque
//! applied from its arrival). Both only gather torques and keep time; the tick's order around
//! them is [`formation_core::protocol::PlantTick::end_tick`].

use super::super::Inbound;
use super::super::controllers::Controllers;
use super::super::latency::LatencyBook;
use super::super::planned::Planned;
use super::super::wire::SensorOut;
use anyhow::{Result, bail};
use formation_bus::{CancellationToken, Throttle};
use formation_core::ids::RobotId;
use formation_core::protocol::PlantTick;
use formation_core::scenario::ControllerLoss;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

/// The torques of the tick under way: which came, what was missed, and the books.
pub(crate) struct Gather {
    pub ctl: Controllers,
    pub book: LatencyBook,
    /// Robots whose torque for the tick under way came.
    fresh: Vec<bool>,
    /// Real time: the fraction of the tick each arm has run.
    done: Vec<f64>,
    /// Ticks that missed a torque, and the torques missed.
    pub misses: u64,
    pub missing: u64,
    missed_log: Throttle,
    policy: ControllerLoss,
}

/// When a lockstep wait gives up and sends the sample again.
pub(crate) struct Waits {
    /// The sample of the tick went out then.
    pub sent: Instant,
    /// The wait ends then at the latest (a miss).
    pub deadline: Instant,
    /// A sample whose torque has not come is sent again after this.
    pub resend: Duration,
}

impl Gather {
    pub fn new(n: usize, book: LatencyBook, policy: ControllerLoss) -> Self {
        Self {
            ctl: Controllers::new(n),
            book,
            fresh: vec![false; n],
            done: vec![0.0; n],
            misses: 0,
            missing: 0,
            missed_log: Throttle::new(),
            policy,
        }
    }

    /// Lockstep (and real time's settle phase): waits until the torque for tick k of every
    /// live agent is in, the deadline, or a shutdown (the caller looks). A live agent still
    /// awaited after `resend` is sent its sample again; an agent that comes back is sent it.
    pub fn lockstep_wait(
        &mut self,
        k: u64,
        plant: &mut PlantTick,
        w: &Waits,
        io: (&SensorOut, &Receiver<Inbound>, &CancellationToken),
        planned: &mut Planned,
    ) -> Result<()> {
        let (sensors, rx, shutdown) = io;
        let n = self.fresh.len();
        let mut resend_at = w.sent + w.resend;
        self.fresh.iter_mut().for_each(|f| *f = false);
        let mut awaited = self.ctl.alive.iter().filter(|a| **a).count();
        while awaited > 0 {
            let now = Instant::now();
            if now >= w.deadline || shutdown.is_cancelled() {
                break;
            }
            if now >= resend_at {
                // A re-request: the sample again to every live agent still awaited.
                for i in (0..n).filter(|&i| !self.fresh[i] && self.ctl.alive[i]) {
                    sensors.publish_one(i, &plant.sensed()[i])?;
                    self.ctl.resent += 1;
                }
                resend_at = now + w.resend;
            }
            // Waits in slices so a shutdown is seen within 50 ms, not at the deadline.
            let wait = (w.deadline.min(resend_at) - now).min(Duration::from_millis(50));
            match rx.recv_timeout(wait) {
                Ok(Inbound::Torque(cmd, at)) => {
                    let i = cmd.robot.index();
                    if cmd.tick == k && !self.fresh[i] {
                        self.fresh[i] = true;
                        if self.ctl.alive[i] {
                            awaited -= 1;
                        }
                    }
                    self.book.offer(plant, &cmd, at, k + 1);
                }
                Ok(Inbound::Brake(cmd, _)) => {
                    self.ctl.brake(plant, &cmd, k, false);
                }
                Ok(Inbound::Shared(i, tick)) => planned.saw_shared(i, tick),
                Ok(Inbound::Alive(i, up)) => {
                    if self.ctl.change(plant, self.policy, i, up, k) && !self.fresh[i] {
                        sensors.publish_one(i, &plant.sensed()[i])?;
                    }
                    awaited = (0..n).filter(|&i| !self.fresh[i] && self.ctl.alive[i]).count();
                }
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => bail!("the torque subscription closed"),
            }
        }
        if shutdown.is_cancelled() {
            return Ok(());
        }
        self.count_lost();
        if awaited > 0 {
            self.misses += 1;
            self.missing += awaited as u64;
            let who: Vec<usize> =
                (0..n).filter(|&i| !self.fresh[i] && self.ctl.alive[i]).map(|i| RobotId::from_index(i).get()).collect();
            tracing::warn!(tick = k, missing = ?who, misses = self.misses, "torques of live agents missing at the deadline: holding the previous ones");
        }
        Ok(())
    }

    /// Real time: tick k's wall period [`start`, `start` + `period`). Like a real robot, the
    /// plant applies each torque from the moment it arrives: arm i is integrated with its
    /// previous torque up to the arrival (as a fraction of the period) and with the new one
    /// after it; a brake command brakes it from its arrival. A robot with no torque for tick k
    /// by the end of the period holds its previous one (a miss).
    pub fn window(
        &mut self,
        k: u64,
        plant: &mut PlantTick,
        (start, period): (Instant, Duration),
        rx: &Receiver<Inbound>,
        planned: &mut Planned,
    ) -> Result<()> {
        let end = start + period;
        self.done.iter_mut().for_each(|f| *f = 0.0);
        self.fresh.iter_mut().for_each(|f| *f = false);
        loop {
            let now = Instant::now();
            if now >= end {
                break;
            }
            let from = match rx.recv_timeout(end - now) {
                Ok(Inbound::Shared(i, tick)) => {
                    planned.saw_shared(i, tick);
                    None
                }
                Ok(Inbound::Alive(i, up)) => {
                    self.ctl.change(plant, self.policy, i, up, k);
                    None
                }
                Ok(Inbound::Torque(cmd, at)) => {
                    let i = cmd.robot.index();
                    if cmd.tick == k {
                        self.fresh[i] = true;
                    }
                    self.book.offer(plant, &cmd, at, k + 1).then_some((i, at))
                }
                // Braked from its arrival on, like a fresh torque.
                Ok(Inbound::Brake(cmd, at)) => self.ctl.brake(plant, &cmd, k, true).then_some((cmd.robot.index(), at)),
                Err(RecvTimeoutError::Timeout) => break,
                Err(RecvTimeoutError::Disconnected) => bail!("the torque subscription closed"),
            };
            if let Some((i, at)) = from {
                apply_from(plant, i, at.saturating_duration_since(start), period, &mut self.done[i]);
            }
        }
        for (i, f) in self.done.iter().enumerate() {
            plant.advance_span(i, 1.0 - f);
        }
        self.count_lost();
        let missed = self.fresh.iter().filter(|f| !**f).count();
        if missed > 0 {
            self.misses += 1;
            self.missing += missed as u64;
            if self.missed_log.hit().is_some() {
                tracing::warn!(
                    tick = k,
                    missed,
                    misses = self.misses,
                    "torques of tick k did not arrive within the period: held"
                );
            }
        }
        Ok(())
    }

    /// A robot whose agent is gone ran this tick without its controller.
    fn count_lost(&mut self) {
        for (i, lost) in self.ctl.lost_ticks.iter_mut().enumerate() {
            if !self.fresh[i] && !self.ctl.alive[i] {
                *lost += 1;
            }
        }
    }
}

/// Real time: robot i's new command, taken `into` its tick of `period`, acts from its arrival:
/// the arm runs with the old one up to there (`done` is the fraction of the tick already run).
fn apply_from(plant: &mut PlantTick, i: usize, into: Duration, period: Duration, done: &mut f64) {
    let f = into.div_duration_f64(period).clamp(0.0, 1.0);
    plant.advance_span(i, f - *done);
    *done = f;
    plant.reapply(i);
}
