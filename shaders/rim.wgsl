// The march's rims (part of stage `march_column`, appended to march.wgsl): each half-column's
// fastest state from which the goal can still be reached, found by braking, its crease and its
// value at rest. Twin: src/solver/cpu/rim.rs, same names.

// The bits of the largest subnormal f32: largest_speed's "none". Keep in sync with
// src/solver/cpu/rim.rs: BELOW_NORMAL.
const BELOW_NORMAL: u32 = 0x007fffffu;

// Whether (θ_i, speed) crosses θg no faster than limit following the braking bound (twin:
// src/solver/cpu/rim.rs, follows_into_goal).
fn follows_into_goal(i: u32, speed: f32, limit: f32) -> bool {
    let b = column_cone(cone, rim_base + i, speed);
    if (b.feasible == 0u) {
        return false;
    }
    let f = goal_follow(i, speed, b.lower);
    return f.time >= 0.0 && f.theta_dot <= limit;
}

// Whether (θ_i, speed) moving in half's direction can brake over dtheta to no faster than limit
// (a signed θ̇); a motion that reverses first counts as braking.
fn brakes_into(i: u32, half: u32, speed: f32, limit: f32, dtheta: f32) -> bool {
    var v = speed;
    if (half == HALF_NEGATIVE) {
        v = -speed;
    }
    let b = column_cone(cone, rim_base + i, v);
    if (b.feasible == 0u) {
        return false;
    }
    let narrowed = stage_cone(i, v, b.lower, b.upper);
    var brake = narrowed.x;
    if (half == HALF_NEGATIVE) {
        brake = narrowed.y;
    }
    // As the stage costs take it: following the braking bound, or holding the end's.
    let land = follow_stage(v, brake, narrowed.z, dtheta).land;
    return land.dcol == 0 || (half == HALF_POSITIVE && land.v1 <= limit) || (half == HALF_NEGATIVE && land.v1 >= limit);
}

// Which test largest_speed_where bisects (WGSL has no closures): brakes_into over (half,
// dtheta), or follows_into_goal.
const BY_BRAKING: u32 = 0u;
const BY_FOLLOWING: u32 = 1u;

fn speed_holds(by: u32, i: u32, half: u32, speed: f32, limit: f32, dtheta: f32) -> bool {
    if (by == BY_FOLLOWING) {
        return follows_into_goal(i, speed, limit);
    }
    return brakes_into(i, half, speed, limit, dtheta);
}

// The largest speed in [0, s_max] at which the test `by` holds (it holds below a threshold and
// fails above it; 0 where it holds at no normal float), by bisection over the bits of the
// positive floats, which order them.
fn largest_speed_where(by: u32, i: u32, half: u32, s_max: f32, limit: f32, dtheta: f32) -> f32 {
    if (speed_holds(by, i, half, s_max, limit, dtheta)) {
        return s_max;
    }
    if (!(s_max > 1.17549435e-38)) {
        return 0.0;
    }
    var lo = BELOW_NORMAL;
    var hi = bitcast<u32>(s_max);
    while (hi - lo > 1u) {
        let mid = lo + (hi - lo) / 2u;
        if (speed_holds(by, i, half, bitcast<f32>(mid), limit, dtheta)) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    if (lo == BELOW_NORMAL) {
        return 0.0;
    }
    return bitcast<f32>(lo);
}

// The largest speed in [0, s_max] at which brakes_into holds.
fn largest_speed(i: u32, half: u32, s_max: f32, limit: f32, dtheta: f32) -> f32 {
    return largest_speed_where(BY_BRAKING, i, half, s_max, limit, dtheta);
}

// Column i's crease (the full-L arc that enters the goal exactly at its corner) below the
// column's edge, or NaN where there is none.
fn crease_speed(i: u32, top: f32, edge: f32) -> f32 {
    let theta = theta_of(i);
    let dtheta = grid.theta_step;
    if (theta >= dp.goal_theta || dp.goal_theta_dot_hi <= 0.0 || i >= grid.nt - 1u) {
        return nan_f32();
    }
    var limit = rim[rim_base + i + 1u].crease;
    var reach = dtheta;
    let into_goal = theta_of(i + 1u) >= dp.goal_theta;
    if (into_goal) {
        limit = dp.goal_theta_dot_hi;
        reach = dp.goal_theta - theta;
    }
    if (is_nan(limit)) {
        return nan_f32();
    }
    // Into the goal the arc is the goal corner's (held or followed), as the edge's.
    var crease = 0.0;
    if (into_goal) {
        crease = goal_corner_speed(i, top);
    } else {
        crease = largest_speed(i, HALF_POSITIVE, top, limit, reach);
    }
    let b = column_cone(cone, rim_base + i, crease);
    let narrowed = stage_cone(i, crease, b.lower, b.upper);
    let land = follow_stage(crease, narrowed.x, narrowed.z, reach).land;
    if (crease < top && crease < edge && land.dcol == 1 && abs(land.v1 - limit) <= 1e-3 * (1.0 + limit)) {
        return crease;
    }
    return nan_f32();
}

// In the column right before the goal: the fastest state that enters the goal at or below its
// corner (θg, hi), a stage of θg − θ_i (see the twin, src/solver/cpu/rim.rs: goal_corner_speed).
fn goal_corner_speed(i: u32, top: f32) -> f32 {
    if (dp.goal_theta_dot_hi < 0.0 || dp.goal_point == 1u) {
        return 0.0;
    }
    let hi = dp.goal_theta_dot_hi;
    let reach = dp.goal_theta - theta_of(i);
    let held = largest_speed(i, HALF_POSITIVE, top, hi, reach);
    let followed = largest_speed_where(BY_FOLLOWING, i, HALF_POSITIVE, top, hi, reach);
    return max(held, followed);
}

// Only the other half's points are read from rim[i]: they are not written during this pass.
// A half whose edge and crease are known (rim[i].geometry) takes them as they are.
fn column_rim(i: u32, half: u32) -> Rim {
    let old = rim[rim_base + i];
    var r = unreached();
    if (half == HALF_POSITIVE) {
        r.edge_neg = old.edge_neg;
        r.edge_neg_value = old.edge_neg_value;
    } else {
        r.edge_pos = old.edge_pos;
        r.edge_pos_value = old.edge_pos_value;
        r.crease = old.crease;
        r.crease_value = old.crease_value;
    }
    let bit = 1u << half;
    let known = (old.geometry & bit) != 0u;
    r.geometry = old.geometry | bit;
    let theta = theta_of(i);
    let last = grid.nt - 1u;
    let dtheta = grid.theta_step;
    let goal_column = theta >= dp.goal_theta;

    r.zero_value = point_value(i, r, 0.0);

    if (half == HALF_POSITIVE) {
        let top = max(theta_dot_of(grid.nd - 1u), 0.0);
        var edge = 0.0;
        if (known) {
            edge = old.edge_pos;
        } else {
            if (i < last) {
                edge = largest_speed(i, half, top, rim[rim_base + i + 1u].edge_pos, dtheta);
                if (theta_of(i + 1u) >= dp.goal_theta && !goal_column) {
                    edge = max(edge, goal_corner_speed(i, top));
                }
            }
            if (goal_column && dp.goal_theta_dot_hi >= 0.0) {
                edge = max(edge, min(dp.goal_theta_dot_hi, top));
            }
        }
        r.edge_pos = edge;
        r.edge_pos_value = point_value(i, r, edge);

        var crease = old.crease;
        if (!known) {
            crease = crease_speed(i, top, edge);
        }
        if (!is_nan(crease)) {
            r.crease = crease;
            r.crease_value = point_value(i, r, crease);
        }
    } else {
        let bottom = max(-grid.theta_dot_min, 0.0);
        var edge = 0.0;
        if (known) {
            edge = old.edge_neg;
        } else {
            if (i > 0u) {
                edge = -largest_speed(i, half, bottom, rim[rim_base + i - 1u].edge_neg, dtheta);
            }
            if (goal_column && dp.goal_theta_dot_lo <= 0.0) {
                edge = min(edge, max(dp.goal_theta_dot_lo, -bottom));
            }
        }
        r.edge_neg = edge;
        r.edge_neg_value = point_value(i, r, edge);
    }
    return r;
}
