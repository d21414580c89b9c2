//! Twin of `shaders/value_iteration.wgsl`: stage `vi_sweep`, one Jacobi sweep of the paper's
//! fixed-time-step Bellman backup, with the same bindings in the same order.
//!
//! Each of the K controls is held for `dt` with the exact constant-acceleration update
//! `θ → θ + θ̇ dt + ½ u dt²`, `θ̇ → θ̇ + u dt`; the value at the landing point is interpolated
//! bilinearly from `value_in` ([`edge_sample`]: +inf outside the grid, a cell with an
//! unreachable corner read from its reachable ones). A step that enters the goal within the grid
//! ([`stays_in_grid`]) costs only the time to enter it; a goal at one speed may also be entered
//! along the exact arc of [`goal_arc`] (policy index K).
//! Values are column-major (`value[i · ND + j]`), like the march's.

use super::common::{
    column_index, control, goal_entry, grid_coord, in_goal, value_change, ConeParams, DpParams,
    GridParams, NO_CONTROL,
};
use rayon::prelude::*;

/// The cell of the grid that holds `(θ, θ̇)`: its first node `(i, j)` and the point's place in
/// it `(fx, fy)`, each in `[0, 1]`; None outside the grid.
fn cell_of(grid: &GridParams, theta: f32, theta_dot: f32) -> Option<(u32, u32, f32, f32)> {
    let x = (theta - grid.theta_min) / grid.theta_step;
    let y = (theta_dot - grid.theta_dot_min) / grid.theta_dot_step;
    if !(x >= 0.0 && x <= (grid.nt - 1) as f32 && y >= 0.0 && y <= (grid.nd - 1) as f32) {
        return None;
    }
    let i = (x as u32).min(grid.nt - 2);
    let j = (y as u32).min(grid.nd - 2);
    Some((i, j, x - i as f32, y - j as f32))
}

/// The four corners of a cell, `(i, j)`, `(i, j + 1)`, `(i + 1, j)`, `(i + 1, j + 1)`.
fn corners(grid: &GridParams, value: &[f32], i: u32, j: u32) -> [f32; 4] {
    let at = |i: u32, j: u32| value[column_index(grid.nd, i, j)];
    [at(i, j), at(i, j + 1), at(i + 1, j), at(i + 1, j + 1)]
}

/// Whether no corner is unreachable (+inf).
fn all_reachable(v: [f32; 4]) -> bool {
    v[0] != f32::INFINITY && v[1] != f32::INFINITY && v[2] != f32::INFINITY && v[3] != f32::INFINITY
}

/// Bilinear interpolation in a cell whose corners are `v`.
fn bilinear(v: [f32; 4], fx: f32, fy: f32) -> f32 {
    let left = v[0] + (v[1] - v[0]) * fy;
    let right = v[2] + (v[3] - v[2]) * fy;
    left + (right - left) * fx
}

/// The value at `(θ, θ̇)` by bilinear interpolation, conservatively: +inf outside the grid or
/// next to an unreachable node. The executing controller reads its solve this way
/// ([`crate::solver::rollout::period_choice`]): a period held toward the reachable set's edge
/// keeps a cell of room.
pub fn bilinear_sample(grid: &GridParams, value: &[f32], theta: f32, theta_dot: f32) -> f32 {
    let Some((i, j, fx, fy)) = cell_of(grid, theta, theta_dot) else {
        return f32::INFINITY;
    };
    let v = corners(grid, value, i, j);
    if !all_reachable(v) {
        return f32::INFINITY;
    }
    bilinear(v, fx, fy)
}

/// Value iteration's reading of the value at a landing point `(θ, θ̇)`: bilinear interpolation
/// where the cell's four corners are reachable, +inf outside the grid; in a cell across the
/// edge of the reachable set, its reachable corners with their bilinear weights renormalised,
/// and +inf where those weights sum to less than ½. Read conservatively
/// ([`bilinear_sample`]), the reachable set shrinks by a cell at every step along its edge,
/// where a time-optimal path runs (canonical scenario, default step, V(start) − T*: +2.8%,
/// +1.6%, +0.96% at 257², 513², 1025² that way; +1.4%, +1.0%, +0.70% this way). This way errs
/// the other way, by up to about half a cell a step: values may reach a little past the true
/// edge, where a rollout can find no control left.
pub fn edge_sample(grid: &GridParams, value: &[f32], theta: f32, theta_dot: f32) -> f32 {
    let Some((i, j, fx, fy)) = cell_of(grid, theta, theta_dot) else {
        return f32::INFINITY;
    };
    let v = corners(grid, value, i, j);
    if all_reachable(v) {
        return bilinear(v, fx, fy);
    }
    let weights = [
        (1.0 - fx) * (1.0 - fy),
        (1.0 - fx) * fy,
        fx * (1.0 - fy),
        fx * fy,
    ];
    let (mut sum, mut weight) = (0.0f32, 0.0f32);
    for k in 0..4 {
        if v[k] != f32::INFINITY {
            sum += v[k] * weights[k];
            weight += weights[k];
        }
    }
    if weight < 0.5 {
        return f32::INFINITY;
    }
    sum / weight
}

/// Whether the motion `θ0 + v0 t + ½ u t²` stays at or below the grid's last column `θmax`
/// (within rounding) over `[0, t]`: a goal entered beyond the grid's end is not entered (the
/// march's stages never leave the grid either; a step that stopped past a problem's end would
/// count as stopping at it).
pub fn stays_in_grid(grid: &GridParams, theta0: f32, v0: f32, u: f32, t: f32) -> bool {
    let theta_max = grid_coord(grid.theta_min, grid.theta_step, grid.nt - 1);
    let vertex = if u < 0.0 { (-v0 / u).clamp(0.0, t) } else { t };
    let at_end = theta0 + v0 * t + 0.5 * u * t * t;
    let at_vertex = theta0 + v0 * vertex + 0.5 * u * vertex * vertex;
    let tol = 1e-5 * (1.0 + theta_max.abs());
    at_end.max(at_vertex) <= theta_max + tol
}

/// For a goal at one speed (`θ̇ = s`, as "stop at the end" is): the constant θ̈ from `(θ, θ̇)`
/// that ends exactly on `(θg, s)`, moving forward, within the node's cone `[lower, upper]`, and
/// within one step `dt` or from the column next to the goal: `(θ̈, time)`, or None. Fixed steps
/// of spread controls land on a single speed only by chance (a drag problem stopping at its end
/// reached no node but the goal's own), so value iteration may also end on it along this arc;
/// from the next column it may take longer than a step (a stop within a cell takes
/// `sqrt(2 Δθ / |L|)`, which a fine grid's step is shorter than), as the march's last stage does.
pub fn goal_arc(
    grid: &GridParams,
    dp: &DpParams,
    theta: f32,
    theta_dot: f32,
    lower: f32,
    upper: f32,
) -> Option<(f32, f32)> {
    let speed = dp.goal_theta_dot_lo;
    let to_goal = dp.goal_theta - theta;
    let moving = theta_dot + speed > 0.0;
    if dp.goal_theta_dot_hi != speed || to_goal <= 0.0 || theta_dot < 0.0 || speed < 0.0 || !moving
    {
        return None;
    }
    let time = 2.0 * to_goal / (theta_dot + speed);
    let u = (speed * speed - theta_dot * theta_dot) / (2.0 * to_goal);
    let next_column = to_goal < 1.5 * grid.theta_step;
    ((time <= dp.dt || next_column) && u >= lower && u <= upper).then_some((u, time))
}

/// Cost of holding `u` for `dt` from `(θ, θ̇)`, and where it lands: value iteration's stage,
/// its landing read by [`edge_sample`].
#[inline]
pub fn vi_stage_cost(
    grid: &GridParams,
    dp: &DpParams,
    value: &[f32],
    theta: f32,
    theta_dot: f32,
    u: f32,
) -> (f32, (f32, f32), bool) {
    held_stage_cost(grid, dp, theta, theta_dot, u, |x, y| {
        edge_sample(grid, value, x, y)
    })
}

/// Cost of holding `u` for `dt` from `(θ, θ̇)`, and where it lands, its landing read by
/// `sample`: the time to the goal where the motion enters it within the step and the grid, else
/// `dt` plus the value where it lands.
pub fn held_stage_cost(
    grid: &GridParams,
    dp: &DpParams,
    theta: f32,
    theta_dot: f32,
    u: f32,
    sample: impl Fn(f32, f32) -> f32,
) -> (f32, (f32, f32), bool) {
    let dt = dp.dt;
    let t = goal_entry(dp, theta, theta_dot, u, dt);
    if t >= 0.0 && stays_in_grid(grid, theta, theta_dot, u, t) {
        let next = (theta + theta_dot * t + 0.5 * u * t * t, theta_dot + u * t);
        return (t, next, true);
    }
    let next = (
        theta + theta_dot * dt + 0.5 * u * dt * dt,
        theta_dot + u * dt,
    );
    (dt + sample(next.0, next.1), next, false)
}

/// Stage `vi_sweep`: one Jacobi sweep, `value_in` to `value_out`; returns the largest change.
#[allow(clippy::too_many_arguments)]
pub fn vi_sweep(
    _cone: &ConeParams,
    grid: &GridParams,
    dp: &DpParams,
    lower: &[f32],
    upper: &[f32],
    value_in: &[f32],
    value_out: &mut [f32],
    policy: &mut [u32],
) -> f32 {
    let nd = grid.nd as usize;
    value_out
        .par_chunks_mut(nd)
        .zip(policy.par_chunks_mut(nd))
        .enumerate()
        .map(|(i, (out, pol))| {
            let theta = grid_coord(grid.theta_min, grid.theta_step, i as u32);
            let mut residual = 0.0f32;
            for j in 0..nd {
                let theta_dot = grid_coord(grid.theta_dot_min, grid.theta_dot_step, j as u32);
                let k = column_index(grid.nd, i as u32, j as u32);
                let (mut best, mut best_k) = (f32::INFINITY, NO_CONTROL);
                if in_goal(dp, theta, theta_dot) {
                    best = 0.0;
                } else if !lower[k].is_nan() {
                    for c in 0..dp.controls {
                        let u = control(lower[k], upper[k], c, dp.controls);
                        let (cost, _, _) = vi_stage_cost(grid, dp, value_in, theta, theta_dot, u);
                        if cost < best {
                            best = cost;
                            best_k = c;
                        }
                    }
                    if let Some((_, time)) =
                        goal_arc(grid, dp, theta, theta_dot, lower[k], upper[k])
                    {
                        if time < best {
                            best = time;
                            best_k = dp.controls;
                        }
                    }
                }
                let old = value_in[k];
                if old != best {
                    residual = residual.max(value_change(old, best));
                }
                out[j] = best;
                pol[j] = best_k;
            }
            residual
        })
        .reduce(|| 0.0, f32::max)
}

/// The read-only inputs of value iteration, in the shader's binding order.
#[derive(Clone, Copy, Debug)]
pub struct ViInputs<'a> {
    /// The model's constants of the cone clip.
    pub cone: &'a ConeParams,
    /// The grid.
    pub grid: &'a GridParams,
    /// Goal, controls and the step `dt`.
    pub dp: &'a DpParams,
    /// `L` per node, column-major, NaN where infeasible.
    pub lower: &'a [f32],
    /// `U` per node, column-major.
    pub upper: &'a [f32],
}

/// Value iteration to convergence on the CPU, calling `on_pass(sweeps, residual)` after each
/// sweep and stopping when it returns false. Returns (value, policy, sweeps, residual).
pub fn value_iteration(
    inputs: &ViInputs,
    tolerance: f32,
    max_sweeps: u32,
    mut on_pass: impl FnMut(u32, f32) -> bool,
) -> (Vec<f32>, Vec<u32>, u32, f32) {
    let g = inputs.grid;
    let n = g.nt as usize * g.nd as usize;
    let mut value = vec![f32::INFINITY; n];
    let mut next = vec![f32::INFINITY; n];
    let mut policy = vec![NO_CONTROL; n];
    let (mut sweeps, mut residual) = (0, f32::INFINITY);
    while sweeps < max_sweeps && residual > tolerance {
        residual = vi_sweep(
            inputs.cone,
            g,
            inputs.dp,
            inputs.lower,
            inputs.upper,
            &value,
            &mut next,
            &mut policy,
        );
        std::mem::swap(&mut value, &mut next);
        sweeps += 1;
        if !on_pass(sweeps, residual) {
            break;
        }
    }
    (value, policy, sweeps, residual)
}
