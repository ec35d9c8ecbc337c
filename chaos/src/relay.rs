//! The relay process: every agent-to-agent message crosses it. It subscribes to every
//! robot's shared data and forwards it, with the weight a_ij of the graph in force, to each
//! robot that listens to the sender. Agents are Zenoh clients of the router, so they cannot
//! reach each other except through here.
//!
//! Which graph: the data of tick k is consumed at tick k+1 in lockstep (the information
//! pattern) and at once in realtime, so the relay forwards it under the graph in force at
//! t_{k+1} (lockstep) or t_k (realtime) — the same weights the in-process run uses.

use crate::topology::Timeline;
use anyhow::Result;
use formation_bus::{Bus, BusArgs, CancellationToken, ModeArgs, SessionMode};
use formation_core::messages::agent_to_agent::{Forwarded, SharedData};
use formation_core::messages::state::{LinkCounters, Mode, RelayState};
use formation_core::messages::{DecodeError, WireMessage, keys};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Flags of the `chaos` process (the relay).
#[derive(Debug, clap::Parser)]
#[command(
    name = "chaos",
    version,
    about = "The relay every agent-to-agent message crosses: owns the topology (and its scheduled \
             switches) and forwards each robot's shared data to the robots that listen to it."
)]
pub struct Args {
    /// Zenoh connection.
    #[command(flatten)]
    pub bus: BusArgs,
    /// Scenario file (the relay uses the topology, its switches and the timing).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Timing mode.
    #[command(flatten)]
    pub timing: ModeArgs,
}

struct Shared {
    state: RelayState,
    links: BTreeMap<(usize, usize), LinkCounters>,
}

/// Checks a shared-data sample: it decodes and its robot is the robot of its key.
pub fn decode_shared(prefix: &str, key: &str, payload: &[u8], n: usize) -> Result<SharedData, DecodeError> {
    let m = SharedData::decode(payload)?;
    if keys::robot_of(prefix, key) != Some(m.robot) || m.robot > n {
        return Err(DecodeError::Range { field: "robot", reason: format!("robot {} on key {key}", m.robot) });
    }
    Ok(m)
}

/// Runs the relay until shutdown.
pub async fn run(args: Args, shutdown: CancellationToken) -> Result<()> {
    let s = formation_bus::load_scenario(&args.scenario)?;
    let mode = args.timing.mode();
    let n = s.len();
    let timeline = Arc::new(Timeline::new(&s));
    let mut bus = Bus::open(&args.bus, SessionMode::Client).await?;
    bus.set_express(false);
    let p = bus.prefix().to_string();
    let mut inbox = Vec::with_capacity(n);
    for i in 1..=n {
        inbox.push(bus.publisher(&keys::inbox(&p, i), Some(Forwarded::SCHEMA)).await?);
    }
    let malformed = Arc::new(AtomicU64::new(0));
    let shared = Arc::new(Mutex::new(Shared {
        state: RelayState {
            t: 0.0,
            mode,
            topology_version: 1,
            topology_index: 0,
            schedule: timeline.phases.iter().map(|ph| (ph.from_s, ph.edges)).collect(),
            links: Vec::new(),
            dropped_malformed: 0,
            unrouted: 0,
        },
        links: BTreeMap::new(),
    }));

    // Forwarding runs inside the Zenoh callback: no thread hop on the agents' critical path.
    let forwarder = Arc::new(Mutex::new(Forwarder {
        inbox,
        timeline: timeline.clone(),
        mode,
        period: s.sim.control_period,
        link_seq: BTreeMap::new(),
        errors: 0,
    }));
    let (pfx, bad, sh, fw) = (p.clone(), malformed.clone(), shared.clone(), forwarder.clone());
    let _sub = bus
        .subscribe(&keys::all_shared(&p), move |sample| match decode_shared(&pfx, &sample.key, &sample.payload, n) {
            Ok(m) => {
                if let Ok(mut f) = fw.lock() {
                    f.forward(&m, &sh);
                }
            }
            Err(e) => {
                let c = bad.fetch_add(1, Ordering::Relaxed);
                if c < 10 || c.is_power_of_two() {
                    tracing::warn!(key = %sample.key, err = %e, dropped = c + 1, "dropped malformed shared data");
                }
            }
        })
        .await?;

    let (_state_q, mut state_queries) = bus.queryable(&keys::chaos_state(&p)).await?;
    let (sh, bad) = (shared.clone(), malformed.clone());
    tokio::spawn(async move {
        while let Some(q) = state_queries.recv().await {
            let snapshot = sh.lock().ok().map(|g| {
                let mut st = g.state.clone();
                st.links = g.links.values().cloned().collect();
                st.dropped_malformed = bad.load(Ordering::Relaxed);
                st
            });
            let r = match snapshot {
                Some(st) => q.reply_json(&st).await,
                None => q.reply_error("state unavailable").await,
            };
            if let Err(e) = r {
                tracing::warn!(err = %e, "replying to a chaos/state query");
            }
        }
    });
    let mut topo_queryables = Vec::with_capacity(n);
    for i in 1..=n {
        let (handle, mut queries) = bus.queryable(&keys::chaos_topology(&p, i)).await?;
        topo_queryables.push(handle);
        let tl = timeline.clone();
        tokio::spawn(async move {
            while let Some(q) = queries.recv().await {
                if let Err(e) = q.reply_json(&tl.tables(i)).await {
                    tracing::warn!(err = %e, robot = i, "replying to a topology query");
                }
            }
        });
    }
    let _token = bus.token(&keys::alive(&p, keys::role::CHAOS, 0)).await?;
    tracing::info!(robots = n, graphs = timeline.phases.len(), mode = mode.as_str(), "relay ready");

    shutdown.cancelled().await;
    drop(_sub);
    bus.close().await;
    Ok(())
}

struct Forwarder {
    inbox: Vec<formation_bus::Publisher>,
    timeline: Arc<Timeline>,
    mode: Mode,
    period: f64,
    link_seq: BTreeMap<(usize, usize), u64>,
    errors: u64,
}

impl Forwarder {
    /// Forwards one robot's shared data to every robot that listens to it under the graph in
    /// force at the consuming tick, and counts it per link.
    fn forward(&mut self, m: &SharedData, shared: &Mutex<Shared>) {
        let consume_tick = match self.mode {
            Mode::Lockstep => m.tick + 1,
            Mode::Realtime => m.tick,
        };
        let k = self.timeline.index_at(consume_tick as f64 * self.period);
        let phase = &self.timeline.phases[k];
        let targets = &phase.out[m.robot - 1];
        for &(to, weight) in targets {
            let seq = self.link_seq.entry((m.robot, to)).or_insert(0);
            *seq += 1;
            let f = Forwarded {
                to,
                from: m.robot,
                tick: m.tick,
                seq: m.seq,
                relay_seq: *seq,
                topology_version: phase.version,
                weight,
                data: m.data,
            };
            if let Err(e) = self.inbox[to - 1].put_blocking(f.encode()) {
                self.errors += 1;
                if self.errors < 10 || self.errors.is_power_of_two() {
                    tracing::warn!(err = %e, to, "forwarding failed");
                }
            }
        }
        if let Ok(mut g) = shared.lock() {
            g.state.t = g.state.t.max(m.tick as f64 * self.period);
            g.state.topology_index = k;
            g.state.topology_version = phase.version;
            if targets.is_empty() {
                g.state.unrouted += 1;
            }
            for &(to, weight) in targets {
                let c = g.links.entry((m.robot, to)).or_insert_with(|| LinkCounters {
                    from: m.robot,
                    to,
                    ..Default::default()
                });
                c.weight = weight;
                c.forwarded += 1;
            }
        }
    }
}
