//! The Zenoh session and the typed operations the fleet uses.

pub use crate::alive::{LOCKSTEP_TOKEN_LOSS_GRACE, TOKEN_LOSS_GRACE, token_loss_grace};
use crate::args::{BusArgs, SessionMode};
pub use crate::error::BusError;
use crate::error::op;
pub use crate::handles::{Incoming, Publisher, QueryRequest, Replies, Reply, StrayCounts, Token, WatchedSub};
pub use crate::tls::tls;
use std::collections::HashSet;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;
use zenoh::Wait;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

/// `FLEET_EXPRESS=1` / `=0` forces express publishers on or off, whatever the process asked.
fn express_override() -> Option<bool> {
    match std::env::var("FLEET_EXPRESS").ok()?.as_str() {
        "1" | "true" => Some(true),
        "0" | "false" => Some(false),
        _ => None,
    }
}

/// What a session opened as the router logs once it listens (`fleet up` waits for it).
pub const ROUTER_LISTENING: &str = "router session open: listening";

/// The longest [`Bus::close`] waits for the session's links to close.
pub const CLOSE_TIMEOUT: Duration = Duration::from_secs(1);

/// An open session with the fleet's prefix.
pub struct Bus {
    session: zenoh::Session,
    prefix: String,
    express: bool,
    droppable: bool,
    /// The run id as the attachment every put carries and every subscription requires.
    run: Option<ZBytes>,
    stray: StrayCounts,
}

impl Bus {
    /// Opens a session: the config file (if any), then mode, endpoints, and multicast scouting
    /// off (explicit endpoints only, zenoh issue #1890); a router without a config file also
    /// gets the admin space, read-only.
    pub async fn open(args: &BusArgs, default_mode: SessionMode) -> Result<Self, BusError> {
        Self::open_with(args, default_mode, &[]).await
    }

    /// [`Bus::open`] with more configuration: `(key, JSON5 value)` pairs inserted last (the
    /// router's `access_control`).
    pub async fn open_with(
        args: &BusArgs,
        default_mode: SessionMode,
        extra: &[(&str, String)],
    ) -> Result<Self, BusError> {
        formation_core::messages::keys::check_prefix(&args.prefix)
            .map_err(|e| BusError::Config(format!("--prefix: {e}")))?;
        let mut config = match &args.zenoh_config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| BusError::Config(format!("--zenoh-config {}: {e}", path.display())))?,
            None => zenoh::Config::default(),
        };
        let mode = args.session_mode.unwrap_or(default_mode);
        let set = |c: &mut zenoh::Config, key: &str, value: String| {
            c.insert_json5(key, &value).map_err(|e| BusError::Config(format!("{key} = {value}: {e}")))
        };
        if args.session_mode.is_some() || args.zenoh_config.is_none() {
            set(&mut config, "mode", format!("\"{}\"", mode.as_str()))?;
        }
        let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        if !args.connect.is_empty() {
            set(&mut config, "connect/endpoints", list(&args.connect))?;
        }
        if !args.listen.is_empty() {
            set(&mut config, "listen/endpoints", list(&args.listen))?;
        }
        if args.zenoh_config.is_none() {
            set(&mut config, "scouting/multicast/enabled", "false".into())?;
            if mode == SessionMode::Router {
                // The admin space (`@/<zid>/router/**`), read-only: standard tools such as
                // `zenoh get -s '@/*/router'` see the router, its sessions and the keys in use,
                // and nobody can change its configuration at runtime.
                set(&mut config, "adminspace/enabled", "true".into())?;
                set(&mut config, "adminspace/permissions/read", "true".into())?;
                set(&mut config, "adminspace/permissions/write", "false".into())?;
            }

            if mode == SessionMode::Client && args.connect.is_empty() {
                return Err(BusError::Config(
                    "a client needs --connect tcp/HOST:PORT (or --zenoh-config): multicast scouting is off".into(),
                ));
            }
        }
        if let (Some(dir), Some(id)) = (&args.certs, &args.identity) {
            tls(&mut config, dir, id, args.zenoh_config.is_some())?;
        }
        if let Some(f) = &args.access_control {
            if mode != SessionMode::Router {
                return Err(BusError::Config(format!(
                    "--access-control {}: only a process that hosts the router enforces access control \
                     (--session-mode router)",
                    f.display()
                )));
            }
            let text = std::fs::read_to_string(f)
                .map_err(|e| BusError::Config(format!("--access-control {}: {e}", f.display())))?;
            set(&mut config, "access_control", text)
                .map_err(|e| BusError::Config(format!("--access-control {}: {e}", f.display())))?;
        }
        for (key, value) in extra {
            set(&mut config, key, value.clone())?;
        }
        let session = zenoh::open(config).await.map_err(|e| BusError::Open {
            mode: mode.as_str(),
            connect: args.connect.clone(),
            listen: args.listen.clone(),
            reason: e.to_string(),
        })?;
        if let Some(id) = &args.run_id {
            crate::args::run_id(id).map_err(|e| BusError::Config(format!("--run-id: {e}")))?;
        }
        if mode == SessionMode::Router {
            // `fleet up` waits for this line before starting the router's clients over QUIC
            // (UDP: no port to probe without a handshake).
            tracing::info!(
                listen = ?args.listen,
                tls = args.certs.is_some(),
                access_control = ?args.access_control,
                "{ROUTER_LISTENING}"
            );
        }
        Ok(Self {
            session,
            prefix: args.prefix.clone(),
            express: false,
            droppable: false,
            run: args.run_id.as_ref().map(|id| ZBytes::from(id.as_bytes().to_vec())),
            stray: StrayCounts::default(),
        })
    }

    /// Chooses "express" publishers (never batched: lowest latency) or batched ones (highest
    /// throughput) for the publishers declared from now on. Measured on this 2-core machine
    /// (BENCHMARKS.md): an express put costs ~40 µs against ~2 µs queued for batching, and
    /// batching took the lockstep fleet from 525 to 860 ticks/s, while real-time mode needs the
    /// lower latency. `FLEET_EXPRESS` overrides the choice.
    pub fn set_express(&mut self, express: bool) {
        self.express = express_override().unwrap_or(express);
    }

    /// Chooses dropping congestion control for the publishers declared from now on: when a
    /// queue towards a slow or paused peer is full, Zenoh drops the sample instead of
    /// blocking the publisher (and, after its `wait_before_close`, closing the transport,
    /// which a 5 s pause of one real-time process did to the others: issue 16). Right for the
    /// real-time control path, where only the newest sample matters and a late one is refused
    /// anyway; lockstep keeps blocking, since it loses nothing.
    pub fn set_droppable(&mut self, droppable: bool) {
        self.droppable = droppable;
    }

    /// The key prefix of this fleet.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Declares a publisher; `schema` None = JSON, Some(s) = binary with that schema.
    pub async fn publisher(&self, key: &str, schema: Option<&str>) -> Result<Publisher, BusError> {
        let encoding = match schema {
            None => Encoding::APPLICATION_JSON,
            Some(s) => Encoding::APPLICATION_OCTET_STREAM.with_schema(s.to_string()),
        };
        let inner = self
            .session
            .declare_publisher(key.to_string())
            .encoding(encoding)
            .congestion_control(if self.droppable { CongestionControl::Drop } else { CongestionControl::Block })
            .express(self.express)
            .await
            .map_err(|e| op("declare publisher", key, e))?;
        Ok(Publisher { inner, key: key.into(), run: self.run.clone() })
    }

    /// The run id this session puts on every sample and requires of every sample it takes.
    pub fn run_id(&self) -> Option<String> {
        self.run.as_ref().map(|z| String::from_utf8_lossy(&z.to_bytes()).into_owned())
    }

    /// The samples this session's subscriptions dropped because they carried another run's
    /// id or none (a handle that stays current).
    pub fn stray(&self) -> StrayCounts {
        self.stray.clone()
    }

    /// Subscribes with a callback run on Zenoh's receive thread for every sample. The callback
    /// must not block; decode and hand the value to a channel. When the session has a run id,
    /// a sample whose attachment is not that id is dropped here, counted in [`Bus::stray`], and
    /// the first one per key is logged with the id it carried.
    pub async fn subscribe<F>(&self, key: &str, f: F) -> Result<WatchedSub, BusError>
    where
        F: Fn(Incoming) + Send + Sync + 'static,
    {
        let expected = self.run.as_ref().map(|z| z.to_bytes().into_owned());
        let stray = self.stray.counter(key);
        let sub_key = key.to_string();
        let sub = self
            .session
            .declare_subscriber(key.to_string())
            .callback(move |s| {
                if let Some(want) = &expected {
                    let got = s.attachment().map(|a| a.to_bytes());
                    if got.as_deref() != Some(want.as_slice()) {
                        if stray.fetch_add(1, Ordering::Relaxed) == 0 {
                            let carried = got.map(|g| String::from_utf8_lossy(&g).into_owned());
                            tracing::warn!(
                                key = %s.key_expr(), subscription = %sub_key, run_id = ?carried,
                                "dropped a sample of another run (or of none); further ones on this key are only counted"
                            );
                        }
                        return;
                    }
                }
                f(Incoming {
                    key: s.key_expr().as_str().to_string(),
                    payload: s.payload().to_bytes().into_owned(),
                    encoding: s.encoding().to_string(),
                    put: s.kind() == SampleKind::Put,
                    timestamp_ns: s.timestamp().and_then(|t| {
                        let since = t.get_time().to_system_time().duration_since(std::time::UNIX_EPOCH).ok()?;
                        u64::try_from(since.as_nanos()).ok()
                    }),
                })
            })
            .await
            .map_err(|e| op("declare subscriber", key, e))?;
        Ok(WatchedSub { _sub: Some(sub), _queryable: None, _liveliness: None })
    }

    /// Subscribes into an unbounded channel.
    pub async fn subscribe_channel(
        &self,
        key: &str,
    ) -> Result<(WatchedSub, mpsc::UnboundedReceiver<Incoming>), BusError> {
        let (tx, rx) = mpsc::unbounded_channel();
        let sub = self
            .subscribe(key, move |s| {
                let _ = tx.send(s);
            })
            .await?;
        Ok((sub, rx))
    }

    /// Declares a queryable on `key`; queries arrive on the channel.
    ///
    /// A query that carries another run's id as its attachment (a process of another run on
    /// the same prefix) is dropped unanswered, counted in [`Bus::stray`] under `key` and logged
    /// once; a query without one (a tool, a third-party Zenoh client) is served.
    pub async fn queryable(&self, key: &str) -> Result<(WatchedSub, mpsc::UnboundedReceiver<QueryRequest>), BusError> {
        let (tx, rx) = mpsc::unbounded_channel();
        let reply_key = key.to_string();
        let expected = self.run.as_ref().map(|z| z.to_bytes().into_owned());
        let stray = self.stray.counter(key);
        let q = self
            .session
            .declare_queryable(key.to_string())
            .callback(move |query| {
                if let (Some(want), Some(got)) = (&expected, query.attachment().map(|a| a.to_bytes()))
                    && got.as_ref() != want.as_slice()
                {
                    if stray.fetch_add(1, Ordering::Relaxed) == 0 {
                        tracing::warn!(
                            key = %query.key_expr(), queryable = %reply_key, run_id = %String::from_utf8_lossy(&got),
                            "dropped a query of another run; further ones on this key are only counted"
                        );
                    }
                    return;
                }
                let _ = tx.send(QueryRequest { query, reply_key: reply_key.clone() });
            })
            .await
            .map_err(|e| op("declare queryable", key, e))?;
        Ok((WatchedSub { _sub: None, _queryable: Some(q), _liveliness: None }, rx))
    }

    /// Sends a query and collects every reply until all repliers answered or `timeout`.
    /// A session with a run id sends it as the query's attachment, so the queryables of another
    /// run on the same prefix drop the query ([`Bus::queryable`]).
    pub async fn get(&self, selector: &str, payload: Option<Vec<u8>>, timeout: Duration) -> Result<Replies, BusError> {
        let mut b = self.session.get(selector.to_string()).timeout(timeout);
        if let Some(run) = &self.run {
            b = b.attachment(run.clone());
        }
        if let Some(p) = payload {
            b = b.payload(p).encoding(Encoding::APPLICATION_JSON);
        }
        let rx = b.await.map_err(|e| op("get", selector, e))?;
        let mut out = Vec::new();
        while let Ok(reply) = rx.recv_async().await {
            match reply.result() {
                Ok(s) => out.push(Reply {
                    key: Some(s.key_expr().as_str().to_string()),
                    payload: s.payload().to_bytes().into_owned(),
                    encoding: s.encoding().to_string(),
                    ok: true,
                }),
                Err(e) => out.push(Reply {
                    key: None,
                    payload: e.payload().to_bytes().into_owned(),
                    encoding: e.encoding().to_string(),
                    ok: false,
                }),
            }
        }
        Ok(out)
    }

    /// Queries `key` until a replier answers with JSON that parses as `T`, retrying every 100 ms
    /// for up to `retry_for` (start-up: the replier may not be declared yet).
    pub async fn get_json<T: serde::de::DeserializeOwned>(
        &self,
        key: &str,
        retry_for: Duration,
        cancel: &CancellationToken,
    ) -> Result<T, BusError> {
        let deadline = tokio::time::Instant::now() + retry_for;
        loop {
            let mut last = String::from("no reply");
            for r in self.get(key, None, Duration::from_secs(2)).await? {
                if !r.ok {
                    last = String::from_utf8_lossy(&r.payload).into_owned();
                    continue;
                }
                match serde_json::from_slice::<T>(&r.payload) {
                    Ok(v) => return Ok(v),
                    Err(e) => last = format!("malformed reply: {e}"),
                }
            }
            if cancel.is_cancelled() {
                return Err(BusError::Cancelled(key.into()));
            }
            if tokio::time::Instant::now() >= deadline {
                return Err(BusError::Timeout(retry_for, format!("a reply on {key} ({last})")));
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// Declares a liveliness token.
    pub async fn token(&self, key: &str) -> Result<Token, BusError> {
        let t =
            self.session.liveliness().declare_token(key.to_string()).await.map_err(|e| op("declare token", key, e))?;
        Ok(Token { _token: t })
    }

    /// Watches liveliness tokens under `key_expr`: the callback gets every appearance (put)
    /// and disappearance (delete), starting with the tokens alive now. A token that comes
    /// back within `grace` ([`token_loss_grace`] of the fleet's mode) never left (no delete,
    /// no put): a router's death deletes every token of its clients, which re-declare them on
    /// the other router of `fleet up --routers 2` a few milliseconds later. So a killed
    /// process is reported `grace` after its socket closed.
    pub async fn watch_alive<F>(&self, key_expr: &str, grace: Duration, f: F) -> Result<WatchedSub, BusError>
    where
        F: Fn(Incoming) + Send + Sync + 'static,
    {
        let grace = Arc::new(crate::alive::Grace::new(grace, f));
        let sub = self
            .session
            .liveliness()
            .declare_subscriber(key_expr.to_string())
            .history(true)
            .callback(move |s| grace.on(s.key_expr().as_str(), s.kind() == SampleKind::Put))
            .await
            .map_err(|e| op("declare liveliness subscriber", key_expr, e))?;
        Ok(WatchedSub { _sub: None, _queryable: None, _liveliness: Some(sub) })
    }

    /// The liveliness tokens alive now under `key_expr` (a liveliness query, bounded by
    /// `timeout`).
    pub async fn alive_tokens(&self, key_expr: &str, timeout: Duration) -> Result<Vec<String>, BusError> {
        let replies = self
            .session
            .liveliness()
            .get(key_expr.to_string())
            .timeout(timeout)
            .await
            .map_err(|e| op("liveliness query", key_expr, e))?;
        let mut out = Vec::new();
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result() {
                out.push(s.key_expr().as_str().to_string());
            }
        }
        out.sort();
        Ok(out)
    }

    /// Waits until every key in `keys` has a liveliness token, bounded by `timeout` and the
    /// cancellation token. The error names the keys still missing.
    pub async fn wait_alive(
        &self,
        keys: &[String],
        timeout: Duration,
        cancel: &CancellationToken,
    ) -> Result<(), BusError> {
        let (tx, mut rx) = mpsc::unbounded_channel();
        let _watch = self
            .watch_alive(&format!("{}/alive/**", self.prefix), TOKEN_LOSS_GRACE, move |s| {
                let _ = tx.send((s.key, s.put));
            })
            .await?;
        let mut missing: HashSet<&str> = keys.iter().map(String::as_str).collect();
        let deadline = tokio::time::Instant::now() + timeout;
        while !missing.is_empty() {
            tokio::select! {
                _ = cancel.cancelled() => return Err(BusError::Cancelled(describe(&missing))),
                _ = tokio::time::sleep_until(deadline) => return Err(BusError::Timeout(timeout, describe(&missing))),
                m = rx.recv() => match m {
                    Some((key, true)) => { missing.remove(key.as_str()); }
                    Some((_, false)) => {}
                    None => return Err(BusError::Cancelled(describe(&missing))),
                }
            }
        }
        Ok(())
    }

    /// Closes the session (undeclares everything at once).
    pub async fn close(self) {
        // A router's session over QUIC took 10 s to close while its clients were still
        // connected (measured 2026-12-25: every secure fleet routed by the simulator ended 10 s
        // after its outputs were written). Whatever is still in flight then is not waited for
        // longer than CLOSE_TIMEOUT: the process's work is done.
        let started = std::time::Instant::now();
        let closed = tokio::time::timeout(CLOSE_TIMEOUT, self.session.close()).await;
        match closed {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::warn!(err = %e, "closing the Zenoh session"),
            Err(_) => {
                tracing::info!(
                    waited_s = started.elapsed().as_secs_f64(),
                    "the Zenoh session did not close within 1 s (its router is gone?): its links are left to the \
                     operating system"
                );
                // Dropping it would close it again, blocking, for as long (zenoh's Session::drop).
                std::mem::forget(self.session);
            }
        }
    }

    /// Closes the session from synchronous code.
    pub fn close_blocking(self) {
        let _ = self.session.close().wait();
    }
}

fn describe(missing: &HashSet<&str>) -> String {
    let mut v: Vec<&str> = missing.iter().copied().collect();
    v.sort();
    format!("liveliness of {}", v.join(", "))
}

#[cfg(test)]
mod key_tests {
    use formation_core::messages::keys;

    #[test]
    fn host_keys_are_valid_zenoh_key_expressions() {
        let host = formation_core::ids::parse_ids("1-2,5,8").expect("a list");
        for k in [keys::host_sensor("fleet", &host), keys::host_torque("a/b", &host), keys::all_host_torques("fleet")] {
            assert!(zenoh::key_expr::KeyExpr::try_from(k.clone()).is_ok(), "{k}");
        }
        let sub = zenoh::key_expr::KeyExpr::try_from(keys::all_host_torques("fleet")).expect("valid");
        let one = zenoh::key_expr::KeyExpr::try_from(keys::host_torque("fleet", &host)).expect("valid");
        assert!(sub.intersects(&one), "the simulator's subscription takes every host's torques");
    }
}
