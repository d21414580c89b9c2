//! Phase-plane planning, the paper's Sec. IV.B: integrate one feasible vector field forward from
//! the start and another backward from the goal, and switch where they meet.
//!
//! Forward the field is full `U` up to a speed cap `c` and `θ̈ = 0` (cruising at `θ̇ = c`) from
//! there; backward from the goal corner `(θg, θ̇max_goal)` it is full `L`. With no cap this is the
//! time-optimal bang-bang plan; a lower cap gives a slower plan, and the plan of a given duration is
//! found by bisection on `c` (the duration falls strictly as `c` rises, and grows without bound as
//! `c → 0`). Cruising needs `L <= 0 <= U` along `θ̇ = c`, which is checked at every step. (Blending
//! `θ̈ = U − σ (U − L)` forward, the example, cannot give long plans: from rest the
//! duration grows only like `log(1/(σmax − σ))`, to 1.98 s at σ's last representable digit in the
//! canonical scenario.) Curves are integrated by RK4 in time on the f64 model ([`TippingModel`])
//! with a fixed step; the error is measured by halving the step.

use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;

/// One sample of a plan: the state at `t` and the θ̈ applied from there on (on the last sample,
/// the θ̈ the plan arrives with). Two samples with the same `t` mark a jump of θ̈ (at the switch,
/// and where the forward curve reaches its speed cap).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanPoint {
    /// s.
    pub t: f64,
    /// rad.
    pub theta: f64,
    /// rad/s.
    pub theta_dot: f64,
    /// rad/s².
    pub theta_ddot: f64,
}

/// How a plan was made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlanKind {
    /// Full U forward, full L backward.
    TimeOptimal,
    /// Full U up to the cruise speed that gives the asked-for duration, cruise, full L.
    FixedDuration {
        /// The speed cap, rad/s.
        cruise_speed: f64,
    },
    /// The DP's feedback controller rolled out with a small step (the curves failed).
    DpRollout,
    /// Forward along the friction cone's edge ([`ForwardRule::FrictionEdge`]), full L backward:
    /// a plan along which the palm can slide.
    FrictionEdge {
        /// The palm's x acceleration held back, m/s².
        reserve: f64,
    },
}

impl PlanKind {
    /// In words, for titles and the terminal.
    pub fn describe(&self) -> String {
        match self {
            PlanKind::TimeOptimal => "time-optimal plan".into(),
            PlanKind::FixedDuration { cruise_speed } => {
                format!("fixed-duration plan, cruise at {cruise_speed:.4} rad/s")
            }
            PlanKind::DpRollout => "DP rollout (the curves failed)".into(),
            PlanKind::FrictionEdge { reserve } => format!(
                "sliding plan: forward on the friction cone's edge with {reserve:.3} m/s² of a1 spare"
            ),
        }
    }
}

/// How the forward curve accelerates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ForwardRule {
    /// Full U (at a finite cap: cruise there).
    Upper,
    /// A θ̈ with the contact force on the friction cone's edge where friction pushes the block
    /// towards +x, midway along the edge's stretch with the palm's x acceleration within
    /// `a1 − reserve` (m/s²) ([`friction_edge_accel`]): the
    /// force kinetic friction would give, with `reserve` left for the palm to slide. Where the
    /// edge leaves that box (friction cannot be saturated there), full U.
    FrictionEdge {
        /// m/s².
        reserve: f64,
    },
}

/// θ̈ (rad/s²) of the friction-edge rule at `x`, or `None` where the edge leaves the palm's box.
///
/// On the edge `f_x = μ f_y`, `f/m = M s` with `M⁻¹ = I + 3 ν νᵀ`, so `s = t e` with
/// `e = M⁻¹ (μ, 1)` and `t >= 0`; the box `|s − c0| <= (a1 − reserve, a2)` bounds `t` to an
/// interval, and the rule takes its middle, θ̈ = −(3/(4d)) t ν·e there.
pub fn friction_edge_accel(model: &TippingModel, x: [f64; 2], reserve: f64) -> Option<f64> {
    use glam::DVec2;
    let frame = model.frame(x[0]);
    let c0 = model.box_centre(&frame, x[1]);
    let edge = DVec2::new(model.friction, 1.0);
    let e = edge + 3.0 * frame.normal.dot(edge) * frame.normal;
    let half = DVec2::new(model.max_accel.x - reserve, model.max_accel.y);
    let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
    for (ek, ck, hk) in [(e.x, c0.x, half.x), (e.y, c0.y, half.y)] {
        if ek.abs() < 1e-300 {
            if (ck).abs() > hk {
                return None;
            }
            continue;
        }
        let (a, b) = ((ck - hk) / ek, (ck + hk) / ek);
        lo = lo.max(a.min(b));
        hi = hi.min(a.max(b));
    }
    if !(lo <= hi && hi.is_finite()) {
        return None;
    }
    // The middle of the edge's stretch inside the box: on no other constraint, so the palm has
    // room both ways and β an interval, not a point.
    let rate = -model.accel_gain() * frame.normal.dot(e);
    Some(rate * 0.5 * (lo + hi))
}

impl ForwardRule {
    /// θ̈ at `x` under this rule (`cap`: the cruise speed of [`ForwardRule::Upper`]), or `None`
    /// where it cannot be followed.
    fn accel(self, model: &TippingModel, x: [f64; 2], cap: f64) -> Option<f64> {
        match self {
            ForwardRule::Upper => model
                .bounds(x[0], x[1])
                .map(|b| forward_field(b.upper, x[1], cap)),
            ForwardRule::FrictionEdge { reserve } => {
                let b = model.bounds(x[0], x[1])?;
                Some(
                    friction_edge_accel(model, x, reserve)
                        .filter(|u| *u <= b.upper + 1e-9 * (1.0 + b.upper.abs()))
                        .unwrap_or(b.upper),
                )
            }
        }
    }
}

/// A plan in the phase plane.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Samples from the start to the goal entry, increasing `t` (ties at the switch).
    pub points: Vec<PlanPoint>,
    /// The switch state `(θ, θ̇)`, if the plan has one.
    pub switch: Option<[f64; 2]>,
    /// How it was made.
    pub kind: PlanKind,
    /// The forward curve `(θ, θ̇)` from the start, drawn past the switch.
    pub forward_curve: Vec<[f64; 2]>,
    /// The backward curve `(θ, θ̇)` from the goal corner, to where it ends.
    pub backward_curve: Vec<[f64; 2]>,
    /// The integration step under full U or L (and for the DP rollout), s.
    pub step: f64,
    /// The integration step while cruising, s.
    pub cruise_step: f64,
    /// |duration(step) − duration(step / 2)|, s: the measured integration error.
    pub integration_error_s: f64,
}

impl Plan {
    /// Duration, s.
    pub fn duration(&self) -> f64 {
        self.points.last().map_or(0.0, |p| p.t)
    }
}

/// Why a pair of curves gave no plan.
#[derive(Clone, Debug, PartialEq)]
pub enum CurveFailure {
    /// A curve ran into a state where rolling contact cannot be kept.
    Infeasible {
        /// "forward" or "backward".
        curve: &'static str,
        /// Where, `(θ, θ̇)`.
        at: [f64; 2],
    },
    /// The forward curve stopped (θ̇ fell to zero) or ran past the time limit before meeting the
    /// backward curve.
    TooSlow,
    /// Cruising at the cap needs `θ̈ = 0`, which is outside `[L, U]` here.
    CannotCruise {
        /// Where, `(θ, θ̇)`.
        at: [f64; 2],
    },
    /// The forward curve passed above the goal set without meeting the backward curve.
    Overshoot {
        /// θ̇ at θg, rad/s.
        theta_dot: f64,
    },
}

impl std::fmt::Display for CurveFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            CurveFailure::Infeasible { curve, at } => write!(
                f,
                "the {curve} curve runs into the infeasible region at (θ, θ̇) = ({:.4} rad, {:.4} rad/s) before the curves meet",
                at[0], at[1]
            ),
            CurveFailure::TooSlow => write!(f, "the forward curve stops before it meets the backward curve"),
            CurveFailure::CannotCruise { at } => write!(
                f,
                "cruising at constant speed is not allowed at (θ, θ̇) = ({:.4} rad, {:.4} rad/s): θ'' = 0 is outside [L, U] there",
                at[0], at[1]
            ),
            CurveFailure::Overshoot { theta_dot } => write!(
                f,
                "the forward curve reaches the goal angle at θ̇ = {theta_dot:.4} rad/s, above the goal set, without meeting the backward curve"
            ),
        }
    }
}

/// The forward field: full U below the speed cap, `θ̈ = 0` (cruise) at it.
pub fn forward_field(upper: f64, theta_dot: f64, cap: f64) -> f64 {
    if theta_dot >= cap {
        0.0
    } else {
        upper
    }
}

/// One RK4 step of `d(θ, θ̇)/dt = sign · (θ̇, field(L, U, θ̇))`; `None` if a stage is infeasible.
fn rk4_step(
    model: &TippingModel,
    x: [f64; 2],
    h: f64,
    sign: f64,
    field: &impl Fn(f64, f64, f64) -> f64,
) -> Option<[f64; 2]> {
    rk4(x, h, |x: [f64; 2]| -> Option<[f64; 2]> {
        let b = model.bounds(x[0], x[1])?;
        Some([sign * x[1], sign * field(b.lower, b.upper, x[1])])
    })
}

/// One classical RK4 step of `dx/dt = f(x)` from `x` over `h`; `None` if `f` is undefined at a
/// stage.
fn rk4(x: [f64; 2], h: f64, f: impl Fn([f64; 2]) -> Option<[f64; 2]>) -> Option<[f64; 2]> {
    let k1 = f(x)?;
    let k2 = f([x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]])?;
    let k3 = f([x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]])?;
    let k4 = f([x[0] + h * k3[0], x[1] + h * k3[1]])?;
    Some([
        x[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        x[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
    ])
}

/// The field's θ̈ at a state, or `None` where infeasible.
fn field_at(
    model: &TippingModel,
    x: [f64; 2],
    field: &impl Fn(f64, f64, f64) -> f64,
) -> Option<f64> {
    model
        .bounds(x[0], x[1])
        .map(|b| field(b.lower, b.upper, x[1]))
}

/// Full L: the backward field.
fn lower_field(lower: f64, _upper: f64, _theta_dot: f64) -> f64 {
    lower
}

/// The backward curve from the goal corner: samples `(τ, θ, θ̇, θ̈)` with τ the time to the goal,
/// θ decreasing, until θ̇ falls to zero, θ passes the start's θ, or `t_max`; and, if it stopped
/// early at an infeasible state, that failure (the samples up to there are still good).
fn backward_curve(
    model: &TippingModel,
    s: &Scenario,
    h: f64,
    t_max: f64,
) -> Result<(Vec<[f64; 4]>, Option<CurveFailure>), CurveFailure> {
    let infeasible = |x: [f64; 2]| CurveFailure::Infeasible {
        curve: "backward",
        at: x,
    };
    let lower = |x: [f64; 2]| model.bounds(x[0], x[1]).map(|b| b.lower);
    let mut x = [s.goal.theta_min, s.goal.theta_dot[1]];
    let mut points = vec![[0.0, x[0], x[1], lower(x).ok_or_else(|| infeasible(x))?]];
    let mut tau = 0.0;
    // (A goal corner at rest, θ̇max_goal = 0, still gets its first step.)
    while tau < t_max && x[0] > s.start.state[0] && (x[1] > 0.0 || points.len() == 1) {
        let step = rk4_step(model, x, h, -1.0, &lower_field);
        let Some((y, u)) = step.and_then(|y| Some((y, lower(y)?))) else {
            return Ok((points, Some(infeasible(x))));
        };
        if y[1] <= 0.0 {
            // Backwards in time the curve comes to rest: the plan's last phase starts from rest.
            let f = x[1] / (x[1] - y[1]);
            let at = [x[0] + f * (y[0] - x[0]), 0.0];
            if let Some(u) = lower(at) {
                points.push([tau + f * h, at[0], 0.0, u]);
            }
            break;
        }
        tau += h;
        x = y;
        points.push([tau, x[0], x[1], u]);
    }
    Ok((points, None))
}

/// The backward curve's `(θ̇, τ)` at θ, by linear interpolation; `None` outside its θ range.
fn backward_at(back: &[[f64; 4]], theta: f64) -> Option<(f64, f64)> {
    let n = back.len();
    if n < 2 || theta > back[0][1] || theta < back[n - 1][1] {
        return None;
    }
    // `back` has θ decreasing.
    let k = back.partition_point(|p| p[1] > theta).clamp(1, n - 1);
    let (a, b) = (back[k - 1], back[k]);
    let f = if a[1] == b[1] {
        0.0
    } else {
        (theta - a[1]) / (b[1] - a[1])
    };
    Some((a[2] + f * (b[2] - a[2]), a[0] + f * (b[0] - a[0])))
}

/// Integration steps, s: while accelerating or braking (full U or L), and while cruising.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Steps {
    /// Under full U or L.
    pub turn: f64,
    /// At θ̈ = 0.
    pub cruise: f64,
}

impl Steps {
    /// Both steps halved (for the error estimate).
    pub fn halved(self) -> Self {
        Steps {
            turn: 0.5 * self.turn,
            cruise: 0.5 * self.cruise,
        }
    }
}

/// The forward curve's next state from `x`: the step taken (shortened to land exactly on the cap)
/// and the state there.
fn forward_step(
    model: &TippingModel,
    x: [f64; 2],
    steps: Steps,
    cap: f64,
    rule: ForwardRule,
) -> Result<(f64, [f64; 2]), CurveFailure> {
    let infeasible = CurveFailure::Infeasible {
        curve: "forward",
        at: x,
    };
    if let ForwardRule::FrictionEdge { reserve } = rule {
        // θ̈ jumps where the edge enters or leaves the box (the rule falls back to U there): a
        // step that would cross is halved until it is below 1e-9 s, so that no step of size
        // straddles the jump (RK4 across it would be first order, and the physics check sees it).
        let f = |x: [f64; 2]| -> Option<[f64; 2]> { Some([x[1], rule.accel(model, x, cap)?]) };
        let on_edge = |x: [f64; 2]| friction_edge_accel(model, x, reserve).is_some();
        let mut h = steps.turn;
        loop {
            let y = rk4(x, h, f).ok_or(infeasible.clone())?;
            if on_edge(y) == on_edge(x) || h < 1e-9 {
                return Ok((h, y));
            }
            h *= 0.5;
        }
    }
    if x[1] >= cap {
        let b = model.bounds(x[0], x[1]).ok_or(infeasible)?;
        if b.lower > 0.0 || b.upper < 0.0 {
            return Err(CurveFailure::CannotCruise { at: x });
        }
        let h = steps.cruise;
        return Ok((h, [x[0] + cap * h, cap]));
    }
    let h = steps.turn;
    let upper = |_l: f64, u: f64, _v: f64| u;
    let y = rk4_step(model, x, h, 1.0, &upper).ok_or(infeasible.clone())?;
    if y[1] <= cap {
        return Ok((h, y));
    }
    // Reach the cap inside this step: shorten it to the crossing (two secant refinements).
    let mut f = (cap - x[1]) / (y[1] - x[1]);
    for _ in 0..2 {
        let z = rk4_step(model, x, f * h, 1.0, &upper).ok_or(infeasible.clone())?;
        let rate = model.bounds(z[0], z[1]).ok_or(infeasible.clone())?.upper;
        f += (cap - z[1]) / (rate * h);
        f = f.clamp(0.0, 1.0);
    }
    let z = rk4_step(model, x, f * h, 1.0, &upper).ok_or(infeasible)?;
    Ok((f * h, [z[0], cap]))
}

/// The plan with speed cap `cap` (rad/s; infinite for the time-optimal plan) and `steps`, giving
/// up (too slow) past `t_max` seconds.
pub fn connect(
    model: &TippingModel,
    s: &Scenario,
    cap: f64,
    steps: Steps,
    t_max: f64,
) -> Result<Plan, CurveFailure> {
    connect_with(model, s, ForwardRule::Upper, cap, steps, t_max)
}

/// [`connect`] with the forward curve following `rule`.
pub fn connect_with(
    model: &TippingModel,
    s: &Scenario,
    rule: ForwardRule,
    cap: f64,
    steps: Steps,
    t_max: f64,
) -> Result<Plan, CurveFailure> {
    let back = backward_curve(model, s, steps.turn, t_max)?;
    connect_to(model, s, rule, cap, steps, t_max, &back)
}

/// The backward curve of [`backward_curve`] and why it was cut short, if it was.
type Backward = (Vec<[f64; 4]>, Option<CurveFailure>);

/// [`connect_with`] onto a backward curve already integrated (with `steps.turn` and `t_max`):
/// the curve does not depend on the forward rule or the cap, so a search over caps makes it once.
fn connect_to(
    model: &TippingModel,
    s: &Scenario,
    rule: ForwardRule,
    cap: f64,
    steps: Steps,
    t_max: f64,
    (back, cut_short): &Backward,
) -> Result<Plan, CurveFailure> {
    let (back, cut_short) = (back.as_slice(), cut_short.clone());
    let infeasible = |x: [f64; 2]| CurveFailure::Infeasible {
        curve: "forward",
        at: x,
    };
    let forward_u = |x: [f64; 2]| -> Result<f64, CurveFailure> {
        rule.accel(model, x, cap).ok_or_else(|| infeasible(x))
    };
    let point = |t: f64, x: [f64; 2], theta_ddot: f64| PlanPoint {
        t,
        theta: x[0],
        theta_dot: x[1],
        theta_ddot,
    };
    let (theta_goal, [v_lo, v_hi]) = (s.goal.theta_min, s.goal.theta_dot);
    let mut x = s.start.state;
    if x[1] > cap {
        return Err(CurveFailure::TooSlow);
    }
    let mut t = 0.0;
    let mut points = vec![point(t, x, forward_u(x)?)];
    // The gap θ̇_forward − θ̇_backward at the previous step, where the backward curve is defined.
    let mut prev_gap: Option<f64> = backward_at(back, x[0]).map(|(v, _)| x[1] - v);
    let mut switch = None;
    loop {
        let (dt, y) = forward_step(model, x, steps, cap, rule)?;
        if y[1] <= 0.0 || t + dt > t_max {
            return Err(CurveFailure::TooSlow);
        }
        // Meeting the backward curve from below.
        let gap = backward_at(back, y[0]).map(|(v, _)| y[1] - v);
        if let (None, Some(g1), Some(why)) = (prev_gap, gap, &cut_short) {
            if g1 >= 0.0 {
                // Above the end of a backward curve that lost contact: they cannot meet.
                return Err(why.clone());
            }
        }
        if let (Some(g0), Some(g1)) = (prev_gap, gap) {
            if g0 < 0.0 && g1 >= 0.0 {
                let f = g0 / (g0 - g1);
                let at = [x[0] + f * (y[0] - x[0]), x[1] + f * (y[1] - x[1])];
                // `at` lies between two states inside the backward curve's range; on a rounding
                // edge the step's end (inside, it has a gap) stands for it.
                let tau = backward_at(back, at[0])
                    .or_else(|| backward_at(back, y[0]))
                    .map_or(f64::NAN, |(_, tau)| tau);
                t += f * dt;
                points.push(point(t, at, forward_u(at)?));
                switch = Some((at, tau));
                break;
            }
        }
        // Entering the goal set directly.
        if y[0] >= theta_goal {
            let f = (theta_goal - x[0]) / (y[0] - x[0]);
            let at = [theta_goal, x[1] + f * (y[1] - x[1])];
            if at[1] > v_hi {
                return Err(CurveFailure::Overshoot { theta_dot: at[1] });
            }
            if at[1] >= v_lo {
                points.push(point(t + f * dt, at, forward_u(at)?));
                break;
            }
        }
        let reached_cap = x[1] < cap && y[1] >= cap;
        x = y;
        t += dt;
        if reached_cap {
            // θ̈ jumps from U to 0: the segment before ends with U.
            let b = model.bounds(x[0], x[1]).ok_or_else(|| infeasible(x))?;
            points.push(point(t, x, b.upper));
        }
        points.push(point(t, x, forward_u(x)?));
        prev_gap = gap;
    }
    let switch_state = switch.map(|(at, _)| at);
    if let Some((at, tau)) = switch {
        // The switch: full L from here on, then the backward samples in time order.
        let lower = model
            .bounds(at[0], at[1])
            .ok_or_else(|| infeasible(at))?
            .lower;
        points.push(point(t, at, lower));
        for p in back.iter().rev().filter(|p| p[0] < tau) {
            points.push(point(t + (tau - p[0]), [p[1], p[2]], p[3]));
        }
    }
    // The forward curve past the switch, for the figure only.
    let mut forward_curve: Vec<[f64; 2]> = points
        .iter()
        .take_while(|p| Some([p.theta, p.theta_dot]) != switch_state)
        .map(|p| [p.theta, p.theta_dot])
        .collect();
    if let Some(mut y) = switch_state {
        forward_curve.push(y);
        let mut extra = 0.0;
        while extra < t_max && y[0] < s.grid.theta[1] && y[1] > 0.0 {
            match forward_step(model, y, steps, cap, rule) {
                Ok((dt, z)) => {
                    y = z;
                    extra += dt;
                }
                Err(_) => break,
            }
            forward_curve.push(y);
        }
    }
    Ok(Plan {
        points,
        switch: switch_state,
        kind: match rule {
            ForwardRule::FrictionEdge { reserve } => PlanKind::FrictionEdge { reserve },
            _ if cap.is_infinite() => PlanKind::TimeOptimal,
            _ => PlanKind::FixedDuration { cruise_speed: cap },
        },
        forward_curve,
        backward_curve: back.iter().map(|p| [p[1], p[2]]).collect(),
        step: steps.turn,
        cruise_step: steps.cruise,
        integration_error_s: f64::NAN,
    })
}

/// The largest step under full U or L in a fixed-duration plan, s: the palm's acceleration is
/// linear between samples, and a coarser step lets it stray outside the friction cone where the
/// plan rides on the cone's edge.
pub const MAX_TURN_STEP: f64 = 1e-5;

/// Samples per plan: the step is the duration divided by this.
pub const STEPS_PER_PLAN: f64 = 20_000.0;

/// The time-optimal plan, or why the curves fail.
pub fn time_optimal(model: &TippingModel, s: &Scenario) -> Result<Plan, CurveFailure> {
    let t_max = 60.0;
    // A coarse pass sizes the step; the error is measured against half that step.
    let coarse_steps = Steps {
        turn: 1e-4,
        cruise: 1e-4,
    };
    let coarse = connect(model, s, f64::INFINITY, coarse_steps, t_max)?;
    let h = (coarse.duration() / STEPS_PER_PLAN).clamp(1e-7, 1e-4);
    let steps = Steps { turn: h, cruise: h };
    let mut plan = connect(model, s, f64::INFINITY, steps, t_max)?;
    let fine = connect(model, s, f64::INFINITY, steps.halved(), t_max)?;
    plan.integration_error_s = (fine.duration() - plan.duration()).abs();
    Ok(plan)
}

/// Why the goal cannot be reached from the start, in one sentence from the model, for a job that
/// has found it so (the DP's V(start) is infinite, or no plan exists).
///
/// A start that cannot be left at rest names its threshold ([`TippingModel::start_blocked`]).
/// Otherwise the sentence follows the fastest forward curve (θ̈ = U from the start, the upper
/// edge of everything reachable) to where it ends: where rolling contact is lost (the cone
/// `[L, U]` closes; the sentence names whether more friction or more palm acceleration would keep
/// it there), where it comes to rest and falls back (U < 0), or where it passes the goal angle too
/// fast (then the braking curve into the goal, θ̈ = L backwards from the goal, says where it ends).
pub fn unreachable_reason(model: &TippingModel, s: &Scenario) -> String {
    if let Some(reason) = model.start_blocked(s) {
        return reason;
    }
    let head = "the goal cannot be reached from the start";
    let at = |x: [f64; 2]| format!("(θ, θ̇) = ({:.4} rad, {:.4} rad/s)", x[0], x[1]);
    if model.bounds(s.start.state[0], s.start.state[1]).is_none() {
        return format!(
            "{head}: rolling contact cannot be kept at the start itself, {}",
            at(s.start.state)
        );
    }
    if let Ok(plan) = time_optimal(model, s) {
        return format!(
            "{head} on this grid, although the exact time-optimal plan reaches it in {:.6} s: a finer grid (grid.size) may find the path",
            plan.duration()
        );
    }
    let upper = |_l: f64, u: f64, _v: f64| u;
    let (h, t_max) = (1e-4, 60.0);
    let (theta_range, speed_range) = (s.grid.theta, s.grid.theta_dot);
    let (mut x, mut t) = (s.start.state, 0.0);
    let ending = loop {
        if x[0] >= s.goal.theta_min {
            break CurveEnd::GoalAngle(x);
        }
        if t > t_max {
            break CurveEnd::TooSlow;
        }
        let Some(y) = rk4_step(model, x, h, 1.0, &upper) else {
            break CurveEnd::Closed(x);
        };
        if x[1] > 0.0 && y[1] <= 0.0 {
            let f = x[1] / (x[1] - y[1]);
            break CurveEnd::Rest(x[0] + f * (y[0] - x[0]));
        }
        if y[0] < theta_range[0] || y[1] > speed_range[1] {
            break CurveEnd::LeavesGrid(y);
        }
        (x, t) = (y, t + h);
    };
    let forward = "the fastest forward curve (θ̈ = U from the start)";
    match ending {
        CurveEnd::Closed(x) => format!(
            "{head}: {forward} loses rolling contact at {}, where the cone [L, U] closes ({})",
            at(x),
            closing_bound(model, x)
        ),
        CurveEnd::Rest(theta) => {
            let u = model.bounds(theta, 0.0).map_or(f64::NAN, |b| b.upper);
            format!(
                "{head}: {forward} comes to rest at θ = {theta:.4} rad, short of the goal angle {:.4} rad, and falls back (U = {u:.4} rad/s² there: friction and the palm cannot hold the block up against gravity)",
                s.goal.theta_min
            )
        }
        CurveEnd::LeavesGrid(y) if y[0] < theta_range[0] => format!(
            "{head}: {forward} leaves the grid at θ = {} rad moving backwards (θ̇ = {:.4} rad/s), before it can turn the block towards the goal",
            theta_range[0], y[1]
        ),
        CurveEnd::LeavesGrid(y) => format!(
            "{head} on this grid: {forward} leaves it at θ̇ = {} rad/s (θ = {:.4} rad); widen grid.theta_dot",
            speed_range[1], y[0]
        ),
        CurveEnd::TooSlow => format!(
            "{head}: {forward} has not reached the goal angle after {t_max} s"
        ),
        CurveEnd::GoalAngle(x) if x[1] > s.goal.theta_dot[1] => {
            let braking = "the braking curve into the goal (θ̈ = L, traced back from the goal corner)";
            let end = match backward_curve(model, s, h, t_max) {
                Err(CurveFailure::Infeasible { at: y, .. })
                | Ok((_, Some(CurveFailure::Infeasible { at: y, .. }))) => format!(
                    "{braking} loses rolling contact at {}, where the cone closes ({})",
                    at(y),
                    closing_bound(model, y)
                ),
                Ok((back, None)) => match back.last() {
                    Some(p) if p[2] <= 0.0 && p[1] > s.start.state[0] => format!(
                        "{braking} starts from rest at θ = {:.4} rad (L = {:.4} rad/s² there: the block cannot be slowed before the goal), so the forward curve passes above it",
                        p[1], p[3]
                    ),
                    _ => format!("{braking} lies below the forward curve all the way"),
                },
                Ok((_, Some(other))) | Err(other) => format!("{braking} fails: {other}"),
            };
            format!(
                "{head}: {forward} reaches the goal angle at θ̇ = {:.4} rad/s, above the goal's θ̇ <= {} rad/s, and {end}",
                x[1], s.goal.theta_dot[1]
            )
        }
        CurveEnd::GoalAngle(x) => format!(
            "{head} on this grid, although {forward} enters the goal set at {}: a finer grid (grid.size) may find the path",
            at(x)
        ),
    }
}

/// Where the fastest forward curve of [`unreachable_reason`] ends.
enum CurveEnd {
    /// At a state beyond which rolling contact cannot be kept.
    Closed([f64; 2]),
    /// At rest, at this θ.
    Rest(f64),
    /// At the goal angle, in this state.
    GoalAngle([f64; 2]),
    /// Past the grid's edge (θ below its least, or θ̇ above its largest), at this state.
    LeavesGrid([f64; 2]),
    /// Not within the time limit.
    TooSlow,
}

/// Which bound closes the cone just beyond `x` (the last feasible state of a curve): whether
/// half again as much friction, or half again as much palm acceleration, would keep rolling
/// contact a little further along the curve.
fn closing_bound(model: &TippingModel, x: [f64; 2]) -> String {
    let feasible_near = |m: &TippingModel| {
        let b = m.bounds(x[0], x[1]);
        b.is_some_and(|b| {
            let h = 2e-4;
            m.bounds(x[0] + h * x[1], x[1] + h * b.upper).is_some()
        })
    };
    let more_friction = TippingModel {
        friction: 1.5 * model.friction,
        ..*model
    };
    let more_accel = TippingModel {
        max_accel: 1.5 * model.max_accel,
        ..*model
    };
    let (mu, a) = (model.friction, model.max_accel);
    match (feasible_near(&more_friction), feasible_near(&more_accel)) {
        (true, false) => format!("friction binds: μ = {mu} is too small there"),
        (false, true) => format!(
            "the palm's bounds bind: (a1, a2) = ({}, {}) m/s² is too little there",
            a.x, a.y
        ),
        (true, true) => format!(
            "μ = {mu} and (a1, a2) = ({}, {}) m/s² together: more of either keeps contact",
            a.x, a.y
        ),
        (false, false) => format!(
            "friction μ = {mu} and the palm's bounds (a1, a2) = ({}, {}) m/s² leave no common acceleration",
            a.x, a.y
        ),
    }
}

/// The plan along the friction cone's edge with `reserve` (m/s²) of the palm's x acceleration
/// held back ([`ForwardRule::FrictionEdge`]), stepped and error-measured as
/// [`time_optimal`].
pub fn along_friction_edge(
    model: &TippingModel,
    s: &Scenario,
    reserve: f64,
) -> Result<Plan, CurveFailure> {
    let t_max = 60.0;
    let rule = ForwardRule::FrictionEdge { reserve };
    let coarse_steps = Steps {
        turn: 1e-4,
        cruise: 1e-4,
    };
    let coarse = connect_with(model, s, rule, f64::INFINITY, coarse_steps, t_max)?;
    let h = (coarse.duration() / STEPS_PER_PLAN).clamp(1e-7, 1e-4);
    let steps = Steps { turn: h, cruise: h };
    let mut plan = connect_with(model, s, rule, f64::INFINITY, steps, t_max)?;
    let fine = connect_with(model, s, rule, f64::INFINITY, steps.halved(), t_max)?;
    plan.integration_error_s = (fine.duration() - plan.duration()).abs();
    Ok(plan)
}

/// Why no plan of the asked-for duration exists.
#[derive(Clone, Debug, PartialEq)]
pub enum DurationError {
    /// Below the optimum T* (s).
    BelowOptimum {
        /// T*, s.
        optimum: f64,
    },
    /// No cruise speed gives it while keeping rolling contact.
    BeyondReach {
        /// The longest duration found, s.
        longest: f64,
        /// Why slower plans fail.
        reason: String,
    },
    /// The time-optimal curves themselves fail.
    NoOptimum(CurveFailure),
}

impl std::fmt::Display for DurationError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            DurationError::BelowOptimum { optimum } => write!(
                f,
                "must be at least the time-optimal duration T* = {optimum:.6} s"
            ),
            DurationError::BeyondReach { longest, reason } => write!(
                f,
                "is beyond what rolling contact allows here: the longest plan found takes {longest:.6} s ({reason})"
            ),
            DurationError::NoOptimum(e) => write!(f, "has no plan: {e}"),
        }
    }
}

/// The plan that takes exactly `duration` seconds (to a bisection tolerance of 1e-10 relative).
pub fn with_duration(
    model: &TippingModel,
    s: &Scenario,
    duration: f64,
) -> Result<Plan, DurationError> {
    let optimum = time_optimal(model, s);
    let (t_star, top) = match &optimum {
        Ok(p) => {
            if duration < p.duration() - 10.0 * p.integration_error_s.max(1e-12) {
                return Err(DurationError::BelowOptimum {
                    optimum: p.duration(),
                });
            }
            // The optimum's top speed: any cap at or above it changes nothing.
            let top = p.points.iter().map(|q| q.theta_dot).fold(0.0f64, f64::max);
            (p.duration(), top)
        }
        // Without a one-switch optimum, capped plans may still exist below the grid's top speed.
        Err(_) => (0.0, s.grid.theta_dot[1]),
    };
    // Accelerating and braking take about as long as in the optimum: resolve them as finely.
    let cruise = (duration / STEPS_PER_PLAN).clamp(1e-7, 1e-3);
    let turn = match &optimum {
        Ok(p) => p.step,
        Err(_) => cruise,
    }
    .min(cruise)
    .min(MAX_TURN_STEP);
    let steps = Steps { turn, cruise };
    let t_max = 1.5 * duration + 0.01;
    let back = backward_curve(model, s, steps.turn, t_max);
    let attempt = |cap: f64| match &back {
        Ok(back) => connect_to(model, s, ForwardRule::Upper, cap, steps, t_max, back),
        Err(e) => Err(e.clone()),
    };
    // Bisection on the cap: too slow (or stopping) counts as longer than asked; a failure
    // (contact lost, no cruise) as a cap too high.
    let (mut lo, mut hi) = (0.0, top);
    let mut best: Option<Plan> = None;
    let mut longest = t_star;
    let mut last_failure: Option<CurveFailure> = None;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        match attempt(mid) {
            Ok(plan) => {
                let d = plan.duration();
                let close = (d - duration).abs() <= 1e-10 * duration;
                if d > duration {
                    lo = mid;
                } else {
                    hi = mid;
                    longest = longest.max(d);
                }
                let better = best
                    .as_ref()
                    .is_none_or(|b| (b.duration() - duration).abs() > (d - duration).abs());
                if better {
                    best = Some(plan);
                }
                if close {
                    break;
                }
            }
            Err(CurveFailure::TooSlow) => lo = mid,
            Err(e) => {
                hi = mid;
                last_failure = Some(e);
            }
        }
        if hi - lo <= 1e-15 * top {
            break;
        }
    }
    let mut plan = best
        .filter(|b| (b.duration() - duration).abs() <= 1e-6 * duration)
        .ok_or_else(|| match (&optimum, last_failure) {
            (Err(e), _) if longest == 0.0 => DurationError::NoOptimum(e.clone()),
            (_, failure) => DurationError::BeyondReach {
                longest,
                reason: failure.map_or("no cruise speed gives that duration".into(), |e| {
                    e.to_string()
                }),
            },
        })?;
    if let PlanKind::FixedDuration { cruise_speed } = plan.kind {
        if let Ok(fine) = connect(model, s, cruise_speed, steps.halved(), t_max) {
            plan.integration_error_s = (fine.duration() - plan.duration()).abs();
        }
    }
    Ok(plan)
}

/// A controller as a plan (the DP's, for when the curves fail): every `h` seconds the
/// controller's θ̈ at the time and state (`choose(t, θ, θ̇)`, or the previous one where it has
/// none) is held,
/// clipped into `[L, U]` along the step
/// as the state moves (so every sample's θ̈ is feasible where it is), and integrated by RK4. Each
/// step is two samples; consecutive steps share a time. `Err` names where the controller gives
/// out.
pub fn from_controller(
    model: &TippingModel,
    s: &Scenario,
    h: f64,
    t_max: f64,
    choose: impl Fn(f64, f64, f64) -> Option<f64>,
) -> Result<Plan, String> {
    let (theta_goal, [v_lo, v_hi]) = (s.goal.theta_min, s.goal.theta_dot);
    let in_goal = |x: [f64; 2]| x[0] >= theta_goal && x[1] >= v_lo && x[1] <= v_hi;
    let at = |x: [f64; 2]| format!("(θ, θ̇) = ({:.4}, {:.4})", x[0], x[1]);
    let mut x = s.start.state;
    let mut t = 0.0;
    let mut points = Vec::new();
    let mut last: Option<f64> = None;
    while !in_goal(x) {
        if t > t_max {
            return Err(format!(
                "the DP controller does not reach the goal within {t_max} s"
            ));
        }
        // Between the DP's nodes the state can graze the edge of its reachable set, where the
        // controller has no finite choice: keep the last control there (clipped as always).
        let held = choose(t, x[0], x[1])
            .or(last)
            .ok_or_else(|| format!("the DP controller has no control at {}", at(x)))?;
        last = Some(held);
        let leaves = || {
            format!(
                "the DP controller leaves the feasible region near {}",
                at(x)
            )
        };
        // The held control, or full braking where it would leave the feasible region (at the
        // fast edge of the region the cone closes, and only slowing down stays inside).
        let (brake, mut y) = [false, true]
            .into_iter()
            .find_map(|brake| {
                let field = move |l: f64, u: f64, _v: f64| if brake { l } else { held.clamp(l, u) };
                rk4_step(model, x, h, 1.0, &field).map(|y| (brake, y))
            })
            .ok_or_else(leaves)?;
        let field = move |l: f64, u: f64, _v: f64| if brake { l } else { held.clamp(l, u) };
        let mut dt = h;
        if x[0] < theta_goal && y[0] >= theta_goal {
            // Crossing θg: land on it (one secant step) if the speed there is a goal speed;
            // otherwise carry on braking past θg.
            let f = (theta_goal - x[0]) / (y[0] - x[0]);
            let z = rk4_step(model, x, f * h, 1.0, &field).ok_or_else(leaves)?;
            if in_goal([theta_goal, z[1]]) {
                dt = f * h;
                y = [theta_goal, z[1]];
            }
        }
        if y[0] > s.grid.theta[1] {
            return Err(format!(
                "the DP controller runs past θ = {} rad without entering the goal",
                s.grid.theta[1]
            ));
        }
        let u_at = |x: [f64; 2]| field_at(model, x, &field).ok_or_else(leaves);
        points.push(PlanPoint {
            t,
            theta: x[0],
            theta_dot: x[1],
            theta_ddot: u_at(x)?,
        });
        t += dt;
        points.push(PlanPoint {
            t,
            theta: y[0],
            theta_dot: y[1],
            theta_ddot: u_at(y)?,
        });
        x = y;
    }
    let curve: Vec<[f64; 2]> = points.iter().map(|p| [p.theta, p.theta_dot]).collect();
    Ok(Plan {
        points,
        switch: None,
        kind: PlanKind::DpRollout,
        forward_curve: curve,
        backward_curve: Vec::new(),
        step: h,
        cruise_step: h,
        integration_error_s: 0.0,
    })
}
