//! The march's rims: each half-column's fastest state from which the goal can still be
//! reached, found by braking (WGSL: the functions of the same names in `shaders/rim.wgsl`).

use super::common::follow_stage;
use super::march::{MarchInputs, MarchState, Rim, BELOW_NORMAL, HALF_NEGATIVE, HALF_POSITIVE};

impl MarchInputs<'_> {
    /// Whether the state at column `i` moving in `half`'s direction at `speed` (rad/s) can brake
    /// (u = L rightward, u = U leftward) over `dtheta` to a velocity no faster than `limit`
    /// (a signed θ̇). A motion that reverses first does not bound the edge and counts as braking.
    pub fn brakes_into(&self, i: u32, half: u32, speed: f32, limit: f32, dtheta: f32) -> bool {
        let v = if half == HALF_POSITIVE { speed } else { -speed };
        let b = self.cone_at(i, v);
        if b.feasible == 0 {
            return false;
        }
        let cone = self.stage_cone(i, v, b.lower, b.upper);
        let brake = if half == HALF_POSITIVE {
            cone.lower
        } else {
            cone.upper
        };
        // As the stage costs take it: following the braking bound, or holding the end's.
        let (_, land) = follow_stage(v, brake, cone.brake, dtheta);
        land.dcol == 0
            || (half == HALF_POSITIVE && land.v1 <= limit)
            || (half == HALF_NEGATIVE && land.v1 >= limit)
    }

    /// The largest speed in `[0, s_max]` for which [`MarchInputs::brakes_into`] holds (it holds
    /// below a threshold and fails above it), by [`largest_speed_where`].
    pub fn largest_speed(&self, i: u32, half: u32, s_max: f32, limit: f32, dtheta: f32) -> f32 {
        largest_speed_where(s_max, |v| self.brakes_into(i, half, v, limit, dtheta))
    }

    /// Whether the state at column `i` (right before the goal) moving right at `speed` crosses θg
    /// no faster than `limit` following the braking bound ([`MarchInputs::goal_follow`]).
    pub fn follows_into_goal(&self, i: u32, speed: f32, limit: f32) -> bool {
        let b = self.cone_at(i, speed);
        b.feasible != 0
            && self
                .goal_follow(i, speed, b.lower)
                .is_some_and(|f| f.theta_dot <= limit)
    }

    /// Column `i`'s rim for a pass over `half`.
    ///
    /// Only the other half's points are read from `old` (they are not written during this pass),
    /// so concurrent workers never read what one of them is writing.
    pub fn column_rim(&self, state: &impl MarchState, i: u32, half: u32, old: &Rim) -> Rim {
        let mut rim = Rim::UNREACHED;
        if half == HALF_POSITIVE {
            rim.edge_neg = old.edge_neg;
            rim.edge_neg_value = old.edge_neg_value;
        } else {
            rim.edge_pos = old.edge_pos;
            rim.edge_pos_value = old.edge_pos_value;
            rim.crease = old.crease;
            rim.crease_value = old.crease_value;
        }
        let bit = 1u32 << half;
        let known = old.geometry & bit != 0;
        rim.geometry = old.geometry | bit;
        let theta = self.theta(i);
        let dp = self.dp;
        let last = self.grid.nt - 1;
        let dtheta = self.grid.theta_step;
        let goal_column = theta >= dp.goal_theta;

        // θ̇ = 0: both directions are open; the other half's values are the latest known.
        rim.zero_value = self.point_value(state, i, &rim, 0.0);

        if half == HALF_POSITIVE {
            let top = self.theta_dot_max().max(0.0);
            // The fastest state that can brake into the reachable part of the next column.
            let mut edge = 0.0f32;
            if known {
                edge = old.edge_pos;
            } else {
                if i < last {
                    edge = self.largest_speed(i, half, top, state.rim(i + 1).edge_pos, dtheta);
                    if self.theta(i + 1) >= dp.goal_theta && !goal_column {
                        edge = edge.max(self.goal_corner_speed(i, top));
                    }
                }
                if goal_column && dp.goal_theta_dot_hi >= 0.0 {
                    edge = edge.max(dp.goal_theta_dot_hi.min(top));
                }
            }
            rim.edge_pos = edge;
            rim.edge_pos_value = self.point_value(state, i, &rim, edge);

            // The crease: the full-L arc that enters the goal exactly at its corner.
            let crease = if known {
                old.crease
            } else {
                self.crease_speed(state, i, top, edge)
            };
            if !crease.is_nan() {
                rim.crease = crease;
                rim.crease_value = self.point_value(state, i, &rim, crease);
            }
        } else {
            let bottom = (-self.grid.theta_dot_min).max(0.0);
            // The fastest leftward state that can brake into the reachable part of column i − 1.
            let mut edge = 0.0f32;
            if known {
                edge = old.edge_neg;
            } else {
                if i > 0 {
                    edge = -self.largest_speed(i, half, bottom, state.rim(i - 1).edge_neg, dtheta);
                }
                if goal_column && dp.goal_theta_dot_lo <= 0.0 {
                    edge = edge.min(dp.goal_theta_dot_lo.max(-bottom));
                }
            }
            rim.edge_neg = edge;
            rim.edge_neg_value = self.point_value(state, i, &rim, edge);
        }
        rim
    }

    /// In the column right before the goal: the fastest state that enters the goal at or below
    /// its corner `(θg, hi)`, a stage of `θg − θ_i` (0 where the goal has no θ̇ >= 0, or is a
    /// point). Braking into
    /// the next column's edge instead gives away the stretch from θg to that column, and every
    /// column before it inherits the loss: where gravity pulls the block on into the goal (`L >
    /// 0` there) that stretch was the largest error of the whole solve.
    fn goal_corner_speed(&self, i: u32, top: f32) -> f32 {
        let dp = self.dp;
        // A point goal (time-to-come's) is entered exactly or not at all: its edge is the march's.
        if dp.goal_theta_dot_hi < 0.0 || dp.goal_point == 1 {
            return 0.0;
        }
        let (hi, reach) = (dp.goal_theta_dot_hi, dp.goal_theta - self.theta(i));
        let held = self.largest_speed(i, HALF_POSITIVE, top, hi, reach);
        let followed = largest_speed_where(top, |v| self.follows_into_goal(i, v, hi));
        held.max(followed)
    }

    /// Column `i`'s crease (the full-L arc that enters the goal exactly at its corner) below the
    /// column's edge `edge`, or NaN where there is none.
    fn crease_speed(&self, state: &impl MarchState, i: u32, top: f32, edge: f32) -> f32 {
        let (dp, theta) = (self.dp, self.theta(i));
        let dtheta = self.grid.theta_step;
        if theta >= dp.goal_theta || dp.goal_theta_dot_hi <= 0.0 || i >= self.grid.nt - 1 {
            return f32::NAN;
        }
        let mut limit = state.rim(i + 1).crease;
        let mut reach = dtheta;
        let into_goal = self.theta(i + 1) >= dp.goal_theta;
        if into_goal {
            limit = dp.goal_theta_dot_hi;
            reach = dp.goal_theta - theta;
        }
        if limit.is_nan() {
            return f32::NAN;
        }
        // Into the goal the arc is the goal corner's (held or followed), as the edge's.
        let crease = if into_goal {
            self.goal_corner_speed(i, top)
        } else {
            self.largest_speed(i, HALF_POSITIVE, top, limit, reach)
        };
        let b = self.cone_at(i, crease);
        let cone = self.stage_cone(i, crease, b.lower, b.upper);
        let (_, land) = follow_stage(crease, cone.lower, cone.brake, reach);
        // A crease that ends at the feasibility boundary or above the edge is no crease.
        if crease < top
            && crease < edge
            && land.dcol == 1
            && (land.v1 - limit).abs() <= 1e-3 * (1.0 + limit)
        {
            crease
        } else {
            f32::NAN
        }
    }
}

/// The largest speed in `[0, s_max]` for which `holds` holds (it holds below a threshold and
/// fails above it; 0 where it holds at no normal float), by bisection over the bits of the
/// positive floats, which order them: the edge to f32's resolution at every speed. A lattice of
/// `s_max / 2²⁴` steps instead rounded each column's edge down by half a step on average, and
/// along a braking curve of 85 columns into a dip to 0.047 rad/s (2049²) that put the edge
/// 1.5% slow there. Twin: shaders/rim.wgsl, `largest_speed_where`.
pub fn largest_speed_where(s_max: f32, holds: impl Fn(f32) -> bool) -> f32 {
    if holds(s_max) {
        return s_max;
    }
    if s_max.is_nan() || s_max <= f32::MIN_POSITIVE {
        return 0.0;
    }
    let (mut lo, mut hi) = (BELOW_NORMAL, s_max.to_bits());
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if holds(f32::from_bits(mid)) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    if lo == BELOW_NORMAL {
        0.0
    } else {
        f32::from_bits(lo)
    }
}
