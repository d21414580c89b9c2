//! The paper's controllable simulation (its Sec. IV.C): a person steers the nullspace coordinate
//! β while the block tips along a plan, with the assurance that any β keeps the contact rolling;
//! or takes the palm's two joysticks and finds out why that assurance matters. What
//! `phasedp serve` streams to the page, stepped here so that it can be tested without a server.
//!
//! The block is the physics check's free rigid body ([`crate::model::tipping::physics`]): it knows nothing of the
//! cone, the plan or β, and the contact law alone decides whether the corner rolls, slides or
//! separates. Only the palm's acceleration is chosen here:
//! - **β mode** (the guarantee), the physics check's replay made live: the palm's acceleration at
//!   any moment is the plan's α with the person's fraction of β's interval at the plan's state
//!   ([`family::beta_at`]), `q̈ = s + θ̇² r − (0, g)`, linear in time between samples of the
//!   plan, as a member of the nullspace family is replayed ([`family::member_with`]; [`STEP_S`]
//!   says which samples). The block on its vertex is an inverted pendulum (instability about 10 /s), so
//!   an open-loop replay drifts off the plan like `e^{λt}` from the integration error alone; as in
//!   the physics check, every [`physics::WINDOW_S`] the block's angle and spin are set back onto
//!   the plan (at its corner's place on the palm). The drift inside a window stays far below
//!   [`TRACKING_TOLERANCE_RAD`] (tested under random β), and the contact law keeps the corner
//!   rolling because `s` lies in `S(θ, θ̇)` at every instant.
//! - **β after the joysticks**: the block is no longer on the plan, so no window puts it back.
//!   The θ̈ applied is the plan's plus a feedback on the error in θ and θ̇ ([`GAIN_P`],
//!   [`GAIN_D`]: critically damped at 20 rad/s), clipped into `[L, U]` *at the block's actual
//!   state*, with β's fraction of the interval there; the palm's acceleration is held over each
//!   step. Rolling contact is then assured wherever the state is feasible, tracking is not (the
//!   plan may ride the cone's edge, where the feedback can push only one way).
//! - **palm mode** (the two joysticks): the palm's acceleration is what the person commands,
//!   clipped to the palm's box `|q̈1| <= a1, |q̈2| <= a2`, with no guarantee at all.

use crate::error::{Error, Result};
use crate::model::tipping::family;
use crate::model::tipping::physics::{
    self, rotate, Body, BodyState, ContactForce, Mode, PalmState,
};
use crate::model::tipping::plan::Plan;
use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;
use crate::progress::Silent;
use crate::solver::backend::Backend;
use glam::DVec2;
use serde::Serialize;
use std::sync::Arc;

/// The simulation's longest step, s. On the plan a step ends on one of the plan's samples (a
/// knot of the family member, so the palm's acceleration there is the member's exactly), never
/// past a jump of θ̈, and is halved while the palm's acceleration bends away from the straight
/// line over it by more than [`ACCEL_TOLERANCE`]. Measured under random β on the canonical and
/// 15 random scenarios (640 runs, time-optimal and 1.6 × T*): at 1e-4 s none slid (largest slip
/// speed 8e-14 m/s, θ within 4e-7 rad of the plan), at 13 ms of one core per simulated second;
/// stepping on every sample (about 1e-5 s apart) costs 45 ms; 2e-4 s let the corner creep at
/// 7e-7 m/s, too near [`physics::SLIP_DETECT`]. After the joysticks every step is this long.
pub const STEP_S: f64 = 1e-4;
/// How far the palm's acceleration may leave the straight line over a step, m/s².
pub const ACCEL_TOLERANCE: f64 = 1e-3;
/// Feedback on the error in θ, 1/s².
pub const GAIN_P: f64 = 400.0;
/// Feedback on the error in θ̇, 1/s.
pub const GAIN_D: f64 = 40.0;
/// In β mode the block stays this close to the plan's θ, rad (what the tests hold it to).
pub const TRACKING_TOLERANCE_RAD: f64 = 1e-3;
/// The goal counts as reached within this of its θ̇ range, rad/s (and
/// [`TRACKING_TOLERANCE_RAD`] of its θ).
pub const GOAL_THETA_DOT_TOLERANCE: f64 = 1e-2;
/// Under the joysticks the run lasts this much longer than the plan, s.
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
    /// [`family::beta_at`]): the guaranteed mode.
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
    model: TippingModel,
    body: Body,
    plan: Arc<Plan>,
    t: f64,
    state: BodyState,
    palm: PalmState,
    contact: Option<ContactForce>,
    mode: ContactMode,
    control: Control,
    beta: f64,
    beta_interval: [f64; 2],
    max_theta_error: f64,
    max_slip_speed: f64,
    left_rolling: bool,
    /// When and how the contact first stopped rolling: `(t, mode, slip speed m/s)`.
    first_loss: Option<(f64, ContactMode, f64)>,
    /// Steered by β alone so far (the windows keep the block on the plan).
    pristine: bool,
    finished: Option<Finish>,
}

impl Live {
    /// A simulation of `scenario` along a plan of `duration` seconds, or `factor` times the
    /// optimum, or the time-optimal plan ([`crate::jobs::plan::plan_only`], which checks them);
    /// the block starts on the plan's start, the palm at the origin at rest, β at the middle.
    pub fn start(scenario: &Scenario, duration: Option<f64>, factor: Option<f64>) -> Result<Live> {
        let plan =
            crate::jobs::plan::plan_only(scenario, duration, factor, &Backend::Cpu, &Silent)?;
        Ok(Live::on_plan(scenario, Arc::new(plan)))
    }

    /// A simulation along `plan`, a plan of `scenario` ([`crate::jobs::plan::plan_only`]'s;
    /// shared, as many simulations of one plan may run at once).
    pub fn on_plan(scenario: &Scenario, plan: Arc<Plan>) -> Live {
        let model = TippingModel::new(scenario);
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
            model,
            body,
            plan,
            t: 0.0,
            state,
            palm: PalmState {
                position: DVec2::ZERO,
                velocity: DVec2::ZERO,
                accel: DVec2::ZERO,
            },
            contact: None,
            mode: ContactMode::Rolling,
            control: Control::Beta(0.5),
            beta: f64::NAN,
            beta_interval: [f64::NAN; 2],
            max_theta_error: 0.0,
            max_slip_speed: 0.0,
            left_rolling: false,
            first_loss: None,
            pristine: true,
            finished: None,
        };
        live.palm.accel = live.command();
        live.contact = Some(physics::contact(&live.body, &live.state, &live.palm));
        live
    }

    /// The plan being followed.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Steer β: `fraction` of its interval (0 to 1). Returns to β mode from the joysticks.
    pub fn set_beta(&mut self, fraction: f64) -> Result<()> {
        if !(fraction.is_finite() && (0.0..=1.0).contains(&fraction)) {
            return Err(Error::option(
                "fraction",
                fraction.to_string(),
                "must be a number from 0 to 1 (a fraction of β's allowed interval)",
            ));
        }
        self.control = Control::Beta(fraction);
        self.palm.accel = self.command();
        Ok(())
    }

    /// Take the two joysticks: command the palm's acceleration `[ax, ay]`, m/s² (clipped to the
    /// palm's box).
    pub fn set_palm(&mut self, accel: [f64; 2]) -> Result<()> {
        if !accel.iter().all(|a| a.is_finite()) {
            return Err(Error::option(
                "accel",
                format!("[{}, {}]", accel[0], accel[1]),
                "must be two finite numbers, the palm's acceleration in m/s²",
            ));
        }
        self.control = Control::Palm(DVec2::from(accel));
        self.palm.accel = self.command();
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
        while self.finished.is_none() && self.t < target {
            self.step();
        }
    }

    /// The plan's `(θ, θ̇, θ̈)` at `t`: from the sample before `t`, under its θ̈ (the plan's
    /// piecewise-constant control), held at the last sample after the end. On a sample, that
    /// sample (with the θ̈ of the one before, if it has none); where two samples share a time (a
    /// jump of θ̈), `left` takes the first (the θ̈ arriving), else the last (the θ̈ leaving) —
    /// a knot of [`family::member_with`] exactly.
    fn reference_from(&self, t: f64, left: bool) -> (f64, f64, f64) {
        let points = &self.plan.points;
        let first_at = points.partition_point(|p| p.t < t);
        let k = if left && points.get(first_at).is_some_and(|p| p.t == t) {
            first_at
        } else {
            points.partition_point(|p| p.t <= t).saturating_sub(1)
        };
        let p = points[k];
        let u = if p.theta_ddot.is_finite() {
            p.theta_ddot
        } else if k > 0 {
            points[k - 1].theta_ddot
        } else {
            0.0
        };
        if k + 1 == points.len() {
            return (p.theta, p.theta_dot, if t == p.t { u } else { 0.0 });
        }
        let tau = t - p.t;
        (
            p.theta + tau * (p.theta_dot + 0.5 * tau * u),
            p.theta_dot + tau * u,
            u,
        )
    }

    fn reference(&self, t: f64) -> (f64, f64, f64) {
        self.reference_from(t, false)
    }

    /// The palm acceleration of the plan at `t` with β at `fraction` of its interval at the
    /// plan's state (a family member's knot, [`family::member_with`]), and `(β, β_min, β_max)`.
    fn plan_accel(&self, t: f64, left: bool, fraction: f64) -> (DVec2, [f64; 3]) {
        let (theta, theta_dot, theta_ddot) = self.reference_from(t, left);
        let p = crate::model::tipping::plan::PlanPoint {
            t,
            theta,
            theta_dot,
            theta_ddot,
        };
        family::knot_accel(&self.model, &p, |lo, hi| family::beta_at(lo, hi, fraction))
    }

    /// The palm acceleration of the current control at the current state; sets β and its
    /// interval for the snapshot.
    fn command(&mut self) -> DVec2 {
        let (theta, theta_dot) = (self.state.angle, self.state.spin);
        let frame = self.model.frame(theta);
        let gain = self.model.accel_gain();
        let accel = match self.control {
            Control::Beta(fraction) if self.pristine => {
                let (a, [beta, lo, hi]) = self.plan_accel(self.t, false, fraction);
                self.beta = beta;
                self.beta_interval = [lo, hi];
                a
            }
            Control::Beta(fraction) => {
                let (p, v, u) = self.reference(self.t);
                let Some(b) = self.model.bounds(theta, theta_dot) else {
                    // Off the feasible region (only after the joysticks): nothing guarantees
                    // contact; the palm holds its acceleration.
                    self.beta_interval = [f64::NAN; 2];
                    return self.palm.accel;
                };
                let wanted = u + GAIN_P * (p - theta) + GAIN_D * (v - theta_dot);
                let alpha = wanted.clamp(b.lower, b.upper) / gain;
                let Some((lo, hi)) = self.model.beta_interval(theta, theta_dot, alpha) else {
                    self.beta_interval = [f64::NAN; 2];
                    return self.palm.accel;
                };
                self.beta_interval = [lo, hi];
                self.beta = family::beta_at(lo, hi, fraction);
                let s = self.model.nullspace_point(&frame, alpha, self.beta);
                self.model.palm_accel(&frame, theta_dot, s)
            }
            Control::Palm(a) => {
                let a = a.clamp(-self.model.max_accel, self.model.max_accel);
                // The β and interval this command amounts to, for the page to show.
                let s = a - (theta_dot * theta_dot * self.model.half_diag) * frame.radial
                    + DVec2::new(0.0, self.model.gravity);
                self.beta = s.dot(frame.radial);
                let alpha = -s.dot(frame.normal);
                self.beta_interval = self
                    .model
                    .beta_interval(theta, theta_dot, alpha)
                    .map_or([f64::NAN; 2], |(lo, hi)| [lo, hi]);
                a
            }
        };
        // Rounding may put the sum a hair outside the palm's box.
        accel.clamp(-self.model.max_accel, self.model.max_accel)
    }

    fn step(&mut self) {
        let (end, end_accel) = match self.control {
            Control::Beta(fraction) if self.pristine => {
                let end = self.end_on_plan(fraction);
                (end, self.plan_accel(end, true, fraction).0)
            }
            _ => (self.t + STEP_S, self.palm.accel),
        };
        let h = end - self.t;
        if let Control::Palm(_) = self.control {
            self.pristine = false;
        }
        let (a0, a1) = (self.palm.accel, end_accel);
        let palm = self.palm;
        let at = |tau: f64| {
            let (position, velocity) = family::integrate_linear(
                palm.position,
                palm.velocity,
                a0,
                a0 + (a1 - a0) * (tau / h),
                tau,
            );
            PalmState {
                position,
                velocity,
                accel: a0 + (a1 - a0) * (tau / h),
            }
        };
        let (next, contact) =
            physics::step_with_palm(&self.body, h, at, &self.state, self.contact.as_ref());
        let window = (self.t / physics::WINDOW_S).floor();
        self.state = next;
        self.palm = at(h);
        self.t = end;
        self.mode = ContactMode::of(&contact);
        self.contact = Some(contact);
        if self.mode != ContactMode::Rolling && !self.left_rolling {
            self.left_rolling = true;
            self.first_loss = Some((self.t - h, self.mode, contact.slip_speed));
        }
        if matches!(self.control, Control::Beta(_)) && !self.left_rolling {
            let (plan_theta, _, _) = self.reference(self.t);
            self.max_theta_error = self
                .max_theta_error
                .max((self.state.angle - plan_theta).abs());
        }
        if self.pristine && matches!(self.control, Control::Beta(_)) {
            self.max_slip_speed = self.max_slip_speed.max(contact.slip_speed.abs());
        }
        if self.pristine && (self.t / physics::WINDOW_S).floor() > window {
            self.put_on_plan();
        }
        self.check_end();
        if self.finished.is_none() {
            self.palm.accel = self.command();
        }
    }

    /// Where a step on the plan ends: on the last plan sample within [`STEP_S`] (so that the
    /// palm's acceleration there is a family member's knot exactly), not past a jump of θ̈, and
    /// halved while the acceleration at the sample nearest the step's middle is off the chord by
    /// more than [`ACCEL_TOLERANCE`] (where the polygon's vertex that sets θ̈ changes, the
    /// acceleration turns a corner). Where no sample lies within a step, a whole step.
    fn end_on_plan(&self, fraction: f64) -> f64 {
        let points = &self.plan.points;
        let limit = self.t + STEP_S;
        let first = points.partition_point(|p| p.t <= self.t);
        if points.get(first).is_none_or(|p| p.t >= limit) {
            return limit;
        }
        let mut last = first;
        while last + 1 < points.len()
            && points[last + 1].t <= limit
            && points[last + 1].t > points[last].t
        {
            last += 1;
        }
        let a0 = self.palm.accel;
        loop {
            let mid = first + (last - first) / 2;
            let (tm, tk) = (points[mid].t, points[last].t);
            if mid == last {
                return tk;
            }
            let a1 = self.plan_accel(tk, true, fraction).0;
            let chord = a0 + (a1 - a0) * ((tm - self.t) / (tk - self.t));
            if (self.plan_accel(tm, true, fraction).0 - chord).length() <= ACCEL_TOLERANCE {
                return tk;
            }
            last = mid;
        }
    }

    /// The block's angle and spin set to the plan's, its corner where it is on the palm and
    /// moving with it (a window of the physics check).
    fn put_on_plan(&mut self) {
        let (theta, theta_dot, _) = self.reference(self.t);
        let corner = self.state.centre + rotate(self.state.angle, self.body.corners()[0]);
        let pivot = DVec2::new(corner.x, self.palm.position.y);
        self.state = physics::on_pivot(&self.body, pivot, self.palm.velocity, theta, theta_dot);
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
        } else {
            match self.control {
                // Pristine steps end on the plan's end exactly; held steps within half of one.
                Control::Beta(_)
                    if self.t >= duration - if self.pristine { 1e-12 } else { 0.5 * STEP_S } =>
                {
                    self.finish("the plan ended".into())
                }
                Control::Palm(_) if self.in_goal() && self.mode == ContactMode::Rolling => {
                    self.finish("the block reached the goal".into())
                }
                Control::Palm(_) if self.t >= duration + PALM_GRACE_S => {
                    self.finish("time ran out".into())
                }
                _ => {}
            }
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
        let (plan_theta, plan_theta_dot, _) = self.reference(self.t);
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
