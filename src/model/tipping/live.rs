//! The paper's controllable simulation (its Sec. IV.C): a person steers the nullspace coordinate
//! β while the block tips along a plan, with the assurance that any β keeps the contact rolling;
//! or takes the palm's two joysticks and finds out why that assurance matters. What
//! `phasedp serve` streams to the page, stepped here so that it can be tested without a server.
//!
//! The block is the physics check's free rigid body ([`crate::model::tipping::physics`]): it knows nothing of the
//! cone, the plan or β, and the contact law alone decides whether the corner rolls, slides or
//! separates. Only the palm's acceleration is chosen here, as a robot chooses it: every control
//! period ([`ExecuteOptions::period`], 1 ms) from the block's state, held over the period, the
//! body integrated without restarts.
//! - **β mode** (the guarantee): the closed loop of `phasedp execute`, the tracking law
//!   ([`Tracker`], docs/model.md §11) on the plan's curve in the phase plane, with β at the
//!   person's fraction of its interval (the member of that fraction, [`Schedule::Constant`]).
//!   The block on its vertex is an inverted pendulum (errors grow at 10–16 /s): without the loop
//!   the block drifts off a slow plan and falls; with it, it stays within
//!   [`TRACKING_TOLERANCE_RAD`] of the plan's θ. The plan keeps the robot's margins
//!   ([`Scenario::for_robot`]); the law may use a quarter of them for corrections, and where the
//!   person's β would break rolling contact over a period it moves β towards the middle of its
//!   interval until the command holds, so no β the slider offers breaks rolling while the law
//!   has room. The same loop takes the block back after the joysticks (β mode again).
//! - **palm mode** (the two joysticks): the palm's acceleration is what the person commands,
//!   clipped to the palm's box `|q̈1| <= a1, |q̈2| <= a2`, with no guarantee at all.

use crate::error::{Error, Result};
use crate::model::tipping::execute::{
    control_scenario, hold_contact, ExecuteOptions, Reference, Tracker, DEFAULT_ROOM, SUBSTEPS,
};
use crate::model::tipping::family::Schedule;
use crate::model::tipping::physics::{
    self, rotate, Body, BodyState, ContactForce, Mode, PalmState,
};
use crate::model::tipping::plan::Plan;
use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;
use glam::DVec2;
use serde::Serialize;
use std::sync::Arc;

/// The body's step, s: [`SUBSTEPS`] to a control period of 1 ms, as `execute` steps it.
pub const STEP_S: f64 = 1e-4;
/// In β mode the block stays this close to the plan's θ, rad (what the tests hold it to).
pub const TRACKING_TOLERANCE_RAD: f64 = 1e-3;
/// The goal counts as reached within this of its θ̇ range, rad/s (and
/// [`TRACKING_TOLERANCE_RAD`] of its θ).
pub const GOAL_THETA_DOT_TOLERANCE: f64 = 1e-2;
/// A run lasts at most this much longer than the plan, s.
pub const PALM_GRACE_S: f64 = 1.0;
/// A corner this far below the palm line has struck it (an impact, which the contact law does
/// not model), m.
pub const STRIKE_DEPTH_M: f64 = 1e-3;
/// A block this far from the palm has left it, m.
pub const FLOWN_M: f64 = 1.0;

/// Who moves the palm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Control {
    /// β at this fraction of its interval at the current state (0 and 1 just inside its ends,
    /// [`crate::model::tipping::family::beta_at`]): the guaranteed mode.
    Beta(f64),
    /// The two joysticks: this palm acceleration, m/s², clipped to the palm's box.
    Palm(DVec2),
}

/// The contact as a person reads it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ContactMode {
    /// The corner moves with the palm.
    Rolling,
    /// The corner slides along the palm (faster than [`physics::SLIP_DETECT`], as the physics
    /// check counts it).
    Sliding,
    /// No contact force: the block is in the air.
    Separated,
}

impl ContactMode {
    fn of(c: &ContactForce) -> Self {
        match c.mode {
            Mode::Separated => ContactMode::Separated,
            Mode::Slip if c.slip_speed.abs() > physics::SLIP_DETECT => ContactMode::Sliding,
            _ => ContactMode::Rolling,
        }
    }
}

/// One moment of the simulation, as the `state` message carries it (field names are the API's).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Snapshot {
    /// Simulated time, s.
    pub t: f64,
    /// The block's angle to the palm, rad.
    pub theta: f64,
    /// rad/s.
    pub theta_dot: f64,
    /// The plan's θ at `t`, rad (its last value after it ends).
    pub plan_theta: f64,
    /// The plan's θ̇ at `t`, rad/s.
    pub plan_theta_dot: f64,
    /// β of the palm's acceleration now, m/s² (the component of `s` along the line through the
    /// centre of mass; under the joysticks, the β their command amounts to).
    pub beta: f64,
    /// β's interval at the block's state and the θ̈ applied, m/s² (NaN, null in JSON, where no
    /// β keeps rolling contact).
    pub beta_interval: [f64; 2],
    /// The fraction of the interval asked for (β mode), NaN under the joysticks.
    pub fraction: f64,
    /// The palm's position, m (it starts at the origin).
    pub palm: [f64; 2],
    /// m/s.
    pub palm_velocity: [f64; 2],
    /// m/s².
    pub palm_accel: [f64; 2],
    /// The block's centre of mass, m.
    pub block_centre: [f64; 2],
    /// The block's angle, rad (θ while it rolls on its corner).
    pub block_angle: f64,
    /// The block's corners, m, the pivot first.
    pub block_corners: [[f64; 2]; 4],
    /// The palm's normal force on the block, N.
    pub normal_force_n: f64,
    /// `1 − |fx| / (μ fn)`: 1 with no friction needed, 0 on the cone's edge (and while sliding).
    pub friction_margin: f64,
    /// The corner's speed along the palm, m/s (0 while it rolls exactly).
    pub slip_speed: f64,
    /// The largest |slip speed| so far while β steered on the plan, m/s.
    pub max_slip_speed: f64,
    /// The contact.
    pub mode: ContactMode,
    /// `"beta"` or `"palm"`.
    pub control: &'static str,
    /// The largest |θ − plan θ| so far while β steered, rad.
    pub max_theta_error: f64,
    /// The plan's duration, s.
    pub duration: f64,
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Finish {
    /// Whether the block ended in the goal set, rolling, never having slid or left the palm.
    pub reached_goal: bool,
    /// s.
    pub t: f64,
    /// Why it ended, in words.
    pub reason: String,
}

/// One controllable simulation.
#[derive(Clone, Debug)]
pub struct Live {
    scenario: Scenario,
    /// The controller's model: what β's interval is shown against.
    model: TippingModel,
    body: Body,
    plan: Arc<Plan>,
    tracker: Tracker,
    /// Body steps taken (the time is `steps × STEP_S`).
    steps: u64,
    /// When the β mode's next command is due, in steps.
    next_command: u64,
    t: f64,
    state: BodyState,
    palm: PalmState,
    contact: Option<ContactForce>,
    /// The corner that sticks and its offset from the palm's origin ([`hold_contact`]).
    anchor: Option<(usize, f64)>,
    mode: ContactMode,
    control: Control,
    beta: f64,
    beta_interval: [f64; 2],
    max_theta_error: f64,
    max_slip_speed: f64,
    left_rolling: bool,
    /// When and how the contact first stopped rolling: `(t, mode, slip speed m/s)`.
    first_loss: Option<(f64, ContactMode, f64)>,
    /// Steered by β alone so far (no joysticks).
    steered: bool,
    finished: Option<Finish>,
}

impl Live {
    /// A simulation along `plan`, a plan of `scenario` (the scenario it was planned with,
    /// margins and all; shared, as many simulations of one plan may run at once).
    pub fn on_plan(scenario: &Scenario, plan: Arc<Plan>) -> Live {
        let control = TippingModel::new(&control_scenario(scenario, DEFAULT_ROOM));
        let tracker = Tracker::new(
            TippingModel::new(scenario),
            control,
            scenario.clone(),
            Reference::new(&plan, scenario.goal.theta_dot),
            Schedule::Constant(0.5),
            ExecuteOptions::default(),
        );
        let body = Body::new(scenario);
        let first = plan.points[0];
        let state = physics::on_pivot(
            &body,
            DVec2::ZERO,
            DVec2::ZERO,
            first.theta,
            first.theta_dot,
        );
        let mut live = Live {
            scenario: scenario.clone(),
            model: control,
            body,
            plan,
            tracker,
            steps: 0,
            next_command: 0,
            t: 0.0,
            state,
            palm: PalmState {
                position: DVec2::ZERO,
                velocity: DVec2::ZERO,
                accel: DVec2::ZERO,
            },
            contact: None,
            anchor: None,
            mode: ContactMode::Rolling,
            control: Control::Beta(0.5),
            beta: f64::NAN,
            beta_interval: [f64::NAN; 2],
            max_theta_error: 0.0,
            max_slip_speed: 0.0,
            left_rolling: false,
            first_loss: None,
            steered: true,
            finished: None,
        };
        live.command();
        live.contact = Some(physics::contact(&live.body, &live.state, &live.palm));
        live
    }

    /// The plan being followed.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The scenario the plan keeps (its margins included).
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Steer β: `fraction` of its interval (0 to 1), from the next control period on. Returns to
    /// β mode (and its closed loop, from the block's state) from the joysticks at once.
    pub fn set_beta(&mut self, fraction: f64) -> Result<()> {
        if !(fraction.is_finite() && (0.0..=1.0).contains(&fraction)) {
            return Err(Error::option(
                "fraction",
                fraction.to_string(),
                "must be a number from 0 to 1 (a fraction of β's allowed interval)",
            ));
        }
        let from_palm = matches!(self.control, Control::Palm(_));
        self.control = Control::Beta(fraction);
        self.tracker.schedule = Schedule::Constant(fraction);
        if from_palm {
            self.tracker.reset();
            self.command();
        }
        Ok(())
    }

    /// Take the two joysticks: command the palm's acceleration `[ax, ay]`, m/s² (clipped to the
    /// palm's box), at once.
    pub fn set_palm(&mut self, accel: [f64; 2]) -> Result<()> {
        if !accel.iter().all(|a| a.is_finite()) {
            return Err(Error::option(
                "accel",
                format!("[{}, {}]", accel[0], accel[1]),
                "must be two finite numbers, the palm's acceleration in m/s²",
            ));
        }
        self.control = Control::Palm(DVec2::from(accel));
        self.steered = false;
        self.command();
        Ok(())
    }

    /// The most a push may change θ̇, rad/s.
    pub const MAX_PUSH: f64 = 5.0;

    /// Pushes the block: its spin changes by `theta_dot` rad/s at once, the corner staying where
    /// it is on the palm (a disturbance the plan did not know; in β mode the loop takes the
    /// block back to the plan's curve, under the joysticks nothing does).
    pub fn push(&mut self, theta_dot: f64) -> Result<()> {
        if !(theta_dot.is_finite() && theta_dot.abs() <= Self::MAX_PUSH) {
            return Err(Error::option(
                "theta_dot",
                theta_dot.to_string(),
                format!(
                    "must be a change of the block's spin from -{0} to {0} rad/s",
                    Self::MAX_PUSH
                ),
            ));
        }
        let pivot = self.state.centre + rotate(self.state.angle, self.body.corners()[0]);
        self.state = physics::on_pivot(
            &self.body,
            pivot,
            self.palm.velocity,
            self.state.angle,
            self.state.spin + theta_dot,
        );
        self.anchor = None;
        Ok(())
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// How the run ended, once it has.
    pub fn finished(&self) -> Option<&Finish> {
        self.finished.as_ref()
    }

    /// Ends the run now (the person pressed stop).
    pub fn stop(&mut self) -> &Finish {
        if self.finished.is_none() {
            self.finish("stopped".into());
        }
        self.finished.as_ref().expect("just set")
    }

    /// Simulates `seconds` more, in whole steps (the last may end up to a step past; nothing
    /// once finished).
    pub fn advance(&mut self, seconds: f64) {
        let target = self.t + seconds.max(0.0);
        while self.finished.is_none() && self.t < target - 1e-12 {
            self.step();
        }
    }

    /// The plan's `(θ, θ̇)` at `t`: from the sample before `t`, under its θ̈ (the plan's
    /// piecewise-constant control), held at the last sample after the end.
    fn reference(&self, t: f64) -> (f64, f64) {
        let points = &self.plan.points;
        let k = points.partition_point(|p| p.t <= t).saturating_sub(1);
        let p = points[k];
        if k + 1 == points.len() {
            return (p.theta, p.theta_dot);
        }
        let u = if p.theta_ddot.is_finite() {
            p.theta_ddot
        } else {
            0.0
        };
        let tau = t - p.t;
        (
            p.theta + tau * (p.theta_dot + 0.5 * tau * u),
            p.theta_dot + tau * u,
        )
    }

    /// Sets the palm's acceleration for the current control at the current state (β mode: the
    /// tracking law's command for the next period, the last one held where none keeps rolling)
    /// and β and its interval for the snapshot.
    fn command(&mut self) {
        let (theta, theta_dot) = (self.state.angle, self.state.spin);
        let max = self.model.max_accel;
        let accel = match self.control {
            Control::Beta(_) => {
                self.next_command = self.steps + SUBSTEPS as u64;
                self.tracker
                    .command(self.t, theta, theta_dot)
                    .unwrap_or(self.palm.accel)
            }
            Control::Palm(a) => a.clamp(-max, max),
        };
        self.palm.accel = accel;
        // The β and interval this command amounts to, for the page to show.
        let frame = self.model.frame(theta);
        let s = accel - (theta_dot * theta_dot * self.model.half_diag) * frame.radial
            + DVec2::new(0.0, self.model.gravity);
        self.beta = s.dot(frame.radial);
        let alpha = -s.dot(frame.normal);
        self.beta_interval = self
            .model
            .beta_interval(theta, theta_dot, alpha)
            .map_or([f64::NAN; 2], |(lo, hi)| [lo, hi]);
    }

    /// One step of the body under the held palm acceleration (a new command first where one is
    /// due).
    fn step(&mut self) {
        if matches!(self.control, Control::Beta(_)) && self.steps >= self.next_command {
            self.command();
        }
        let (p0, v0, a) = (self.palm.position, self.palm.velocity, self.palm.accel);
        let at = |tau: f64| PalmState {
            position: p0 + tau * v0 + (0.5 * tau * tau) * a,
            velocity: v0 + tau * a,
            accel: a,
        };
        let (next, contact) =
            physics::step_with_palm(&self.body, STEP_S, at, &self.state, self.contact.as_ref());
        self.state = next;
        self.palm = at(STEP_S);
        self.steps += 1;
        self.t = self.steps as f64 * STEP_S;
        self.anchor = if contact.mode == Mode::Separated {
            None
        } else {
            hold_contact(
                &self.body,
                &mut self.state,
                &self.palm,
                &contact,
                self.anchor,
            )
        };
        self.mode = ContactMode::of(&contact);
        self.contact = Some(contact);
        if self.mode != ContactMode::Rolling && !self.left_rolling {
            self.left_rolling = true;
            self.first_loss = Some((self.t - STEP_S, self.mode, contact.slip_speed));
        }
        if self.steered && !self.left_rolling {
            let plan_theta = self.tracker.reference.theta_at(self.t);
            self.max_theta_error = self
                .max_theta_error
                .max((self.state.angle - plan_theta).abs());
        }
        if self.steered {
            self.max_slip_speed = self.max_slip_speed.max(contact.slip_speed.abs());
        }
        self.check_end();
    }

    fn in_goal(&self) -> bool {
        let g = &self.scenario.goal;
        let (theta, theta_dot) = (self.state.angle, self.state.spin);
        theta >= g.theta_min - TRACKING_TOLERANCE_RAD
            && theta_dot >= g.theta_dot[0] - GOAL_THETA_DOT_TOLERANCE
            && theta_dot <= g.theta_dot[1] + GOAL_THETA_DOT_TOLERANCE
    }

    fn check_end(&mut self) {
        let duration = self.plan.duration();
        let lowest = self
            .body
            .corners()
            .iter()
            .map(|&c| self.state.centre.y + rotate(self.state.angle, c).y)
            .fold(f64::INFINITY, f64::min);
        if lowest < self.palm.position.y - STRIKE_DEPTH_M {
            self.finish(
                "the block struck the palm (an impact, which this simulation does not model)"
                    .into(),
            );
        } else if (self.state.centre - self.palm.position).length() > FLOWN_M {
            self.finish("the block left the palm".into());
        } else if self.state.angle > std::f64::consts::PI {
            self.finish("the block toppled over".into());
        } else if self.in_goal() && self.mode == ContactMode::Rolling {
            self.finish("the block reached the goal".into());
        } else if self.t >= duration + PALM_GRACE_S {
            self.finish("time ran out".into());
        }
    }

    fn finish(&mut self, reason: String) {
        let reason = match self.first_loss {
            Some((t, ContactMode::Sliding, _)) => {
                format!("{reason}; the corner began to slide at t = {t:.4} s")
            }
            Some((t, _, _)) => format!("{reason}; the block lost contact at t = {t:.4} s"),
            None => reason,
        };
        self.finished = Some(Finish {
            reached_goal: self.in_goal() && !self.left_rolling,
            t: self.t,
            reason,
        });
    }

    /// The state now.
    pub fn snapshot(&self) -> Snapshot {
        let (plan_theta, plan_theta_dot) = self.reference(self.t);
        let corners = self
            .body
            .corners()
            .map(|c| (self.state.centre + rotate(self.state.angle, c)).to_array());
        let (normal, margin) = match &self.contact {
            Some(c) if c.mode != Mode::Separated => (c.force.y, c.friction_margin),
            Some(_) => (0.0, f64::NAN),
            None => (f64::NAN, f64::NAN),
        };
        Snapshot {
            t: self.t,
            theta: self.state.angle,
            theta_dot: self.state.spin,
            plan_theta,
            plan_theta_dot,
            beta: self.beta,
            beta_interval: self.beta_interval,
            fraction: match self.control {
                Control::Beta(f) => f,
                Control::Palm(_) => f64::NAN,
            },
            palm: self.palm.position.to_array(),
            palm_velocity: self.palm.velocity.to_array(),
            palm_accel: self.palm.accel.to_array(),
            block_centre: self.state.centre.to_array(),
            block_angle: self.state.angle,
            block_corners: corners,
            normal_force_n: normal,
            friction_margin: margin,
            slip_speed: self.contact.map_or(0.0, |c| c.slip_speed),
            max_slip_speed: self.max_slip_speed,
            mode: self.mode,
            control: match self.control {
                Control::Beta(_) => "beta",
                Control::Palm(_) => "palm",
            },
            max_theta_error: self.max_theta_error,
            duration: self.plan.duration(),
        }
    }
}
