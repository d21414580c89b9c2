//! The stage into the goal (WGSL: the functions of the same names in `shaders/goal.wgsl`): the
//! braking bound followed into it (policy K + 1). Whether a stage may enter the goal at all is
//! the march's (`may_enter_goal`).

use super::common::{rising_stage_time, tangents_hold, DpParams};
use super::march::MarchInputs;

impl MarchInputs<'_> {
    /// In the column right before the goal (`θ_i < θg <= θ_{i+1}`), moving right towards a goal
    /// at positive speeds: the braking bound followed into the goal, from `lower` (`L` here)
    /// rising linearly to its value at θg (the stage's end bound, [`MarchInputs::stage_end_bounds`],
    /// interpolated there), as [`follow_stage`](super::common::follow_stage) follows it over a whole stage: it crosses θg as
    /// its mean does and takes [`rising_stage_time`]. `None` where the bound does not rise over
    /// the stretch or where the tangents fail; it enters the goal where it crosses θg within the
    /// goal's speeds ([`GoalFollow::enters`]). Policy index K + 1 stands for it.
    ///
    /// A stage that may enter the goal holds a constant control, and its lowest, the end's
    /// bound, gave away `2 (L1 − L0)(θg − θ_i)` of `v²` there, which every braking curve into the
    /// goal carries unchanged back to its slowest point: the edge 3.5% slow at a dip to
    /// 0.046 rad/s (1025²), +0.66% of T* in all.
    pub fn goal_follow(&self, i: u32, v0: f32, lower: f32) -> Option<GoalFollow> {
        let end = self.stage_end_bounds(i, v0, lower).0;
        follow_into_goal(self.dp, self.theta(i), self.grid.theta_step, v0, lower, end)
    }
}

/// The braking bound followed into the goal ([`MarchInputs::goal_follow`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalFollow {
    /// Its mean, rad/s² (the constant control that crosses θg at the same speed).
    pub theta_ddot: f32,
    /// θ̇ where it crosses θg, rad/s.
    pub theta_dot: f32,
    /// The time to θg, s.
    pub time: f32,
}

/// [`MarchInputs::goal_follow`] from `(theta, v0)` over a stage of `dtheta` (rad) whose braking
/// bound goes from `lower` to `end_lower` at its end.
pub fn follow_into_goal(
    dp: &DpParams,
    theta: f32,
    dtheta: f32,
    v0: f32,
    lower: f32,
    end_lower: f32,
) -> Option<GoalFollow> {
    if dp.goal_point == 1
        || v0 <= 0.0
        || theta >= dp.goal_theta
        || theta + dtheta < dp.goal_theta
        || dp.goal_theta_dot_hi <= 0.0
    {
        return None;
    }
    let reach = dp.goal_theta - theta;
    let at_goal = lower + (end_lower - lower) * (reach / dtheta);
    let rise = 0.5 * (at_goal - lower);
    // NaN (an end off the grid) or a bound that does not rise: the held controls do as well.
    if rise.is_nan() || rise <= 0.0 {
        return None;
    }
    let mean = lower + rise;
    let disc = v0 * v0 + 2.0 * mean * reach;
    if !tangents_hold(reach, v0, mean, rise) || disc < 0.0 {
        return None;
    }
    let v1 = disc.sqrt();
    Some(GoalFollow {
        theta_ddot: mean,
        theta_dot: v1,
        time: rising_stage_time(reach, v0, v1, mean, rise),
    })
}

impl GoalFollow {
    /// Whether it crosses θg within the goal's speeds, within rounding as
    /// [`goal_entry`](super::common::goal_entry) has it.
    pub fn enters(&self, dp: &DpParams) -> bool {
        let tol = 1e-5 * (1.0 + self.theta_dot.abs());
        self.theta_dot >= dp.goal_theta_dot_lo - tol && self.theta_dot <= dp.goal_theta_dot_hi + tol
    }
}
