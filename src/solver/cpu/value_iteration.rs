//! Twin of `shaders/value_iteration.wgsl`: stage `vi_sweep`, one Jacobi sweep of the paper's
//! fixed-time-step Bellman backup, with the same bindings in the same order.
//!
//! Each of the K controls is held for `dt` with the exact constant-acceleration update
//! `θ → θ + θ̇ dt + ½ u dt²`, `θ̇ → θ̇ + u dt`; the value at the landing point is interpolated
//! bilinearly from `value_in`, conservatively: +inf if the point is outside the grid or any of the
//! four corners is unreachable. A step that enters the goal costs only the time to enter it.
//! Values are column-major (`value[i · ND + j]`), like the march's.

use super::common::{
    column_index, control, goal_entry, grid_coord, in_goal, value_change, ConeParams, DpParams,
    GridParams, NO_CONTROL,
};
use rayon::prelude::*;

/// The value at `(θ, θ̇)` by bilinear interpolation; +inf outside the grid or next to an
/// unreachable node.
pub fn bilinear_sample(grid: &GridParams, value: &[f32], theta: f32, theta_dot: f32) -> f32 {
    let x = (theta - grid.theta_min) / grid.theta_step;
    let y = (theta_dot - grid.theta_dot_min) / grid.theta_dot_step;
    if !(x >= 0.0 && x <= (grid.nt - 1) as f32 && y >= 0.0 && y <= (grid.nd - 1) as f32) {
        return f32::INFINITY;
    }
    let i = (x as u32).min(grid.nt - 2);
    let j = (y as u32).min(grid.nd - 2);
    let (fx, fy) = (x - i as f32, y - j as f32);
    let at = |i: u32, j: u32| value[column_index(grid.nd, i, j)];
    let (v00, v01, v10, v11) = (at(i, j), at(i, j + 1), at(i + 1, j), at(i + 1, j + 1));
    if v00 == f32::INFINITY || v01 == f32::INFINITY || v10 == f32::INFINITY || v11 == f32::INFINITY
    {
        return f32::INFINITY;
    }
    let left = v00 + (v01 - v00) * fy;
    let right = v10 + (v11 - v10) * fy;
    left + (right - left) * fx
}

/// Cost of holding `u` for `dt` from `(θ, θ̇)`, and where it lands.
pub fn vi_stage_cost(
    grid: &GridParams,
    dp: &DpParams,
    value: &[f32],
    theta: f32,
    theta_dot: f32,
    u: f32,
) -> (f32, (f32, f32), bool) {
    let dt = dp.dt;
    let t = goal_entry(dp, theta, theta_dot, u, dt);
    if t >= 0.0 {
        let next = (theta + theta_dot * t + 0.5 * u * t * t, theta_dot + u * t);
        return (t, next, true);
    }
    let next = (
        theta + theta_dot * dt + 0.5 * u * dt * dt,
        theta_dot + u * dt,
    );
    (
        dt + bilinear_sample(grid, value, next.0, next.1),
        next,
        false,
    )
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
