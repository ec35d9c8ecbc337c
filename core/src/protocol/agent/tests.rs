//! Unit tests of the agent's protocol.
use super::*;
use crate::messages::agent_to_agent::{InEdge, Item};

fn scenario() -> Scenario {
    super::super::paper_h1()
}

fn machine(s: &Scenario, mode: Mode) -> AgentMachine {
    AgentMachine::new(
        s,
        RobotId::from_index(0),
        MachineConfig { mode, wait: Duration::from_secs(2), timeout_s: 0.5, checkpoint_every: 0, stale_after: None },
    )
}

fn sample(k: u64) -> SensorSample {
    SensorSample { robot: RobotId::of(1), tick: k, seq: k, t: 0.0, q: Vector2::new(0.3, -0.2), dq: Vector2::zeros() }
}

fn collect(m: &mut AgentMachine, now: Instant) -> Vec<Output> {
    let mut v = Vec::new();
    m.poll(now, &mut |o| v.push(o));
    v
}

#[test]
fn lockstep_tick_zero_shares_first_then_waits_for_its_bundle() {
    let s = scenario();
    let mut m = machine(&s, Mode::Lockstep);
    let now = Instant::now();
    m.on_sensor(sample(0), now);
    let out = collect(&mut m, now);
    assert!(matches!(out.as_slice(), [Output::Shared(d)] if d.tick == 0), "{out:?}");
    assert!(collect(&mut m, now).is_empty(), "waits for the bundle, shares once");
    let edges = Timeline::new(&s).phases[0].inn[0].clone();
    let item = Item { from: RobotId::of(2), tick: 0, seq: 0, data: NeighbourData::default() };
    m.on_bundle(Bundle { to: RobotId::of(1), tick: 0, seq: 1, topology_version: 1, edges, items: vec![item] });
    let out = collect(&mut m, now);
    assert!(matches!(out.as_slice(), [Output::Torque(c)] if c.tick == 0), "{out:?}");
    // Tick 1 without its bundle: released at the deadline, counted, then shared after.
    m.on_sensor(sample(1), now);
    assert!(collect(&mut m, now).is_empty());
    let out = collect(&mut m, now + Duration::from_secs(3));
    assert!(
        matches!(out.as_slice(), [Output::LateBundle { tick: 1 }, Output::Torque(_), Output::Shared(d)] if d.tick == 1),
        "{out:?}"
    );
    assert_eq!(m.counters().late_neighbour_data, 1);
    // Older samples are stale (the newest again is a re-request).
    m.on_sensor(sample(0), now);
    assert_eq!(m.counters().stale, 1);
}

fn bundle0(s: &Scenario, tick: u64) -> Bundle {
    let edges = Timeline::new(s).phases[0].inn[0].clone();
    Bundle { to: RobotId::of(1), tick, seq: tick + 1, topology_version: 1, edges, items: vec![] }
}

#[test]
fn a_repeated_sample_is_a_re_request_answered_with_the_same_messages() {
    let s = scenario();
    let mut m = machine(&s, Mode::Lockstep);
    let now = Instant::now();
    m.on_sensor(sample(0), now);
    m.on_bundle(bundle0(&s, 0));
    let first = collect(&mut m, now);
    let (Output::Shared(d0), Output::Torque(t0)) = (&first[0], &first[1]) else { panic!("{first:?}") };
    // Tick 0 answered: the same sample again brings back the same shared data and torque.
    m.on_sensor(sample(0), now);
    assert_eq!(collect(&mut m, now), vec![Output::Shared(*d0), Output::Torque(*t0)]);
    // Tick 1 waiting for its bundle: a re-request sends only the shared data again (the
    // torque of tick 1 is not computed yet), and does not release the tick.
    m.on_sensor(sample(1), now);
    assert!(collect(&mut m, now).is_empty());
    m.on_sensor(sample(1), now);
    assert_eq!(collect(&mut m, now), vec![Output::Shared(*d0)]);
    assert_eq!(m.counters().rerequests, 2);
    assert_eq!(m.counters().stale, 0, "a re-request is not a stale sample");
    m.on_bundle(bundle0(&s, 1));
    let out = collect(&mut m, now);
    assert!(matches!(out.as_slice(), [Output::Torque(c), Output::Shared(d)] if c.tick == 1 && d.tick == 1));
    // Real time has no re-requests: the same tick again is stale.
    let mut r = machine(&s, Mode::Realtime);
    r.on_sensor(sample(0), now);
    collect(&mut r, now);
    r.on_sensor(sample(0), now);
    assert!(collect(&mut r, now).is_empty());
    assert_eq!((r.counters().rerequests, r.counters().stale), (0, 1));
}

#[test]
fn without_a_relay_a_lockstep_tick_goes_ahead_at_once() {
    let s = scenario();
    let mut m = machine(&s, Mode::Lockstep);
    let now = Instant::now();
    m.on_sensor(sample(0), now);
    assert!(matches!(collect(&mut m, now).as_slice(), [Output::Shared(_)]), "waits for the live relay");
    m.set_relay_alive(false);
    let out = collect(&mut m, now);
    assert!(matches!(out.as_slice(), [Output::LateBundle { tick: 0 }, Output::Torque(c)] if c.tick == 0), "{out:?}");
    assert_eq!(m.counters().late_neighbour_data, 1);
}

#[test]
fn a_rejoining_agent_takes_its_first_sample_at_any_tick_and_runs_it_at_once() {
    let s = scenario();
    let now = Instant::now();
    let mut cold = machine(&s, Mode::Lockstep);
    cold.on_sensor(sample(500), now);
    assert_eq!(cold.counters().implausible_sensor, 1, "a fresh agent takes only tick 0");
    let mut m = machine(&s, Mode::Lockstep);
    m.rejoin();
    m.on_sensor(sample(500), now);
    let out = collect(&mut m, now);
    assert!(
        matches!(out.as_slice(), [Output::Torque(c), Output::Shared(d)] if c.tick == 500 && d.tick == 500),
        "{out:?}"
    );
    // After the join tick the usual pattern: only the next tick, waiting for its bundle.
    m.on_sensor(sample(502), now);
    assert_eq!(m.counters().implausible_sensor, 1);
    m.on_sensor(sample(501), now);
    assert!(collect(&mut m, now).is_empty(), "tick 501 waits for its bundle");
    m.on_bundle(bundle0(&s, 501));
    assert!(matches!(collect(&mut m, now).as_slice(), [Output::Torque(c), _] if c.tick == 501));
    assert_eq!(m.state().tick, 501);
    // Real time: a restarted agent takes a sample far more than a second ahead of tick 0.
    let mut rt = machine(&s, Mode::Realtime);
    rt.on_sensor(sample(5000), now);
    assert_eq!(rt.counters().implausible_sensor, 1);
    rt.rejoin();
    rt.on_sensor(sample(5000), now);
    assert!(collect(&mut rt, now).iter().any(|o| matches!(o, Output::Torque(c) if c.tick == 5000)));
}

/// Issue 31, bug 1: an agent paused past Zenoh's lease came back at its old tick and refused
/// every sample of the run as implausible. The simulator's own tick (sim/state) tells it that
/// it lost the run; its own next tick, or one within reach, does not.
#[test]
fn an_agent_left_behind_by_the_run_knows_it_from_the_simulators_tick() {
    let s = scenario();
    let now = Instant::now();
    let mut m = machine(&s, Mode::Lockstep);
    m.on_sensor(sample(0), now);
    m.on_bundle(bundle0(&s, 0));
    let _ = collect(&mut m, now);
    assert_eq!(m.state().tick, 0);
    assert!(!m.lost_the_run(0) && !m.lost_the_run(1), "the run at this agent's tick or the next");
    assert!(m.lost_the_run(2), "the run two ticks ahead: a lockstep agent takes only the next");
    assert!(m.lost_the_run(500));
    assert!(!m.lost_the_run(s.sim.ticks as u64 + 1), "a tick past the horizon is no run's");
    // Once told, it takes the run's sample at once, and is no longer behind.
    m.rejoin();
    assert!(!m.lost_the_run(500), "a rejoin is pending");
    m.on_sensor(sample(500), now);
    assert!(collect(&mut m, now).iter().any(|o| matches!(o, Output::Torque(c) if c.tick == 500)));
    assert!(!m.lost_the_run(501));
    // Real time allows a second of samples ahead.
    let rt = machine(&s, Mode::Realtime);
    let second = (1.0 / s.sim.control_period).ceil() as u64;
    assert!(!rt.lost_the_run(second - 1) && rt.lost_the_run(second));
}

#[test]
fn a_refused_step_resends_the_previous_torque() {
    let s = scenario();
    let mut m = machine(&s, Mode::Realtime);
    let now = Instant::now();
    m.on_sensor(sample(0), now);
    let first = collect(&mut m, now);
    let Some(Output::Torque(t0)) = first.iter().find(|o| matches!(o, Output::Torque(_))).cloned() else {
        panic!("{first:?}")
    };
    let mut bad = sample(1);
    bad.dq = Vector2::new(1e308, 0.0);
    m.on_sensor(bad, now);
    let out = collect(&mut m, now);
    assert!(matches!(out[0], Output::Refused { tick: 1, count: 1, .. }), "{out:?}");
    let Output::Torque(t1) = &out[1] else { panic!("{out:?}") };
    assert_eq!(t1.tau, t0.tau, "the previous torque is held");
    assert_eq!(m.state().counters.refused_steps, 1);
}

#[test]
fn implausible_samples_and_bundles_are_refused_and_counted() {
    let s = scenario();
    let mut m = machine(&s, Mode::Lockstep);
    let now = Instant::now();
    // A forged sensor tick (the horizon) must not freeze the agent: refused, then the
    // genuine tick 0 is still taken.
    m.on_sensor(sample(s.sim.ticks as u64), now);
    m.on_sensor(sample(1), now);
    assert_eq!(m.counters().implausible_sensor, 2, "lockstep takes only the next tick");
    m.on_sensor(sample(0), now);
    assert!(matches!(collect(&mut m, now).as_slice(), [Output::Shared(_)]));
    let table = Timeline::new(&s).phases[0].inn[0].clone();
    let bundle = |version, edges: Vec<InEdge>, item_tick| Bundle {
        to: RobotId::of(1),
        tick: 0,
        seq: 1,
        topology_version: version,
        edges,
        items: vec![Item { from: RobotId::of(2), tick: item_tick, seq: item_tick, data: NeighbourData::default() }],
    };
    let mut heavy = table.clone();
    heavy[0].weight = 1000.0;
    m.on_bundle(bundle(1 << 62, table.clone(), 0));
    m.on_bundle(bundle(1, heavy, 0));
    m.on_bundle(bundle(1, table.clone(), 1_000_000_000_000));
    let mut jump = bundle(1, table.clone(), 0);
    jump.items[0].seq = 1 << 62; // newest-wins by seq would hold it forever
    m.on_bundle(jump);
    assert_eq!(m.counters().implausible_bundles, 4);
    assert!(collect(&mut m, now).is_empty(), "none of them released tick 0");
    m.on_bundle(bundle(1, table, 0));
    assert!(matches!(collect(&mut m, now).as_slice(), [Output::Torque(c)] if c.tick == 0));
    assert_eq!(m.state().topology_version, 1);
}

#[test]
fn the_final_tick_reports_without_adapting() {
    let s = scenario();
    let mut m = machine(&s, Mode::Realtime);
    let k = s.sim.ticks as u64;
    // Realtime accepts a sample at most a second ahead of the next tick: walk there.
    for j in (0..k).step_by(999) {
        m.on_sensor(sample(j), Instant::now());
        collect(&mut m, Instant::now());
    }
    let theta = m.step().controller().theta_hat;
    m.on_sensor(sample(k), Instant::now());
    let out = collect(&mut m, Instant::now());
    assert!(matches!(&out[0], Output::Torque(c) if c.tick == k && c.tau == Vector2::zeros()), "{out:?}");
    assert_eq!(m.step().controller().theta_hat, theta);
}

#[test]
fn realtime_a_stale_measurement_commands_the_brake_until_the_next_sample_and_never_in_lockstep() {
    let s = scenario();
    let ms = Duration::from_millis;
    let cfg = |mode| MachineConfig {
        mode,
        wait: Duration::from_secs(2),
        timeout_s: 0.5,
        checkpoint_every: 0,
        stale_after: (mode == Mode::Realtime).then_some(ms(100)),
    };
    let t0 = Instant::now();
    let mut m = AgentMachine::new(&s, RobotId::from_index(0), cfg(Mode::Realtime));
    assert!(collect(&mut m, t0 + ms(500)).is_empty(), "no brake before the first measurement");
    m.on_sensor(sample(0), t0);
    let out = collect(&mut m, t0);
    let Some(Output::Torque(tau)) = out.iter().find(|o| matches!(o, Output::Torque(_))) else { panic!("{out:?}") };
    let tau_seq = tau.seq;
    assert!(collect(&mut m, t0 + ms(100)).is_empty(), "100 ms old is not older than 100 ms");
    let out = collect(&mut m, t0 + ms(101));
    let [Output::Brake { cmd, first: true }] = out.as_slice() else { panic!("{out:?}") };
    assert_eq!((cmd.robot, cmd.tick, cmd.seq), (RobotId::of(1), 0, tau_seq + 1), "numbered after the torque");
    assert!((cmd.age_s - 0.101).abs() < 1e-9);
    assert!(m.state().braking);
    assert!(collect(&mut m, t0 + ms(150)).is_empty(), "repeated once per period, not per poll");
    let out = collect(&mut m, t0 + ms(201));
    assert!(matches!(out.as_slice(), [Output::Brake { first: false, .. }]), "{out:?}");
    assert_eq!((m.counters().safe_stops, m.counters().brake_commands), (1, 2));
    // A new measurement: its torque goes out and the brake spell ends.
    m.on_sensor(sample(30), t0 + ms(300));
    let out = collect(&mut m, t0 + ms(300));
    assert!(out.iter().any(|o| matches!(o, Output::Torque(c) if c.tick == 30 && c.seq > cmd.seq)), "{out:?}");
    assert!(!out.iter().any(|o| matches!(o, Output::Brake { .. })));
    assert!(!m.state().braking);
    let out = collect(&mut m, t0 + ms(401));
    assert!(matches!(out.as_slice(), [Output::Brake { first: true, cmd }] if cmd.tick == 30), "{out:?}");
    assert_eq!(m.counters().safe_stops, 2);
    // After the final tick no measurement is due: no brake.
    m.rejoin();
    m.on_sensor(sample(s.sim.ticks as u64), t0 + ms(500));
    collect(&mut m, t0 + ms(500));
    assert!(!collect(&mut m, t0 + ms(5000)).iter().any(|o| matches!(o, Output::Brake { .. })));

    // Lockstep waits: a measurement of any age never brakes.
    let mut l = AgentMachine::new(&s, RobotId::from_index(0), cfg(Mode::Lockstep));
    l.on_sensor(sample(0), t0);
    collect(&mut l, t0);
    assert!(!collect(&mut l, t0 + Duration::from_secs(60)).iter().any(|o| matches!(o, Output::Brake { .. })));
    assert_eq!(l.counters().brake_commands, 0);
}

#[test]
fn realtime_a_backlog_of_samples_stale_on_arrival_is_skipped_and_a_clock_offset_cancels() {
    let s = scenario();
    let ms = Duration::from_millis;
    let cfg = MachineConfig {
        mode: Mode::Realtime,
        wait: Duration::from_secs(2),
        timeout_s: 0.5,
        checkpoint_every: 0,
        stale_after: Some(ms(100)),
    };
    let torques = |out: &[Output]| out.iter().filter(|o| matches!(o, Output::Torque(_))).count();
    let t0 = Instant::now();
    let mut m = AgentMachine::new(&s, RobotId::from_index(0), cfg);
    // Our clock 7 s ahead of the stamping router's: every age is ~7 s, and none is stale.
    for k in 0..5 {
        m.on_measurement(sample(k), t0 + ms(10 * k), Some(7.0 + 1e-4 * k as f64));
        assert_eq!(torques(&collect(&mut m, t0 + ms(10 * k))), 1, "tick {k}");
    }
    let (theta, s_bar) = (m.step().controller().theta_hat, m.step().controller().s_bar);
    // The agent was stopped for 5 s: its queued samples come at once, 5 s old down to 110 ms
    // (the floor rose 5 ms meanwhile).
    let wake = t0 + ms(5040);
    let mut out = Vec::new();
    for k in 5..490 {
        let age = 7.0 + (500 - k) as f64 * 0.01;
        m.on_measurement(sample(k), wake, Some(age));
        out.extend(collect(&mut m, wake));
        assert_eq!(torques(&out), 0, "the stale sample of tick {k} was used");
    }
    assert_eq!(m.counters().stale_on_arrival, 485);
    assert_eq!(m.step().controller().theta_hat, theta, "θ̂ did not adapt over the backlog");
    // s̄ integrated r̄ over each skipped period: r̄ = q - h (no tracking), 485 periods.
    let (ctl, period) = (m.step().controller(), s.sim.control_period);
    let expect = s_bar + (Vector2::new(0.3, -0.2) - ctl.h) * (485.0 * period);
    assert!((ctl.s_bar - expect).norm() < 1e-9, "s̄ {} against {expect}", ctl.s_bar);
    // The newest measurement used is 5 s old: the brake, once.
    assert!(matches!(out.as_slice(), [Output::Brake { first: true, cmd }] if cmd.tick == 4), "{out:?}");
    // The sample of the tick under way is fresh: used; ticks skipped were not "ahead".
    m.on_measurement(sample(504), wake, Some(7.0 + 0.0001));
    assert_eq!(torques(&collect(&mut m, wake)), 1);
    assert_eq!(m.counters().implausible_sensor, 0);
    assert!(!m.state().braking);
    // A sample the router stamped 150 ms before it came is stale even though it is new here;
    // the brake then runs from the measurement's time.
    m.on_measurement(sample(505), wake + ms(10), Some(7.15));
    assert_eq!(m.counters().stale_on_arrival, 486);
    // The router's clock stepped back by a second: samples look 1 s old but come at their pace.
    // Skipped for twice the timeout, then the new offset is taken and they are used again.
    let step_at = wake + ms(20);
    let mut used = None;
    for k in 506..540u64 {
        let at = step_at + ms(10 * (k - 506));
        m.on_measurement(sample(k), at, Some(8.0));
        if torques(&collect(&mut m, at)) == 1 {
            used = Some(k);
            break;
        }
    }
    assert_eq!(used, Some(526), "used again once skips lasted over 2 x 100 ms (from tick 505 on)");
    // Lockstep (no stale_after) never skips, whatever the age.
    let mut l = machine(&s, Mode::Lockstep);
    l.on_measurement(sample(0), t0, Some(1e9));
    assert_eq!(l.counters().stale_on_arrival, 0);
}
