//! The relay's routing state behind its lock: the lockstep or real-time router, the bundles to
//! deliver (per robot, or batched per agent host), the guards (the tick deadline, bundles sent
//! again) and the counters `{p}/chaos/state` reports.

use crate::delay_line::DelayLine;
use formation_bus::{Publisher, Throttle};
use formation_core::faults::Engine;
use formation_core::ids::{RobotId, SimClock};
use formation_core::messages::agent_to_agent::{Bundle, Item, SharedData};
use formation_core::messages::batch::BatchWriter;
use formation_core::messages::state::{ChaosFaultView, Mode, ProcessingTime, RelayState, TopologyEdge};
use formation_core::network::relay::route_now;
use formation_core::network::{LockstepRelay, Offer, Routed, Timeline};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Bundles re-sent to one robot at most this often.
const RESEND_EVERY: Duration = Duration::from_millis(100);

/// An agent host's bundle batch on `{p}/host/{set}/inbox`.
pub(super) struct HostOut {
    pub(super) publisher: Publisher,
    pub(super) writer: BatchWriter,
}

pub(super) enum Router {
    Lockstep(Box<LockstepRelay>),
    Realtime { timeline: Timeline, engine: Box<Engine>, seq: Vec<u64> },
}

pub(super) struct Core {
    pub(super) router: Router,
    pub(super) period: f64,
    pub(super) t: f64,
    pub(super) inbox: Arc<Vec<Publisher>>,
    /// The agent hosts to batch for (`--host`), and per robot its host.
    pub(super) hosts: Vec<HostOut>,
    pub(super) host_of: Vec<Option<usize>>,
    pub(super) bundles: Vec<Bundle>,
    /// Real time: the bundles released by the shared data being routed, delivered together.
    pub(super) released: Vec<Bundle>,
    pub(super) routed: Vec<Routed>,
    pub(super) delay_line: Arc<DelayLine>,
    pub(super) duplicate_offers: u64,
    pub(super) out_of_window: u64,
    pub(super) forced_ticks: u64,
    pub(super) publish_errors: Throttle,
    pub(super) plan_version: u64,
    pub(super) waiting_since: Option<(u64, Instant)>,
    /// Time from a shared-data message's arrival in the callback to its last delivery (µs).
    pub(super) processing: hdrhistogram::Histogram<u64>,
    /// Per robot, whether its agent's liveliness token is gone.
    pub(super) gone: Vec<bool>,
    /// Lockstep: per robot, the newest bundle sent and when it was last sent again.
    pub(super) last_bundle: Vec<Option<Bundle>>,
    pub(super) last_resend: Vec<Option<Instant>>,
    pub(super) resent_bundles: u64,
}

impl Core {
    pub(super) fn engine(&self) -> &Engine {
        match &self.router {
            Router::Lockstep(r) => r.engine(),
            Router::Realtime { engine, .. } => engine,
        }
    }

    pub(super) fn engine_mut(&mut self) -> &mut Engine {
        match &mut self.router {
            Router::Lockstep(r) => r.engine_mut(),
            Router::Realtime { engine, .. } => engine,
        }
    }

    pub(super) fn timeline(&self) -> &Timeline {
        match &self.router {
            Router::Lockstep(r) => r.timeline(),
            Router::Realtime { timeline, .. } => timeline,
        }
    }

    /// Delivers the bundles of one routing step: for the robots of an agent host (`--host`)
    /// in one batch per host, for every other robot on its own inbox.
    pub(super) fn deliver(&mut self, bundles: &[Bundle]) {
        // One pass: each bundle into its host's batch (in order) or onto its robot's inbox.
        for b in bundles {
            match self.host_of[b.to.index()] {
                Some(h) => self.hosts[h].writer.push_with(b.size(), |buf| b.encode_into(buf)),
                None => {
                    if let Err(e) = self.inbox[b.to.index()].put_blocking(b.encode())
                        && let Some(errors) = self.publish_errors.hit()
                    {
                        tracing::warn!(err = %e, to = b.to.get(), errors, "delivering a bundle failed");
                    }
                }
            }
            self.keep(b);
        }
        for host in &mut self.hosts {
            if !host.writer.is_empty()
                && let Err(e) = host.publisher.put_blocking(host.writer.finish())
                && let Some(errors) = self.publish_errors.hit()
            {
                tracing::warn!(err = %e, key = host.publisher.key(), errors, "delivering a bundle batch failed");
            }
        }
    }

    /// Lockstep: keeps robot i's newest bundle, to send again on a re-request.
    pub(super) fn keep(&mut self, b: &Bundle) {
        if matches!(self.router, Router::Lockstep(_)) {
            // Kept to send again (copied into the slot's own buffers: no allocation once warm).
            match &mut self.last_bundle[b.to.index()] {
                Some(last) => {
                    last.items.clear();
                    last.items.extend_from_slice(&b.items);
                    last.edges.clear();
                    last.edges.extend_from_slice(&b.edges);
                    (last.tick, last.seq, last.topology_version) = (b.tick, b.seq, b.topology_version);
                }
                slot => *slot = Some(b.clone()),
            }
        }
    }

    /// Publishes the bundles in `self.bundles`.
    pub(super) fn publish_pending(&mut self) {
        let bundles = std::mem::take(&mut self.bundles);
        self.deliver(&bundles);
        self.bundles = bundles;
    }

    /// Lockstep: robot `i` sent data of a tick already routed (an answer to a re-request):
    /// sends its newest bundle again, at most every [`RESEND_EVERY`].
    pub(super) fn resend_bundle(&mut self, i: usize) {
        let now = Instant::now();
        if self.last_resend[i].is_some_and(|t| now - t < RESEND_EVERY) {
            return;
        }
        let Some(b) = &self.last_bundle[i] else { return };
        if let Err(e) = self.inbox[i].put_blocking(b.encode())
            && let Some(errors) = self.publish_errors.hit()
        {
            tracing::warn!(err = %e, to = i + 1, errors, "sending a bundle again failed");
        }
        self.last_resend[i] = Some(now);
        self.resent_bundles += 1;
    }

    /// Robot i's agent appeared or went away (lockstep: the relay stops or resumes waiting
    /// for its data, [`LockstepRelay::set_alive`]).
    pub(super) fn on_alive(&mut self, i: usize, up: bool) {
        let changed = self.gone[i] == up;
        self.gone[i] = !up;
        if let Router::Lockstep(r) = &mut self.router {
            self.bundles.clear();
            r.set_alive(i, up, &mut self.bundles);
            self.publish_pending();
        }
        if changed {
            if up {
                tracing::info!(robot = i + 1, "the agent is back: waiting for its data from the next tick it sends");
            } else {
                // Also at every normal end (the agents stop); the simulator warns of a death.
                tracing::info!(robot = i + 1, "the agent is gone: routing without it");
            }
        }
    }

    /// Routes shared data (one message, or a host's batch) and delivers what it released
    /// together: in real time one bundle batch per host for the whole batch.
    pub(super) fn on_shared(&mut self, ms: impl IntoIterator<Item = SharedData>) {
        let started = Instant::now();
        for m in ms {
            self.route(m);
        }
        let now = std::mem::take(&mut self.released);
        self.deliver(&now);
        self.released = now;
        self.released.clear();
        let us = started.elapsed().as_micros() as u64;
        let _ = self.processing.record(us.clamp(1, 10_000_000));
    }

    pub(super) fn route(&mut self, m: SharedData) {
        self.t = self.t.max(SimClock::new(self.period).time(m.tick));
        match &mut self.router {
            Router::Lockstep(r) => {
                let i = m.robot.index();
                let (routed, m_tick) = (m.tick < r.next_tick(), m.tick);
                let offered = r.offer(m);
                self.bundles.clear();
                r.drain(&mut self.bundles);
                let waiting = r.next_tick();
                self.waiting_since = match self.waiting_since {
                    Some((k, since)) if k == waiting => Some((k, since)),
                    _ => Some((waiting, Instant::now())),
                };
                match offered {
                    Offer::Accepted => {}
                    Offer::Duplicate => {
                        self.duplicate_offers += 1;
                        if routed {
                            self.resend_bundle(i);
                        }
                    }
                    Offer::OutOfWindow => self.out_of_window += 1,
                    Offer::Joined => {
                        tracing::info!(
                            robot = i + 1,
                            tick = m_tick,
                            "first data of the agent back dropped: waited for from the next tick"
                        );
                    }
                }
                self.publish_pending();
                self.bundles.clear();
                if let Router::Lockstep(r) = &mut self.router {
                    r.route_past_absent(&mut self.bundles);
                }
                self.publish_pending();
            }
            Router::Realtime { timeline, engine, seq } => {
                let t = SimClock::new(self.period).time(m.tick);
                self.routed.clear();
                route_now(timeline, engine, &m, t, &mut self.routed);
                let phase = timeline.at(t);
                let item = Item { from: m.robot, tick: m.tick, seq: m.seq, data: m.data };
                for r in &self.routed {
                    if r.verdict.copies == 0 {
                        continue;
                    }
                    seq[r.to.index()] += 1;
                    let b = Bundle {
                        to: r.to,
                        tick: m.tick,
                        seq: seq[r.to.index()],
                        topology_version: phase.version,
                        edges: phase.inn[r.to.index()].clone(),
                        items: vec![item; r.verdict.copies as usize],
                    };
                    if r.verdict.delay_s > 0.0 {
                        self.delay_line.push(Instant::now() + Duration::from_secs_f64(r.verdict.delay_s), b);
                    } else {
                        self.released.push(b);
                    }
                }
            }
        }
    }

    /// Lockstep: routes a tick that stayed incomplete past the deadline.
    pub(super) fn check_deadline(&mut self, deadline: Duration) {
        let Router::Lockstep(r) = &mut self.router else { return };
        let Some((k, since)) = self.waiting_since else { return };
        if since.elapsed() < deadline || r.next_tick() != k || !r.has_later_data() {
            return;
        }
        let missing = r.missing(k);
        tracing::warn!(tick = k, missing = ?missing, "tick incomplete past the deadline: routing it without them");
        self.forced_ticks += 1;
        self.bundles.clear();
        r.force_next(&mut self.bundles);
        r.drain(&mut self.bundles);
        self.waiting_since = Some((r.next_tick(), Instant::now()));
        self.publish_pending();
    }

    pub(super) fn state(&self, mode: Mode, malformed: u64) -> RelayState {
        let tl = self.timeline();
        let k = tl.index_at(self.t);
        let phase = &tl.phases[k];
        let plan = self.engine().plan();
        RelayState {
            t: self.t,
            mode,
            topology_version: phase.version,
            topology_index: k,
            schedule: tl.phases.iter().map(|ph| (ph.from_s, ph.edges)).collect(),
            topology: phase
                .inn
                .iter()
                .enumerate()
                .flat_map(|(i, row)| {
                    row.iter().map(move |e| TopologyEdge { from: e.from, to: RobotId::from_index(i), weight: e.weight })
                })
                .collect(),
            seed: plan.seed,
            plan_version: self.plan_version,
            faults: plan
                .faults
                .iter()
                .enumerate()
                .map(|(index, f)| ChaosFaultView {
                    index,
                    active: f.active(self.t),
                    channel: f.channel,
                    from_s: f.from_s,
                    until_s: f.until_s.is_finite().then_some(f.until_s),
                    scope: f.scope.clone(),
                    effect: f.effect,
                })
                .collect(),
            links: self.engine().counters().cloned().collect(),
            processing_us: ProcessingTime {
                count: self.processing.len(),
                p50: self.processing.value_at_quantile(0.5),
                p99: self.processing.value_at_quantile(0.99),
                max: self.processing.max(),
            },
            dropped_malformed: malformed,
            duplicate_offers: self.duplicate_offers,
            out_of_window: self.out_of_window,
            forced_ticks: self.forced_ticks,
            routed_without_absent: match &self.router {
                Router::Lockstep(r) => r.routed_without_absent(),
                Router::Realtime { .. } => 0,
            },
            resent_bundles: self.resent_bundles,
            absent: (0..self.gone.len()).filter(|&i| self.gone[i]).map(|i| i + 1).collect(),
            delay_line_late_us: self.delay_line.lateness(),
            unrouted: match &self.router {
                Router::Lockstep(r) => r.unrouted(),
                Router::Realtime { .. } => 0,
            },
            stray: 0,
        }
    }
}
