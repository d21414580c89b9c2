//! Closed-loop execution: the independent rigid body of [`physics`], integrated without restarts,
//! with the palm commanded every control period (a zero-order hold) from the *measured* block state
//! by a feedback law. Where the physics check replays a plan in windows that restart from it, this
//! is what a robot does: it measures, commands, and lives with what follows.
//!
//! One control period, at the measured `(θ, θ̇)` (delayed and noisy as asked; with a delay, the
//! controller predicts the state now from the measurement and the commands it has held since,
//! `law::predict`):
//! 1. the law proposes θ̈: [`Law::Track`] follows the plan's curve `θ̇_p(θ)` in the phase plane,
//!    `θ̈ = θ̈_p(θ) θ̇ / θ̇_p(θ) − k (θ̇ − θ̇_p(θ))`, which makes the velocity error `e = θ̇ − θ̇_p(θ)`
//!    obey `ė = −k e` (docs/model.md, "Executing a plan"); [`Law::Policy`] takes the time-optimal
//!    feedback of a solve at that state;
//! 2. θ̈ is clipped into `[L, U]` of the *control model* (the plan's scenario with a fraction of
//!    its margins given back for corrections, [`ExecuteOptions::room`]), so the contact keeps
//!    rolling while the model is right;
//! 3. β is placed by the member's rule inside its interval, taken from the plan's own model (all
//!    margins) where θ̈ lies in its cone, else from the control model;
//! 4. the palm acceleration `q̈ = s + θ̇² r − (0, g)` with `s = α â + β r̂` is clipped to the palm's
//!    bounds and held for the period, while the body (with the *true* geometry, mass, friction) is
//!    stepped by RK4 in [`SUBSTEPS`] steps.

mod law;

pub use law::{Law, Reference, Tracker, STEPS_TO_SAFETY};

use crate::model::tipping::family::Schedule;
use crate::model::tipping::physics::{self, Body, BodyState, ContactForce, Mode, PalmState};
use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;
use glam::DVec2;

/// RK4 steps of the body per control period.
pub const SUBSTEPS: usize = 10;
/// A run counts as slipping when its pivot has moved more than this along the palm, m.
pub const SLIP_TOLERANCE_M: f64 = 1e-5;
/// The default gain of the tracking law, 1/s: the velocity error decays as `e^{−k t}`, faster
/// than the inverted pendulum of the block on its corner grows (about 10–16 /s).
pub const DEFAULT_GAIN: f64 = 50.0;
/// The default fraction of each margin the controller may use for corrections.
pub const DEFAULT_ROOM: f64 = 0.25;

/// Which feedback law commands the palm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Controller {
    /// Follow the plan's curve in the phase plane.
    Track,
    /// The time-optimal feedback of `solve`, interpolated at the measured state.
    Policy,
}

impl Controller {
    /// Its name, as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            Controller::Track => "track",
            Controller::Policy => "policy",
        }
    }
}

/// How a run is executed, and the errors the plan does not know.
#[derive(Clone, Debug, PartialEq)]
pub struct ExecuteOptions {
    /// The feedback law.
    pub controller: Controller,
    /// The control period, s (zero-order hold).
    pub period: f64,
    /// Measurement delay, s (rounded to whole periods).
    pub delay: f64,
    /// The gain of the tracking law, 1/s.
    pub gain: f64,
    /// Fraction of each margin the controller may use for corrections, in [0, 1].
    pub room: f64,
    /// Trials (each draws its own start error and noise).
    pub trials: usize,
    /// Seed of the draws.
    pub seed: u64,
    /// Start errors `(δθ rad, δθ̇ rad/s)`: each trial draws uniformly within ±.
    pub start_error: [f64; 2],
    /// Measurement noise, standard deviations `(rad, rad/s)`.
    pub noise: [f64; 2],
    /// `(key, relative error)`: the body's true value is the planned one times `1 + error`.
    pub model_error: Vec<(String, f64)>,
}

impl Default for ExecuteOptions {
    fn default() -> Self {
        ExecuteOptions {
            controller: Controller::Track,
            period: 1e-3,
            delay: 0.0,
            gain: DEFAULT_GAIN,
            room: DEFAULT_ROOM,
            trials: 1,
            seed: 0,
            start_error: [0.0, 0.0],
            noise: [0.0, 0.0],
            model_error: Vec::new(),
        }
    }
}

/// The scenario keys `--model-error` may change.
pub const MODEL_ERROR_KEYS: &[&str] = &[
    "block.length",
    "block.width",
    "block.mass",
    "contact.friction",
    "world.gravity",
];

/// The controller's scenario: `planned` with the fraction `room` of each margin given back for
/// corrections ([`ExecuteOptions::room`]), and the speed margin given back whole: it is the
/// braking the plan leaves for exactly these corrections, not a guard against the model.
pub fn control_scenario(planned: &Scenario, room: f64) -> Scenario {
    let mut control = planned.clone();
    control.margin = crate::model::tipping::scenario::Margin {
        friction: planned.margin.friction * (1.0 - room),
        normal_force: planned.margin.normal_force * (1.0 - room),
        palm_accel: planned.margin.palm_accel * (1.0 - room),
        speed: 0.0,
    };
    control
}

/// The body's true scenario: `planned` with each `(key, rel)` of `errors` scaled by `1 + rel`.
pub fn true_scenario(planned: &Scenario, errors: &[(String, f64)]) -> Scenario {
    let mut s = planned.clone();
    for (key, rel) in errors {
        let slot = match key.as_str() {
            "block.length" => &mut s.block.length,
            "block.width" => &mut s.block.width,
            "block.mass" => &mut s.block.mass,
            "contact.friction" => &mut s.contact.friction,
            "world.gravity" => &mut s.world.gravity,
            _ => continue,
        };
        *slot *= 1.0 + rel;
    }
    s
}

/// One sample of a run, every control period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// s.
    pub t: f64,
    /// The true block angle, rad.
    pub theta: f64,
    /// rad/s.
    pub theta_dot: f64,
    /// The plan's θ at this time, rad.
    pub theta_plan: f64,
    /// The palm's position, m.
    pub palm: DVec2,
    /// The commanded palm acceleration, m/s².
    pub palm_accel: DVec2,
    /// The normal force, N (0 when separated).
    pub normal_force_n: f64,
    /// `1 − |fx| / (μ fn)` with the true μ (0 while sliding or separated).
    pub friction_margin: f64,
    /// The contact's mode.
    pub mode: Mode,
}

/// The outcome of one run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RunReport {
    /// Trial number, from 0.
    pub trial: usize,
    /// Member name.
    pub member: String,
    /// Whether the goal set was entered while rolling.
    pub reached_goal: bool,
    /// Whether it reached the goal without slip or lift-off.
    pub succeeded: bool,
    /// When the run ended (the goal entered, or why it stopped), s.
    pub time_s: f64,
    /// The largest `|θ(t) − θ_plan(t)|`, rad.
    pub max_theta_error_rad: f64,
    /// The largest `|θ̇ − θ̇_plan(θ)|`: the distance from the plan's curve, rad/s.
    pub max_phase_error_rad_s: f64,
    /// How far the pivot moved along the palm at most, m.
    pub max_slip_m: f64,
    /// Whether the block left the palm.
    pub lifted_off: bool,
    /// The least normal force while in contact, N.
    pub min_normal_force_n: f64,
    /// The least friction margin while in contact.
    pub min_friction_margin: f64,
    /// The start state `(θ, θ̇)` of the trial.
    pub start: [f64; 2],
    /// Why the run ended, in words.
    pub ended: String,
    /// The samples.
    #[serde(skip)]
    pub samples: Vec<Sample>,
}

/// What one run needs.
pub struct Run<'a> {
    /// The plan's model (all margins).
    pub plan_model: &'a TippingModel,
    /// The controller's model (some margins given back).
    pub control_model: &'a TippingModel,
    /// The planned scenario (for the goal and the palm's bounds).
    pub scenario: &'a Scenario,
    /// The true body.
    pub body: &'a Body,
    /// The plan's curve.
    pub reference: &'a Reference,
    /// The law.
    pub law: &'a Law<'a>,
    /// The member's β rule.
    pub schedule: &'a Schedule,
    /// The options.
    pub options: &'a ExecuteOptions,
}

/// A small deterministic generator (SplitMix64) for the trials' draws.
#[derive(Clone, Debug)]
pub struct Draws(u64);

impl Draws {
    /// The stream of `seed` and `stream`.
    pub fn new(seed: u64, stream: u64) -> Draws {
        Draws(seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15))
    }

    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [−a, a].
    pub fn within(&mut self, a: f64) -> f64 {
        a * (2.0 * self.unit() - 1.0)
    }

    /// A standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u = 1.0 - self.unit();
        let v = self.unit();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// The start of trial `trial`: the scenario's start moved by a uniform draw within
/// `start_error` (kept at or above the start where it lies flat at rest: below θ = 0 the block
/// would tip the other way). Trial 0 of a batch with errors draws too.
pub fn trial_start(scenario: &Scenario, options: &ExecuteOptions, trial: usize) -> [f64; 2] {
    let [t0, v0] = scenario.start.state;
    let mut draws = Draws::new(options.seed, 2 * trial as u64);
    let mut theta = t0 + draws.within(options.start_error[0]);
    let mut theta_dot = v0 + draws.within(options.start_error[1]);
    theta = theta.max(scenario.grid.theta[0]);
    if theta <= 0.0 {
        theta = 0.0;
        theta_dot = theta_dot.abs();
    }
    [theta, theta_dot]
}

/// Executes one member in closed loop from `start`; `trial` picks the noise stream.
///
/// Long for a reason: one control period after another (measure, command, hold, step, record): the
/// run loop reads as the robot runs.
pub fn execute(run: &Run, trial: usize, member: &str, start: [f64; 2]) -> RunReport {
    let o = run.options;
    let goal = &run.scenario.goal;
    let body = run.body;
    let mut state = physics::on_pivot(body, DVec2::ZERO, DVec2::ZERO, start[0], start[1]);
    let (mut palm_pos, mut palm_vel) = (DVec2::ZERO, DVec2::ZERO);
    let mut noise = Draws::new(o.seed, 2 * trial as u64 + 1);
    let delay_periods = (o.delay / o.period).round() as usize;
    let mut history: std::collections::VecDeque<[f64; 2]> = Default::default();
    // The commands held since the oldest state in `history` was measured.
    let mut sent: std::collections::VecDeque<DVec2> = Default::default();
    let horizon = 2.0 * run.reference.duration() + 1.0;
    let h = o.period / SUBSTEPS as f64;
    let mut prev: Option<ContactForce> = None;
    let mut report = RunReport {
        trial,
        member: member.to_string(),
        reached_goal: false,
        succeeded: false,
        time_s: 0.0,
        max_theta_error_rad: 0.0,
        max_phase_error_rad_s: 0.0,
        max_slip_m: 0.0,
        lifted_off: false,
        min_normal_force_n: f64::INFINITY,
        min_friction_margin: f64::INFINITY,
        start,
        ended: String::new(),
        samples: Vec::new(),
    };
    let pivot_start = pivot_x(body, &state);
    // The touching corner's offset along the palm from the palm's origin, while it sticks.
    let mut anchor: Option<(usize, f64)> = None;
    let mut palm_accel = DVec2::ZERO;
    let mut integral = 0.0;
    let mut t = 0.0;
    let mut last = ContactForce {
        force: DVec2::ZERO,
        mode: Mode::Stick,
        friction_margin: 1.0,
        slip_speed: 0.0,
        lever: DVec2::ZERO,
        corner: 0,
    };
    let mut steps = 0usize;
    loop {
        let (theta, theta_dot) = (state.angle, state.spin);
        let theta_plan = run.reference.theta_at(t);
        report.max_theta_error_rad = report.max_theta_error_rad.max((theta - theta_plan).abs());
        let (v_plan, _) = run.reference.at_theta(theta);
        report.max_phase_error_rad_s = report.max_phase_error_rad_s.max((theta_dot - v_plan).abs());
        // The pivot's travel along the palm from the palm point it started on (which moves with
        // the palm from x = 0).
        let slip = (pivot_x(body, &state) - pivot_start) - palm_pos.x;
        report.max_slip_m = report.max_slip_m.max(slip.abs());
        report.samples.push(Sample {
            t,
            theta,
            theta_dot,
            theta_plan,
            palm: palm_pos,
            palm_accel,
            normal_force_n: if last.mode == Mode::Separated {
                0.0
            } else {
                last.force.y
            },
            friction_margin: last.friction_margin,
            mode: last.mode,
        });
        let in_goal = theta >= goal.theta_min
            && theta_dot >= goal.theta_dot[0]
            && theta_dot <= goal.theta_dot[1];
        let ended = if in_goal {
            report.reached_goal = true;
            Some("entered the goal set".to_string())
        } else if report.lifted_off {
            Some(format!("the block left the palm at t = {t:.4} s"))
        } else if report.max_slip_m > 1e-3 {
            Some(format!("the pivot slid more than 1 mm by t = {t:.4} s"))
        } else if !(-0.05..=std::f64::consts::PI - 0.05).contains(&theta) {
            Some(format!(
                "the block fell over (θ = {theta:.3} rad) at t = {t:.4} s"
            ))
        } else if theta < 1e-9 && theta_dot <= 0.0 && t > 0.5 * horizon {
            Some(format!("the block lies flat again at t = {t:.4} s"))
        } else if t >= horizon {
            Some(format!(
                "the goal was not reached within {horizon:.3} s (θ = {theta:.4} rad, θ̇ = {theta_dot:.4} rad/s)"
            ))
        } else {
            None
        };
        if let Some(why) = ended {
            report.time_s = t;
            report.ended = why;
            break;
        }
        // Measure (delayed, noisy), command, hold.
        history.push_back([theta, theta_dot]);
        if history.len() > delay_periods + 1 {
            history.pop_front();
        }
        let measured = history[0];
        let noisy = [
            measured[0] + o.noise[0] * noise.normal(),
            measured[1] + o.noise[1] * noise.normal(),
        ];
        // The controller knows its delay and the commands it has sent since the measurement.
        let [mt, mv] = law::predict(run.control_model, noisy, sent.iter().copied(), o.period);
        if let Some(a) = law::command(run, t, mt, mv, &mut integral) {
            palm_accel = a;
        }
        if delay_periods > 0 {
            sent.push_back(palm_accel);
            if sent.len() > delay_periods {
                sent.pop_front();
            }
        }
        for _ in 0..SUBSTEPS {
            let (p0, v0, a) = (palm_pos, palm_vel, palm_accel);
            let palm_at = |tau: f64| PalmState {
                position: p0 + tau * v0 + (0.5 * tau * tau) * a,
                velocity: v0 + tau * a,
                accel: a,
            };
            let (next, c) = physics::step_with_palm(body, h, palm_at, &state, prev.as_ref());
            let palm = palm_at(h);
            palm_pos = palm.position;
            palm_vel = palm.velocity;
            state = next;
            if (c.mode == Mode::Separated || c.force.y < 0.0) && state.angle > 1e-6 {
                report.lifted_off = true;
            } else if c.mode != Mode::Separated {
                report.min_normal_force_n = report.min_normal_force_n.min(c.force.y);
                report.min_friction_margin = report.min_friction_margin.min(c.friction_margin);
                anchor = hold_contact(body, &mut state, &palm, &c, anchor);
            }
            last = c;
            prev = Some(c);
            if report.lifted_off || !(state.spin.abs() < 1e3 && state.centre.is_finite()) {
                break;
            }
        }
        if !(state.spin.abs() < 1e3 && state.centre.is_finite()) {
            report.lifted_off = true;
            report.time_s = t;
            report.ended = format!("the contact lost hold and the body spun off at t = {t:.4} s");
            break;
        }
        steps += 1;
        t = steps as f64 * o.period;
    }
    if !report.min_normal_force_n.is_finite() {
        report.min_normal_force_n = 0.0;
    }
    if !report.min_friction_margin.is_finite() {
        report.min_friction_margin = 0.0;
    }
    report.succeeded =
        report.reached_goal && !report.lifted_off && report.max_slip_m <= SLIP_TOLERANCE_M;
    report
}

/// Holds the contact that the step's law kept: RK4 integrates the body and the palm separately,
/// so a corner that sticks (or slides) drifts off the palm line by the integrator's error, about
/// 1e-7 m in 0.1 s, enough for the contact law to call it separated. The corner is put back on the
/// palm (height and vertical velocity), and while it sticks, back on the palm point it stuck to
/// (position and velocity along the palm), by moving the centre of mass; the corrections are of
/// the integrator's size and change neither the angle nor the spin. Returns the sticking corner
/// and its offset from the palm's origin (None while it slides).
pub(crate) fn hold_contact(
    body: &Body,
    state: &mut BodyState,
    palm: &PalmState,
    c: &ContactForce,
    anchor: Option<(usize, f64)>,
) -> Option<(usize, f64)> {
    let rho = physics::rotate(state.angle, body.corners()[c.corner]);
    let corner = state.centre + rho;
    let corner_vel = state.velocity + state.spin * DVec2::new(-rho.y, rho.x);
    let gap = corner.y - palm.position.y;
    if gap.abs() < 1e-5 {
        state.centre.y -= gap;
        state.velocity.y += palm.velocity.y - corner_vel.y;
    }
    if c.mode != Mode::Stick {
        return None;
    }
    let offset = match anchor {
        Some((k, offset)) if k == c.corner => offset,
        _ => corner.x - palm.position.x,
    };
    state.centre.x += palm.position.x + offset - corner.x;
    state.velocity.x += palm.velocity.x - corner_vel.x;
    Some((c.corner, offset))
}

/// The x of the tipping corner (the pivot), m.
fn pivot_x(body: &Body, state: &BodyState) -> f64 {
    state.centre.x + physics::rotate(state.angle, body.corners()[0]).x
}

/// How fast errors grow along a palm motion replayed open loop: two replays of `member` from its
/// plan's start, one with θ̇ raised by `1e-6` rad/s; the slope of `ln |δθ(t)|` over the second half
/// of the plan (least squares), 1/s, and `|δθ|` at the end, rad. `None` when the replay is too
/// short to fit.
pub fn growth_rate(
    body: &Body,
    member: &crate::model::tipping::family::Member,
) -> Option<(f64, f64)> {
    const KICK: f64 = 1e-6;
    let base = physics::plan_state(body, member, 0);
    let k0 = &member.knots[0];
    let kicked = physics::on_pivot(body, k0.pivot, k0.pivot_vel, k0.theta, k0.theta_dot + KICK);
    let a = physics::simulate(body, member, base);
    let b = physics::simulate(body, member, kicked);
    let times: Vec<f64> = member
        .knots
        .windows(2)
        .filter(|w| w[1].t != w[0].t)
        .map(|w| w[1].t)
        .collect();
    let end = *times.last()?;
    let points: Vec<(f64, f64)> = times
        .iter()
        .zip(a.iter().zip(&b))
        .filter(|(t, _)| **t >= 0.5 * end)
        .filter_map(|(t, (x, y))| {
            let d = (x.0.angle - y.0.angle).abs();
            (d > 0.0).then(|| (*t, d.ln()))
        })
        .collect();
    if points.len() < 8 {
        return None;
    }
    let n = points.len() as f64;
    let (mt, my) = points
        .iter()
        .fold((0.0, 0.0), |(s, r), p| (s + p.0 / n, r + p.1 / n));
    let (sxy, sxx) = points.iter().fold((0.0, 0.0), |(a, b), p| {
        (a + (p.0 - mt) * (p.1 - my), b + (p.0 - mt) * (p.0 - mt))
    });
    let last = (a.last()?.0.angle - b.last()?.0.angle).abs();
    (sxx > 0.0).then(|| (sxy / sxx, last))
}
