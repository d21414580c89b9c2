//! Dispatch of stage `vi_sweep` (shaders/value_iteration.wgsl): Jacobi sweeps with ping-pong
//! value buffers, several sweeps per submission, the residual read after each submission.

use super::buffers::{self, check_fits};
use super::context::GpuContext;
use crate::cpu::march::NO_CONTROL;
use crate::dp::{Method, Problem, Solution, SolveOptions};
use crate::error::Result;
use crate::stages::VI_SWEEP;

/// Sweeps encoded per submission (the residual is that of the last one).
const SWEEPS_PER_SUBMIT: u32 = 8;

/// Value iteration to convergence on the GPU, calling `on_pass(sweeps, residual)` per submission.
pub fn value_iteration(
    gpu: &GpuContext,
    problem: &Problem,
    options: &SolveOptions,
    on_pass: impl FnMut(u32, f32) -> bool,
) -> Result<Solution> {
    check_fits(
        gpu,
        &problem.grid,
        problem.grid.len() as u64 * 4,
        "value iteration",
    )?;
    super::work::banded(1);
    gpu.scoped("value iteration", || {
        value_iteration_scoped(gpu, problem, options, on_pass)
    })
}

fn value_iteration_scoped(
    gpu: &GpuContext,
    problem: &Problem,
    options: &SolveOptions,
    mut on_pass: impl FnMut(u32, f32) -> bool,
) -> Result<Solution> {
    let g = &problem.grid_params;
    let n = problem.grid.len();
    let max_groups = gpu.limits.max_compute_workgroups_per_dimension;
    if g.nt > max_groups || g.nd.div_ceil(gpu.wg_size) > max_groups {
        return Err(crate::cone::too_large(
            &problem.grid,
            format!("value iteration dispatches one workgroup row per column and the GPU allows at most {max_groups}"),
        ));
    }
    let stage = gpu.pipeline(&VI_SWEEP);
    let cone = buffers::uniform(gpu, "cone", &problem.cone);
    let grid = buffers::uniform(gpu, "grid", g);
    let dp = buffers::uniform(gpu, "dp", &problem.dp);
    let lower = buffers::storage(gpu, "lower", &problem.lower);
    let upper = buffers::storage(gpu, "upper", &problem.upper);
    let values = [
        buffers::storage(gpu, "value_a", &vec![f32::INFINITY; n]),
        buffers::storage(gpu, "value_b", &vec![f32::INFINITY; n]),
    ];
    let policy = buffers::storage(gpu, "policy", &vec![NO_CONTROL; n]);
    let residual = buffers::storage(gpu, "residual", &[0u32]);
    let groups = |from: usize| {
        buffers::bind_group(
            gpu,
            stage,
            &[
                ("cone", cone.as_entire_binding()),
                ("grid", grid.as_entire_binding()),
                ("dp", dp.as_entire_binding()),
                ("lower", lower.as_entire_binding()),
                ("upper", upper.as_entire_binding()),
                ("value_in", values[from].as_entire_binding()),
                ("value_out", values[1 - from].as_entire_binding()),
                ("policy", policy.as_entire_binding()),
                ("residual", residual.as_entire_binding()),
            ],
        )
    };
    let bind_groups = [groups(0)?, groups(1)?];
    let (mut sweeps, mut res, mut current) = (0u32, f32::INFINITY, 0usize);
    while sweeps < options.max_passes && res > options.tolerance {
        let batch = SWEEPS_PER_SUBMIT.min(options.max_passes - sweeps);
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        for b in 0..batch {
            if b + 1 == batch {
                encoder.clear_buffer(&residual, 0, None);
            }
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_pipeline(&stage.pipeline);
            pass.set_bind_group(0, &bind_groups[current], &[]);
            pass.dispatch_workgroups(g.nd.div_ceil(gpu.wg_size), g.nt, 1);
            super::work::dispatched(1);
            drop(pass);
            current = 1 - current;
        }
        gpu.queue.submit([encoder.finish()]);
        res = buffers::residual(gpu, &residual)?;
        sweeps += batch;
        super::work::passed(batch as u64);
        if !on_pass(sweeps, res) {
            break;
        }
    }
    Ok(Solution {
        method: Method::ValueIteration,
        value: buffers::read(gpu, &values[current])?,
        policy: buffers::read(gpu, &policy)?,
        rims: Vec::new(),
        passes: sweeps,
        residual: res,
        converged: res <= options.tolerance,
    })
}
