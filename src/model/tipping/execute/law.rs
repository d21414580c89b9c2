//! The tracking law: the plan as a curve in the phase plane ([`Reference`]), the law that
//! chooses θ̈ for a period ([`Law`]), the palm command built from it that must hold over the
//! whole period, and [`Tracker`], the law stepped by a caller (docs/model.md §11).

use super::{ExecuteOptions, Run};
use crate::model::tipping::family::{beta_at, least_norm_beta, Schedule};
use crate::model::tipping::physics::Body;
use crate::model::tipping::plan::Plan;
use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;
use glam::DVec2;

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

    /// `(θ̇_p, θ̈_p)` at θ: θ̇² linear between samples (exact under a constant θ̈, and near rest,
    /// where θ̇ grows as √θ and a θ̇ linear in θ would stand still over a first sample a step
    /// of θ away), θ̈ of the segment; held past the ends.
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
        let x = a[1] * a[1] + f * (b[1] * b[1] - a[1] * a[1]);
        (x.max(0.0).sqrt(), a[2])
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

/// The time-optimal policy of [`Law::Policy`]: `f([θ, θ̇], [lo, hi], h)`.
pub type PolicyFn<'a> = dyn Fn([f64; 2], [f64; 2], f64) -> Option<f64> + Sync + 'a;

/// A feedback law: the θ̈ it chooses at a measured `(θ, θ̇)` within `[lo, hi]`, to be held for
/// one period `h`.
pub enum Law<'a> {
    /// [`super::Controller::Track`] with its gain, 1/s.
    Track(&'a Reference, f64),
    /// [`super::Controller::Policy`]: the θ̈ to hold for a period `h` from a state, within the
    /// bounds given (`f(state, [lo, hi], h)`), `None` where the solve has no control that keeps
    /// the block in its reachable set.
    Policy(&'a PolicyFn<'a>),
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
            // Outside the solve's reachable set every control is lost to the solve; the way back
            // towards it is the hardest brake (moving on) or push (falling back).
            Law::Policy(f) => Some(
                f(state, bounds, h)
                    .map_or(if theta_dot > 0.0 { lo } else { hi }, |a| a.clamp(lo, hi)),
            ),
        }
    }
}

/// How many steps a command may take from the law's θ̈ and the member's β towards the middle of
/// the cone and of β's interval, to find a command that holds over the whole period.
pub const STEPS_TO_SAFETY: usize = 8;

/// Bisections of the last safety step (θ̈ from the plan's towards the middle of the cone): to
/// 1/1024 of the way.
const SAFETY_BISECTIONS: usize = 10;

/// Whether the palm acceleration `accel` keeps the contact force of the block at `(θ, θ̇)` inside
/// the model's friction cone and above its least normal force (the palm's own bounds are the
/// command's, not the state's).
fn holds(model: &TippingModel, accel: DVec2, [theta, theta_dot]: [f64; 2]) -> bool {
    let frame = model.frame(theta);
    // s = q̈ − θ̇² r + (0, g): the palm acceleration plus the shifted box's centre.
    let s = accel + model.box_centre(&frame, theta_dot);
    let force = model.force_per_mass(&frame, s);
    force.y >= model.min_normal_accel && force.x.abs() <= model.friction * force.y
}

/// RK4 steps per period of [`predict`].
const PREDICT_STEPS: usize = 4;

/// The state `(θ, θ̇)` now, predicted from a delayed measurement by rolling the model's block
/// forward under the palm accelerations held since (one per `period`, oldest first): a known
/// measurement delay, compensated as a Smith predictor does. With none sent, the measurement.
pub fn predict(
    model: &TippingModel,
    measured: [f64; 2],
    held: impl Iterator<Item = DVec2>,
    period: f64,
) -> [f64; 2] {
    // θ̈ of the rolling block under palm acceleration `a`: −k ν·s, s = a − θ̇² r + (0, g).
    let theta_ddot = |a: DVec2, [theta, theta_dot]: [f64; 2]| {
        let frame = model.frame(theta);
        model.theta_ddot(&frame, a + model.box_centre(&frame, theta_dot))
    };
    let h = period / PREDICT_STEPS as f64;
    let mut x = measured;
    for a in held {
        for _ in 0..PREDICT_STEPS {
            let f = |y: [f64; 2]| [y[1], theta_ddot(a, y)];
            let add = |y: [f64; 2], k: [f64; 2], c: f64| [y[0] + c * k[0], y[1] + c * k[1]];
            let k1 = f(x);
            let k2 = f(add(x, k1, 0.5 * h));
            let k3 = f(add(x, k2, 0.5 * h));
            let k4 = f(add(x, k3, h));
            x = [
                x[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
                x[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            ];
        }
    }
    x
}

/// The palm acceleration (m/s²) the controller commands at a measured state at time `t`.
/// The phase error `e = θ̇ − θ̇_p(θ)` is added to `integral` (times the period) when the chosen
/// θ̈ is not on a bound of the cone.
pub(super) fn command(
    run: &Run,
    t: f64,
    theta: f64,
    theta_dot: f64,
    integral: &mut f64,
) -> Option<DVec2> {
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
    // The plan's own θ̈ here: feasible with all the margins (the policy follows no plan: its own
    // θ̈ within the cone of all the margins, the solve's, exact in f64 where the grid's is not).
    let planned = match run.law {
        Law::Track(..) => run.reference.at_theta(theta).1,
        Law::Policy(_) => run
            .plan_model
            .bounds(theta, theta_dot)
            .map_or(theta_ddot, |b| theta_ddot.clamp(b.lower, b.upper)),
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
    // eighths, then θ̈ towards the plan's own θ̈ there, then on towards the middle of the cone:
    // tracking in eighths too (a tracked block that gives up an eighth while accelerating lags
    // the plan, which its braking then has room for), the policy by as little as holds
    // (bisection: it chooses again from the value every period, and an eighth of the cone given
    // up while braking at the cone's edge leaves the block too fast to stop).
    // The palm acceleration of a command at `(f, g, m)`, and whether it holds.
    let candidate = |f: f64, g: f64, m: f64| -> Option<(DVec2, bool)> {
        let theta_ddot = wanted + g * (planned - wanted) + m * (middle - planned);
        let alpha = theta_ddot / run.control_model.accel_gain();
        let (model, (lo, hi)) = match run.plan_model.beta_interval(theta, theta_dot, alpha) {
            Some(i) => (run.plan_model, i),
            None => run
                .control_model
                .beta_interval(theta, theta_dot, alpha)
                .map(|i| (run.control_model, i))?,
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
        Some((
            a,
            holds(run.control_model, a, start) && holds(run.control_model, a, end),
        ))
    };
    let eighths = match run.law {
        Law::Track(..) => 3,
        Law::Policy(_) => 2,
    };
    let accel = back_off(candidate, eighths)?;
    let [a1, a2] = run.scenario.palm.max_accel;
    Some(DVec2::new(accel.x.clamp(-a1, a1), accel.y.clamp(-a2, a2)))
}

/// The first command of `candidate(f, g, m)` that holds, backing off from `(0, 0, 0)` in
/// eighths (`f`: β towards the middle of its interval, then `g`: θ̈ towards the plan's, then
/// `m`: on towards the middle of the cone), the first `eighths` of the three in turn; where none
/// holds, the least `m` in (0, 1] that does, by bisection, else the last command tried.
fn back_off(
    candidate: impl Fn(f64, f64, f64) -> Option<(DVec2, bool)>,
    eighths: usize,
) -> Option<DVec2> {
    let (mut accel, mut safe) = (None, false);
    let n = STEPS_TO_SAFETY as f64;
    for k in 0..=eighths * STEPS_TO_SAFETY {
        let step = |from: usize| (k.saturating_sub(from).min(STEPS_TO_SAFETY) as f64) / n;
        let (f, g, m) = (step(0), step(STEPS_TO_SAFETY), step(2 * STEPS_TO_SAFETY));
        if let Some((a, ok)) = candidate(f, g, m) {
            (accel, safe) = (Some(a), ok);
            if ok {
                break;
            }
        }
    }
    if !safe {
        // The least step towards the middle that holds: m in (0, 1], by bisection.
        let (mut fails, mut works) = (0.0, 1.0);
        match candidate(1.0, 1.0, works) {
            Some((a, true)) => accel = Some(a),
            Some((a, false)) => {
                accel = Some(a);
                works = f64::NAN;
            }
            None => works = f64::NAN,
        }
        for _ in 0..SAFETY_BISECTIONS {
            if works.is_nan() {
                break;
            }
            let m = 0.5 * (fails + works);
            match candidate(1.0, 1.0, m) {
                Some((a, true)) => {
                    accel = Some(a);
                    works = m;
                }
                _ => fails = m,
            }
        }
    }
    accel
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

    /// Forgets the law's integral (a new start, as after the joysticks).
    pub fn reset(&mut self) {
        self.integral = 0.0;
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
