// The stage into the goal (part of stage `march_column`, appended to march.wgsl): the braking
// bound followed into it (policy K + 1). Twin: src/solver/cpu/goal.rs, same names.

// The braking bound followed into the goal (time < 0: none). Twin: src/solver/cpu/goal.rs,
// GoalFollow.
struct GoalFollow {
    theta_ddot: f32,
    theta_dot: f32,
    time: f32,
}

// Within rounding as goal_entry has it.
fn goal_follow_enters(f: GoalFollow) -> bool {
    let tol = 1e-5 * (1.0 + abs(f.theta_dot));
    return f.theta_dot >= dp.goal_theta_dot_lo - tol && f.theta_dot <= dp.goal_theta_dot_hi + tol;
}

// In the column right before the goal, moving right towards a goal at positive speeds: the
// braking bound followed from lower here to its value at θg (twin: src/solver/cpu/goal.rs,
// MarchInputs::goal_follow).
fn goal_follow(i: u32, v0: f32, lower: f32) -> GoalFollow {
    let end = stage_end_bounds(i, v0, lower).x;
    return follow_into_goal(theta_of(i), grid.theta_step, v0, lower, end);
}

// Twin: src/solver/cpu/goal.rs, follow_into_goal.
fn follow_into_goal(theta: f32, dtheta: f32, v0: f32, lower: f32, end_lower: f32) -> GoalFollow {
    let none = GoalFollow(nan_f32(), nan_f32(), -1.0);
    if (dp.goal_point == 1u || v0 <= 0.0 || theta >= dp.goal_theta || theta + dtheta < dp.goal_theta || dp.goal_theta_dot_hi <= 0.0) {
        return none;
    }
    let reach = dp.goal_theta - theta;
    let at_goal = lower + (end_lower - lower) * (reach / dtheta);
    let rise = 0.5 * (at_goal - lower);
    // NaN (an end off the grid) or a bound that does not rise: the held controls do as well.
    if (!(rise > 0.0)) {
        return none;
    }
    let mean = lower + rise;
    let disc = v0 * v0 + 2.0 * mean * reach;
    if (!tangents_hold(reach, v0, mean, rise) || disc < 0.0) {
        return none;
    }
    let v1 = sqrt(disc);
    return GoalFollow(mean, v1, rising_stage_time(reach, v0, v1, mean, rise));
}
