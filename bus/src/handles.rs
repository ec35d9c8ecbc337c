//! What the bus's operations hand back: a received sample, a declared publisher, a
//! declaration kept alive (subscriber, queryable, liveliness token), a query to answer, its
//! replies, and the counts of stray samples a session dropped.

use crate::error::{BusError, op};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use zenoh::Wait;
use zenoh::bytes::{Encoding, ZBytes};

/// A received sample: key, payload and encoding.
#[derive(Debug, Clone)]
pub struct Incoming {
    /// Key of the sample.
    pub key: String,
    /// Payload bytes.
    pub payload: Vec<u8>,
    /// Encoding as text (e.g. `application/json`).
    pub encoding: String,
    /// False for a delete (e.g. a liveliness token that went away).
    pub put: bool,
    /// The sample's Zenoh timestamp as nanoseconds since the Unix epoch, where it has one
    /// (the router stamps every sample it routes; liveliness changes have none).
    pub timestamp_ns: Option<u64>,
}

impl Incoming {
    /// How old the sample is by its Zenoh timestamp: this machine's clock minus the stamp (s;
    /// negative when the stamping router's clock is ahead of ours); None without a stamp.
    pub fn clock_age_s(&self) -> Option<f64> {
        let stamp = self.timestamp_ns?;
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).ok()?.as_nanos();
        Some((now as i128 - stamp as i128) as f64 * 1e-9)
    }
}

/// A declared publisher. Blocking congestion control by default (lockstep: fleet traffic is
/// never dropped by Zenoh itself; the chaos proxy decides what is lost); dropping for the
/// real-time control path ([`crate::Bus::set_droppable`]).
pub struct Publisher {
    pub(crate) inner: zenoh::pubsub::Publisher<'static>,
    pub(crate) key: String,
    /// The run id, put as every sample's attachment (a reference-counted clone per put: no
    /// allocation).
    pub(crate) run: Option<ZBytes>,
}

impl Publisher {
    /// Puts raw bytes (the publisher's encoding).
    pub async fn put(&self, payload: Vec<u8>) -> Result<(), BusError> {
        self.inner.put(payload).attachment(self.run.clone()).await.map_err(|e| op("put", &self.key, e))
    }

    /// Puts raw bytes from synchronous code (the fleet's hot loops run on their own threads).
    pub fn put_blocking(&self, payload: Vec<u8>) -> Result<(), BusError> {
        self.inner.put(payload).attachment(self.run.clone()).wait().map_err(|e| op("put", &self.key, e))
    }

    /// Puts a JSON value from synchronous code.
    pub fn put_json_blocking<T: Serialize>(&self, value: &T) -> Result<(), BusError> {
        let bytes = serde_json::to_vec(value).map_err(|e| op("encode JSON", &self.key, e))?;
        self.put_blocking(bytes)
    }

    /// Puts a JSON value.
    pub async fn put_json<T: Serialize>(&self, value: &T) -> Result<(), BusError> {
        let bytes = serde_json::to_vec(value).map_err(|e| op("encode JSON", &self.key, e))?;
        self.put(bytes).await
    }

    /// The key.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// Keeps a subscriber (or queryable) declared; dropping it undeclares.
pub struct WatchedSub {
    pub(crate) _sub: Option<zenoh::pubsub::Subscriber<()>>,
    pub(crate) _queryable: Option<zenoh::query::Queryable<()>>,
    pub(crate) _liveliness: Option<zenoh::pubsub::Subscriber<()>>,
}

/// A liveliness token; dropping it (or closing the session) withdraws it.
pub struct Token {
    pub(crate) _token: zenoh::liveliness::LivelinessToken,
}

/// A query received by a queryable.
pub struct QueryRequest {
    pub(crate) query: zenoh::query::Query,
    pub(crate) reply_key: String,
}

impl QueryRequest {
    /// The selector as sent.
    pub fn selector(&self) -> String {
        self.query.selector().to_string()
    }

    /// True when the query names exactly the queryable's key (not a wildcard that merely
    /// matches it): command queryables act only on such queries.
    pub fn is_exact(&self) -> bool {
        self.query.key_expr().as_str() == self.reply_key
    }

    /// The payload, if any.
    pub fn payload(&self) -> Option<Vec<u8>> {
        self.query.payload().map(|p| p.to_bytes().into_owned())
    }

    /// Replies with a JSON value on the queryable's key.
    pub async fn reply_json<T: Serialize>(&self, value: &T) -> Result<(), BusError> {
        let bytes = serde_json::to_vec_pretty(value).map_err(|e| op("encode JSON", &self.reply_key, e))?;
        self.query
            .reply(self.reply_key.clone(), bytes)
            .encoding(Encoding::APPLICATION_JSON)
            .await
            .map_err(|e| op("reply", &self.reply_key, e))
    }

    /// Replies with an error message (JSON `{"error": ...}`).
    pub async fn reply_error(&self, message: &str) -> Result<(), BusError> {
        let bytes = serde_json::to_vec(&serde_json::json!({ "error": message })).unwrap_or_default();
        self.query
            .reply_err(bytes)
            .encoding(Encoding::APPLICATION_JSON)
            .await
            .map_err(|e| op("reply_err", &self.reply_key, e))
    }
}

/// One reply to a query.
#[derive(Debug, Clone)]
pub struct Reply {
    /// Key of the reply (None for an error reply).
    pub key: Option<String>,
    /// Payload.
    pub payload: Vec<u8>,
    /// Encoding as text.
    pub encoding: String,
    /// False for an error reply.
    pub ok: bool,
}

/// All replies to one query.
pub type Replies = Vec<Reply>;

/// Samples a session dropped because they carried another run's id, or none, per
/// subscription key expression. A cheap handle: clones share the counts.
#[derive(Clone, Default)]
pub struct StrayCounts {
    pub(crate) per_key: Arc<Mutex<BTreeMap<String, Arc<AtomicU64>>>>,
}

impl StrayCounts {
    pub(crate) fn counter(&self, key: &str) -> Arc<AtomicU64> {
        let mut g = self.per_key.lock().unwrap_or_else(|p| p.into_inner());
        g.entry(key.to_string()).or_default().clone()
    }

    /// The counts per subscription key expression (keys with none dropped are left out).
    pub fn per_key(&self) -> BTreeMap<String, u64> {
        let g = self.per_key.lock().unwrap_or_else(|p| p.into_inner());
        g.iter().map(|(k, v)| (k.clone(), v.load(Ordering::Relaxed))).filter(|(_, n)| *n > 0).collect()
    }

    /// All stray samples dropped so far.
    pub fn total(&self) -> u64 {
        let g = self.per_key.lock().unwrap_or_else(|p| p.into_inner());
        g.values().map(|v| v.load(Ordering::Relaxed)).sum()
    }
}
