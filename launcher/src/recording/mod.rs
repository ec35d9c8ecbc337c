//! The flight recorder's file: Zenoh samples in MCAP (docs/recording.md), written by a
//! thread of its own and read back whole or up to where a killed recorder stopped.
//!
//! What goes where:
//! - one channel per key and kind of payload, topic = the Zenoh key, message encoding `json`
//!   (so Foxglove, Lichtblick and the `mcap` libraries show every field with no code of ours);
//! - the fleet's binary messages (sensor, torque, shared, bundle) decoded to JSON with a JSON
//!   schema named after the wire schema (`formation/sensor/v1`, ...); the wire bytes are
//!   derivable (`view::from_json` gives them back bit for bit, as `fleet replay` does);
//! - JSON payloads (states, progress, schedules, checkpoints) as the bytes that came, with a
//!   JSON schema inferred from the first message of the channel;
//! - anything else (text, bytes, a malformed binary message, a delete) as
//!   `formation/raw/v1`: `{bytes, hex}` with every byte, and the text or the decode error;
//! - liveliness tokens as `formation/liveliness/v1` `{alive}` on the token's key;
//! - log time = when the recorder received it, publish time = the sample's Zenoh timestamp
//!   (the router's clock) or the log time, sequence = the message's tick where it has one;
//! - metadata `fleet` (prefix, run id, key expression, start), attachments (the resolved
//!   scenario, the chaos plan, the states at the start), metadata `recorder` at the end (counts).
//!
//! Zstd chunks are closed at least every second ([`FLUSH_EVERY`]), so a recording cut short by
//! a kill is readable up to its last complete chunk: at most the last second is lost.

use crate::view::{self, Decoded};
use anyhow::{Context, Result, bail};
use formation_core::messages::WireMessage;
use serde_json::{Value, json};
use std::collections::{BTreeMap, HashMap};
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// How often the writer closes its chunk (the most a kill can lose).
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);
/// Messages the queue between the Zenoh callback and the writer holds; when it is full the
/// callback waits (in lockstep that slows the fleet instead of losing a message; the waits are
/// counted).
pub const QUEUE: usize = 1 << 16;
/// zstd level of the chunks.
const ZSTD_LEVEL: u32 = 1;
/// Target size of a chunk before compression.
const CHUNK_BYTES: u64 = 1 << 20;

/// The schema of a channel of undecodable payloads.
pub const RAW_SCHEMA: &str = "formation/raw/v1";
/// The schema of a channel of liveliness changes.
pub const ALIVE_SCHEMA: &str = "formation/liveliness/v1";

/// Nanoseconds since the Unix epoch now.
pub fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// One thing received, on its way to the file.
#[derive(Debug, Clone)]
pub struct Entry {
    /// Zenoh key.
    pub key: String,
    /// Payload bytes.
    pub payload: Vec<u8>,
    /// False for a delete.
    pub put: bool,
    /// Received at (ns since the epoch).
    pub log_ns: u64,
    /// The sample's timestamp (ns since the epoch), if it had one.
    pub publish_ns: Option<u64>,
    /// A liveliness change (`put` = the token appeared), not a sample.
    pub liveliness: bool,
}

/// What a recording holds besides its messages, written at its start.
#[derive(Debug, Clone, Default)]
pub struct Header {
    /// `fleet` metadata: prefix, run id, key expression, anything else worth a line.
    pub fleet: BTreeMap<String, String>,
    /// (name, media type, bytes).
    pub attachments: Vec<(String, String, Vec<u8>)>,
}

/// What a finished recording holds.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Summary {
    /// The file.
    pub path: PathBuf,
    /// Messages written.
    pub messages: u64,
    /// Messages per topic (channels of one topic summed).
    pub per_topic: BTreeMap<String, u64>,
    /// Channels.
    pub channels: usize,
    /// Payload bytes received.
    pub payload_bytes: u64,
    /// Size of the file.
    pub file_bytes: u64,
    /// Times the queue was full and a callback waited for the writer.
    pub queue_full_waits: u64,
    /// Messages lost: received but never written (the writer failed: the error says why).
    pub dropped: u64,
    /// Wall seconds from the first to the last message.
    pub span_s: f64,
    /// Received messages per wall second of the recording.
    pub messages_per_s: f64,
}

/// The sending side, given to the Zenoh callbacks (cheap to clone).
#[derive(Clone)]
pub struct Sink {
    tx: SyncSender<Entry>,
    waits: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
}

impl Sink {
    /// Queues `e`; waits while the queue is full (counted); counts it lost if the writer is gone.
    pub fn send(&self, e: Entry) {
        match self.tx.try_send(e) {
            Ok(()) => {}
            Err(TrySendError::Full(e)) => {
                self.waits.fetch_add(1, Relaxed);
                if self.tx.send(e).is_err() {
                    self.dropped.fetch_add(1, Relaxed);
                }
            }
            Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Relaxed);
            }
        }
    }
}

/// A recording being written.
pub struct Recorder {
    sink: Option<Sink>,
    thread: Option<std::thread::JoinHandle<Result<Summary>>>,
}

impl Recorder {
    /// Creates `path` (its directory too) and starts the writer thread.
    pub fn create(path: &Path, header: Header) -> Result<Self> {
        if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        let file = std::fs::File::create(path).with_context(|| format!("creating the recording {}", path.display()))?;
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // Level 1 in the writer thread itself: the fleet needs the cores (zstd's own
            // workers, one per core by default, competed with it; BENCHMARKS.md "Recorder").
            .compression_level(ZSTD_LEVEL)
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .profile("")
            .library(format!("formation-fleet {}", env!("CARGO_PKG_VERSION")));
        let mut w = File::new(opts.create(BufWriter::new(file)).context("starting the MCAP file")?);
        w.header(&header)?;
        let (tx, rx) = sync_channel(QUEUE);
        let (waits, dropped) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
        let sink = Sink { tx, waits: waits.clone(), dropped: dropped.clone() };
        let path = path.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || w.run(&rx, &path, &waits, &dropped))
            .context("starting the recorder thread")?;
        Ok(Self { sink: Some(sink), thread: Some(thread) })
    }

    /// The sending side.
    pub fn sink(&self) -> Sink {
        self.sink.clone().unwrap_or_else(|| unreachable!("the sink lives until finish"))
    }

    /// Stops taking messages once every [`Sink`] is dropped, writes what is queued, the
    /// `recorder` metadata and the summary, and closes the file.
    pub fn finish(mut self) -> Result<Summary> {
        self.sink.take();
        match self.thread.take().map(std::thread::JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => anyhow::bail!("the recorder thread panicked"),
            None => anyhow::bail!("the recorder was finished twice"),
        }
    }
}

/// Which channel a message goes to: the payload's kind on that key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Class {
    Binary(&'static str),
    Json,
    Raw,
    Alive,
}

struct File<W: Write + Seek> {
    w: mcap::Writer<W>,
    schemas: HashMap<&'static str, u16>,
    /// Key → its channels by class (looked up by `&str`: no allocation per message).
    channels: HashMap<String, Vec<(Class, u16, u32)>>,
    summary: Summary,
    first_ns: Option<u64>,
    last_ns: u64,
}

impl<W: Write + Seek> File<W> {
    fn new(w: mcap::Writer<W>) -> Self {
        Self {
            w,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            summary: Summary::default(),
            first_ns: None,
            last_ns: 0,
        }
    }

    fn header(&mut self, h: &Header) -> Result<()> {
        self.w.write_metadata(&mcap::records::Metadata { name: "fleet".into(), metadata: h.fleet.clone() })?;
        let at = now_ns();
        for (name, media_type, data) in &h.attachments {
            self.w.attach(&mcap::Attachment {
                log_time: at,
                create_time: at,
                name: name.clone(),
                media_type: media_type.clone(),
                data: std::borrow::Cow::Borrowed(data),
            })?;
        }
        Ok(())
    }

    fn run(mut self, rx: &Receiver<Entry>, path: &Path, waits: &AtomicU64, dropped: &AtomicU64) -> Result<Summary>
    where
        W: Send,
    {
        let mut flushed = Instant::now();
        let result = loop {
            match rx.recv_timeout(FLUSH_EVERY) {
                Ok(e) => {
                    if let Err(err) = self.write(&e) {
                        break Err(err);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break Ok(()),
            }
            if flushed.elapsed() >= FLUSH_EVERY {
                flushed = Instant::now();
                if let Err(e) = self.w.flush() {
                    break Err(e.into());
                }
            }
        };
        // Whatever the writer could not take is lost: count it (the error says why).
        let lost = rx.try_iter().count() as u64;
        dropped.fetch_add(lost, Relaxed);
        result.with_context(|| format!("writing the recording {}", path.display()))?;
        let s = &mut self.summary;
        s.path = path.to_path_buf();
        s.queue_full_waits = waits.load(Relaxed);
        s.dropped = dropped.load(Relaxed);
        s.channels = self.channels.values().map(Vec::len).sum();
        s.span_s = self.first_ns.map_or(0.0, |f| self.last_ns.saturating_sub(f) as f64 * 1e-9);
        s.messages_per_s = if s.span_s > 0.0 { s.messages as f64 / s.span_s } else { 0.0 };
        let counts = BTreeMap::from([
            ("messages".to_string(), s.messages.to_string()),
            ("dropped".to_string(), s.dropped.to_string()),
            ("queue_full_waits".to_string(), s.queue_full_waits.to_string()),
            ("span_s".to_string(), format!("{:.3}", s.span_s)),
        ]);
        self.w.write_metadata(&mcap::records::Metadata { name: "recorder".into(), metadata: counts })?;
        self.w.finish().context("closing the recording")?;
        let mut summary = self.summary;
        summary.file_bytes = std::fs::metadata(path).map_or(0, |m| m.len());
        Ok(summary)
    }

    fn schema(&mut self, name: &'static str, text: impl FnOnce() -> Value) -> Result<u16> {
        if let Some(&id) = self.schemas.get(name) {
            return Ok(id);
        }
        let id = self.w.add_schema(name, "jsonschema", text().to_string().as_bytes())?;
        self.schemas.insert(name, id);
        Ok(id)
    }

    fn write(&mut self, e: &Entry) -> Result<()> {
        let (class, data, tick): (Class, std::borrow::Cow<'_, [u8]>, Option<u64>) = if e.liveliness {
            (Class::Alive, json!({ "alive": e.put }).to_string().into_bytes().into(), None)
        } else if !e.put {
            (Class::Raw, raw(&e.payload, None, true).to_string().into_bytes().into(), None)
        } else {
            match view::decode(&e.payload) {
                d @ (Decoded::Sensor(_)
                | Decoded::Torque(_)
                | Decoded::Brake(_)
                | Decoded::Shared(_)
                | Decoded::Bundle(_)) => {
                    let (schema, tick) = match &d {
                        Decoded::Sensor(m) => (SENSOR, m.tick),
                        Decoded::Torque(m) => (TORQUE, m.tick),
                        Decoded::Brake(m) => (BRAKE, m.tick),
                        Decoded::Shared(m) => (SHARED, m.tick),
                        Decoded::Bundle(m) => (BUNDLE, m.tick),
                        _ => unreachable!("matched above"),
                    };
                    // Straight from the fields to the bytes (no JSON tree in between).
                    let mut buf = Vec::with_capacity(256);
                    serde_json::to_writer(&mut buf, &view::Fields::of(&d))?;
                    (Class::Binary(schema), buf.into(), Some(tick))
                }
                d @ Decoded::Batch(..) => {
                    let Decoded::Batch(b, entries) = &d else { unreachable!("matched above") };
                    // The tick of its first entry (a host's batch is of one tick or event).
                    let tick = entries.first().and_then(|d| match d {
                        Decoded::Sensor(m) => Some(m.tick),
                        Decoded::Torque(m) => Some(m.tick),
                        Decoded::Brake(m) => Some(m.tick),
                        Decoded::Bundle(m) => Some(m.tick),
                        Decoded::Shared(m) => Some(m.tick),
                        _ => None,
                    });
                    let mut buf = Vec::with_capacity(256 * entries.len());
                    serde_json::to_writer(&mut buf, &view::Fields::of(&d))?;
                    (Class::Binary(b.schema), buf.into(), tick)
                }
                Decoded::Json(j) => (Class::Json, e.payload.as_slice().into(), j.get("tick").and_then(Value::as_u64)),
                Decoded::Malformed(why) => (
                    Class::Raw,
                    raw(&e.payload, Some(("malformed", &why)), false).to_string().into_bytes().into(),
                    None,
                ),
                Decoded::Text(t) => {
                    (Class::Raw, raw(&e.payload, Some(("text", &t)), false).to_string().into_bytes().into(), None)
                }
                Decoded::Bytes => (Class::Raw, raw(&e.payload, None, false).to_string().into_bytes().into(), None),
            }
        };
        let (channel, n) = self.channel(&e.key, class, &data)?;
        let sequence = tick.map_or(n, |t| u32::try_from(t).unwrap_or(u32::MAX));
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence,
            log_time: e.log_ns,
            publish_time: e.publish_ns.unwrap_or(e.log_ns),
        };
        self.w.write_to_known_channel(&header, &data)?;
        let s = &mut self.summary;
        s.messages += 1;
        s.payload_bytes += e.payload.len() as u64;
        match s.per_topic.get_mut(&e.key) {
            Some(c) => *c += 1,
            None => {
                s.per_topic.insert(e.key.clone(), 1);
            }
        }
        self.first_ns.get_or_insert(e.log_ns);
        self.last_ns = self.last_ns.max(e.log_ns);
        Ok(())
    }

    /// The channel of `key` for `class` (added on first use) and the message's number on it.
    fn channel(&mut self, key: &str, class: Class, first: &[u8]) -> Result<(u16, u32)> {
        if let Some((_, id, n)) = self.channels.get_mut(key).and_then(|v| v.iter_mut().find(|c| c.0 == class)) {
            *n = n.wrapping_add(1);
            return Ok((*id, *n));
        }
        let schema = match class {
            Class::Binary(name) => self.schema(name, || binary_schema(name))?,
            Class::Raw => self.schema(RAW_SCHEMA, raw_schema)?,
            Class::Alive => self.schema(ALIVE_SCHEMA, alive_schema)?,
            Class::Json => {
                // One inferred schema per channel, named after the key.
                let value: Value = serde_json::from_slice(first).unwrap_or(Value::Null);
                let mut s = infer_schema(&value);
                s["title"] = Value::String(key.to_string());
                self.w.add_schema(key, "jsonschema", s.to_string().as_bytes())?
            }
        };
        let id = self.w.add_channel(schema, key, "json", &BTreeMap::new())?;
        self.channels.entry(key.to_string()).or_default().push((class, id, 0));
        Ok((id, 0))
    }
}

const SENSOR: &str = formation_core::messages::sim_to_agent::SensorSample::SCHEMA;
const TORQUE: &str = formation_core::messages::agent_to_sim::TorqueCommand::SCHEMA;
const BRAKE: &str = formation_core::messages::agent_to_sim::BrakeCommand::SCHEMA;
const SHARED: &str = formation_core::messages::agent_to_agent::SharedData::SCHEMA;
const BUNDLE: &str = formation_core::messages::agent_to_agent::Bundle::SCHEMA;

fn raw(payload: &[u8], extra: Option<(&str, &str)>, delete: bool) -> Value {
    let mut v = json!({ "bytes": payload.len(), "hex": view::full_hex(payload) });
    if let Some((k, text)) = extra {
        v[k] = Value::String(text.to_string());
    }
    if delete {
        v["delete"] = Value::Bool(true);
    }
    v
}

/// The JSON schema of a binary message as [`view::to_json`] shows it.
fn binary_schema(name: &str) -> Value {
    let int = json!({"type": "integer", "minimum": 0});
    let num = json!({"type": "number"});
    let pair = json!({"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2});
    let data = |extra: Value| {
        let mut p = json!({"r_bar": pair, "dr_bar": pair, "s_bar": pair});
        if let (Some(p), Value::Object(e)) = (p.as_object_mut(), extra) {
            p.extend(e);
        }
        p
    };
    if name.ends_with("-batch/v1") {
        // An agent host's batch: its entries are the messages of their own schemas.
        let entries = json!({"type": "array", "items": {"type": "object"}, "minItems": 1});
        return json!({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": name, "type": "object",
            "properties": {"schema": {"type": "string", "const": name}, "entries": entries}});
    }
    let mut props = json!({"schema": {"type": "string", "const": name}, "tick": int, "seq": int});
    let more = match name {
        SENSOR => json!({"robot": int, "t": num, "q": pair, "dq": pair}),
        TORQUE => json!({"robot": int, "tau": pair, "theta_hat_norm": num, "b": num}),
        BRAKE => json!({"robot": int, "age_s": num}),
        SHARED => data(json!({"robot": int})),
        _ => json!({
            "to": int, "topology_version": int,
            "edges": {"type": "array", "items": {"type": "object", "properties": {"from": int, "weight": num}}},
            "items": {"type": "array", "items": {"type": "object", "properties": data(json!({"from": int, "tick": int, "seq": int}))}},
        }),
    };
    if let (Some(p), Value::Object(m)) = (props.as_object_mut(), more) {
        p.extend(m);
    }
    json!({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": name, "type": "object", "properties": props})
}

fn raw_schema() -> Value {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema", "title": RAW_SCHEMA, "type": "object",
        "properties": {
            "bytes": {"type": "integer"}, "hex": {"type": "string"}, "text": {"type": "string"},
            "malformed": {"type": "string"}, "delete": {"type": "boolean"}
        }
    })
}

fn alive_schema() -> Value {
    json!({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": ALIVE_SCHEMA, "type": "object",
           "properties": {"alive": {"type": "boolean"}}})
}

/// A JSON schema that `value` satisfies: its types, recursively (arrays by their first item).
pub fn infer_schema(value: &Value) -> Value {
    let mut s = inner_schema(value);
    s["$schema"] = json!("https://json-schema.org/draft/2020-12/schema");
    s
}

fn inner_schema(value: &Value) -> Value {
    match value {
        Value::Null => json!({}),
        Value::Bool(_) => json!({"type": "boolean"}),
        Value::Number(n) if n.is_u64() || n.is_i64() => json!({"type": "integer"}),
        Value::Number(_) => json!({"type": "number"}),
        Value::String(_) => json!({"type": "string"}),
        Value::Array(a) => json!({"type": "array", "items": a.first().map_or(json!({}), inner_schema)}),
        Value::Object(m) => json!({
            "type": "object",
            "properties": m.iter().map(|(k, v)| (k.clone(), inner_schema(v))).collect::<serde_json::Map<_, _>>(),
        }),
    }
}

/// One message read back.
#[derive(Debug, Clone)]
pub struct Message {
    /// Topic (the Zenoh key).
    pub topic: String,
    /// The channel's schema name.
    pub schema: String,
    /// Log time (ns since the epoch).
    pub log_ns: u64,
    /// Publish time (ns since the epoch).
    pub publish_ns: u64,
    /// Sequence (the tick where the message has one).
    pub sequence: u32,
    /// The message as written (JSON).
    pub data: Vec<u8>,
}

impl Message {
    /// The payload the recorder received, rebuilt: a binary message re-encoded from its fields,
    /// JSON as it came, raw bytes from their hex; None for liveliness changes and deletes.
    pub fn payload(&self) -> Option<Vec<u8>> {
        let binary = [SENSOR, TORQUE, BRAKE, SHARED, BUNDLE].contains(&self.schema.as_str())
            || formation_core::messages::batch::BATCH_KINDS.iter().any(|b| b.schema == self.schema);
        if self.schema == ALIVE_SCHEMA {
            return None;
        }
        if !binary && self.schema != RAW_SCHEMA {
            return Some(self.data.clone());
        }
        let v: Value = serde_json::from_slice(&self.data).ok()?;
        if binary {
            return view::from_json(&v);
        }
        if v.get("delete").is_some() {
            return None;
        }
        view::from_hex(v.get("hex")?.as_str()?)
    }

    /// The message as JSON.
    pub fn json(&self) -> Option<Value> {
        serde_json::from_slice(&self.data).ok()
    }
}

/// A recording read back.
#[derive(Debug, Default)]
pub struct Recording {
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachments: name → bytes.
    pub attachments: BTreeMap<String, Vec<u8>>,
    /// Messages in file order (the order received).
    pub messages: Vec<Message>,
    /// Why the file ended early (a recorder killed: no summary, a partial chunk), if it did.
    pub truncated: Option<String>,
}

impl Recording {
    /// Reads `path`: every record up to the end, or up to the last complete one of a file cut
    /// short (then [`Self::truncated`] says why).
    pub fn read(path: &Path) -> Result<Self> {
        let buf = std::fs::read(path).with_context(|| format!("reading the recording {}", path.display()))?;
        if !buf.starts_with(mcap::MAGIC) {
            bail!(
                "{} is not an MCAP file: it does not start with the MCAP magic bytes ({} bytes read)",
                path.display(),
                buf.len()
            );
        }
        let mut out = Self::default();
        let opts = enumset::EnumSet::only(mcap::read::Options::IgnoreEndMagic);
        let mut chunks = 0usize;
        let records = mcap::read::LinearReader::new_with_options(&buf, opts)
            .with_context(|| format!("{} is not an MCAP file", path.display()))?;
        for r in records {
            match r {
                Ok(mcap::records::Record::Metadata(m)) => {
                    out.metadata.insert(m.name, m.metadata);
                }
                Ok(mcap::records::Record::Attachment { header, data, .. }) => {
                    out.attachments.insert(header.name, data.into_owned());
                }
                Ok(mcap::records::Record::Chunk { .. }) => chunks += 1,
                Ok(_) => {}
                Err(e) => {
                    out.truncated = Some(format!("after {chunks} complete chunks: {e}"));
                    break;
                }
            }
        }
        for m in mcap::MessageStream::new_with_options(&buf, opts)? {
            match m {
                Ok(m) => out.messages.push(Message {
                    topic: m.channel.topic.clone(),
                    schema: m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                    log_ns: m.log_time,
                    publish_ns: m.publish_time,
                    sequence: m.sequence,
                    data: m.data.into_owned(),
                }),
                Err(e) => {
                    out.truncated.get_or_insert_with(|| format!("after {} messages: {e}", out.messages.len()));
                    break;
                }
            }
        }
        Ok(out)
    }

    /// The `fleet` metadata field `k`.
    pub fn fleet(&self, k: &str) -> Option<&str> {
        self.metadata.get("fleet")?.get(k).map(String::as_str)
    }
}

#[cfg(test)]
mod tests;
