//! Closed-loop execution: the independent rigid body of [`physics`], integrated without restarts,
//! with the palm commanded every control period (a zero-order hold) from the *measured* block state
//! by a feedback law. Where the physics check replays a plan in windows that restart from it, this
//! is what a robot does: it measures, commands, and lives with what follows.
//!
//! One control period, at the measured `(θ, θ̇)` (delayed and noisy as asked):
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

use crate::model::tipping::family::{beta_at, least_norm_beta, Schedule};
use crate::model::tipping::physics::{self, Body, BodyState, ContactForce, Mode, PalmState};
use crate::model::tipping::plan::Plan;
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

/// The plan as a curve in the phase plane: `θ̇_p(θ)` and `θ̈_p(θ)` by θ, and `θ_p(t)` by time.
#[derive(Clone, Debug)]
pub struct Reference {
    /// `(θ, θ̇, θ̈ of the segment that starts here)`, θ strictly increasing.
    by_theta: Vec<[f64; 3]>,
    /// Past the plan's end: the goal's θ̇ window `[lo, hi]`, a quarter of its width inside.
    past_end: [f64; 2],
    /// `(t, θ)`, t increasing.
    by_time: Vec<[f64; 2]>,
}

impl Reference {
    /// The reference of a plan whose θ does not decrease (every plan from rest towards standing),
    /// into the goal window `goal_theta_dot` (rad/s).
    pub fn new(plan: &Plan, goal_theta_dot: [f64; 2]) -> Reference {
        let mut by_theta: Vec<[f64; 3]> = Vec::with_capacity(plan.points.len());
        for (k, p) in plan.points.iter().enumerate() {
            let theta_ddot = if p.theta_ddot.is_nan() && k > 0 {
                plan.points[k - 1].theta_ddot
            } else {
                p.theta_ddot
            };
            match by_theta.last_mut() {
                Some(last) if p.theta <= last[0] => last[2] = theta_ddot,
                _ => by_theta.push([p.theta, p.theta_dot, theta_ddot]),
            }
        }
        let by_time = plan.points.iter().map(|p| [p.t, p.theta]).collect();
        let [g0, g1] = goal_theta_dot;
        let inset = 0.25 * (g1 - g0);
        Reference {
            by_theta,
            by_time,
            past_end: [g0 + inset, g1 - inset],
        }
    }

    /// `(θ̇_p, θ̈_p)` at θ: θ̇ linear between samples, θ̈ of the segment; held past the ends.
    pub fn at_theta(&self, theta: f64) -> (f64, f64) {
        let r = &self.by_theta;
        let k = r.partition_point(|p| p[0] <= theta);
        if k == 0 {
            return (r[0][1], r[0][2]);
        }
        if k == r.len() {
            let [lo, hi] = self.past_end;
            return (r[k - 1][1].clamp(lo, hi), 0.0);
        }
        let (a, b) = (r[k - 1], r[k]);
        let f = (theta - a[0]) / (b[0] - a[0]);
        (a[1] + f * (b[1] - a[1]), a[2])
    }

    /// `θ_p(t)`, held at the end.
    pub fn theta_at(&self, t: f64) -> f64 {
        let r = &self.by_time;
        let k = r.partition_point(|p| p[0] <= t);
        if k == 0 {
            return r[0][1];
        }
        if k == r.len() {
            return r[k - 1][1];
        }
        let (a, b) = (r[k - 1], r[k]);
        if b[0] <= a[0] {
            return b[1];
        }
        a[1] + (t - a[0]) / (b[0] - a[0]) * (b[1] - a[1])
    }

    /// The plan's duration, s.
    pub fn duration(&self) -> f64 {
        self.by_time.last().map_or(0.0, |p| p[0])
    }
}

/// A feedback law: the θ̈ it chooses at a measured `(θ, θ̇)` within `[lo, hi]`, to be held for
/// one period `h`.
pub enum Law<'a> {
    /// [`Controller::Track`] with its gain, 1/s.
    Track(&'a Reference, f64),
    /// [`Controller::Policy`]: θ̈ at a state, `None` where the solve has no control.
    Policy(&'a (dyn Fn(f64, f64) -> Option<f64> + Sync)),
}

impl Law<'_> {
    /// The θ̈ to hold for `h` seconds from `(θ, θ̇)`, within `[lo, hi]` (rad/s²).
    ///
    /// Tracking is the sampled form of `ė = −k e` for the velocity error `e = θ̇ − θ̇_p(θ)`: the
    /// constant θ̈ = a over the period that makes the error at its end `e · e^{−k h}`,
    /// `θ̇ + a h − θ̇_p(θ + θ̇ h + ½ a h²) = e e^{−k h}`, found by bisection on `[lo, hi]` (or the
    /// end nearer to it). At the plan's switch, where `θ̇_p(θ)` turns a corner, this holds the mix
    /// of U and L that lands on the braking curve, where a law evaluated at the period's start
    /// would hold U for a whole period too long, (U − L) h off the curve.
    ///
    /// `integral` is `∫ e dt` so far (rad): the law is a PI, `ė = −k e − (k²/4) ∫ e`, critically
    /// damped, whose integral removes what a constant θ̈ over the period does not model (the
    /// block is an inverted pendulum: under a held palm its θ̈ grows through the period) and a
    /// model's error; the caller adds to it only while θ̈ is not clipped (no wind-up).
    pub fn theta_ddot(
        &self,
        state: [f64; 2],
        bounds: [f64; 2],
        h: f64,
        integral: f64,
    ) -> Option<f64> {
        let ([theta, theta_dot], [lo, hi]) = (state, bounds);
        match self {
            // The plan never turns back (θ̇_p >= 0), so a block that does is below the curve, where
            // U is the way back to it (measured against the curve, a block falling back near rest
            // would seem to approach it: θ̇_p(θ) falls steeply towards θ = 0).
            Law::Track(..) if theta_dot < 0.0 => Some(hi),
            Law::Track(reference, gain) => {
                let (v, _) = reference.at_theta(theta);
                let target =
                    (theta_dot - v) * (-gain * h).exp() - 0.25 * gain * gain * h * integral;
                let miss = |a: f64| {
                    let end = theta + theta_dot * h + 0.5 * a * h * h;
                    theta_dot + a * h - reference.at_theta(end).0 - target
                };
                if miss(lo) >= 0.0 {
                    return Some(lo);
                }
                if miss(hi) <= 0.0 {
                    return Some(hi);
                }
                let (mut a, mut b) = (lo, hi);
                for _ in 0..48 {
                    let m = 0.5 * (a + b);
                    if miss(m) < 0.0 {
                        a = m;
                    } else {
                        b = m;
                    }
                }
                Some(0.5 * (a + b))
            }
            Law::Policy(f) => f(theta, theta_dot).map(|a| a.clamp(lo, hi)),
        }
    }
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

/// The palm acceleration the controller commands at a measured state at time `t`, m/s².
/// How many steps a command may take from the law's θ̈ and the member's β towards the middle of
/// the cone and of β's interval, to find a command that holds over the whole period.
pub const STEPS_TO_SAFETY: usize = 8;

/// Whether the palm acceleration `accel` keeps the contact force of the block at `(θ, θ̇)` inside
/// the model's friction cone and above its least normal force (the palm's own bounds are the
/// command's, not the state's).
fn holds(model: &TippingModel, accel: DVec2, [theta, theta_dot]: [f64; 2]) -> bool {
    let frame = model.frame(theta);
    let s = accel - (theta_dot * theta_dot * model.half_diag) * frame.radial
        + DVec2::new(0.0, model.gravity);
    let force = model.force_per_mass(&frame, s);
    force.y >= model.min_normal_accel && force.x.abs() <= model.friction * force.y
}

/// The phase error `e = θ̇ − θ̇_p(θ)` is added to `integral` (times the period) when the chosen
/// θ̈ is not on a bound of the cone.
fn command(run: &Run, t: f64, theta: f64, theta_dot: f64, integral: &mut f64) -> Option<DVec2> {
    let bounds = run
        .control_model
        .bounds(theta, theta_dot)
        .or_else(|| run.plan_model.bounds(theta, theta_dot))?;
    let h = run.options.period;
    let theta_ddot = run.law.theta_ddot(
        [theta, theta_dot],
        [bounds.lower, bounds.upper],
        h,
        *integral,
    )?;
    if theta_ddot > bounds.lower && theta_ddot < bounds.upper {
        *integral += (theta_dot - run.reference.at_theta(theta).0) * h;
    }
    // The command is made for the state half a period ahead: the palm's acceleration is held
    // while the block moves, and made for the middle of the period it is off by ±h/2 at the ends
    // rather than by h at the end (the block's θ̈ under a held palm drifts through the period,
    // and near a cone's edge that drift is what breaks rolling).
    let start = [theta, theta_dot];
    let (theta, theta_dot) = (
        theta + 0.5 * h * theta_dot + 0.125 * h * h * theta_ddot,
        theta_dot + 0.5 * h * theta_ddot,
    );
    let cone = run.control_model.bounds(theta, theta_dot);
    let wanted = match cone {
        Some(b) => theta_ddot.clamp(b.lower, b.upper),
        None => theta_ddot,
    };
    // The plan's own θ̈ here: feasible with all the margins (the policy follows no plan: its
    // safety steps go to the middle of the cone alone).
    let planned = match run.law {
        Law::Track(..) => run.reference.at_theta(theta).1,
        Law::Policy(_) => theta_ddot,
    };
    let planned = cone.map_or(planned, |b| planned.clamp(b.lower, b.upper));
    let middle = cone.map_or(planned, |b| 0.5 * (b.lower + b.upper));
    let fraction = match run.schedule {
        Schedule::LeastNorm => None,
        s => Some(
            s.fraction(t + 0.5 * h, run.reference.duration())
                .clamp(0.0, 1.0),
        ),
    };
    // Made for the middle of the period, the command must also hold at its two ends, where the
    // block has moved under it (near a friction edge the contact's load can change by a tenth of
    // μ in a millisecond). If it does not, β is moved towards the middle of its interval in
    // eighths, then θ̈ towards the plan's own θ̈ there, then on towards the middle of the cone,
    // until it does.
    let mut accel = None;
    for k in 0..=3 * STEPS_TO_SAFETY {
        let n = STEPS_TO_SAFETY as f64;
        let step = |from: usize| (k.saturating_sub(from).min(STEPS_TO_SAFETY) as f64) / n;
        let (f, g, m) = (step(0), step(STEPS_TO_SAFETY), step(2 * STEPS_TO_SAFETY));
        let theta_ddot = wanted + g * (planned - wanted) + m * (middle - planned);
        let alpha = theta_ddot / run.control_model.accel_gain();
        let (model, (lo, hi)) = match run.plan_model.beta_interval(theta, theta_dot, alpha) {
            Some(i) => (run.plan_model, i),
            None => match run.control_model.beta_interval(theta, theta_dot, alpha) {
                Some(i) => (run.control_model, i),
                None => continue,
            },
        };
        let beta = match fraction {
            None => {
                let b = least_norm_beta(model, theta, theta_dot, lo, hi);
                b + f * (0.5 * (lo + hi) - b)
            }
            Some(x) => beta_at(lo, hi, x + f * (0.5 - x)),
        };
        let frame = model.frame(theta);
        let a = model.palm_accel(
            &frame,
            theta_dot,
            model.nullspace_point(&frame, alpha, beta),
        );
        let end = [
            start[0] + h * start[1] + 0.5 * h * h * theta_ddot,
            start[1] + h * theta_ddot,
        ];
        accel = Some(a);
        if holds(run.control_model, a, start) && holds(run.control_model, a, end) {
            break;
        }
    }
    let accel = accel?;
    let [a1, a2] = run.scenario.palm.max_accel;
    Some(DVec2::new(accel.x.clamp(-a1, a1), accel.y.clamp(-a2, a2)))
}

/// Executes one member in closed loop from `start`; `trial` picks the noise stream.
pub fn execute(run: &Run, trial: usize, member: &str, start: [f64; 2]) -> RunReport {
    let o = run.options;
    let goal = &run.scenario.goal;
    let body = run.body;
    let mut state = physics::on_pivot(body, DVec2::ZERO, DVec2::ZERO, start[0], start[1]);
    let (mut palm_pos, mut palm_vel) = (DVec2::ZERO, DVec2::ZERO);
    let mut noise = Draws::new(o.seed, 2 * trial as u64 + 1);
    let delay_periods = (o.delay / o.period).round() as usize;
    let mut history: std::collections::VecDeque<[f64; 2]> = Default::default();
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
        let mt = measured[0] + o.noise[0] * noise.normal();
        let mv = measured[1] + o.noise[1] * noise.normal();
        if let Some(a) = command(run, t, mt, mv, &mut integral) {
            palm_accel = a;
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
fn hold_contact(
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

/// The tracking law as a stand-alone controller, for a caller that steps its own simulator or
/// robot (the MuJoCo example): [`Tracker::command`] once a control period.
#[derive(Clone, Debug)]
pub struct Tracker {
    /// The plan's model (all margins).
    pub plan_model: TippingModel,
    /// The controller's model (some margins given back).
    pub control_model: TippingModel,
    /// The planned scenario.
    pub scenario: Scenario,
    /// The plan's curve.
    pub reference: Reference,
    /// The member's β rule.
    pub schedule: Schedule,
    /// The options (period, gain).
    pub options: ExecuteOptions,
    integral: f64,
}

impl Tracker {
    /// A tracker of `reference` for the member whose β follows `schedule`.
    pub fn new(
        plan_model: TippingModel,
        control_model: TippingModel,
        scenario: Scenario,
        reference: Reference,
        schedule: Schedule,
        options: ExecuteOptions,
    ) -> Tracker {
        Tracker {
            plan_model,
            control_model,
            scenario,
            reference,
            schedule,
            options,
            integral: 0.0,
        }
    }

    /// The palm acceleration (m/s²) to hold for the next period, from the block's measured angle
    /// θ (rad) and rate θ̇ (rad/s) at time `t` (s); `None` where no command keeps rolling contact
    /// (hold the last one).
    pub fn command(&mut self, t: f64, theta: f64, theta_dot: f64) -> Option<DVec2> {
        let body = Body::new(&self.scenario);
        let law = Law::Track(&self.reference, self.options.gain);
        let run = Run {
            plan_model: &self.plan_model,
            control_model: &self.control_model,
            scenario: &self.scenario,
            body: &body,
            reference: &self.reference,
            law: &law,
            schedule: &self.schedule,
            options: &self.options,
        };
        command(&run, t, theta, theta_dot, &mut self.integral)
    }
}
