//! Liveliness with a grace: a token that goes away and comes back within [`TOKEN_LOSS_GRACE`]
//! never left. A router that dies takes every token of its clients with it; under `fleet up
//! --routers 2` the clients re-declare them on the other router within milliseconds (measured:
//! 10 ms for two clients, `BENCHMARKS.md`), and without the grace every process would see all
//! the others die and come back — the simulator would apply the controller-loss policy to every
//! robot, the relay would route without everybody, and a lockstep run would change. A process
//! that is really gone (killed, its session closed) is reported once the grace has passed.

use crate::bus::Incoming;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How long a liveliness token may be away before its process counts as gone.
pub const TOKEN_LOSS_GRACE: Duration = Duration::from_millis(200);

#[derive(Debug, Default)]
struct Entry {
    /// Changes of this key so far (a pending delete is delivered only if none followed it).
    generation: u64,
    /// Deleted, not yet reported, not yet back.
    pending: bool,
}

/// The callback of a liveliness watch behind the grace.
pub(crate) struct Grace<F> {
    grace: Duration,
    f: Arc<F>,
    keys: Arc<Mutex<HashMap<String, Entry>>>,
}

impl<F: Fn(Incoming) + Send + Sync + 'static> Grace<F> {
    pub fn new(grace: Duration, f: F) -> Self {
        Self { grace, f: Arc::new(f), keys: Arc::default() }
    }

    /// A token under watch appeared (`put`) or went away.
    pub fn on(&self, key: &str, put: bool) {
        let mut keys = self.keys.lock().unwrap_or_else(|e| e.into_inner());
        let e = keys.entry(key.to_string()).or_default();
        e.generation += 1;
        if put {
            if std::mem::take(&mut e.pending) {
                tracing::debug!(key, "liveliness token back within the grace: it never left");
                return;
            }
            (self.f)(incoming(key, true));
            return;
        }
        e.pending = true;
        let (generation, grace, owned) = (e.generation, self.grace, key.to_string());
        let (shared, f) = (self.keys.clone(), self.f.clone());
        // Deletions are rare (a process gone, a router failover): one short-lived thread each.
        let spawned = std::thread::Builder::new().name("alive-grace".into()).spawn(move || {
            std::thread::sleep(grace);
            let mut keys = shared.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(e) = keys.get_mut(&owned)
                && e.generation == generation
                && std::mem::take(&mut e.pending)
            {
                // Under the lock, so that a put that comes later is delivered after it.
                f(incoming(&owned, false));
            }
        });
        if let Err(err) = spawned {
            tracing::warn!(key, error = %err, "no thread for the grace: the token counts as gone now");
            e.pending = false;
            (self.f)(incoming(key, false));
        }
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
}
