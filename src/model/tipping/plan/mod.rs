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
    /// How the plan was integrated.
    pub integration: Integration,
}

/// How a plan was integrated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Integration {
    /// RK4 in time along the curves, fixed step.
    Time,
    /// The envelopes over θ ([`envelope`]): the maximum velocity curve takes part.
    Envelopes,
}

impl Integration {
    /// In words, for the summary.
    pub fn describe(self) -> &'static str {
        match self {
            Integration::Time => {
                "RK4 in time on the f64 model, fixed step; error = |T(step) − T(step/2)|"
            }
            Integration::Envelopes => {
                "the least of the envelopes R (full U from the start) and C (full L into the goal), each held at the maximum velocity curve, RK4 over equal steps of θ in θ̇² on the f64 model; error = |T(steps) − T(2 steps)|"
            }
        }
    }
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
///
/// Long for a reason: the forward curve, the backward curve and the switch between them, integrated
/// together: split, each piece would carry the other's state.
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
        integration: Integration::Time,
    })
}

/// The largest step under full U or L in a fixed-duration plan, s: the palm's acceleration is
/// linear between samples, and a coarser step lets it stray outside the friction cone where the
/// plan rides on the cone's edge.
pub const MAX_TURN_STEP: f64 = 1e-5;

/// Samples per plan: the step is the duration divided by this.
pub const STEPS_PER_PLAN: f64 = 20_000.0;

/// The time-optimal plan, or why the curves fail.
///
/// Where the forward curve runs into the infeasible region before it meets the backward curve,
/// the maximum velocity curve takes part: the plan of the envelopes ([`envelope`]).
pub fn time_optimal(model: &TippingModel, s: &Scenario) -> Result<Plan, CurveFailure> {
    let (mut plan, steps) = match time_optimal_in(model, s, STEPS_PER_PLAN, 1e-4) {
        Err(failure @ CurveFailure::Infeasible { .. }) => {
            return envelope::time_optimal(model, s, failure)
        }
        result => result?,
    };
    // The error is measured against half the step.
    let fine = connect(model, s, f64::INFINITY, steps.halved(), 60.0)?;
    plan.integration_error_s = (fine.duration() - plan.duration()).abs();
    Ok(plan)
}

/// The time-optimal plan in about `per_plan` steps (a pass of steps of `coarse` s sizes them),
/// with the steps it took, and no error estimate (`integration_error_s` 0).
pub fn time_optimal_in(
    model: &TippingModel,
    s: &Scenario,
    per_plan: f64,
    coarse: f64,
) -> Result<(Plan, Steps), CurveFailure> {
    let t_max = 60.0;
    let coarse_steps = Steps {
        turn: coarse,
        cruise: coarse,
    };
    let sizing = connect(model, s, f64::INFINITY, coarse_steps, t_max)?;
    let h = (sizing.duration() / per_plan).clamp(1e-7, coarse);
    let steps = Steps { turn: h, cruise: h };
    Ok((connect(model, s, f64::INFINITY, steps, t_max)?, steps))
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

mod duration;
pub mod envelope;
mod unreachable;

pub use duration::{from_controller, with_duration, DurationError};
pub use unreachable::unreachable_reason;
