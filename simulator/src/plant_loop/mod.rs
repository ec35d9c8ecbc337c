//! The plant thread's loop: per tick, keep time, carry out the boundary's planned faults,
//! publish the sensor samples, gather the torques ([`gather`]: the lockstep wait or the
//! real-time window), then end the tick with [`PlantTick::end_tick`], the one order every
//! runner shares (the in-process runs and `fleet report` drive it too), and publish the
//! progress.

use super::Inbound;
use super::controllers::{Controllers, watch_brakes};
use super::latency::{LatencyBook, RING};
use super::planned;
use super::wire::SensorOut;
use anyhow::{Context, Result};
use formation_bus::{CancellationToken, Publisher, Throttle};
use formation_core::ids::SimClock;
use formation_core::messages::state::{Mode, SimProgress, SimState};
use formation_core::protocol::{Observer, PlantTick, TickEnd};
use formation_core::scenario::{ActuatorWatchdog, Scenario};
use formation_sim::record::{Observe, Recorder, Theta};
use gather::{Gather, Waits};
use hdrhistogram::Histogram;
use std::sync::Mutex;
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

mod gather;

/// How the plant keeps time.
pub(crate) struct Timing {
    pub mode: Mode,
    pub rate: f64,
    pub lockstep_deadline: Duration,
    pub resend: Duration,
    pub deadline_fraction: f64,
    /// Real time: ticks [0, settle_ticks) wait for every live agent's torque (`--settle-s`).
    pub settle_ticks: u64,
    pub planned: planned::Planned,
}

/// Real time, settle phase: how long a tick waits for its torques at most.
const SETTLE_WAIT: Duration = Duration::from_secs(1);

/// What the plant thread hands back.
pub(crate) struct LoopOut {
    pub rec: formation_sim::Recording,
    pub misses: u64,
    pub missing: u64,
    pub late: u64,
    /// Realtime ticks whose sensor data went out after their own deadline (the plant loop was
    /// behind the wall clock).
    pub overruns: u64,
    pub latency: Histogram<u64>,
    /// Time to publish one tick's sensor samples (µs).
    pub publish: Histogram<u64>,
    /// Counters of the sensor (0 -> i) and actuator (i -> 0) links under chaos.
    pub plant_links: Vec<formation_core::messages::state::LinkCounters>,
    /// Real time: stalls longer than the watchdog after which the loop resumed at the wall
    /// clock, and the wall time they took.
    pub stalls: u64,
    pub stalled_s: f64,
    /// Real time: the settle phase's ticks and wall time.
    pub settle: (u64, f64),
    /// Real time: what the actuator watchdog did.
    pub watchdog: Option<formation_core::protocol::WatchdogCounts>,
    /// Real time: the agents' brake commands the plant took, per robot.
    pub brake_commands: Vec<u64>,
    pub controllers: Controllers,
    /// The planned process faults carried out.
    pub planned: Vec<serde_json::Value>,
}

/// What the loop talks to.
pub(crate) struct Io<'a> {
    pub sensors: &'a mut SensorOut,
    pub progress: &'a Publisher,
    pub rx: &'a Receiver<Inbound>,
    pub state: &'a Mutex<SimState>,
    pub shutdown: &'a CancellationToken,
}

/// Real time: the wall clock of the ticks. Tick k's wall slot starts at `anchor` + k periods;
/// a stall or the settle phase moves the anchor.
struct Pace {
    start: Instant,
    anchor: Instant,
    period: Duration,
    /// A loop this far behind the wall clock (a SIGSTOP, a starved process) resumes at the
    /// wall clock instead of running the missed ticks in a burst.
    stall_after: Duration,
    stalls: u64,
    stalled: Duration,
    /// Wall time when the settle phase ended.
    settled: Duration,
}

impl Pace {
    fn new(s: &Scenario, rate: f64) -> Self {
        let start = Instant::now();
        Self {
            start,
            anchor: start,
            period: Duration::from_secs_f64(s.sim.control_period / rate),
            // The watchdog time is validated to be at least one control period.
            stall_after: Duration::from_secs_f64(s.watchdog.after_s.max(ActuatorWatchdog::STALL_AFTER_S) / rate),
            stalls: 0,
            stalled: Duration::ZERO,
            settled: Duration::ZERO,
        }
    }

    /// The wall instant `ticks` periods after the anchor.
    fn at(&self, ticks: f64) -> Instant {
        self.anchor + self.period.mul_f64(ticks)
    }

    /// Waits for tick k's wall slot (real time). While settling a tick waits for its
    /// torques, so being behind is no stall; the real-time clock starts anew when it ends.
    fn keep_time(&mut self, k: u64, settle_ticks: u64) {
        if k > 0 && k <= settle_ticks {
            if Instant::now() > self.at(k as f64) {
                self.anchor = Instant::now() - self.period.mul_f64(k as f64);
            }
            if k == settle_ticks {
                self.settled = self.start.elapsed();
                tracing::info!(
                    ticks = k,
                    wall_s = self.settled.as_secs_f64(),
                    "settled: the real-time clock starts (torques from here on are applied as they arrive)"
                );
            }
        }
        let at = self.at(k as f64);
        let now = Instant::now();
        if at > now {
            std::thread::sleep(at - now);
        } else if now - at > self.stall_after {
            let behind = now - at;
            self.anchor += behind;
            self.stalls += 1;
            self.stalled += behind;
            tracing::warn!(
                tick = k,
                behind_ms = behind.as_secs_f64() * 1e3,
                stalls = self.stalls,
                "the plant loop stalled: resuming at the wall clock, the missed ticks are not run in a burst"
            );
        }
    }
}

/// Drives the plant's tick ([`PlantTick`]): publish the sensor samples, gather torques until
/// the tick's deadline (lockstep: every torque or the wall-clock deadline; realtime: the end
/// of the wall period, applying each torque from its arrival), then end the tick.
pub(crate) fn run_loop(s: &Scenario, mut timing: Timing, io: Io<'_>) -> Result<LoopOut> {
    let n = s.len();
    let planned = &mut timing.planned;
    let clock = SimClock::new(s.sim.control_period);
    let mut plant = PlantTick::new(s);
    let realtime = timing.mode == Mode::Realtime;
    if realtime {
        plant.arm_watchdog(&s.watchdog);
    }
    let mut pace = Pace::new(s, timing.rate);
    let (mut braked, brake_log) = (vec![false; n], Throttle::new());
    let mut rec = Recorder::new(s, true);
    let mut b = vec![0.0; n];
    let book = LatencyBook {
        sent: [(u64::MAX, Instant::now()); RING as usize],
        hist: Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).context("latency histogram")?,
        late: 0,
    };
    let mut g = Gather::new(n, book, s.controller_loss);
    let mut overruns = 0u64;
    let mut publish = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).context("publish histogram")?;
    let (mut progress_seq, mut last_progress) = (0u64, Instant::now());
    let ticks = s.sim.ticks as u64;
    for k in 0..=ticks {
        if io.shutdown.is_cancelled() {
            abort_at(&mut rec, &plant, s, k, &mut b);
            break;
        }
        let t = clock.time(k);
        let settling = k < timing.settle_ticks;
        if realtime {
            pace.keep_time(k, timing.settle_ticks);
        }
        // Planned process faults of this boundary (at the horizon only a start, whose agent
        // answers the final sample as in the twin).
        let mut lp =
            planned::Loop { plant: &mut plant, ctl: &mut g.ctl, book: &mut g.book, rx: io.rx, shutdown: io.shutdown };
        planned.at_boundary(k, &mut lp)?;
        let publish_start = Instant::now();
        if realtime && publish_start > pace.at(k as f64 + timing.deadline_fraction) {
            overruns += 1;
        }
        io.sensors.publish_tick(plant.sense(k))?;
        let sent = Instant::now();
        g.book.sent[(k % RING) as usize] = (k, sent);
        publish.saturating_record((sent - publish_start).as_micros().max(1) as u64);
        if !realtime || settling {
            let deadline = sent + if settling { SETTLE_WAIT } else { timing.lockstep_deadline };
            let w = Waits { sent, deadline, resend: timing.resend };
            g.lockstep_wait(k, &mut plant, &w, (io.sensors, io.rx, io.shutdown), planned)?;
            if io.shutdown.is_cancelled() {
                abort_at(&mut rec, &plant, s, k, &mut b);
                break;
            }
        }
        let slot = (pace.at(k as f64), pace.period);
        let end = plant.end_tick(k, &mut Observe::new(&mut rec, s, &mut b, Theta::Held), |plant| {
            if realtime {
                watch_brakes(plant, &mut braked, k, &brake_log, s.watchdog.after_s);
            }
            if realtime && !settling {
                g.window(k, plant, slot, io.rx, planned)
            } else {
                plant.advance();
                Ok(())
            }
        })?;
        match &end {
            TickEnd::Next | TickEnd::Horizon => {}
            TickEnd::Diverged(d) => {
                // The non-finite state is recorded, never published.
                tracing::error!(t_s = d.t_s, robot = d.robot.get(), what = %d.what, "the plant diverged: run stopped");
            }
            TickEnd::Reflex => {
                rec.reflex(format!(
                    "every robot stood braked by the plant's reflex for {} s (faults.reflex_stop_s): the torques came \
                     too late (older than {} s, or {} ticks in a row without one for its own tick); {} of {k} ticks \
                     had missed a torque",
                    s.watchdog.stop_after_s, s.watchdog.after_s, s.watchdog.missed_ticks, g.misses
                ));
                tracing::error!(tick = k, t_s = t, "the reflex stopped the fleet: run ended (outcome reflex)");
            }
        }
        if !rec.ended(end) {
            break;
        }
        if let Ok(mut st) = io.state.lock() {
            st.t = t;
            st.tick = k;
            st.deadline_misses = g.misses;
            st.missing_torques = g.missing;
            if realtime {
                st.stalls = pace.stalls;
                st.braked.clear();
                st.braked.extend((0..n).filter(|&i| plant.braked(i)).map(|i| i + 1));
            }
            st.lost.clear();
            st.lost.extend((0..n).filter(|&i| !g.ctl.alive[i]).map(|i| i + 1));
        }
        if last_progress.elapsed() >= Duration::from_millis(100) {
            last_progress = Instant::now();
            progress_seq += 1;
            let msg = SimProgress {
                tick: k,
                t_s: t,
                horizon_s: s.sim.horizon,
                done: false,
                seq: progress_seq,
                formation_error: rec.last_formation_error().filter(|e| e.is_finite()),
            };
            io.progress.put_json_blocking(&msg)?;
        }
    }
    let rec = rec.finish(plant.steps(), pace.start.elapsed().as_secs_f64());
    // The last state recorded: T for a complete run, earlier for a diverged or stopped one.
    let t_end = rec.times.last().copied().unwrap_or(0.0);
    let (k_end, complete) = (clock.periods(t_end), rec.end.is_none());
    if let Ok(mut st) = io.state.lock() {
        st.t = t_end;
        st.tick = k_end;
        st.done = complete;
    }
    progress_seq += 1;
    let last = SimProgress {
        tick: k_end,
        t_s: t_end,
        horizon_s: s.sim.horizon,
        done: complete,
        seq: progress_seq,
        formation_error: rec.formation_error.last().copied().filter(|e| e.is_finite()),
    };
    if let Err(e) = io.progress.put_json_blocking(&last) {
        tracing::warn!(err = %e, "publishing the last progress message");
    }
    Ok(LoopOut {
        rec,
        misses: g.misses,
        missing: g.missing,
        late: g.book.late,
        overruns,
        stalls: pace.stalls,
        stalled_s: pace.stalled.as_secs_f64(),
        settle: (timing.settle_ticks.min(ticks), pace.settled.as_secs_f64()),
        watchdog: plant.watchdog_counts(),
        brake_commands: plant.brake_commands().to_vec(),
        controllers: g.ctl,
        planned: std::mem::take(&mut planned.done),
        latency: g.book.hist,
        publish,
        plant_links: plant.link_counters(),
    })
}

/// Stopped early (a signal, or the launcher stopping the fleet): keep what the run has, up to
/// the state at t_k, and say so in the outputs.
fn abort_at(rec: &mut Recorder, plant: &PlantTick, s: &Scenario, k: u64, b: &mut [f64]) {
    let t = SimClock::new(s.sim.control_period).time(k);
    rec.aborted(format!("stopped by a shutdown signal at tick {k} of {} (t = {t} s)", s.sim.ticks));
    Observe::new(rec, s, b, Theta::Held).observe(k, plant, false);
}
