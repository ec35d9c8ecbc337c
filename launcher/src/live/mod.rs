//! `fleet view` and `fleet up --view`: the live view in a browser. A page of our own (in
//! `launcher/web/`, compiled into the binary: nothing is fetched at run time) served over
//! HTTP by axum, fed by server-sent events at 20 Hz from a [`model::Model`] that the fleet's
//! Zenoh samples (or a recording's messages) keep up to date.
//!
//! Routes: `/` the page, `/view.js` its code, `/events` the event stream (`init` with the
//! history so far, then a `frame` every 50 ms), `/frame` and `/history` the same as plain JSON
//! (for curl and scripts).

pub mod model;

use crate::cli::ViewArgs;
use crate::recording::{ALIVE_SCHEMA, Recording};
use anyhow::{Context, Result};
use axum::Router;
use axum::http::header;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse};
use axum::routing::get;
use formation_bus::{Bus, CancellationToken, SessionMode, WatchedSub};
use formation_core::messages::keys;
use futures_util::StreamExt;
use model::Model;
use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// Frames per second sent to each page.
pub const FRAME_HZ: u64 = 20;
/// How often the live source asks the simulator, the proxy and the tender-service for their
/// states (the graph in force, the per-link counters, who is braked or lost).
const STATE_POLL: Duration = Duration::from_millis(200);

const INDEX_HTML: &str = include_str!("../../web/index.html");
const VIEW_JS: &str = include_str!("../../web/view.js");

type Shared = Arc<Mutex<Model>>;

fn lock(m: &Shared) -> std::sync::MutexGuard<'_, Model> {
    // A panic while holding the lock cannot leave the model half-written in a way that
    // matters to a picture: keep serving.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// A running view server: the HTTP listener, the frame ticker and what feeds the model.
pub struct ViewServer {
    addr: SocketAddr,
    cancel: CancellationToken,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    subs: Vec<WatchedSub>,
    bus: Option<Arc<Bus>>,
}

impl ViewServer {
    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Stops serving (open pages see the stream end), drops the subscriptions and closes the
    /// view's session.
    pub async fn stop(self) {
        self.cancel.cancel();
        drop(self.subs);
        for t in self.tasks {
            let _ = tokio::time::timeout(Duration::from_secs(2), t).await;
        }
        if let Some(bus) = self.bus.and_then(Arc::into_inner) {
            bus.close().await;
        }
    }
}

/// Binds `listen` (the error names it) without serving yet.
pub async fn bind(listen: SocketAddr) -> Result<tokio::net::TcpListener> {
    let l =
        tokio::net::TcpListener::bind(listen).await.with_context(|| format!("the live view: listening on {listen}"))?;
    if !listen.ip().is_loopback() {
        tracing::warn!(%listen, "the live view listens beyond loopback: anyone who reaches it sees the fleet's state");
    }
    Ok(l)
}

/// Serves `model` on `listener` and ticks its frames, until `cancel`.
fn serve(
    listener: tokio::net::TcpListener,
    model: Shared,
    cancel: CancellationToken,
) -> Result<(SocketAddr, Vec<tokio::task::JoinHandle<()>>)> {
    let addr = listener.local_addr()?;
    let first = serde_json::to_string(&lock(&model).frame(Instant::now()))?;
    let (tx, rx) = watch::channel::<Arc<str>>(first.into());
    let ticker = {
        let (model, cancel) = (model.clone(), cancel.clone());
        tokio::spawn(async move {
            let mut every = tokio::time::interval(Duration::from_millis(1000 / FRAME_HZ));
            every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                tokio::select! {
                    _ = cancel.cancelled() => break,
                    _ = every.tick() => {}
                }
                let frame = lock(&model).frame(Instant::now());
                match serde_json::to_string(&frame) {
                    Ok(s) => {
                        let _ = tx.send(s.into());
                    }
                    Err(e) => tracing::error!("the live view's frame did not serialise: {e}"),
                }
            }
        })
    };
    let history = {
        let model = model.clone();
        move || {
            let h = lock(&model).history();
            serde_json::to_string(&h).unwrap_or_else(|_| "{}".into())
        }
    };
    let events = {
        let (rx, cancel, history) = (rx.clone(), cancel.clone(), history.clone());
        move || async move {
            let init = Event::default().event("init").data(history());
            let frames = futures_util::stream::unfold(rx, |mut rx| async move {
                rx.changed().await.ok()?;
                let s = rx.borrow_and_update().clone();
                Some((Event::default().event("frame").data(&*s), rx))
            });
            let stream = futures_util::stream::once(async move { init })
                .chain(frames)
                .map(Ok::<_, Infallible>)
                .take_until(cancel.cancelled_owned());
            Sse::new(stream).keep_alive(KeepAlive::default())
        }
    };
    let json = |s: String| ([(header::CONTENT_TYPE, "application/json")], s).into_response();
    let app = Router::new()
        .route("/", get(|| async { Html(INDEX_HTML) }))
        .route("/view.js", get(|| async { ([(header::CONTENT_TYPE, "text/javascript; charset=utf-8")], VIEW_JS) }))
        .route("/events", get(events))
        .route("/frame", {
            let rx = rx.clone();
            get(move || async move { json(rx.borrow().to_string()) })
        })
        .route("/history", get(move || async move { json(history()) }));
    let server = {
        let cancel = cancel.clone();
        tokio::spawn(async move {
            let done = cancel.clone();
            if let Err(e) = axum::serve(listener, app).with_graceful_shutdown(done.cancelled_owned()).await {
                tracing::error!("the live view's server: {e}");
            }
        })
    };
    Ok((addr, vec![ticker, server]))
}

/// Feeds `model` from a running fleet on `bus`: the sensor samples (arms and trajectories),
/// the simulator's progress (formation error), the tender schedule, and a poll of the
/// simulator's, the proxy's and the tender-service's states.
async fn feed_live(
    bus: &Arc<Bus>,
    model: &Shared,
    cancel: &CancellationToken,
) -> Result<(Vec<WatchedSub>, tokio::task::JoinHandle<()>)> {
    let p = bus.prefix().to_string();
    let mut subs = Vec::new();
    let sensors = [format!("{p}/agent/*/sensor"), format!("{p}/host/*/sensor")];
    for key in sensors.into_iter().chain([keys::sim_progress(&p), keys::tender_schedule(&p)]) {
        let m = model.clone();
        subs.push(
            bus.subscribe(&key, move |s| {
                if s.put {
                    lock(&m).on_sample(&s.key, &s.payload, Instant::now());
                }
            })
            .await
            .with_context(|| format!("subscribing to {key}"))?,
        );
    }
    let poll = {
        let (bus, model, cancel) = (bus.clone(), model.clone(), cancel.clone());
        tokio::spawn(async move {
            let mut every = tokio::time::interval(STATE_POLL);
            every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tokio::select! {
                    _ = cancel.cancelled() => break,
                    _ = every.tick() => {}
                }
                for key in [keys::sim_state(&p), keys::chaos_state(&p), keys::tender_state(&p)] {
                    let replies = tokio::select! {
                        _ = cancel.cancelled() => return,
                        r = bus.get(&key, None, Duration::from_millis(500)) => r,
                    };
                    if let Ok(replies) = replies {
                        let mut m = lock(&model);
                        for r in replies.into_iter().filter(|r| r.ok) {
                            m.on_sample(r.key.as_deref().unwrap_or(&key), &r.payload, Instant::now());
                        }
                    }
                }
            }
        })
    };
    Ok((subs, poll))
}

/// Starts a live view of the fleet on `bus`, a session of its own (closed by
/// [`ViewServer::stop`]).
pub async fn start_live(
    bus: Bus,
    listener: tokio::net::TcpListener,
    scenario: Option<&formation_core::scenario::Scenario>,
) -> Result<ViewServer> {
    let bus = Arc::new(bus);
    let cancel = CancellationToken::new();
    let mut m = Model::new(bus.prefix(), format!("live {}", bus.prefix()));
    if let Some(s) = scenario {
        m.on_scenario(s);
    }
    let model: Shared = Arc::new(Mutex::new(m));
    let (subs, poll) = feed_live(&bus, &model, &cancel).await?;
    let (addr, mut tasks) = serve(listener, model, cancel.clone())?;
    tasks.push(poll);
    Ok(ViewServer { addr, cancel, tasks, subs, bus: Some(bus) })
}

/// `fleet up --view`: a session of its own on `bus` (the observer's identity on a secure
/// fleet) and the scenario handed in, so the page knows the graph and the tenders at once.
pub async fn start_for_fleet(
    bus: &formation_bus::BusArgs,
    listener: tokio::net::TcpListener,
    scenario: &formation_core::scenario::Scenario,
) -> Result<ViewServer> {
    let vbus = Bus::open(bus, SessionMode::Client).await.context("the live view's session")?;
    let v = start_live(vbus, listener, Some(scenario)).await?;
    tracing::info!(addr = %v.addr(), "serving the live view");
    Ok(v)
}

/// Plays `rec` into `model` with its recorded timing at `rate` (0: at once). The resolved
/// scenario (`fleet up --record` attaches it) and the states `fleet record` attached at the
/// start (the simulator's, the proxy's, the tender-service's) come first, so the page knows the
/// robots, the graph and the tender schedule from the first frame.
async fn play(rec: Recording, model: Shared, rate: f64, cancel: CancellationToken) {
    let prefix = rec.fleet("prefix").unwrap_or(keys::DEFAULT_PREFIX).to_string();
    if let Some(text) = rec.attachments.get("scenario.toml") {
        match std::str::from_utf8(text)
            .map_err(|e| e.to_string())
            .and_then(|t| formation_core::scenario::Scenario::from_toml(t).map_err(|e| e.to_string()))
        {
            Ok(s) => lock(&model).on_scenario(&s),
            Err(e) => tracing::warn!("the recording's scenario.toml does not load ({e}): playing without it"),
        }
    }
    for (name, key) in [
        ("sim_state.json", keys::sim_state(&prefix)),
        ("chaos_state.json", keys::chaos_state(&prefix)),
        ("tender_state.json", keys::tender_state(&prefix)),
    ] {
        if let Some(data) = rec.attachments.get(name) {
            lock(&model).on_sample(&key, data, Instant::now());
        }
    }
    let first = rec.messages.first().map_or(0, |m| m.log_ns);
    let start = tokio::time::Instant::now();
    let mut played = 0u64;
    for m in &rec.messages {
        if m.schema == ALIVE_SCHEMA {
            continue;
        }
        let Some(payload) = m.payload() else { continue };
        if rate > 0.0 {
            let at = start + Duration::from_secs_f64(m.log_ns.saturating_sub(first) as f64 * 1e-9 / rate);
            tokio::select! {
                _ = cancel.cancelled() => return,
                _ = tokio::time::sleep_until(at) => {}
            }
        } else if played.is_multiple_of(4096) {
            tokio::task::yield_now().await;
        }
        lock(&model).on_sample(&m.topic, &payload, Instant::now());
        played += 1;
    }
    tracing::info!(
        messages = played,
        wall_s = start.elapsed().as_secs_f64(),
        "the recording played to its end; the page keeps its last frame"
    );
}

/// `fleet view`.
pub async fn run(a: ViewArgs) -> Result<()> {
    let shutdown = formation_bus::cancel_on_signals();
    let listener = bind(a.listen).await?;
    let server = match &a.play {
        Some(file) => {
            let rec = Recording::read(file)?;
            if let Some(why) = &rec.truncated {
                tracing::warn!(file = %file.display(), "the recording ends early ({why}): playing what it holds");
            }
            let prefix = rec.fleet("prefix").unwrap_or(keys::DEFAULT_PREFIX).to_string();
            let model: Shared = Arc::new(Mutex::new(Model::new(&prefix, format!("recording {}", file.display()))));
            let cancel = CancellationToken::new();
            let (addr, mut tasks) = serve(listener, model.clone(), cancel.clone())?;
            tasks.push(tokio::spawn(play(rec, model, a.rate, cancel.clone())));
            ViewServer { addr, cancel, tasks, subs: Vec::new(), bus: None }
        }
        None => {
            let bus = Bus::open(&a.bus.bus_args(), SessionMode::Client)
                .await
                .with_context(|| format!("connecting to {}", a.bus.describe()))?;
            start_live(bus, listener, None).await?
        }
    };
    eprintln!("live view on http://{}/ (Ctrl-C to stop)", server.addr());
    shutdown.cancelled().await;
    server.stop().await;
    Ok(())
}
