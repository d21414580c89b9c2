//! Twin of `shaders/march_init.wgsl`: the march's inputs built from a problem's cone, goal and
//! radial table alone.

use super::common::{
    column_cone, column_index, grid_coord, in_goal, ConeParams, DpParams, GridParams, NO_CONTROL,
};
use super::march::MarchStep;

/// Twin of stage `march_init` (shaders/march_init.wgsl), the same bindings in the same order:
/// the march's inputs at every node of `step`'s band of columns of every instance, `[L, U]` by
/// [`column_cone`] (NaN where infeasible), the start value (0 in the goal, +inf elsewhere) and no
/// control; instance by instance, the band's columns, column-major. The CPU march reads a
/// problem's own fields; this is what the GPU stage is checked against.
#[allow(clippy::too_many_arguments)]
pub fn march_init(
    grid: &GridParams,
    step: &MarchStep,
    cones: &[ConeParams],
    dps: &[DpParams],
    radial: &[[f32; 2]],
    rows: &[[f32; 4]],
    lower: &mut [f32],
    upper: &mut [f32],
    value: &mut [f32],
    policy: &mut [u32],
) {
    let band = step.band_columns as usize * grid.nd as usize;
    for (instance, (cone, dp)) in cones.iter().zip(dps).enumerate() {
        for c in 0..step.band_columns {
            let i = step.band_column + c;
            let theta = grid_coord(grid.theta_min, grid.theta_step, i);
            let column = instance * grid.nt as usize + i as usize;
            for j in 0..grid.nd {
                let theta_dot = grid_coord(grid.theta_dot_min, grid.theta_dot_step, j);
                let bounds = column_cone(cone, radial, rows, column, theta_dot);
                let k = instance * band + column_index(grid.nd, c, j);
                lower[k] = bounds.lower;
                upper[k] = bounds.upper;
                value[k] = if in_goal(dp, theta, theta_dot) {
                    0.0
                } else {
                    f32::INFINITY
                };
                policy[k] = NO_CONTROL;
            }
        }
    }
}
