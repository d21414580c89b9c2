//! Dispatch of stage `march_column` (shaders/march.wgsl): one dispatch per column and half, a
//! whole pass encoded in one command buffer, the column and half picked by a dynamic offset into
//! a table of steps.

use super::buffers::{self, check_fits};
use super::context::{GpuContext, WG_SIZE};
use crate::cpu::common::{first_positive, goal_values};
use crate::cpu::march::{half_step, Rim, HALF_NEGATIVE, HALF_POSITIVE, NO_CONTROL};
use crate::dp::{Method, Problem, Solution, SolveOptions};
use crate::error::Result;
use crate::stages::MARCH_COLUMN;

/// Runs the march to convergence on the GPU, calling `on_pass(passes, residual)` after each pass.
pub fn march(
    gpu: &GpuContext,
    problem: &Problem,
    options: &SolveOptions,
    on_pass: impl FnMut(u32, f32) -> bool,
) -> Result<Solution> {
    check_fits(
        gpu,
        &problem.grid,
        problem.grid.len() as u64 * 4,
        "the march",
    )?;
    super::work::banded(1);
    gpu.scoped("the march", || march_scoped(gpu, problem, options, on_pass))
}

fn march_scoped(
    gpu: &GpuContext,
    problem: &Problem,
    options: &SolveOptions,
    mut on_pass: impl FnMut(u32, f32) -> bool,
) -> Result<Solution> {
    let g = &problem.grid_params;
    let (nt, nd) = (g.nt, g.nd);
    let n = problem.grid.len();
    let stage = gpu.pipeline(&MARCH_COLUMN);

    let value = goal_values(g, &problem.dp);
    let first_positive = first_positive(g);

    // The steps of one pass, in order: the positive half right to left, the negative left to right.
    let stride = gpu.limits.min_uniform_buffer_offset_alignment.max(16) as usize;
    let steps: Vec<_> = (0..nt)
        .rev()
        .map(|c| half_step(c, HALF_POSITIVE, first_positive, nd))
        .chain((0..nt).map(|c| half_step(c, HALF_NEGATIVE, first_positive, nd)))
        .collect();
    let mut table = vec![0u8; steps.len() * stride];
    for (k, s) in steps.iter().enumerate() {
        table[k * stride..k * stride + 16].copy_from_slice(bytemuck::bytes_of(s));
    }
    let step_buf = buffers::init(gpu, "steps", &table, wgpu::BufferUsages::UNIFORM);
    let cone = buffers::uniform(gpu, "cone", &problem.cone);
    let grid = buffers::uniform(gpu, "grid", g);
    let dp = buffers::uniform(gpu, "dp", &problem.dp);
    let radial = buffers::storage(gpu, "radial", &problem.radial);
    let lower = buffers::storage(gpu, "lower", &problem.lower);
    let upper = buffers::storage(gpu, "upper", &problem.upper);
    let value_buf = buffers::storage(gpu, "value", &value);
    let policy_buf = buffers::storage(gpu, "policy", &vec![NO_CONTROL; n]);
    let rim_buf = buffers::storage(gpu, "rim", &vec![Rim::UNREACHED; nt as usize]);
    let residual = buffers::storage(gpu, "residual", &[0u32]);
    let step = wgpu::BindingResource::Buffer(wgpu::BufferBinding {
        buffer: &step_buf,
        offset: 0,
        size: wgpu::BufferSize::new(16),
    });
    let bind_group = buffers::bind_group(
        gpu,
        stage,
        &[
            ("cone", cone.as_entire_binding()),
            ("grid", grid.as_entire_binding()),
            ("dp", dp.as_entire_binding()),
            ("step", step),
            ("radial", radial.as_entire_binding()),
            ("lower", lower.as_entire_binding()),
            ("upper", upper.as_entire_binding()),
            ("value", value_buf.as_entire_binding()),
            ("policy", policy_buf.as_entire_binding()),
            ("rim", rim_buf.as_entire_binding()),
            ("residual", residual.as_entire_binding()),
        ],
    )?;

    let (mut passes, mut res) = (0, f32::INFINITY);
    while passes < options.max_passes && res > options.tolerance {
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        encoder.clear_buffer(&residual, 0, None);
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_pipeline(&stage.pipeline);
            for (k, s) in steps.iter().enumerate() {
                if s.rows == 0 {
                    continue;
                }
                pass.set_bind_group(0, &bind_group, &[(k * stride) as u32]);
                pass.dispatch_workgroups(s.rows.div_ceil(WG_SIZE), 1, 1);
                super::work::dispatched(1);
            }
        }
        gpu.queue.submit([encoder.finish()]);
        res = buffers::residual(gpu, &residual)?;
        passes += 1;
        super::work::passed(1);
        if !on_pass(passes, res) {
            break;
        }
    }
    Ok(Solution {
        method: Method::March,
        value: buffers::read(gpu, &value_buf)?,
        policy: buffers::read(gpu, &policy_buf)?,
        rims: buffers::read(gpu, &rim_buf)?,
        passes,
        residual: res,
        converged: res <= options.tolerance,
    })
}
