//! [`AgentStep`]: robot i's law with its reference (the tender schedule, J(t)), the data it
//! shares, the refused-step hold and its torque message; the part of a tick every runner
//! shares (the fast in-process run drives it alone).

use crate::control::{AgentController, ControlOutput, Measurement, NeighbourData, NonFiniteStep, Reference};
use crate::error::ConfigError;
use crate::ids::{RobotId, SimClock};
use crate::messages::agent_to_agent::SharedData;
use crate::messages::agent_to_sim::TorqueCommand;
use crate::messages::checkpoint::Checkpoint;
use crate::messages::tender::TenderState;
use crate::scenario::{Scenario, Tracking, validate_tracking};
use nalgebra::Vector2;

/// Robot i's law, its reference and its torque: the part of a tick every runner shares.
#[derive(Debug, Clone)]
pub struct AgentStep {
    pub(super) id: RobotId,
    pub(super) n: usize,
    pub(super) clock: SimClock,
    pub(super) horizon: f64,
    pub(super) checked: bool,
    pub(super) ctl: AgentController,
    pub(super) tracking: Option<Tracking>,
    pub(super) tender_version: Option<u64>,
    pub(super) last_out: ControlOutput,
    pub(super) torque_seq: u64,
}

/// What [`AgentStep::step`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stepped {
    /// The output in force: this step's, or the previous one's when the step was refused.
    pub out: ControlOutput,
    /// Why the step was refused (θ̂ and s̄ kept, previous torque held), if it was.
    pub refused: Option<NonFiniteStep>,
}

/// What [`AgentStep::set_schedule`] did with a tender schedule.
#[derive(Debug, Clone, PartialEq)]
pub enum Schedule {
    /// Installed (newer than the one in use).
    Installed(u64),
    /// Not newer than the version in use: ignored.
    Old,
    /// Its tracking does not validate: ignored.
    Invalid(ConfigError),
}

impl AgentStep {
    /// Robot `id` of scenario `s` at t = 0, with no tracking until a schedule is installed.
    /// `checked`: refuse non-finite steps (every runner with inputs from a network); the fast
    /// in-process loop, whose inputs come from its own plant, passes false (the check costs
    /// ~60 % there, BENCHMARKS.md).
    pub fn new(s: &Scenario, id: RobotId, checked: bool) -> Self {
        let r = &s.robots[id.index()];
        Self {
            id,
            n: s.len(),
            clock: SimClock::new(s.sim.control_period),
            horizon: s.sim.horizon,
            checked,
            ctl: AgentController::new(r.h, r.gains, s.protocol, r.theta_hat0),
            tracking: None,
            tender_version: None,
            last_out: ControlOutput::default(),
            torque_seq: 0,
        }
    }

    /// This robot.
    pub fn id(&self) -> RobotId {
        self.id
    }

    /// The controller (θ̂_i, s̄_i, gains).
    pub fn controller(&self) -> &AgentController {
        &self.ctl
    }

    /// The control clock.
    pub fn clock(&self) -> SimClock {
        self.clock
    }

    /// Installs a tracking directly (in-process runners: the scenario's own).
    pub fn set_tracking(&mut self, tracking: Option<Tracking>) {
        self.tracking = tracking;
    }

    /// Installs a tender schedule if it is newer than the one in use and its tracking validates
    /// for this fleet and horizon.
    pub fn set_schedule(&mut self, st: &TenderState) -> Schedule {
        if self.tender_version.is_some_and(|v| st.version <= v) {
            return Schedule::Old;
        }
        let tracking = match &st.tracking {
            None => None,
            Some(tf) => match validate_tracking(tf, self.n, self.horizon) {
                Ok(t) => Some(t),
                Err(e) => return Schedule::Invalid(e),
            },
        };
        self.tracking = tracking;
        self.tender_version = Some(st.version);
        Schedule::Installed(st.version)
    }

    /// b_i(t), J(t), J̇(t), J̈(t) under the schedule in use (zeros without tracking).
    pub fn reference(&self, t: f64) -> Reference {
        match &self.tracking {
            None => Reference::default(),
            Some(tr) => {
                let j = tr.signal.sample(t);
                Reference { b: tr.tenders.b(self.id.index(), t), j: j.j, dj: j.dj, ddj: j.ddj }
            }
        }
    }

    /// What this robot shares at tick k: (r̄, dr̄, s̄)(t_k), with s̄ as it is now (call it before
    /// [`Self::step`] advances s̄).
    #[inline]
    pub fn share(&self, k: u64, m: &Measurement, r: &Reference) -> SharedData {
        SharedData { robot: self.id, tick: k, seq: k, data: self.ctl.share(m, r) }
    }

    /// Runs the law once over one control period. `neighbours` yields (a_ij, data of j) for
    /// every in-neighbour used. A refused step (checked runners only) changes nothing and
    /// keeps the previous output in force.
    #[inline]
    pub fn step<'a>(
        &mut self,
        m: &Measurement,
        r: &Reference,
        neighbours: impl IntoIterator<Item = (f64, &'a NeighbourData)>,
    ) -> Stepped {
        let period = self.clock.period;
        if !self.checked {
            let out = self.ctl.step_unchecked(m, r, neighbours, period);
            return Stepped { out, refused: None };
        }
        match self.ctl.step(m, r, neighbours, period) {
            Ok(out) => {
                self.last_out = out;
                Stepped { out, refused: None }
            }
            Err(e) => Stepped { out: self.last_out, refused: Some(e) },
        }
    }

    /// A measurement the law is not run on (stale on arrival, real time): s̄ = ∫ r̄ dt still
    /// covers its period (the robot's formation error was real), θ̂ does not adapt (no torque
    /// of the law acted on the robot then).
    pub fn integrate_only(&mut self, m: &Measurement, r: &Reference) {
        self.ctl.s_bar += self.ctl.share(m, r).r_bar * self.clock.period;
    }

    /// The controller state after the step of tick k, to resume from.
    pub fn checkpoint(&self, k: u64) -> Checkpoint {
        Checkpoint {
            robot: self.id,
            tick: k,
            theta_hat: self.ctl.theta_hat.as_slice().try_into().expect("θ̂ has 5 entries"),
            s_bar: self.ctl.s_bar.into(),
            tau: self.last_out.tau.into(),
            torque_seq: self.torque_seq,
            tender_version: self.tender_version,
        }
    }

    /// Resumes from a checkpoint (checked by the caller with [`Checkpoint::check`]): θ̂, s̄,
    /// the torque in force and the torque sequence. The tender schedule is not taken from it
    /// (the tender-service is asked for the one in force).
    pub fn restore(&mut self, c: &Checkpoint) {
        self.ctl.theta_hat = crate::dynamics::Theta::from_column_slice(&c.theta_hat);
        self.ctl.s_bar = Vector2::from(c.s_bar);
        self.last_out.tau = Vector2::from(c.tau);
        self.torque_seq = c.torque_seq;
    }

    /// The torque message of tick k for the output in force.
    pub fn torque(&mut self, k: u64, tau: Vector2<f64>, r: &Reference) -> TorqueCommand {
        self.torque_seq += 1;
        TorqueCommand {
            robot: self.id,
            tick: k,
            seq: self.torque_seq,
            tau,
            theta_hat_norm: self.ctl.theta_hat.norm(),
            b: r.b,
        }
    }
}
