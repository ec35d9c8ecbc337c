//! `fleet record`, `fleet up --record` and `fleet replay`: the flight recorder on Zenoh. The
//! file format is [`crate::recording`]; this module subscribes and publishes.

use crate::cli::{RecordArgs, ReplayArgs};
use crate::recording::{Entry, Header, Recorder, Recording, Summary, now_ns};
use anyhow::{Context, Result, bail};
use formation_bus::{Bus, BusArgs, SessionMode, WatchedSub};
use formation_core::messages::keys;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::time::Duration;

/// A recording under way: the subscriptions feeding it and the writer.
pub struct Live {
    recorder: Recorder,
    subs: Vec<WatchedSub>,
}

impl Live {
    /// Subscribes to `key_expr` and to the liveliness tokens under the bus's prefix (a token
    /// away for less than `grace`, the fleet's, never left), and writes what comes to `path`.
    pub async fn start(bus: &Bus, key_expr: &str, path: &Path, header: Header, grace: Duration) -> Result<Self> {
        let recorder = Recorder::create(path, header)?;
        let sink = recorder.sink();
        let sub = bus
            .subscribe(key_expr, move |s| {
                sink.send(Entry {
                    key: s.key,
                    payload: s.payload,
                    put: s.put,
                    log_ns: now_ns(),
                    publish_ns: s.timestamp_ns,
                    liveliness: false,
                })
            })
            .await?;
        let sink = recorder.sink();
        let alive = bus
            .watch_alive(&keys::all_alive(bus.prefix()), grace, move |s| {
                sink.send(Entry {
                    key: s.key,
                    payload: Vec::new(),
                    put: s.put,
                    log_ns: now_ns(),
                    publish_ns: None,
                    liveliness: true,
                })
            })
            .await?;
        Ok(Self { recorder, subs: vec![sub, alive] })
    }

    /// Undeclares the subscriptions, writes what is queued and closes the file.
    pub fn finish(self) -> Result<Summary> {
        drop(self.subs);
        self.recorder.finish()
    }
}

/// The `fleet` metadata of a recording of `bus`'s fleet.
pub fn fleet_metadata(bus: &Bus, key_expr: &str, by: &str) -> BTreeMap<String, String> {
    let mut m = BTreeMap::from([
        ("prefix".to_string(), bus.prefix().to_string()),
        ("key_expr".to_string(), key_expr.to_string()),
        ("started_unix_ns".to_string(), now_ns().to_string()),
        ("recorder".to_string(), format!("{by} (formation-fleet {})", env!("CARGO_PKG_VERSION"))),
    ]);
    if let Some(id) = bus.run_id() {
        m.insert("run_id".into(), id);
    }
    m
}

/// The fleet's states at the start, as attachments (whatever answers within a second).
async fn state_attachments(bus: &Bus) -> Vec<(String, String, Vec<u8>)> {
    let p = bus.prefix().to_string();
    let mut out = Vec::new();
    for (name, key) in [
        ("sim_state.json", keys::sim_state(&p)),
        ("chaos_state.json", keys::chaos_state(&p)),
        ("tender_state.json", keys::tender_state(&p)),
    ] {
        if let Ok(replies) = bus.get(&key, None, Duration::from_secs(1)).await
            && let Some(r) = replies.into_iter().find(|r| r.ok)
        {
            out.push((name.to_string(), "application/json".to_string(), r.payload));
        }
    }
    out
}

/// Prints what a recording holds.
pub fn print_summary(s: &Summary, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(s)?);
        return Ok(());
    }
    println!(
        "recorded {} messages on {} channels ({} topics) in {:.1} s ({:.0} messages/s): {} ({:.2} MB, {:.2} MB of payload)",
        s.messages,
        s.channels,
        s.per_topic.len(),
        s.span_s,
        s.messages_per_s,
        s.path.display(),
        s.file_bytes as f64 / 1e6,
        s.payload_bytes as f64 / 1e6
    );
    if s.dropped > 0 || s.queue_full_waits > 0 {
        println!(
            "  the recorder lost {} messages and made Zenoh wait {} times on a full queue",
            s.dropped, s.queue_full_waits
        );
    }
    Ok(())
}

/// `fleet record`.
pub async fn record(a: RecordArgs) -> Result<()> {
    let bus = Bus::open(&a.bus.bus_args(), SessionMode::Client)
        .await
        .with_context(|| format!("connecting to {}", a.bus.describe()))?;
    let p = bus.prefix().to_string();
    let key_expr = a.key_expr.clone().unwrap_or_else(|| format!("{p}/**"));
    let mut header = Header { fleet: fleet_metadata(&bus, &key_expr, "fleet record"), attachments: Vec::new() };
    if let Some(f) = &a.scenario {
        let text = std::fs::read(f).with_context(|| format!("--scenario {}", f.display()))?;
        header.attachments.push(("scenario.toml".into(), "application/toml".into(), text));
    }
    header.attachments.extend(state_attachments(&bus).await);
    // The fleet's own liveliness grace, from the simulator's state (real time's without one).
    let mode = header
        .attachments
        .iter()
        .find(|(name, _, _)| name == "sim_state.json")
        .and_then(|(_, _, json)| serde_json::from_slice::<serde_json::Value>(json).ok())
        .and_then(|v| serde_json::from_value::<formation_bus::Mode>(v["mode"].clone()).ok())
        .unwrap_or(formation_bus::Mode::Realtime);
    // The run is over when the simulator says so (its last progress message) or its token goes.
    let (_progress, mut progress) = bus.subscribe_channel(&keys::sim_progress(&p)).await?;
    let sim_token = keys::alive(&p, keys::role::SIMULATOR, 0);
    let (gone_tx, mut gone) = tokio::sync::mpsc::unbounded_channel();
    let _sim = bus
        .watch_alive(&sim_token, formation_bus::token_loss_grace(mode), move |s| {
            if !s.put {
                let _ = gone_tx.send(());
            }
        })
        .await?;
    let live = Live::start(&bus, &key_expr, &a.out, header, formation_bus::token_loss_grace(mode)).await?;
    eprintln!("recording {key_expr} to {} (Ctrl-C to stop)", a.out.display());
    let shutdown = formation_bus::cancel_on_signals();
    let until = a.duration.map(|d| tokio::time::Instant::now() + Duration::from_secs_f64(d));
    let why = loop {
        tokio::select! {
            _ = shutdown.cancelled() => break "stopped by a signal",
            _ = async { match until { Some(u) => tokio::time::sleep_until(u).await, None => std::future::pending().await } } => break "--duration reached",
            Some(s) = progress.recv() => {
                let done = serde_json::from_slice::<serde_json::Value>(&s.payload).is_ok_and(|v| v["done"] == true);
                if done && !a.keep_going { break "the run is done"; }
            }
            Some(()) = gone.recv() => if !a.keep_going { break "the simulator is gone (the run ended)"; },
        }
    };
    // The last messages of the run (the final states, the tokens going) come after the end.
    if why != "stopped by a signal" {
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let summary = live.finish()?;
    bus.close().await;
    eprintln!("recording stopped: {why}");
    print_summary(&summary, a.json)
}

/// What a replay published.
#[derive(Debug, Default, serde::Serialize)]
struct ReplaySummary {
    file: String,
    prefix: String,
    recorded_prefix: String,
    published: u64,
    per_schema: BTreeMap<String, u64>,
    skipped_liveliness: u64,
    skipped_deletes: u64,
    outside_prefix: u64,
    wall_s: f64,
    recorded_span_s: f64,
    truncated: Option<String>,
}

/// `fleet replay`.
pub async fn replay(a: ReplayArgs) -> Result<()> {
    let rec = Recording::read(&a.file)?;
    if let Some(why) = &rec.truncated {
        tracing::warn!(file = %a.file.display(), "the recording ends early ({why}): replaying what it holds");
    }
    let Some(recorded) = rec.fleet("prefix").map(str::to_string) else {
        bail!("{}: no `fleet` metadata with the recorded prefix (not a recording of ours?)", a.file.display());
    };
    let prefix = a.prefix.clone().unwrap_or_else(|| recorded.clone());
    keys::check_prefix(&prefix).map_err(|e| anyhow::anyhow!("--prefix: {e}"))?;
    let run_id = a.run_id.clone().or_else(|| rec.fleet("run_id").map(str::to_string));
    let bus_args = BusArgs {
        connect: if a.connect.is_empty() && a.zenoh_config.is_none() {
            vec![crate::cli::ToolBus::DEFAULT_CONNECT.to_string()]
        } else {
            a.connect.clone()
        },
        prefix: prefix.clone(),
        run_id,
        zenoh_config: a.zenoh_config.clone(),
        ..Default::default()
    };
    let bus = Bus::open(&bus_args, SessionMode::Client).await.context("connecting to the router")?;
    // A replayed torque or sensor sample on a running fleet's keys would command its robots.
    let tokens = bus.alive_tokens(&keys::all_alive(&prefix), Duration::from_secs(1)).await?;
    if !tokens.is_empty() {
        bail!(
            "a fleet is running on the prefix `{prefix}` ({} process(es) alive: {}): replaying its recording there would \
             command its robots; replay under another prefix with --prefix NAME",
            tokens.len(),
            tokens.join(", ")
        );
    }
    let shutdown = formation_bus::cancel_on_signals();
    let mut out = ReplaySummary {
        file: a.file.display().to_string(),
        prefix: prefix.clone(),
        recorded_prefix: recorded.clone(),
        truncated: rec.truncated.clone(),
        ..Default::default()
    };
    let (first, last) = match (rec.messages.first(), rec.messages.last()) {
        (Some(f), Some(l)) => (f.log_ns, l.log_ns),
        _ => (0, 0),
    };
    out.recorded_span_s = last.saturating_sub(first) as f64 * 1e-9;
    let mut publishers: HashMap<String, formation_bus::Publisher> = HashMap::new();
    let start = tokio::time::Instant::now();
    for m in &rec.messages {
        if shutdown.is_cancelled() {
            break;
        }
        if m.schema == crate::recording::ALIVE_SCHEMA {
            out.skipped_liveliness += 1;
            continue;
        }
        let Some(payload) = m.payload() else {
            out.skipped_deletes += 1;
            continue;
        };
        let Some(rest) = m.topic.strip_prefix(recorded.as_str()).filter(|r| r.starts_with('/')) else {
            out.outside_prefix += 1;
            continue;
        };
        if a.rate > 0.0 {
            let at = start + Duration::from_secs_f64(m.log_ns.saturating_sub(first) as f64 * 1e-9 / a.rate);
            tokio::select! {
                _ = shutdown.cancelled() => break,
                _ = tokio::time::sleep_until(at) => {}
            }
        }
        let key = format!("{prefix}{rest}");
        let publisher = match publishers.get(&key) {
            Some(p) => p,
            None => {
                let p = bus.publisher(&key, None).await?;
                publishers.entry(key.clone()).or_insert(p)
            }
        };
        publisher.put(payload).await?;
        out.published += 1;
        *out.per_schema.entry(m.schema.clone()).or_default() += 1;
    }
    out.wall_s = start.elapsed().as_secs_f64();
    // Let the last samples leave before the session closes.
    tokio::time::sleep(Duration::from_millis(200)).await;
    drop(publishers);
    bus.close().await;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "replayed {} messages of {} under `{}` in {:.1} s (recorded over {:.1} s){}",
            out.published,
            out.file,
            out.prefix,
            out.wall_s,
            out.recorded_span_s,
            if out.truncated.is_some() { "; the recording was cut short" } else { "" }
        );
    }
    Ok(())
}
