//! `fleet hiccup`: how much of the wall clock this machine gives a process, and what that
//! leaves for a real-time loop, measured without the fleet (in the spirit of cyclictest and
//! jHiccup), so that a real-time fleet result can be told apart from the machine's own pauses.
//!
//! 1. **spin**: one thread per CPU reads the clock in a tight loop. A gap between two readings
//!    longer than `--gap-us` is time that thread did not run: the kernel or the hypervisor had
//!    the CPU. Reported: gaps per second above 0.1 / 0.5 / 1 / 5 ms, the longest, the share of
//!    wall time lost, and the stalls during which every thread stood still at once (nothing of
//!    ours could run anywhere).
//! 2. **paced**: one thread with the simulator's own pacing (sleep until k·T, then `--work-us`
//!    of work). A tick whose work ends after (k+1)·T is a deadline miss. No network, no other
//!    process: this is the floor of any real-time run on this machine, since a fleet tick does
//!    more work than this and crosses more scheduling decisions (sensor -> agent -> torque).
//! 3. **chain**: the paced loop's tick handed through `--chain-threads` threads and back (a
//!    blocking channel between each, the same total work split evenly), as a fleet tick goes
//!    simulator -> controller -> simulator. A tick whose token is not back by (k+1)·T is a
//!    miss. Still no network and no serialisation: what the machine's scheduling alone costs a
//!    tick that needs several threads to run in turn within one period.

use crate::cli::HiccupArgs;
use anyhow::{Context, Result, ensure};
use hdrhistogram::Histogram;
use serde::Serialize;
use std::time::{Duration, Instant};

/// A stretch of time a thread did not run: (start, length) in ns from the common start.
type Gap = (u64, u64);

/// At most this many gaps are kept per thread (preallocated; the spin loop never allocates).
const MAX_GAPS: usize = 1 << 20;

/// Gap thresholds reported (µs).
const THRESHOLDS_US: [u64; 4] = [100, 500, 1000, 5000];

/// What the spin phase found.
#[derive(Debug, Serialize)]
pub struct SpinReport {
    /// Threads that spun (one per CPU unless `--threads`).
    pub threads: usize,
    /// Wall time of the phase (s).
    pub seconds: f64,
    /// Gaps per second per thread above 0.1, 0.5, 1 and 5 ms.
    pub gaps_per_s_over_us: Vec<(u64, f64)>,
    /// The longest gap of any thread (µs).
    pub longest_gap_us: f64,
    /// Share of wall time the threads did not run, mean over threads.
    pub lost_share: f64,
    /// Stalls of every thread at once (the whole machine stood still for us): per second
    /// above 0.1, 0.5, 1 and 5 ms.
    pub machine_stalls_per_s_over_us: Vec<(u64, f64)>,
    /// The longest machine-wide stall (µs).
    pub longest_machine_stall_us: f64,
    /// Gaps not kept because a thread's buffer was full.
    pub gaps_dropped: u64,
}

/// What the paced phase found.
#[derive(Debug, Serialize)]
pub struct PacedReport {
    /// Period (µs).
    pub period_us: u64,
    /// Work per tick (µs).
    pub work_us: u64,
    /// Ticks run.
    pub ticks: u64,
    /// Ticks whose work ended after the end of their period.
    pub deadline_misses: u64,
    /// `deadline_misses / ticks`.
    pub miss_share: f64,
    /// How late the loop woke after k·T (µs): p50, p99, p99.9, max.
    pub wake_late_us: [u64; 4],
}

/// What the chain phase found.
#[derive(Debug, Serialize)]
pub struct ChainReport {
    /// Threads the tick crosses in turn (the pacing one included).
    pub threads: usize,
    /// Period (µs).
    pub period_us: u64,
    /// Work per tick, all threads together (µs).
    pub work_us: u64,
    /// Ticks run.
    pub ticks: u64,
    /// Ticks whose token was not back by the end of their period.
    pub deadline_misses: u64,
    /// `deadline_misses / ticks`.
    pub miss_share: f64,
    /// From the tick's start (k·T) to its token back at the pacing thread, late ones included
    /// (µs): p50, p99, p99.9, max.
    pub round_trip_us: [u64; 4],
}

/// The whole report (`--json` prints it).
#[derive(Debug, Serialize)]
pub struct HiccupReport {
    /// Spin phase.
    pub spin: SpinReport,
    /// Paced phase.
    pub paced: PacedReport,
    /// Chain phase (absent with `--chain-threads 0`).
    pub chain: Option<ChainReport>,
}

/// `fleet hiccup`.
pub fn run(a: HiccupArgs) -> Result<()> {
    let r = measure(&a)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print!("{}", render(&r));
    }
    Ok(())
}

/// Runs both phases.
pub fn measure(a: &HiccupArgs) -> Result<HiccupReport> {
    ensure!(a.seconds.is_finite() && a.seconds > 0.0, "--seconds {}: must be a positive number", a.seconds);
    ensure!(a.gap_us > 0, "--gap-us: must be at least 1");
    ensure!(a.period_us > 0, "--period-us: must be at least 1");
    ensure!(a.work_us < a.period_us, "--work-us {}: must be shorter than --period-us {}", a.work_us, a.period_us);
    ensure!(a.chain_threads != 1, "--chain-threads 1: must be 0 (no chain phase) or at least 2");
    ensure!(a.chain_threads <= 64, "--chain-threads {}: at most 64", a.chain_threads);
    let threads = match a.threads {
        Some(0) => anyhow::bail!("--threads: must be at least 1"),
        Some(n) => n,
        None => std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
    };
    let spin = spin(threads, Duration::from_secs_f64(a.seconds), Duration::from_micros(a.gap_us))?;
    let (period, work) = (Duration::from_micros(a.period_us), Duration::from_micros(a.work_us));
    let ticks = (a.seconds * 1e6 / a.period_us as f64).ceil() as u64;
    let paced = paced(period, work, ticks)?;
    let chain = match a.chain_threads {
        0 => None,
        n => Some(chain(n, period, work, ticks)?),
    };
    Ok(HiccupReport { spin, paced, chain })
}

/// One line per figure, for humans (and for `fleet net-bench`).
pub fn render(r: &HiccupReport) -> String {
    let s = &r.spin;
    let p = &r.paced;
    let rates = |v: &[(u64, f64)]| {
        v.iter().map(|(us, n)| format!("> {} ms: {n:.2}/s", *us as f64 / 1000.0)).collect::<Vec<_>>().join(", ")
    };
    let chain = r.chain.as_ref().map_or(String::new(), |c| {
        format!(
            "chain of {} threads, {} µs period, {} µs work in all, {} ticks: {} deadline misses ({:.3} %); back after p50 {} µs, p99 {} µs, p99.9 {} µs, max {} µs\n",
            c.threads,
            c.period_us,
            c.work_us,
            c.ticks,
            c.deadline_misses,
            100.0 * c.miss_share,
            c.round_trip_us[0],
            c.round_trip_us[1],
            c.round_trip_us[2],
            c.round_trip_us[3],
        )
    });
    format!(
        "spin, {} threads, {:.1} s: gaps per thread {}; longest {:.2} ms; wall time lost {:.2} %\n\
         machine-wide stalls (every thread at once): {}; longest {:.2} ms\n\
         paced loop, {} µs period, {} µs work, {} ticks: {} deadline misses ({:.3} %); woke late p50 {} µs, p99 {} µs, p99.9 {} µs, max {} µs\n{chain}",
        s.threads,
        s.seconds,
        rates(&s.gaps_per_s_over_us),
        s.longest_gap_us / 1000.0,
        100.0 * s.lost_share,
        rates(&s.machine_stalls_per_s_over_us),
        s.longest_machine_stall_us / 1000.0,
        p.period_us,
        p.work_us,
        p.ticks,
        p.deadline_misses,
        100.0 * p.miss_share,
        p.wake_late_us[0],
        p.wake_late_us[1],
        p.wake_late_us[2],
        p.wake_late_us[3],
    )
}

fn spin(threads: usize, run_for: Duration, min_gap: Duration) -> Result<SpinReport> {
    let start = Instant::now() + Duration::from_millis(20);
    let end = start + run_for;
    let min_gap_ns = min_gap.as_nanos() as u64;
    let handles: Vec<_> = (0..threads)
        .map(|_| {
            std::thread::spawn(move || {
                let mut gaps: Vec<Gap> = Vec::with_capacity(MAX_GAPS);
                let mut dropped = 0u64;
                while Instant::now() < start {
                    std::hint::spin_loop();
                }
                let mut last = Instant::now();
                while last < end {
                    let now = Instant::now();
                    let d = (now - last).as_nanos() as u64;
                    if d >= min_gap_ns {
                        if gaps.len() < MAX_GAPS {
                            gaps.push(((last - start).as_nanos() as u64, d));
                        } else {
                            dropped += 1;
                        }
                    }
                    last = now;
                }
                (gaps, dropped)
            })
        })
        .collect();
    let mut per_thread = Vec::with_capacity(threads);
    let mut dropped = 0;
    for h in handles {
        let (g, d) = h.join().map_err(|_| anyhow::anyhow!("a spin thread panicked"))?;
        per_thread.push(g);
        dropped += d;
    }
    let seconds = run_for.as_secs_f64();
    let all: Vec<Gap> = per_thread.iter().flatten().copied().collect();
    let stalls = intersect_all(&per_thread);
    let lost: u64 = all.iter().map(|g| g.1).sum();
    Ok(SpinReport {
        threads,
        seconds,
        gaps_per_s_over_us: rates_over(&all, seconds * threads as f64),
        longest_gap_us: all.iter().map(|g| g.1).max().unwrap_or(0) as f64 / 1000.0,
        lost_share: lost as f64 / (run_for.as_nanos() as f64 * threads as f64),
        machine_stalls_per_s_over_us: rates_over(&stalls, seconds),
        longest_machine_stall_us: stalls.iter().map(|g| g.1).max().unwrap_or(0) as f64 / 1000.0,
        gaps_dropped: dropped,
    })
}

/// Gaps longer than each threshold, per second of `per_seconds`.
fn rates_over(gaps: &[Gap], per_seconds: f64) -> Vec<(u64, f64)> {
    THRESHOLDS_US.iter().map(|&us| (us, gaps.iter().filter(|g| g.1 > us * 1000).count() as f64 / per_seconds)).collect()
}

/// The stretches during which every thread was in a gap: the intersection of the threads'
/// gap sets. Each thread's gaps are sorted and disjoint (they come from one clock loop).
pub fn intersect_all(per_thread: &[Vec<Gap>]) -> Vec<Gap> {
    let Some((first, rest)) = per_thread.split_first() else { return Vec::new() };
    rest.iter().fold(first.clone(), |acc, g| intersect(&acc, g))
}

fn intersect(a: &[Gap], b: &[Gap]) -> Vec<Gap> {
    let (mut i, mut j, mut out) = (0, 0, Vec::new());
    while i < a.len() && j < b.len() {
        let (s1, e1) = (a[i].0, a[i].0 + a[i].1);
        let (s2, e2) = (b[j].0, b[j].0 + b[j].1);
        let (s, e) = (s1.max(s2), e1.min(e2));
        if s < e {
            out.push((s, e - s));
        }
        if e1 <= e2 {
            i += 1;
        } else {
            j += 1;
        }
    }
    out
}

fn paced(period: Duration, work: Duration, ticks: u64) -> Result<PacedReport> {
    let mut late = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).context("histogram")?;
    let mut misses = 0u64;
    let start = Instant::now() + Duration::from_millis(10);
    for k in 0..ticks {
        let at = start + period.mul_f64(k as f64);
        let now = Instant::now();
        if at > now {
            std::thread::sleep(at - now);
        }
        let woke = Instant::now();
        late.saturating_record(woke.saturating_duration_since(at).as_micros().max(1) as u64);
        work_from(woke, work);
        if Instant::now() > at + period {
            misses += 1;
        }
    }
    Ok(PacedReport {
        period_us: period.as_micros() as u64,
        work_us: work.as_micros() as u64,
        ticks,
        deadline_misses: misses,
        miss_share: misses as f64 / ticks.max(1) as f64,
        wake_late_us: quantiles(&late),
    })
}

/// p50, p99, p99.9 and max of `h`.
fn quantiles(h: &Histogram<u64>) -> [u64; 4] {
    [h.value_at_quantile(0.5), h.value_at_quantile(0.99), h.value_at_quantile(0.999), h.max()]
}

/// Spins for `d` from `from`.
fn work_from(from: Instant, d: Duration) {
    while from.elapsed() < d {
        std::hint::spin_loop();
    }
}

/// Ticks a chain phase keeps in flight at most (a stalled thread backs the chain up; a tick
/// that finds it full is a miss).
const CHAIN_BACKLOG: usize = 64;

fn chain(threads: usize, period: Duration, work: Duration, ticks: u64) -> Result<ChainReport> {
    use std::sync::mpsc::{RecvTimeoutError, TrySendError, sync_channel};
    let share = work / threads as u32;
    let mut trip = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).context("histogram")?;
    // Tokens are (tick, its start); bounded channels, so the phase allocates nothing per tick.
    let (first_tx, mut rx) = sync_channel::<(u64, Instant)>(CHAIN_BACKLOG);
    let mut hops = Vec::with_capacity(threads - 1);
    for _ in 1..threads {
        let (tx, next_rx) = sync_channel::<(u64, Instant)>(CHAIN_BACKLOG);
        let inbox = std::mem::replace(&mut rx, next_rx);
        hops.push(std::thread::spawn(move || {
            // Ends when the previous thread hangs up (or the next one did).
            while let Ok(token) = inbox.recv() {
                work_from(Instant::now(), share);
                if tx.send(token).is_err() {
                    break;
                }
            }
        }));
    }
    let back = rx;
    let mut misses = 0u64;
    let start = Instant::now() + Duration::from_millis(10);
    for k in 0..ticks {
        let at = start + period.mul_f64(k as f64);
        let deadline = at + period;
        let now = Instant::now();
        if at > now {
            std::thread::sleep(at - now);
        }
        work_from(Instant::now(), share);
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = first_tx.try_send((k, at)) {
            misses += 1;
            continue;
        }
        let mut home = false;
        loop {
            let now = Instant::now();
            match back.recv_timeout(deadline.saturating_duration_since(now)) {
                Ok((j, t0)) => {
                    trip.saturating_record(t0.elapsed().as_micros().max(1) as u64);
                    if j == k {
                        home = Instant::now() <= deadline;
                        break;
                    }
                    // An earlier tick's token, late: already counted.
                }
                Err(RecvTimeoutError::Timeout) => break,
                Err(RecvTimeoutError::Disconnected) => anyhow::bail!("a chain thread ended early"),
            }
        }
        if !home {
            misses += 1;
        }
    }
    drop(first_tx);
    // Late tokens still in flight are drained by the threads' hang-up.
    drop(back);
    for h in hops {
        h.join().map_err(|_| anyhow::anyhow!("a chain thread panicked"))?;
    }
    Ok(ChainReport {
        threads,
        period_us: period.as_micros() as u64,
        work_us: work.as_micros() as u64,
        ticks,
        deadline_misses: misses,
        miss_share: misses as f64 / ticks.max(1) as f64,
        round_trip_us: quantiles(&trip),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn machine_stalls_are_where_every_thread_stood_still() {
        let a = vec![(0, 10), (20, 10), (100, 50)];
        let b = vec![(5, 20), (120, 5), (140, 30)];
        assert_eq!(intersect_all(&[a.clone(), b.clone()]), vec![(5, 5), (20, 5), (120, 5), (140, 10)]);
        // A third thread that never stalled: the machine never stood still.
        assert!(intersect_all(&[a.clone(), b, vec![]]).is_empty());
        // One thread: its own gaps.
        assert_eq!(intersect_all(std::slice::from_ref(&a)), a);
        assert!(intersect_all(&[]).is_empty());
    }

    #[test]
    fn gap_rates_count_only_gaps_above_each_threshold() {
        let gaps = vec![(0, 200_000), (1, 600_000), (2, 2_000_000), (3, 6_000_000), (4, 50_000)];
        let r = rates_over(&gaps, 2.0);
        assert_eq!(r, vec![(100, 2.0), (500, 1.5), (1000, 1.0), (5000, 0.5)]);
    }

    #[test]
    fn a_paced_loop_with_work_longer_than_its_slack_misses_every_tick() {
        // 2 ms period, 1.9 ms of work after a wake-up that is never early: at most the
        // 0.1 ms slack absorbs the wake-up delay; with 3 ms of work it cannot fit at all.
        let r = paced(Duration::from_millis(2), Duration::from_millis(3), 20).unwrap();
        assert_eq!(r.deadline_misses, 20);
        assert_eq!(r.ticks, 20);
        assert!(r.wake_late_us[3] >= r.wake_late_us[0]);
    }

    #[test]
    fn a_chain_counts_a_tick_missed_when_its_token_is_not_back_in_time() {
        // 2.1 ms of work over 3 threads in a 1 ms period: no token is ever back in time, and
        // the round trip is at least the work.
        let r = chain(3, Duration::from_millis(1), Duration::from_micros(2100), 20).unwrap();
        assert_eq!((r.ticks, r.deadline_misses, r.threads), (20, 20, 3));
        assert!(r.round_trip_us[0] >= 2100, "{:?}", r.round_trip_us);
        // A 50 ms period with 0.3 ms of work: a tick misses only if the machine stalls for most
        // of 50 ms, and the tokens come back.
        let r = chain(2, Duration::from_millis(50), Duration::from_micros(300), 10).unwrap();
        assert!(r.deadline_misses <= 3, "{r:?}");
        assert!(r.round_trip_us[0] >= 300 && r.round_trip_us[0] < 50_000, "{:?}", r.round_trip_us);
    }
}
