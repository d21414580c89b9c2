//! Twin of `shaders/cone.wgsl`: stage `cone_field`, the same bindings in the same order.

use super::common::{cone_clip, grid_coord, ConeParams, GridParams};
use glam::Vec2;
use rayon::prelude::*;

/// `[L, U]` (NaN where infeasible) and the feasibility flag at every node of a band of rows.
///
/// Where the shader runs one invocation per node, this runs one row per rayon task: `lower`,
/// `upper` and `feasible` hold `grid.rows × grid.nt` nodes, row-major.
pub fn cone_field(
    cone: &ConeParams,
    grid: &GridParams,
    radial: &[[f32; 2]],
    lower: &mut [f32],
    upper: &mut [f32],
    feasible: &mut [u32],
) {
    let nt = grid.nt as usize;
    lower
        .par_chunks_mut(nt)
        .zip(upper.par_chunks_mut(nt))
        .zip(feasible.par_chunks_mut(nt))
        .enumerate()
        .for_each(|(band_row, ((lower, upper), feasible))| {
            let theta_dot = grid_coord(
                grid.theta_dot_min,
                grid.theta_dot_step,
                grid.row_offset + band_row as u32,
            );
            for i in 0..nt {
                let bounds = cone_clip(cone, Vec2::from(radial[i]), theta_dot);
                lower[i] = bounds.lower;
                upper[i] = bounds.upper;
                feasible[i] = bounds.feasible;
            }
        });
}
