//! The relay's routing as pure logic, shared by the `chaos` process and the in-process
//! simulator so that both deliver exactly the same data.
//!
//! **Lockstep** ([`LockstepRelay`]): the relay collects every robot's shared data of tick k;
//! once all n are in, it routes them along the graph in force at the consuming tick
//! c0(k) = k + 1 (c0(0) = 0: tick 0 uses tick-0 data), asks the [`Engine`] about every link in
//! the order (sender, receiver), and files each surviving copy for consuming tick
//! c0(k) + round(delay / T_c). It then closes the bundles that nothing can reach any more
//! (c = k + 1; after tick 0 also c = 0) and hands one [`Bundle`] per receiver. Every choice is
//! a function of the data, the plan and its seed, never of arrival order or wall time, so a
//! lockstep run under chaos replays bit for bit.
//!
//! **Realtime**: the process routes each message on arrival with [`route_now`] and delays in
//! wall time.

use super::timeline::Timeline;
use crate::faults::engine::{Engine, Verdict};
use crate::ids::{RobotId, SimClock};
use crate::messages::agent_to_agent::{Bundle, Item, SharedData};
use std::collections::BTreeMap;

/// How many ticks ahead of the oldest incomplete tick shared data is accepted.
pub const WINDOW: u64 = 64;

/// Outcome of [`LockstepRelay::offer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// Held until its tick is complete.
    Accepted,
    /// That robot's data of that tick is already held (or was routed).
    Duplicate,
    /// Tick outside [next, next + WINDOW] or after the horizon.
    OutOfWindow,
    /// The first data of a robot whose agent came back: dropped (whether it came before or
    /// after its tick was routed past the robot depends on timing alone); the robot is waited
    /// for from the next tick on.
    Joined,
}

/// One message routed in realtime ([`route_now`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Routed {
    /// Sender j.
    pub from: RobotId,
    /// Receiver i.
    pub to: RobotId,
    /// What the engine decided.
    pub verdict: Verdict,
}

/// Whether the lockstep relay waits for a robot's data: its agent's liveliness as the relay
/// sees it (the `chaos` process from the agent's token, the in-process twin from the plan's
/// process faults).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Presence {
    /// Its agent is alive and sends data from this tick on (0 from the start).
    From(u64),
    /// Its agent is gone.
    Gone,
    /// Its agent is back but sent no data yet.
    Joining,
}

impl Presence {
    /// Whether data of tick k is waited for.
    pub fn awaited(self, k: u64) -> bool {
        matches!(self, Presence::From(f) if f <= k)
    }
}

/// The lockstep relay.
#[derive(Debug, Clone)]
pub struct LockstepRelay {
    n: usize,
    clock: SimClock,
    last_tick: u64,
    timeline: Timeline,
    engine: Engine,
    next: u64,
    pending: BTreeMap<u64, Vec<Option<SharedData>>>,
    queues: Vec<BTreeMap<u64, Vec<Item>>>,
    seq: Vec<u64>,
    unrouted: u64,
    presence: Vec<Presence>,
    routed_without_absent: u64,
}

/// The consuming tick of data of tick k without delay.
pub fn base_tick(k: u64) -> u64 {
    if k == 0 { 0 } else { k + 1 }
}

impl LockstepRelay {
    /// For `n` robots, control period `period`, ticks 0..=`last_tick`.
    pub fn new(n: usize, period: f64, last_tick: u64, timeline: Timeline, engine: Engine) -> Self {
        Self {
            n,
            clock: SimClock::new(period),
            last_tick,
            timeline,
            engine,
            next: 0,
            pending: BTreeMap::new(),
            queues: vec![BTreeMap::new(); n],
            seq: vec![0; n],
            unrouted: 0,
            presence: vec![Presence::From(0); n],
            routed_without_absent: 0,
        }
    }

    /// The fault engine (plan, counters).
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// The fault engine, to change the plan.
    pub fn engine_mut(&mut self) -> &mut Engine {
        &mut self.engine
    }

    /// The topology timeline.
    pub fn timeline(&self) -> &Timeline {
        &self.timeline
    }

    /// Oldest tick whose data is not complete yet.
    pub fn next_tick(&self) -> u64 {
        self.next
    }

    /// Messages of robots nobody listened to.
    pub fn unrouted(&self) -> u64 {
        self.unrouted
    }

    /// Robot `i`'s (0-based) presence.
    pub fn presence(&self, i: usize) -> Presence {
        self.presence[i]
    }

    /// Ticks routed without the robots whose agent was absent ([`Self::route_past_absent`]).
    pub fn routed_without_absent(&self) -> u64 {
        self.routed_without_absent
    }

    /// Robot `i`'s (0-based) agent appeared (`up`) or went away; then routes past the absent
    /// ([`Self::route_past_absent`], bundles appended to `out`). True when its presence changed.
    /// An agent that comes back is waited for from the first tick it sends.
    pub fn set_alive(&mut self, i: usize, up: bool, out: &mut Vec<Bundle>) -> bool {
        let was = self.presence[i];
        self.presence[i] = match (up, was) {
            (true, Presence::Gone) => Presence::Joining,
            (true, p) => p,
            (false, _) => Presence::Gone,
        };
        self.route_past_absent(out);
        was != self.presence[i]
    }

    /// Routes, in order, every oldest tick whose missing robots are all absent (gone, or back
    /// but not sending yet) and that has someone's data; its bundles are appended to `out`.
    pub fn route_past_absent(&mut self, out: &mut Vec<Bundle>) {
        loop {
            let k = self.next;
            if k > self.last_tick || self.presence.iter().all(|p| p.awaited(k)) {
                return;
            }
            let missing = self.missing(k);
            if missing.len() == self.n || missing.iter().any(|j| self.presence[j.index()].awaited(k)) {
                return;
            }
            self.routed_without_absent += 1;
            self.force_next(out);
            self.drain(out);
        }
    }

    /// Offers one robot's shared data (robot checked in 1..=n by the caller). The first data
    /// of a robot whose agent came back is dropped ([`Offer::Joined`]) and the robot is waited
    /// for from the tick after it: so whether its join tick is routed with it never depends on
    /// which message came first.
    pub fn offer(&mut self, m: SharedData) -> Offer {
        let i = m.robot.index();
        if self.presence[i] == Presence::Joining {
            self.presence[i] = Presence::From((m.tick + 1).max(self.next));
            return Offer::Joined;
        }
        if m.tick < self.next || m.tick > self.next + WINDOW || m.tick > self.last_tick {
            return if m.tick < self.next { Offer::Duplicate } else { Offer::OutOfWindow };
        }
        let slot = &mut self.pending.entry(m.tick).or_insert_with(|| vec![None; self.n])[m.robot.index()];
        if slot.is_some() {
            return Offer::Duplicate;
        }
        *slot = Some(m);
        Offer::Accepted
    }

    /// True when data of a tick after the oldest incomplete one is waiting.
    pub fn has_later_data(&self) -> bool {
        self.pending.keys().any(|&k| k > self.next)
    }

    /// Robots whose data of tick `k` is not in.
    pub fn missing(&self, k: u64) -> Vec<RobotId> {
        match self.pending.get(&k) {
            None => RobotId::all(self.n).collect(),
            Some(v) => v.iter().enumerate().filter(|(_, m)| m.is_none()).map(|(i, _)| RobotId::from_index(i)).collect(),
        }
    }

    /// Routes the oldest incomplete tick with the data it has (the process calls this when a
    /// robot's message of that tick never came), closing its bundles.
    pub fn force_next(&mut self, out: &mut Vec<Bundle>) {
        self.pending.entry(self.next).or_insert_with(|| vec![None; self.n]);
        self.drain_inner(out, true);
    }

    /// Routes every complete tick in order and appends the bundles it closes to `out`.
    pub fn drain(&mut self, out: &mut Vec<Bundle>) {
        self.drain_inner(out, false);
    }

    fn drain_inner(&mut self, out: &mut Vec<Bundle>, mut force: bool) {
        while force || self.pending.get(&self.next).is_some_and(|v| v.iter().all(Option::is_some)) {
            force = false;
            let k = self.next;
            let data = self.pending.remove(&k).unwrap_or_default();
            let c0 = base_tick(k);
            let phase_index = self.timeline.index_at(self.clock.time(c0));
            for m in data.into_iter().flatten() {
                let targets = &self.timeline.phases[phase_index].out[m.robot.index()];
                if targets.is_empty() {
                    self.unrouted += 1;
                }
                for &(to, weight) in targets {
                    let v = self.engine.decide(m.robot.get(), to.get(), self.clock.time(k), weight);
                    let c = c0 + self.clock.periods(v.delay_s);
                    let item = Item { from: m.robot, tick: m.tick, seq: m.seq, data: m.data };
                    let q = self.queues[to.index()].entry(c).or_default();
                    for _ in 0..v.copies {
                        q.push(item);
                    }
                }
            }
            if k == 0 {
                self.close(0, out);
            }
            self.close(k + 1, out);
            self.next += 1;
        }
    }

    fn close(&mut self, c: u64, out: &mut Vec<Bundle>) {
        if c > self.last_tick {
            return;
        }
        let phase = self.timeline.at(self.clock.time(c));
        for i in 0..self.n {
            self.seq[i] += 1;
            out.push(Bundle {
                to: RobotId::from_index(i),
                tick: c,
                seq: self.seq[i],
                topology_version: phase.version,
                edges: phase.inn[i].clone(),
                items: self.queues[i].remove(&c).unwrap_or_default(),
            });
        }
    }
}

/// Realtime routing of one message at sim time `t`: the receivers under the graph in force,
/// each with the engine's verdict.
pub fn route_now(timeline: &Timeline, engine: &mut Engine, m: &SharedData, t: f64, out: &mut Vec<Routed>) {
    let phase = timeline.at(t);
    for &(to, weight) in &phase.out[m.robot.index()] {
        out.push(Routed { from: m.robot, to, verdict: engine.decide(m.robot.get(), to.get(), t, weight) });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::NeighbourData;
    use crate::faults::plan::{Channel, ChaosPlan, Effect, Fault, Jitter, Scope};
    use crate::messages::agent_to_agent::InEdge;
    use crate::network::timeline::Phase;
    use nalgebra::Vector2;

    /// 3 robots: 1 -> 2, 2 -> 3, 3 -> 1, 1 -> 3.
    fn timeline() -> Timeline {
        let edges = [(1, 2), (2, 3), (3, 1), (1, 3)];
        let mut out = vec![Vec::new(); 3];
        let mut inn = vec![Vec::new(); 3];
        for &(j, i) in &edges {
            out[j - 1].push((RobotId::of(i), 1.0));
            inn[i - 1].push(InEdge { from: RobotId::of(j), weight: 1.0 });
        }
        inn.iter_mut().for_each(|v| v.sort_by_key(|e| e.from));
        Timeline { phases: vec![Phase { from_s: 0.0, version: 1, out, inn, edges: edges.len() }] }
    }

    fn data(robot: usize, tick: u64) -> SharedData {
        SharedData {
            robot: RobotId::of(robot),
            tick,
            seq: tick,
            data: NeighbourData { r_bar: Vector2::new(robot as f64, tick as f64), ..Default::default() },
        }
    }

    fn fault(effect: Effect) -> Fault {
        Fault { channel: Channel::Agents, from_s: 0.0, until_s: f64::INFINITY, scope: Scope::Fleet, effect }
    }

    fn relay(faults: Vec<Fault>) -> LockstepRelay {
        LockstepRelay::new(3, 1e-3, 200, timeline(), Engine::new(ChaosPlan { seed: 3, faults, kernel: Vec::new() }))
    }

    fn noisy() -> Vec<Fault> {
        vec![
            fault(Effect::Delay { fixed_s: 2e-3, jitter_s: 2e-3, jitter: Jitter::Uniform }),
            fault(Effect::Loss { rate: 0.3 }),
            fault(Effect::Duplicate { rate: 0.2 }),
        ]
    }

    #[test]
    fn bundles_do_not_depend_on_arrival_order() {
        let mut a = relay(noisy());
        let mut out_a = Vec::new();
        for k in 0..100 {
            for r in 1..=3 {
                a.offer(data(r, k));
                a.drain(&mut out_a);
            }
        }
        // Robots in reverse order, and every tick's data offered one tick early for two robots.
        let mut b = relay(noisy());
        let mut out_b = Vec::new();
        for k in 0..100u64 {
            for r in [3, 2] {
                b.offer(data(r, k + 1));
            }
            if k == 0 {
                for r in [3, 2] {
                    b.offer(data(r, 0));
                }
            }
            b.offer(data(1, k));
            b.drain(&mut out_b);
        }
        out_a.retain(|x| x.tick <= 100);
        out_b.retain(|x| x.tick <= 100);
        assert_eq!(out_a, out_b);
        assert_eq!(out_a.len(), 3 * 101, "one bundle per receiver and consuming tick 0..=100");
        assert!(out_a.iter().any(|b| b.items.is_empty()) && out_a.iter().any(|b| b.items.len() > 2));
    }

    #[test]
    fn delays_are_whole_control_periods_after_the_information_pattern() {
        let mut r = relay(vec![fault(Effect::Delay { fixed_s: 3e-3, jitter_s: 0.0, jitter: Jitter::Uniform })]);
        let mut out = Vec::new();
        for k in 0..20 {
            for robot in 1..=3 {
                r.offer(data(robot, k));
            }
            r.drain(&mut out);
        }
        // Robot 2 listens to robot 1 only: tick-k data is consumed at k + 1 + 3 (k = 0: at 3).
        let to2: Vec<(u64, Vec<u64>)> = out
            .iter()
            .filter(|b| b.to == RobotId::of(2))
            .map(|b| (b.tick, b.items.iter().map(|i| i.tick).collect()))
            .collect();
        assert_eq!(to2[0], (0, vec![]));
        assert_eq!(to2[3], (3, vec![0]));
        assert_eq!(to2[4], (4, vec![]), "tick 0's data is consumed at 0 without delay, so nothing is due at 4");
        assert_eq!(to2[5], (5, vec![1]));
        assert_eq!(to2[10], (10, vec![6]));
        assert_eq!(out.iter().find(|b| b.to == RobotId::of(3) && b.tick == 10).map(|b| b.items.len()), Some(2));
    }

    #[test]
    fn an_absent_robot_is_routed_past_and_a_returning_one_waited_for_after_its_first_data() {
        let mut r = relay(vec![]);
        let mut out = Vec::new();
        for k in 0..3 {
            for j in 1..=3 {
                r.offer(data(j, k));
            }
        }
        r.drain(&mut out);
        assert_eq!(r.next_tick(), 3);
        // Robot 2's agent dies at the boundary of tick 3: tick 3 goes without it once the
        // others' data is in, and so do the ticks while it is away.
        assert!(r.set_alive(1, false, &mut out));
        assert_eq!(r.presence(1), Presence::Gone);
        out.clear();
        r.offer(data(1, 3));
        r.offer(data(3, 3));
        r.drain(&mut out);
        assert!(out.is_empty(), "drain alone waits for every robot");
        r.route_past_absent(&mut out);
        assert_eq!((r.next_tick(), r.routed_without_absent()), (4, 1));
        // Back at tick 4: its first data is dropped whether it came first or last, and tick 4
        // goes without it; from tick 5 on it is waited for.
        assert!(r.set_alive(1, true, &mut out));
        assert_eq!(r.presence(1), Presence::Joining);
        assert_eq!(r.offer(data(2, 4)), Offer::Joined);
        assert_eq!(r.presence(1), Presence::From(5));
        r.offer(data(1, 4));
        r.offer(data(3, 4));
        r.route_past_absent(&mut out);
        assert_eq!(r.next_tick(), 5, "tick 4 routed without robot 2's dropped data");
        r.offer(data(1, 5));
        r.offer(data(3, 5));
        r.route_past_absent(&mut out);
        assert_eq!(r.next_tick(), 5, "tick 5 waits for robot 2");
        assert_eq!(r.offer(data(2, 5)), Offer::Accepted);
        r.drain(&mut out);
        assert_eq!(r.next_tick(), 6);
    }

    #[test]
    fn duplicates_and_stragglers_are_refused_and_a_stuck_tick_can_be_forced() {
        let mut r = relay(vec![]);
        let mut out = Vec::new();
        assert_eq!(r.offer(data(1, 0)), Offer::Accepted);
        assert_eq!(r.offer(data(1, 0)), Offer::Duplicate);
        assert_eq!(r.offer(data(1, WINDOW + 1)), Offer::OutOfWindow);
        assert_eq!(r.offer(data(1, 201)), Offer::OutOfWindow, "after the horizon");
        r.offer(data(2, 0));
        r.offer(data(1, 1));
        r.drain(&mut out);
        assert!(out.is_empty(), "robot 3's tick-0 data is missing");
        assert_eq!(r.missing(0), vec![RobotId::of(3)]);
        assert!(r.has_later_data());
        r.force_next(&mut out);
        assert_eq!(r.next_tick(), 1);
        assert_eq!(out.len(), 6, "bundles of ticks 0 and 1 for 3 receivers");
        assert!(
            out.iter().filter(|b| b.to == RobotId::of(1)).all(|b| b.items.is_empty()),
            "robot 1 listens only to robot 3"
        );
        assert_eq!(r.offer(data(3, 0)), Offer::Duplicate, "a tick that was routed is closed");
    }
}
