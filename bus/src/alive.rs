//! Liveliness with a grace: a token that goes away and comes back within the grace never left.
//! A router that dies takes every token of its clients with it; under `fleet up --routers 2`
//! the clients re-declare them on the other router within milliseconds (measured: 10 ms for
//! two clients on a quiet machine, `BENCHMARKS.md`), and without the grace every process would
//! see all the others die and come back — the simulator would apply the controller-loss policy
//! to every robot, the relay would route without everybody, and a lockstep run would change. A
//! process that is really gone (killed, its session closed) is reported once the grace has
//! passed.
//!
//! The grace depends on the mode ([`token_loss_grace`]). Real time must notice a dead
//! controller fast (its robot brakes meanwhile in any case): 200 ms. Lockstep has no deadline,
//! and its promise is that a failover changes nothing, whatever the machine's load: under two
//! loaded cores a failover took longer than 200 ms (the tokens' time away is logged when they
//! come back), so lockstep gives them 2 s; a killed agent then holds the run 2 s longer.

use crate::Mode;
use crate::handles::Incoming;
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Real time: how long a liveliness token may be away before its process counts as gone.
pub const TOKEN_LOSS_GRACE: Duration = Duration::from_millis(200);

/// Lockstep: how long a liveliness token may be away before its process counts as gone.
pub const LOCKSTEP_TOKEN_LOSS_GRACE: Duration = Duration::from_secs(2);

/// The grace of a fleet running in `mode`.
pub fn token_loss_grace(mode: Mode) -> Duration {
    match mode {
        Mode::Lockstep => LOCKSTEP_TOKEN_LOSS_GRACE,
        Mode::Realtime => TOKEN_LOSS_GRACE,
    }
}

#[derive(Debug, Default)]
struct Entry {
    /// Changes of this key so far (a pending delete is delivered only if none followed it).
    generation: u64,
    /// Deleted, not yet reported, not yet back.
    pending: bool,
    /// When the pending delete came.
    since: Option<Instant>,
}

#[derive(Default)]
struct State {
    keys: HashMap<String, Entry>,
    /// Deletes waiting for their grace to pass, oldest first (one grace for all: FIFO order
    /// is deadline order): (deadline, key, generation).
    due: VecDeque<(Instant, String, u64)>,
    /// A worker thread is delivering `due` (it ends when `due` is empty).
    worker: bool,
}

struct Shared<F> {
    state: Mutex<State>,
    f: F,
}

impl<F> Shared<F> {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The callback of a liveliness watch behind the grace. One short-lived worker thread per
/// watch delivers the deletes whose grace has passed, however many tokens go at once (a
/// router's death takes all of a large fleet's tokens).
pub(crate) struct Grace<F> {
    grace: Duration,
    shared: Arc<Shared<F>>,
}

impl<F: Fn(Incoming) + Send + Sync + 'static> Grace<F> {
    pub fn new(grace: Duration, f: F) -> Self {
        Self { grace, shared: Arc::new(Shared { state: Mutex::default(), f }) }
    }

    /// A token under watch appeared (`put`) or went away. The callback runs under the lock, so
    /// that what it sees of one key is in order.
    pub fn on(&self, key: &str, put: bool) {
        let mut st = self.shared.lock();
        let e = st.keys.entry(key.to_string()).or_default();
        e.generation += 1;
        if put {
            if std::mem::take(&mut e.pending) {
                let away_ms = e.since.take().map(|t| t.elapsed().as_secs_f64() * 1e3);
                tracing::info!(
                    key,
                    away_ms,
                    grace_ms = self.grace.as_millis() as u64,
                    "liveliness token back within the grace: it never left"
                );
                return;
            }
            (self.shared.f)(incoming(key, true));
            return;
        }
        e.pending = true;
        e.since = Some(Instant::now());
        let generation = e.generation;
        st.due.push_back((Instant::now() + self.grace, key.to_string(), generation));
        if st.worker {
            return;
        }
        let shared = self.shared.clone();
        let spawned = std::thread::Builder::new().name("alive-grace".into()).spawn(move || deliver(&shared));
        match spawned {
            Ok(_) => st.worker = true,
            Err(err) => {
                tracing::warn!(key, error = %err, "no thread for the grace: the tokens count as gone now");
                for (_, key, generation) in std::mem::take(&mut st.due) {
                    report(&mut st, &self.shared.f, &key, generation);
                }
            }
        }
    }
}

/// The worker: delivers each delete once its grace has passed, unless its token came back.
fn deliver<F: Fn(Incoming)>(shared: &Shared<F>) {
    let mut st = shared.lock();
    loop {
        let Some((deadline, _, _)) = st.due.front() else {
            st.worker = false;
            return;
        };
        let now = Instant::now();
        if *deadline > now {
            // Whatever is queued meanwhile is due later than the front (one grace for all).
            let wait = *deadline - now;
            drop(st);
            std::thread::sleep(wait);
            st = shared.lock();
            continue;
        }
        if let Some((_, key, generation)) = st.due.pop_front() {
            report(&mut st, &shared.f, &key, generation);
        }
    }
}

/// Reports `key` gone if nothing happened to it since the delete of `generation`.
fn report<F: Fn(Incoming)>(st: &mut State, f: &F, key: &str, generation: u64) {
    if let Some(e) = st.keys.get_mut(key)
        && e.generation == generation
        && std::mem::take(&mut e.pending)
    {
        f(incoming(key, false));
    }
}

fn incoming(key: &str, put: bool) -> Incoming {
    Incoming { key: key.to_string(), payload: Vec::new(), encoding: String::new(), put, timestamp_ns: None }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;

    type Seen = mpsc::Receiver<(String, bool)>;

    fn watch(grace_ms: u64) -> (Grace<impl Fn(Incoming) + Send + Sync + 'static>, Seen) {
        let (tx, rx) = mpsc::channel();
        let tx = Mutex::new(tx);
        let g = Grace::new(Duration::from_millis(grace_ms), move |i: Incoming| {
            let _ = tx.lock().unwrap().send((i.key, i.put));
        });
        (g, rx)
    }

    #[test]
    fn a_token_back_within_the_grace_never_left_and_one_that_stays_away_is_gone_after_it() {
        let (g, rx) = watch(100);
        g.on("a", true);
        g.on("b", true);
        assert_eq!(rx.recv().unwrap(), ("a".into(), true));
        assert_eq!(rx.recv().unwrap(), ("b".into(), true));
        // A failover: away for a few ms.
        g.on("a", false);
        std::thread::sleep(Duration::from_millis(5));
        g.on("a", true);
        // A death: b stays away.
        let t = std::time::Instant::now();
        g.on("b", false);
        assert_eq!(rx.recv_timeout(Duration::from_secs(5)).unwrap(), ("b".into(), false));
        assert!(t.elapsed() >= Duration::from_millis(100), "reported before the grace: {:?}", t.elapsed());
        assert!(rx.recv_timeout(Duration::from_millis(300)).is_err(), "a's blip must not be reported");
        // b comes back later: a new appearance.
        g.on("b", true);
        assert_eq!(rx.recv().unwrap(), ("b".into(), true));
        // Away, back, away again: the second absence counts from its own start.
        g.on("a", false);
        g.on("a", true);
        g.on("a", false);
        assert_eq!(rx.recv_timeout(Duration::from_secs(5)).unwrap(), ("a".into(), false));
        assert!(rx.recv_timeout(Duration::from_millis(300)).is_err(), "one delete for a");
    }

    #[test]
    fn a_thousand_tokens_gone_at_once_are_reported_once_each_by_one_worker() {
        let (g, rx) = watch(50);
        let keys: Vec<String> = (0..1000).map(|i| format!("alive/agent/{i}")).collect();
        for k in &keys {
            g.on(k, true);
        }
        for k in &keys {
            g.on(k, false);
        }
        // Half of them come back within the grace (a failover), the rest stay away.
        for k in keys.iter().step_by(2) {
            g.on(k, true);
        }
        let mut seen: Vec<(String, bool)> =
            (0..1500).map(|_| rx.recv_timeout(Duration::from_secs(5)).unwrap()).collect();
        assert!(rx.recv_timeout(Duration::from_millis(200)).is_err(), "nothing more");
        assert!(seen[..1000].iter().all(|(_, put)| *put));
        let mut gone: Vec<String> = seen
            .split_off(1000)
            .into_iter()
            .map(|(k, put)| {
                assert!(!put);
                k
            })
            .collect();
        gone.sort();
        let mut expected: Vec<String> = keys.iter().skip(1).step_by(2).cloned().collect();
        expected.sort();
        assert_eq!(gone, expected);
        assert!(!g.shared.lock().worker, "the worker ends when nothing is due");
    }
}
