//! The real-time delay line of the relay: bundles the fault plan delays, each due at a
//! wall-clock instant, served by one thread in due order.

use anyhow::Result;
use formation_bus::{CancellationToken, Publisher, Throttle};
use formation_core::messages::agent_to_agent::Bundle;
use formation_core::messages::state::ProcessingTime;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

/// Realtime delay line: bundles due at a wall-clock instant, served by one thread.
pub(crate) struct DelayLine {
    heap: Mutex<BinaryHeap<Reverse<(Instant, u64, usize)>>>,
    slots: Mutex<std::collections::HashMap<u64, Bundle>>,
    wake: Condvar,
    next: AtomicU64,
    /// How late each bundle left after its due instant (µs).
    late: Mutex<hdrhistogram::Histogram<u64>>,
}

impl DelayLine {
    pub(crate) fn new() -> Result<Self> {
        Ok(Self {
            heap: Mutex::new(BinaryHeap::new()),
            slots: Mutex::new(Default::default()),
            wake: Condvar::new(),
            next: AtomicU64::new(0),
            late: Mutex::new(hdrhistogram::Histogram::new_with_bounds(1, 60_000_000, 3)?),
        })
    }

    /// Lateness so far.
    pub(crate) fn lateness(&self) -> ProcessingTime {
        self.late.lock().map_or_else(
            |_| ProcessingTime::default(),
            |h| ProcessingTime {
                count: h.len(),
                p50: h.value_at_quantile(0.5),
                p99: h.value_at_quantile(0.99),
                max: h.max(),
            },
        )
    }

    pub(crate) fn push(&self, due: Instant, b: Bundle) {
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut s) = self.slots.lock() {
            s.insert(id, b);
        }
        if let Ok(mut h) = self.heap.lock() {
            h.push(Reverse((due, id, 0)));
        }
        self.wake.notify_one();
    }

    /// Wakes the serving thread (to see a cancelled stop at once).
    pub(crate) fn wake_all(&self) {
        self.wake.notify_all();
    }

    /// Serves due bundles until `stop` is cancelled.
    pub(crate) fn serve(&self, inbox: &[Publisher], stop: &CancellationToken) {
        let errors = Throttle::new();
        while !stop.is_cancelled() {
            let Ok(mut h) = self.heap.lock() else { return };
            let now = Instant::now();
            match h.peek() {
                Some(Reverse((due, _, _))) if *due <= now => {
                    let Some(Reverse((due, id, _))) = h.pop() else { continue };
                    drop(h);
                    if let Ok(mut late) = self.late.lock() {
                        late.saturating_record((now - due).as_micros().max(1) as u64);
                    }
                    let b = self.slots.lock().ok().and_then(|mut s| s.remove(&id));
                    if let Some(b) = b
                        && let Err(e) = inbox[b.to.index()].put_blocking(b.encode())
                        && let Some(errors) = errors.hit()
                    {
                        tracing::warn!(err = %e, errors, "delivering a delayed bundle failed");
                    }
                }
                Some(Reverse((due, _, _))) => {
                    let wait = (*due - now).min(Duration::from_millis(50));
                    let _ = self.wake.wait_timeout(h, wait);
                }
                None => {
                    let _ = self.wake.wait_timeout(h, Duration::from_millis(50));
                }
            }
        }
    }
}
