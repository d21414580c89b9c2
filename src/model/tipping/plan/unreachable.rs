//! Why the goal cannot be reached: the sentence that follows the fastest forward curve to where it
//! ends.

use super::*;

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
