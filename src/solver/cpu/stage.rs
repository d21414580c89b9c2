//! One stage's cone and its narrowing (WGSL: the functions of the same names in
//! `shaders/march.wgsl`): what [`MarchInputs::stage_cone`](super::march::MarchInputs::stage_cone)
//! spreads the controls over, the braking bound its lowest controls follow, and that bound moved
//! by its chord's sag; whether a stage may enter the goal. Pure functions of the bounds, below
//! the march (which re-exports them).

use super::common::DpParams;

/// `u` where it lies within `[lower, upper]`, else NaN.
pub fn in_cone(u: f32, lower: f32, upper: f32) -> f32 {
    if u >= lower && u <= upper {
        u
    } else {
        f32::NAN
    }
}

/// `[lower, upper]` narrowed to `end_lower` and `end_upper` where they are numbers and
/// narrower (halfway to them, their mean, with `follow`), and leave a control; else
/// `[lower, upper]`. See [`MarchInputs::stage_cone`](super::march::MarchInputs::stage_cone).
pub fn narrow_cone(
    lower: f32,
    upper: f32,
    end_lower: f32,
    end_upper: f32,
    follow: bool,
) -> (f32, f32) {
    let toward = |start: f32, end: f32| if follow { 0.5 * (start + end) } else { end };
    let lo = if end_lower > lower {
        toward(lower, end_lower)
    } else {
        lower
    };
    let hi = if end_upper < upper {
        toward(upper, end_upper)
    } else {
        upper
    };
    if lo <= hi {
        (lo, hi)
    } else {
        (lower, upper)
    }
}

/// The braking bound at the stage's end that the lowest controls of a halfway-narrowed cone
/// follow (`L` moving right, `U` moving left), or NaN where the braking side was not narrowed
/// halfway. See [`MarchInputs::stage_cone`](super::march::MarchInputs::stage_cone).
pub fn stage_brake(
    follow: bool,
    v0: f32,
    (lower, upper): (f32, f32),
    (lo, hi): (f32, f32),
    (end_lower, end_upper): (f32, f32),
) -> f32 {
    if follow && v0 > 0.0 && lo != lower {
        end_lower
    } else if follow && v0 < 0.0 && hi != upper {
        end_upper
    } else {
        f32::NAN
    }
}

/// Whether a stage from `theta` over `dtheta` (rad) may enter the goal: the goal lies within
/// the stage (for a point goal, it is the next column either way).
pub fn may_enter_goal(dp: &DpParams, theta: f32, dtheta: f32) -> bool {
    if dp.goal_point == 1 {
        let to_goal = (dp.goal_theta - theta).abs();
        to_goal > 0.5 * dtheta && to_goal < 1.5 * dtheta
    } else {
        theta + dtheta >= dp.goal_theta
    }
}

/// A followed braking bound moved by its chord's sag. The lowest controls of a halfway-narrowed
/// cone follow `L` linearly from the stage's start to its end; where `L` is concave along the
/// braking curve the line runs below it between the ends, brakes harder than the block can, and
/// the values come out below the exact optimum. Along a slow braking curve `L` is strongly
/// concave (`dL/dθ` carries `∂L/∂θ̇ · L/θ̇`): V(start) was 0.88% below T* at 257² on a dip to
/// 0.046 rad/s. A quadratic sags by an eighth of its second difference at the middle of a
/// stage; the second difference along the curve (`behind`, from
/// [`MarchInputs::behind_bound`](super::march::MarchInputs::behind_bound), the start and the
/// end) moves the line up (`L`, moving right) or down (`U`, moving left) by that, within the
/// cone. Unchanged where nothing is followed or `behind` is NaN.
pub fn stage_sag(
    v0: f32,
    (lower, upper): (f32, f32),
    (lo, hi): (f32, f32),
    brake: f32,
    behind: f32,
) -> (f32, f32, f32) {
    if brake.is_nan() || behind.is_nan() {
        return (lo, hi, brake);
    }
    if v0 > 0.0 {
        let sag = (-0.125 * (brake - 2.0 * lower + behind))
            .max(0.0)
            .min(hi - lo);
        (lo + sag, hi, brake + sag)
    } else {
        let sag = (0.125 * (brake - 2.0 * upper + behind))
            .max(0.0)
            .min(hi - lo);
        (lo, hi - sag, brake - sag)
    }
}

/// A stage's cone ([`MarchInputs::stage_cone`](super::march::MarchInputs::stage_cone)): the
/// controls are spread over `[lower, upper]`; `brake` is the braking bound at the stage's end
/// that the lowest of them follow ([`follow_stage`](super::common::follow_stage)), NaN where
/// none does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageCone {
    /// The lowest control, rad/s².
    pub lower: f32,
    /// The highest control, rad/s².
    pub upper: f32,
    /// The braking bound at the stage's end, rad/s², or NaN.
    pub brake: f32,
}
