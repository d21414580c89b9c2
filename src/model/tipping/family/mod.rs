//! The nullspace family, the paper's Sec. IV.C: along a plan `α(t)` is fixed (it sets θ̈) and the
//! nullspace coordinate `β(t)` may take any value in an interval; each schedule of `β` is one palm
//! motion, and all of them give the same `θ(t)`.
//!
//! A member's palm acceleration at each plan sample is `q̈ = s + θ̇² r − (0, g)` with
//! `s = α â + β r̂` ([`TippingModel::palm_accel`]); between samples it is linear in time, and
//! the palm's velocity and position are its exact integrals. That piecewise-linear acceleration is
//! exactly what the physics check replays.

use crate::model::tipping::plan::{Plan, PlanPoint};
use crate::model::TippingModel;
use glam::DVec2;

/// How far inside each end of β's interval the fractions 0 and 1 sit, as a fraction of its
/// width: at the ends themselves the normal force (or the friction margin) is exactly zero, and
/// the integration error of the physics check alone would lose contact there.
pub const BETA_EDGE: f64 = 0.02;

/// β for a fraction of its interval `[lo, hi]`: 0 and 1 are [`BETA_EDGE`] of the width inside
/// the ends, ½ is the middle; fractions outside [0, 1] leave the interval.
pub fn beta_at(lo: f64, hi: f64, fraction: f64) -> f64 {
    lo + (BETA_EDGE + fraction * (1.0 - 2.0 * BETA_EDGE)) * (hi - lo)
}

/// The β (m/s²) of least palm acceleration `|q̈|` at `(θ, θ̇)`, kept within the fractions 0 and
/// 1 of `[lo, hi]` ([`beta_at`]; a one-point interval gives its point).
///
/// `q̈ = s + θ̇² d r̂ − (0, g)` with `s = −α ν + β r̂` and `ν ⟂ r̂`: β moves `q̈` along `r̂` only,
/// so `|q̈|` is least where its `r̂` component `β + θ̇² d − g r̂_y` vanishes, clipped to the
/// interval (the norm is convex in β).
pub fn least_norm_beta(model: &TippingModel, theta: f64, theta_dot: f64, lo: f64, hi: f64) -> f64 {
    let radial = model.frame(theta).radial;
    let best = model.gravity * radial.y - theta_dot * theta_dot * model.half_diag;
    best.clamp(beta_at(lo, hi, 0.0), beta_at(lo, hi, 1.0))
}

/// The palm acceleration `(q̈1, q̈2)` (m/s²) that gives `θ̈` (rad/s²) at `(θ, θ̇)` with the
/// least-norm β ([`least_norm_beta`]): what policy_palm.npy holds for the policy's θ̈. A θ̈ a
/// hair outside `[L, U]` (f32 rounding of the DP) is clipped into it, as along a plan
/// ([`nullspace_at`]). `None` where the state is infeasible or θ̈ is not a number.
pub fn palm_command(
    model: &TippingModel,
    theta: f64,
    theta_dot: f64,
    theta_ddot: f64,
) -> Option<DVec2> {
    if !theta_ddot.is_finite() {
        return None;
    }
    let p = PlanPoint {
        t: 0.0,
        theta,
        theta_dot,
        theta_ddot,
    };
    let (alpha, lo, hi) = nullspace_at(model, &p);
    if !(lo.is_finite() && hi.is_finite()) {
        return None;
    }
    let beta = least_norm_beta(model, theta, theta_dot, lo, hi);
    let frame = model.frame(theta);
    Some(model.palm_accel(
        &frame,
        theta_dot,
        model.nullspace_point(&frame, alpha, beta),
    ))
}

/// How a member places `β` inside its interval: `β = beta_at(β_min, β_max, fraction)`, or by a
/// rule of the state.
#[derive(Clone, Debug, PartialEq)]
pub enum Schedule {
    /// The palm acceleration of least norm at every sample ([`least_norm_beta`]): the choice
    /// policy_palm.npy makes at every node.
    LeastNorm,
    /// The same fraction throughout. Fractions outside [0, 1] leave the interval on purpose (the
    /// physics check must then fail); the command line only accepts [0, 1].
    Constant(f64),
    /// A smooth sweep across the interval, `½ − ½ cos(2π cycles t / T)`: from 0 to 1 and back.
    Sweep {
        /// Full sweeps over the plan.
        cycles: f64,
    },
    /// A user's schedule: `(t s, fraction)` rows, sorted by time, linearly interpolated and held
    /// at the ends.
    Table(Vec<(f64, f64)>),
}

impl Schedule {
    /// The fraction at time `t` of a plan lasting `duration` seconds.
    /// ([`Schedule::LeastNorm`] has no fraction of time: NaN.)
    pub fn fraction(&self, t: f64, duration: f64) -> f64 {
        match self {
            Schedule::LeastNorm => f64::NAN,
            Schedule::Constant(f) => *f,
            Schedule::Sweep { cycles } => {
                0.5 - 0.5 * (std::f64::consts::TAU * cycles * t / duration.max(1e-12)).cos()
            }
            Schedule::Table(rows) => {
                let k = rows.partition_point(|r| r.0 <= t);
                if k == 0 {
                    rows.first().map_or(0.5, |r| r.1)
                } else if k == rows.len() {
                    rows[k - 1].1
                } else {
                    let (a, b) = (rows[k - 1], rows[k]);
                    a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0)
                }
            }
        }
    }

    /// A short label for legends and CSV member names.
    pub fn label(&self) -> String {
        match self {
            Schedule::LeastNorm => "least palm acceleration".into(),
            Schedule::Constant(f) => format!("β fraction {}", crate::text::short(*f)),
            Schedule::Sweep { cycles } => {
                format!("β sweep ×{}", crate::text::short(*cycles))
            }
            Schedule::Table(_) => "β from schedule file".into(),
        }
    }
}

/// The default family of `n` members: constant fractions spread over [0, 1] (half of them,
/// rounded up), then sweeps of 1, 2, ... cycles.
pub fn default_schedules(n: usize) -> Vec<Schedule> {
    let constants = n.div_ceil(2);
    let mut out: Vec<Schedule> = (0..constants)
        .map(|k| {
            Schedule::Constant(if constants == 1 {
                0.5
            } else {
                k as f64 / (constants - 1) as f64
            })
        })
        .collect();
    out.extend((1..=n - constants).map(|c| Schedule::Sweep { cycles: c as f64 }));
    out
}

/// α and the β interval along a plan sample: `(α, β_min, β_max)` in m/s². A θ̈ a hair outside
/// `[L, U]` (the end of a step of the DP's piecewise-constant control) is clipped into it; the
/// physics check sees any difference that makes. NaN where the state is infeasible.
pub fn nullspace_at(model: &TippingModel, p: &PlanPoint) -> (f64, f64, f64) {
    let gain = model.accel_gain();
    let alpha = p.theta_ddot / gain;
    if let Some((lo, hi)) = model.beta_interval(p.theta, p.theta_dot, alpha) {
        return (alpha, lo, hi);
    }
    let Some(b) = model.bounds(p.theta, p.theta_dot) else {
        return (alpha, f64::NAN, f64::NAN);
    };
    let alpha = p.theta_ddot.clamp(b.lower, b.upper) / gain;
    match model.beta_interval(p.theta, p.theta_dot, alpha) {
        Some((lo, hi)) => (alpha, lo, hi),
        None => (alpha, f64::NAN, f64::NAN),
    }
}

/// One palm-motion knot of a member.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Knot {
    /// s.
    pub t: f64,
    /// The plan's θ (rad) and θ̇ (rad/s) here.
    pub theta: f64,
    /// rad/s.
    pub theta_dot: f64,
    /// β (m/s²) and its interval.
    pub beta: f64,
    /// m/s².
    pub beta_min: f64,
    /// m/s².
    pub beta_max: f64,
    /// The pivot (the block's touching vertex), m, m/s, m/s².
    pub pivot: DVec2,
    /// m/s.
    pub pivot_vel: DVec2,
    /// m/s².
    pub pivot_acc: DVec2,
    /// The palm point the pivot started on, m, m/s, m/s² (the pivot itself while rolling).
    pub palm: DVec2,
    /// m/s.
    pub palm_vel: DVec2,
    /// m/s².
    pub palm_acc: DVec2,
    /// The pivot's velocity along the palm relative to it, m/s (0 while rolling).
    pub slip_vel: f64,
}

impl Knot {
    /// The block's centre of mass, m.
    pub fn centre(&self, model: &TippingModel) -> DVec2 {
        self.pivot + model.half_diag * model.frame(self.theta).radial
    }
}

/// One palm motion of the family.
#[derive(Clone, Debug, PartialEq)]
pub struct Member {
    /// A label.
    pub name: String,
    /// Knots at the plan's samples (acceleration linear between them).
    pub knots: Vec<Knot>,
}

/// Integrates a piecewise-linear acceleration exactly: `(position, velocity)` at `t0 + d`.
pub fn integrate_linear(p: DVec2, v: DVec2, a0: DVec2, a1: DVec2, d: f64) -> (DVec2, DVec2) {
    (
        p + d * v + (d * d / 6.0) * (2.0 * a0 + a1),
        v + (0.5 * d) * (a0 + a1),
    )
}

/// The member of `plan` with β placed by `schedule`; pivot and palm start at the origin, at rest.
pub fn member(model: &TippingModel, plan: &Plan, schedule: &Schedule, name: &str) -> Member {
    let duration = plan.duration();
    member_with(model, plan, name, |p, lo, hi| match schedule {
        Schedule::LeastNorm => least_norm_beta(model, p.theta, p.theta_dot, lo, hi),
        _ => beta_at(lo, hi, schedule.fraction(p.t, duration)),
    })
}

/// The palm acceleration at a plan sample with β = `beta(β_min, β_max)`, and `[β, β_min, β_max]`
/// (m/s²): a member's knot ([`nullspace_at`], then `q̈ = s + θ̇² r − (0, g)`).
pub fn knot_accel(
    model: &TippingModel,
    p: &PlanPoint,
    beta: impl FnOnce(f64, f64) -> f64,
) -> (DVec2, [f64; 3]) {
    let (alpha, lo, hi) = nullspace_at(model, p);
    let beta = beta(lo, hi);
    let frame = model.frame(p.theta);
    let s = model.nullspace_point(&frame, alpha, beta);
    (model.palm_accel(&frame, p.theta_dot, s), [beta, lo, hi])
}

/// The member of `plan` with β = `beta(sample, β_min, β_max)` at each sample.
pub fn member_with(
    model: &TippingModel,
    plan: &Plan,
    name: &str,
    beta: impl Fn(&PlanPoint, f64, f64) -> f64,
) -> Member {
    let mut knots: Vec<Knot> = Vec::with_capacity(plan.points.len());
    for (k, p) in plan.points.iter().enumerate() {
        // A sample without θ̈ of its own ends the previous segment.
        let p = if p.theta_ddot.is_nan() && k > 0 {
            PlanPoint {
                theta_ddot: plan.points[k - 1].theta_ddot,
                ..*p
            }
        } else {
            *p
        };
        let (acc, [beta, lo, hi]) = knot_accel(model, &p, |lo, hi| beta(&p, lo, hi));
        let (pos, vel) = match knots.last() {
            None => (DVec2::ZERO, DVec2::ZERO),
            Some(prev) => integrate_linear(
                prev.pivot,
                prev.pivot_vel,
                prev.pivot_acc,
                acc,
                p.t - prev.t,
            ),
        };
        knots.push(Knot {
            t: p.t,
            theta: p.theta,
            theta_dot: p.theta_dot,
            beta,
            beta_min: lo,
            beta_max: hi,
            pivot: pos,
            pivot_vel: vel,
            pivot_acc: acc,
            palm: pos,
            palm_vel: vel,
            palm_acc: acc,
            slip_vel: 0.0,
        });
    }
    Member {
        name: name.to_string(),
        knots,
    }
}

/// Pieces of the near-home schedule ([`near_home_schedule`]).
pub const NEAR_HOME_PIECES: usize = 64;

/// The mean squared distance of a member's palm from where it starts, m², over the plan's time
/// (trapezoidal in time): what [`near_home_schedule`] minimises.
pub fn mean_square_travel(member: &Member) -> f64 {
    let k = &member.knots;
    let duration = k.last().map_or(0.0, |e| e.t) - k.first().map_or(0.0, |s| s.t);
    if duration <= 0.0 {
        return 0.0;
    }
    let home = k[0].palm;
    let sum: f64 = k
        .windows(2)
        .map(|w| {
            0.5 * (w[1].t - w[0].t)
                * ((w[0].palm - home).length_squared() + (w[1].palm - home).length_squared())
        })
        .sum();
    sum / duration
}

/// The schedule that keeps the palm nearest home: of the β fractions piecewise linear in time
/// over [`NEAR_HOME_PIECES`] equal pieces (each in [0, 1]), the one whose palm has the least
/// [`mean_square_travel`].
///
/// β is linear in its fraction and the palm's position is linear in β (double integration of
/// `q̈ = −α ν + β r̂ + θ̇² d r̂ − (0, g)`), so the palm's path is `p0 + G f` for the knot fractions
/// `f`; the columns of `G` are members of unit fractions. The problem is a 65-variable
/// least-squares in a box, solved by projected coordinate descent on the normal equations to a
/// relative change of 1e-12 (it is convex: the constant fractions are among its candidates, so
/// the result is never worse than any of them).
pub fn near_home_schedule(model: &TippingModel, plan: &Plan) -> Schedule {
    let duration = plan.duration();
    let n = NEAR_HOME_PIECES + 1;
    let times: Vec<f64> = (0..n)
        .map(|k| duration * k as f64 / NEAR_HOME_PIECES as f64)
        .collect();
    let table = |f: &[f64]| Schedule::Table(times.iter().copied().zip(f.iter().copied()).collect());
    if duration <= 0.0 {
        return table(&vec![0.5; n]);
    }
    // The path at fractions f, as the stacked offsets from home, weighted by sqrt of the
    // trapezoid's time weights so that a plain sum of squares is the mean square travel.
    let path = |f: &[f64]| -> Vec<f64> {
        let m = member(model, plan, &table(f), "");
        let k = &m.knots;
        let mut out = Vec::with_capacity(2 * k.len());
        for (i, knot) in k.iter().enumerate() {
            let dt_left = if i > 0 { knot.t - k[i - 1].t } else { 0.0 };
            let dt_right = if i + 1 < k.len() {
                k[i + 1].t - knot.t
            } else {
                0.0
            };
            let w = (0.5 * (dt_left + dt_right) / duration).sqrt();
            let d = knot.palm - k[0].palm;
            out.push(w * d.x);
            out.push(w * d.y);
        }
        out
    };
    let zero = vec![0.0; n];
    let p0 = path(&zero);
    let columns: Vec<Vec<f64>> = (0..n)
        .map(|c| {
            let mut unit = zero.clone();
            unit[c] = 1.0;
            path(&unit).iter().zip(&p0).map(|(a, b)| a - b).collect()
        })
        .collect();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let gram: Vec<Vec<f64>> = columns
        .iter()
        .map(|a| columns.iter().map(|b| dot(a, b)).collect())
        .collect();
    let linear: Vec<f64> = columns.iter().map(|a| dot(a, &p0)).collect();
    // Minimise ½ fᵀ H f + cᵀ f over the box [0, 1]ⁿ, from the best constant fraction (exact
    // along the all-ones direction), so that the descent, which never goes uphill, ends at
    // least as near home as every constant member.
    let ones_h: f64 = gram.iter().map(|row| row.iter().sum::<f64>()).sum();
    let ones_c: f64 = linear.iter().sum();
    let start = if ones_h > 0.0 {
        (-ones_c / ones_h).clamp(0.0, 1.0)
    } else {
        0.5
    };
    let mut f = vec![start; n];
    for _ in 0..20_000 {
        let mut change: f64 = 0.0;
        for c in 0..n {
            if gram[c][c] <= 0.0 {
                continue;
            }
            let grad = dot(&gram[c], &f) + linear[c];
            let next = (f[c] - grad / gram[c][c]).clamp(0.0, 1.0);
            change = change.max((next - f[c]).abs());
            f[c] = next;
        }
        if change < 1e-12 {
            break;
        }
    }
    table(&f)
}

mod slide;

pub use slide::{
    friction_stretches, slide_by_distance, sliding_member, sliding_members, DistanceSlide,
    FrictionStretch, Slide, MAX_SLIDE_DISTANCE, RESERVES, SLIDE_MARGIN, SLIDE_ROOM,
};
