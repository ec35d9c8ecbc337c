//! Plumbing every fleet process shares, written once: the tasks of a process (one
//! cancellation token, one tracker, awaited on shutdown), queryable servers, and a throttle for
//! warnings that could otherwise flood the log (one per dropped sample under chaos).

use crate::bus::{Bus, BusError, QueryRequest, WatchedSub};
use serde::Serialize;
use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

/// Decides which occurrences of a repeated event are logged: the first 10, then the 16th,
/// 32nd, 64th, ... (powers of two), so a flood costs O(log n) lines and the count is in each.
#[derive(Debug, Default)]
pub struct Throttle {
    count: AtomicU64,
}

impl Throttle {
    /// A throttle at 0.
    pub const fn new() -> Self {
        Self { count: AtomicU64::new(0) }
    }

    /// Counts one occurrence; `Some(count so far)` when this one should be logged.
    #[inline]
    pub fn hit(&self) -> Option<u64> {
        let c = self.count.fetch_add(1, Ordering::Relaxed) + 1;
        (c <= 10 || c.is_power_of_two()).then_some(c)
    }

    /// Occurrences so far.
    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }
}

/// The background tasks of one process: spawned under its cancellation token, tracked, and
/// awaited on shutdown (STYLE §6: cancel, close, wait under a timeout, then close the session).
#[derive(Debug, Clone)]
pub struct Tasks {
    token: CancellationToken,
    tracker: TaskTracker,
}

impl Tasks {
    /// Tasks stopped by `token` (the process's root token, or a child of it).
    pub fn new(token: CancellationToken) -> Self {
        Self { token, tracker: TaskTracker::new() }
    }

    /// The token the tasks watch.
    pub fn token(&self) -> &CancellationToken {
        &self.token
    }

    /// Runs `f` until it ends or the token is cancelled.
    pub fn spawn<F>(&self, f: F)
    where
        F: Future<Output = ()> + Send + 'static,
    {
        let token = self.token.clone();
        self.tracker.spawn(async move {
            tokio::select! {
                _ = token.cancelled() => {}
                _ = f => {}
            }
        });
    }

    /// Cancels every task and waits for them (at most `timeout`); returns how many were still
    /// running then (0 when every task stopped).
    pub async fn shutdown(&self, timeout: Duration) -> usize {
        self.token.cancel();
        self.tracker.close();
        match tokio::time::timeout(timeout, self.tracker.wait()).await {
            Ok(()) => 0,
            Err(_) => {
                let left = self.tracker.len();
                tracing::warn!(tasks = left, ?timeout, "tasks still running at shutdown");
                left
            }
        }
    }
}

/// Serves the queryable `key`: every query is handed to `handle`, one at a time, until the
/// tasks are cancelled. Keep the returned handle alive as long as the queryable should be.
pub async fn serve<H, Fut>(bus: &Bus, key: &str, tasks: &Tasks, handle: H) -> Result<WatchedSub, BusError>
where
    H: Fn(QueryRequest) -> Fut + Send + 'static,
    Fut: Future<Output = Result<(), BusError>> + Send + 'static,
{
    let (sub, mut queries) = bus.queryable(key).await?;
    let key = key.to_string();
    tasks.spawn(async move {
        while let Some(q) = queries.recv().await {
            if let Err(e) = handle(q).await {
                tracing::warn!(key = %key, err = %e, "replying to a query");
            }
        }
    });
    Ok(sub)
}

/// Serves a *command* queryable: like [`serve`], but a query whose key expression is not
/// exactly `key` (e.g. `get('fleet/**')` from a browsing client) is neither answered nor handed
/// to `handle`, so reading the key space never changes anything. Such queries are counted in
/// `ignored` and logged at debug level.
pub async fn serve_command<H, Fut>(
    bus: &Bus,
    key: &str,
    tasks: &Tasks,
    ignored: std::sync::Arc<Throttle>,
    handle: H,
) -> Result<WatchedSub, BusError>
where
    H: Fn(QueryRequest) -> Fut + Send + 'static,
    Fut: Future<Output = Result<(), BusError>> + Send + 'static,
{
    let k = key.to_string();
    serve(bus, key, tasks, move |q| {
        let exact = q.is_exact();
        let fut = if exact {
            Some(handle(q))
        } else {
            if let Some(c) = ignored.hit() {
                tracing::debug!(key = %k, ignored = c, "a wildcard query reached a command queryable: ignored");
            }
            None
        };
        async move {
            match fut {
                Some(f) => f.await,
                None => Ok(()),
            }
        }
    })
    .await
}

/// Serves `key` with the JSON of `state()` (an error reply when it gives None).
pub async fn serve_json<T, F>(bus: &Bus, key: &str, tasks: &Tasks, state: F) -> Result<WatchedSub, BusError>
where
    T: Serialize + Send + Sync + 'static,
    F: Fn() -> Option<T> + Send + Sync + 'static,
{
    let state = std::sync::Arc::new(state);
    serve(bus, key, tasks, move |q| {
        let value = state();
        async move {
            match value {
                Some(v) => q.reply_json(&v).await,
                None => q.reply_error("state unavailable").await,
            }
        }
    })
    .await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_throttle_logs_the_first_ten_then_powers_of_two() {
        let t = Throttle::new();
        let logged: Vec<u64> = (0..100).filter_map(|_| t.hit()).collect();
        assert_eq!(logged, vec![1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 16, 32, 64]);
        assert_eq!(t.count(), 100);
    }

    /// Issue 31, bug 3: queries were not filtered by run id, so checkpoint, state, award and
    /// nemesis queries of one run reached another on the same prefix. Over a real loopback
    /// router: a query of another run is dropped unanswered and counted; one of the same run,
    /// and one with no run id (a tool, a third-party client), are answered.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_query_of_another_run_is_dropped_and_one_of_the_run_or_of_none_answered() {
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let ep = format!("tcp/127.0.0.1:{port}");
        let args = |run: Option<&str>, listen: bool| crate::BusArgs {
            connect: if listen { Vec::new() } else { vec![ep.clone()] },
            listen: if listen { vec![ep.clone()] } else { Vec::new() },
            session_mode: Some(if listen { crate::SessionMode::Router } else { crate::SessionMode::Client }),
            prefix: "qrun".into(),
            run_id: run.map(String::from),
            ..Default::default()
        };
        let server = Bus::open(&args(Some("runa"), true), crate::SessionMode::Router).await.unwrap();
        let tasks = Tasks::new(CancellationToken::new());
        let _q = serve_json(&server, "qrun/sim/state", &tasks, || Some(serde_json::json!({"tick": 7}))).await.unwrap();
        let ask = |run: Option<&'static str>| {
            let a = args(run, false);
            async move {
                let c = Bus::open(&a, crate::SessionMode::Client).await.unwrap();
                let r = c.get("qrun/sim/state", None, Duration::from_secs(2)).await.unwrap();
                c.close().await;
                r.iter().filter(|r| r.ok).count()
            }
        };
        assert_eq!(ask(Some("runa")).await, 1, "the run's own query is answered");
        assert_eq!(ask(None).await, 1, "a query without a run id (a tool) is answered");
        assert_eq!(ask(Some("runb")).await, 0, "another run's query must not be answered");
        assert_eq!(server.stray().total(), 1, "the dropped query is counted");
        tasks.shutdown(Duration::from_secs(1)).await;
        server.close().await;
    }

    #[tokio::test]
    async fn tasks_stop_on_shutdown() {
        let tasks = Tasks::new(CancellationToken::new());
        tasks.spawn(std::future::pending());
        tasks.spawn(async {});
        assert_eq!(tasks.shutdown(Duration::from_secs(2)).await, 0);
        assert!(tasks.token().is_cancelled());
    }
}
