//! What the live view knows of a fleet, built from the samples of its keys (live from Zenoh,
//! or from a recording) and turned into the frames the page draws. No I/O: the caller hands
//! in each sample with the instant it came, and asks for a frame.
//!
//! Every sample is checked the way the fleet's own processes check it (the binary sensor
//! schema, the JSON state types); one that does not decode, names another robot than its key,
//! or holds a robot beyond the fleet is counted under "problems" with the reason and changes
//! nothing else.

use formation_core::messages::batch;
use formation_core::messages::state::{RelayState, SimProgress, SimState};
use formation_core::messages::tender::TenderState;
use formation_core::messages::{WireMessage, codec::decode_json, sim_to_agent::SensorSample};
use formation_core::scenario::TenderFile;
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::Instant;

/// The most robots a view draws (a sample naming a robot beyond this, or beyond the fleet's
/// own count once `sim/state` has told it, is a problem, not a new arm).
pub const MAX_ROBOTS: usize = 1024;
/// Points kept per trajectory and of the formation error; past this the oldest half is
/// thinned to every other point, so a long run keeps its whole shape in bounded memory.
pub const MAX_POINTS: usize = 4096;
/// A robot whose newest sample is older than this (wall s) is drawn as stale.
pub const STALE_S: f64 = 2.0;

/// A bounded history that thins itself: every other point of the older half goes when full,
/// and the spacing asked of new points doubles, so it spans the whole run.
#[derive(Debug, Clone, Default)]
struct Trail<T> {
    points: Vec<(f64, T)>,
    spacing: f64,
}

impl<T: Copy> Trail<T> {
    fn new(spacing: f64) -> Self {
        Self { points: Vec::new(), spacing }
    }

    fn push(&mut self, t: f64, v: T) {
        if let Some(&(last, _)) = self.points.last() {
            if t < last {
                // Time went back (a replay started again, a restarted simulator): start over.
                self.points.clear();
            } else if t - last < self.spacing {
                return;
            }
        }
        if self.points.len() >= MAX_POINTS {
            let half = self.points.len() / 2;
            let mut k = 0;
            self.points.retain(|_| {
                k += 1;
                k > half || k % 2 == 1
            });
            self.spacing *= 2.0;
        }
        self.points.push((t, v));
    }
}

#[derive(Debug, Clone)]
struct Arm {
    q: Option<[f64; 2]>,
    t: f64,
    tick: u64,
    seen: Option<Instant>,
    trail: Trail<[f32; 2]>,
}

impl Arm {
    fn new() -> Self {
        Self { q: None, t: 0.0, tick: 0, seen: None, trail: Trail::new(0.01) }
    }
}

/// One problem kind: how often, and the newest reason.
#[derive(Debug, Clone, Serialize)]
pub struct Problem {
    /// Samples refused for this reason kind.
    pub count: u64,
    /// The newest one's reason.
    pub last: String,
}

/// An edge of the signed graph in force.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Edge {
    /// Sender j.
    pub from: usize,
    /// Receiver i.
    pub to: usize,
    /// a_ij: negative for a competitive link.
    pub weight: f64,
}

/// One directed link through the chaos proxy.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Link {
    /// Sender j.
    pub from: usize,
    /// Receiver i.
    pub to: usize,
    /// Delivered.
    pub forwarded: u64,
    /// Dropped by the plan.
    pub dropped: u64,
    /// Delayed.
    pub delayed: u64,
}

/// One arm in a frame.
#[derive(Debug, Clone, Serialize)]
pub struct ArmView {
    /// Robot number (1-based).
    pub id: usize,
    /// q (rad); None before any sample.
    pub q: Option<[f64; 2]>,
    /// Sim time of the newest sample (s).
    pub t: f64,
    /// Wall seconds since it came (None before any).
    pub age_s: Option<f64>,
    /// Older than [`STALE_S`].
    pub stale: bool,
    /// b_i(t) ≠ 0: it tracks J(t) now.
    pub tracking: bool,
    /// The plant's actuator watchdog brakes it now (real time).
    pub braked: bool,
    /// Its controller is gone (the plant applies `faults.on_controller_loss`).
    pub lost: bool,
}

/// What the page draws, 20 times a second.
#[derive(Debug, Clone, Serialize)]
pub struct Frame {
    /// Frame number.
    pub seq: u64,
    /// What feeds the view: `live <prefix>` or `recording <file>`.
    pub source: String,
    /// Scenario name, when the simulator said.
    pub scenario: Option<String>,
    /// Timing mode, when the simulator said.
    pub mode: Option<String>,
    /// Newest sim time seen (s).
    pub t: f64,
    /// Horizon (s), when known.
    pub horizon: Option<f64>,
    /// The run is over.
    pub done: bool,
    /// Robot count (from `sim/state`, else the highest robot seen).
    pub robots: usize,
    /// The arms.
    pub arms: Vec<ArmView>,
    /// Newest formation error (rad) and its sim time.
    pub error: Option<[f64; 2]>,
    /// Robots tracking J(t) now.
    pub tracking: Vec<usize>,
    /// The signed graph in force (from the proxy's state).
    pub edges: Vec<Edge>,
    /// Where the graph comes from (`chaos/state`), None while unknown.
    pub graph_source: Option<String>,
    /// Per-link counters of the chaos proxy.
    pub links: Vec<Link>,
    /// Robots whose agent the proxy sees gone.
    pub absent: Vec<usize>,
    /// Samples accepted per kind.
    pub received: BTreeMap<&'static str, u64>,
    /// Wall seconds since each kind was last heard of.
    pub ages_s: BTreeMap<&'static str, f64>,
    /// Refused samples per kind.
    pub problems: BTreeMap<String, Problem>,
}

/// The history a page gets when it connects: every trajectory and the formation error so far.
#[derive(Debug, Clone, Serialize)]
pub struct History {
    /// Per robot (index = robot - 1): (q1, q2) points.
    pub trails: Vec<Vec<[f32; 2]>>,
    /// (t, error) points.
    pub error: Vec<[f64; 2]>,
}

/// The view's state of one fleet.
#[derive(Debug)]
pub struct Model {
    prefix: String,
    source: String,
    robots_declared: Option<usize>,
    arms: Vec<Arm>,
    t: f64,
    horizon: Option<f64>,
    done: bool,
    scenario: Option<String>,
    mode: Option<String>,
    error: Option<[f64; 2]>,
    error_trail: Trail<f64>,
    tenders: Option<Vec<TenderFile>>,
    tender_b: Vec<f64>,
    edges: Option<Vec<Edge>>,
    scenario_graphs: Vec<(f64, Vec<Edge>)>,
    links: Vec<Link>,
    absent: Vec<usize>,
    braked: Vec<usize>,
    lost: Vec<usize>,
    received: BTreeMap<&'static str, u64>,
    heard: BTreeMap<&'static str, Instant>,
    problems: BTreeMap<String, Problem>,
    seq: u64,
}

impl Model {
    /// A view of the fleet under `prefix`, fed by `source` (shown on the page).
    pub fn new(prefix: &str, source: String) -> Self {
        Self {
            prefix: format!("{prefix}/"),
            source,
            robots_declared: None,
            arms: Vec::new(),
            t: 0.0,
            horizon: None,
            done: false,
            scenario: None,
            mode: None,
            error: None,
            error_trail: Trail::new(0.01),
            tenders: None,
            tender_b: Vec::new(),
            edges: None,
            scenario_graphs: Vec::new(),
            links: Vec::new(),
            absent: Vec::new(),
            braked: Vec::new(),
            lost: Vec::new(),
            received: BTreeMap::new(),
            heard: BTreeMap::new(),
            problems: BTreeMap::new(),
            seq: 0,
        }
    }

    fn problem(&mut self, kind: &str, why: String) {
        let p = self.problems.entry(kind.to_string()).or_insert(Problem { count: 0, last: String::new() });
        p.count += 1;
        p.last = why;
    }

    fn accepted(&mut self, kind: &'static str, now: Instant) {
        *self.received.entry(kind).or_default() += 1;
        self.heard.insert(kind, now);
    }

    fn robot_limit(&self) -> usize {
        self.robots_declared.unwrap_or(MAX_ROBOTS)
    }

    /// Takes what the scenario says: the robot count, the tender schedule and the graphs of
    /// its topology schedule (drawn until the proxy's own state says which graph is in force).
    pub fn on_scenario(&mut self, s: &formation_core::scenario::Scenario) {
        self.robots_declared = Some(s.len().min(MAX_ROBOTS));
        self.arms.resize_with(s.len().min(MAX_ROBOTS), Arm::new);
        self.scenario = Some(s.name.clone());
        self.horizon = Some(s.sim.horizon);
        if let Some(t) = &s.tracking {
            self.tenders = Some(
                t.tenders
                    .phases
                    .iter()
                    .map(|p| TenderFile {
                        from_s: p.from,
                        until_s: p.until,
                        robots: p.robots.iter().map(|i| i + 1).collect(),
                        b: p.b,
                    })
                    .collect(),
            );
        } else {
            self.tenders = Some(Vec::new());
        }
        self.scenario_graphs = s
            .topologies
            .iter()
            .map(|ph| {
                let edges = ph.graph.edges().iter().map(|e| Edge { from: e.from + 1, to: e.to + 1, weight: e.weight });
                (ph.from_s, edges.collect())
            })
            .collect();
    }

    /// Takes one sample of key `key`. Keys outside the prefix, and keys the view does not
    /// draw, are ignored; a sample that does not decode is counted as a problem.
    pub fn on_sample(&mut self, key: &str, payload: &[u8], now: Instant) {
        let Some(rest) = key.strip_prefix(self.prefix.as_str()) else { return };
        let parts: Vec<&str> = rest.split('/').collect();
        match parts.as_slice() {
            ["agent", i, "sensor"] => self.on_sensor(i, payload, now),
            ["host", set, "sensor"] => self.on_sensor_batch(set, payload, now),
            ["sim", "progress"] => match decode_json::<SimProgress>(payload) {
                Ok(p) => self.on_progress(p, now),
                Err(e) => self.problem("sim/progress", e.to_string()),
            },
            ["sim", "state"] => match decode_json::<SimState>(payload) {
                Ok(s) => self.on_sim_state(s, now),
                Err(e) => self.problem("sim/state", e.to_string()),
            },
            ["tender", kind @ ("schedule" | "state")] => match decode_json::<TenderState>(payload) {
                Ok(s) => self.on_tender(s, now),
                Err(e) => self.problem(&format!("tender/{kind}"), e.to_string()),
            },
            ["chaos", "state"] => match decode_json::<RelayState>(payload) {
                Ok(s) => self.on_relay(s, now),
                Err(e) => self.problem("chaos/state", e.to_string()),
            },
            _ => {}
        }
    }

    fn on_sensor(&mut self, i: &str, payload: &[u8], now: Instant) {
        let s = match SensorSample::decode(payload) {
            Ok(s) => s,
            Err(e) => return self.problem("agent/*/sensor", e.to_string()),
        };
        let robot = s.robot.get();
        if i.parse::<usize>().ok() != Some(robot) {
            return self.problem("agent/*/sensor", format!("a sample of robot {robot} on the key of robot {i}"));
        }
        self.take_sensor(s, now);
    }

    /// An agent host's sensor batch: each sample as on its robot's own key (the whole batch
    /// refused if one is not of the host's robots).
    fn on_sensor_batch(&mut self, set: &str, payload: &[u8], now: Instant) {
        let entries = match batch::entries(payload, batch::SENSOR_BATCH) {
            Ok(e) => e,
            Err(e) => return self.problem("host/*/sensor", e.to_string()),
        };
        let of = |e: &[u8]| {
            let s = SensorSample::decode(e).map_err(|e| e.to_string())?;
            match formation_core::ids::chunk_contains(set, s.robot.get()) {
                true => Ok(s),
                false => Err(format!("a sample of robot {} in the batch of host {set}", s.robot)),
            }
        };
        if let Some(Err(e)) = entries.map(of).find(Result::is_err) {
            return self.problem("host/*/sensor", e);
        }
        for s in entries.filter_map(|e| of(e).ok()) {
            self.take_sensor(s, now);
        }
    }

    fn take_sensor(&mut self, s: SensorSample, now: Instant) {
        let robot = s.robot.get();
        if robot > self.robot_limit() {
            let limit = self.robot_limit();
            return self.problem("agent/*/sensor", format!("robot {robot} is beyond the fleet's {limit}"));
        }
        if self.arms.len() < robot {
            self.arms.resize_with(robot, Arm::new);
        }
        let arm = &mut self.arms[robot - 1];
        arm.q = Some([s.q.x, s.q.y]);
        arm.t = s.t;
        arm.tick = s.tick;
        arm.seen = Some(now);
        arm.trail.push(s.t, [s.q.x as f32, s.q.y as f32]);
        if s.t < self.t - 1.0 {
            // A replay from the start, or a new run on the prefix: the old error curve goes.
            self.error_trail.points.clear();
            self.error = None;
        }
        self.t = if s.t < self.t - 1.0 { s.t } else { self.t.max(s.t) };
        self.accepted("sensor", now);
    }

    fn on_progress(&mut self, p: SimProgress, now: Instant) {
        if !(p.t_s.is_finite() && p.horizon_s.is_finite()) {
            return self.problem("sim/progress", "a sim time or horizon that is not finite".into());
        }
        self.horizon = Some(p.horizon_s);
        self.done = p.done;
        self.t = self.t.max(p.t_s);
        match p.formation_error {
            Some(e) if e.is_finite() && e >= 0.0 => {
                self.error = Some([p.t_s, e]);
                self.error_trail.push(p.t_s, e);
            }
            Some(e) => self.problem("sim/progress", format!("formation error {e} (the run left the finite numbers?)")),
            None => {}
        }
        self.accepted("progress", now);
    }

    fn on_sim_state(&mut self, s: SimState, now: Instant) {
        if s.robots == 0 || s.robots > MAX_ROBOTS {
            return self.problem("sim/state", format!("{} robots", s.robots));
        }
        self.robots_declared = Some(s.robots);
        self.arms.truncate(s.robots);
        self.arms.resize_with(s.robots, Arm::new);
        self.scenario = Some(s.scenario);
        self.mode = Some(s.mode.as_str().to_string());
        self.done |= s.done;
        self.braked = s.braked;
        self.lost = s.lost;
        self.accepted("sim_state", now);
    }

    fn on_tender(&mut self, s: TenderState, now: Instant) {
        self.tenders = Some(s.tracking.map(|t| t.tenders).unwrap_or_default());
        self.tender_b = s.b;
        if s.horizon_s.is_finite() {
            self.horizon = Some(s.horizon_s);
        }
        self.accepted("tender", now);
    }

    fn on_relay(&mut self, s: RelayState, now: Instant) {
        let limit = self.robot_limit();
        let ok = |a: usize, b: usize| (1..=limit).contains(&a) && (1..=limit).contains(&b);
        if let Some(e) = s.topology.iter().find(|e| !ok(e.from.get(), e.to.get()) || !e.weight.is_finite()) {
            return self.problem("chaos/state", format!("edge {} -> {} of weight {}", e.from, e.to, e.weight));
        }
        self.edges =
            Some(s.topology.iter().map(|e| Edge { from: e.from.get(), to: e.to.get(), weight: e.weight }).collect());
        self.links = s
            .links
            .iter()
            .filter(|l| ok(l.from, l.to))
            .map(|l| Link { from: l.from, to: l.to, forwarded: l.forwarded, dropped: l.dropped, delayed: l.delayed })
            .collect();
        self.absent = s.absent;
        self.accepted("chaos_state", now);
    }

    /// Robots (1-based) that track J(t) at the newest sim time: from the tender-service's
    /// schedule (its phases at t), else from its last b vector.
    fn tracking(&self) -> Vec<usize> {
        let n = self.arms.len().max(self.tender_b.len());
        match &self.tenders {
            Some(phases) => (1..=n)
                .filter(|i| {
                    phases
                        .iter()
                        .any(|p| p.from_s <= self.t && self.t < p.until_s && p.b != 0.0 && p.robots.contains(i))
                })
                .collect(),
            None => (1..=n).filter(|&i| self.tender_b.get(i - 1).is_some_and(|&b| b != 0.0)).collect(),
        }
    }

    /// The frame to draw now.
    pub fn frame(&mut self, now: Instant) -> Frame {
        self.seq += 1;
        let tracking = self.tracking();
        let (edges, graph_source) = match (&self.edges, self.scenario_graphs.iter().rev().find(|g| g.0 <= self.t)) {
            (Some(e), _) => (e.clone(), Some("chaos/state".to_string())),
            (None, Some((from, e))) => (e.clone(), Some(format!("the scenario's schedule (from {from} s)"))),
            (None, None) => (Vec::new(), None),
        };
        let age = |seen: Option<Instant>| seen.map(|s| now.saturating_duration_since(s).as_secs_f64());
        let arms = self
            .arms
            .iter()
            .enumerate()
            .map(|(k, a)| {
                let id = k + 1;
                let age_s = age(a.seen);
                ArmView {
                    id,
                    q: a.q,
                    t: a.t,
                    age_s,
                    stale: age_s.is_none_or(|s| s > STALE_S) && !self.done,
                    tracking: tracking.contains(&id),
                    braked: self.braked.contains(&id),
                    lost: self.lost.contains(&id),
                }
            })
            .collect();
        Frame {
            seq: self.seq,
            source: self.source.clone(),
            scenario: self.scenario.clone(),
            mode: self.mode.clone(),
            t: self.t,
            horizon: self.horizon,
            done: self.done,
            robots: self.arms.len(),
            arms,
            error: self.error,
            tracking,
            edges,
            graph_source,
            links: self.links.clone(),
            absent: self.absent.clone(),
            received: self.received.clone(),
            ages_s: self.heard.iter().map(|(k, v)| (*k, now.saturating_duration_since(*v).as_secs_f64())).collect(),
            problems: self.problems.clone(),
        }
    }

    /// Everything drawn so far, for a page that connects now.
    pub fn history(&self) -> History {
        History {
            trails: self.arms.iter().map(|a| a.trail.points.iter().map(|p| p.1).collect()).collect(),
            error: self.error_trail.points.iter().map(|&(t, e)| [t, e]).collect(),
        }
    }
}

#[cfg(test)]
mod tests;
