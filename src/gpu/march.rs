//! Dispatch of stage `march_column` (shaders/march.wgsl): one dispatch per column and half,
//! a whole pass encoded in one command buffer, the column and half picked by a dynamic offset
//! into a table of steps. Batched: the problems of one grid march together, every dispatch
//! backing up the same half-column of each of them (`z` = instance), so a batch costs the
//! dispatches of its slowest problem; an instance leaves the batch once it has converged (or
//! used its passes), and its passes and residual are its own, as if it had run alone.

use super::buffers::{self, check_fits};
use super::context::GpuContext;
use crate::cpu::common::{first_positive, goal_values};
use crate::cpu::march::{
    half_step, MarchStep, Rim, HALF_NEGATIVE, HALF_POSITIVE, NO_CONTROL, RIM_LEVELS,
};
use crate::dp::{Method, Problem, Solution, SolveOptions};
use crate::error::{Error, Result};
use crate::stages::MARCH_COLUMN;

/// The most device memory one batch's fields take (the batch is split beyond it).
const MAX_BATCH_BYTES: u64 = 1 << 30;

/// What a dispatch of several columns adds to the residual when its loops ended before its
/// last column (`residual` holds value changes' bits otherwise, never this NaN's).
/// Keep in sync with shaders/march.wgsl: CUT_SHORT.
const CUT_SHORT: u32 = u32::MAX;

/// The loop iterations one invocation may make in a dispatch of several columns. llvmpipe ends
/// every loop of an invocation once it has iterated 65,535 times in all (measured: a run of 129
/// columns at 129 × 41 stopped after 108 of them, and after 40 with the rim computed twice),
/// which this keeps at half.
const LOOP_BUDGET: u32 = 1 << 15;

/// An upper bound on invocation 0's loop iterations per column: the rim (two bisections of
/// `RIM_LEVELS` levels, each level a `cone_clip` of up to 16 iterations; up to four point values,
/// each K + 1 stages with a 5-candidate entry test) and its share of the rows (`chunks` rows, each
/// K + 1 stages). About twice what llvmpipe counted at K = 10 (600 a column).
fn loop_iterations_per_column(controls: u32, chunks: u32) -> u32 {
    let (clip, stage) = (16 + 1, 5 + 1 + 1);
    let rim = 2 * (RIM_LEVELS + 1) * clip + 4 * (controls + 1) * stage + clip;
    rim + chunks * ((controls + 1) * stage + 1) + 1
}

/// How many columns a dispatch of several columns walks, for K = `controls` and half-columns
/// of up to `rows` rows in workgroups of `wg_size`: as many as keep invocation 0 within
/// `LOOP_BUDGET` loop iterations (llvmpipe ends every loop of an invocation after 65,535 in all).
pub fn columns_per_dispatch(controls: u32, rows: u32, wg_size: u32) -> u32 {
    let per_column = loop_iterations_per_column(controls, rows.div_ceil(wg_size).max(1));
    (LOOP_BUDGET / per_column).max(1)
}

/// One pass's steps in order: the positive half right to left, then the negative left to
/// right, `run` columns a step.
pub(crate) fn pass_steps(nt: u32, nd: u32, first_positive: u32, run: u32) -> Vec<MarchStep> {
    let starts = |half: u32| -> Vec<(u32, u32)> {
        (0..nt.div_ceil(run))
            .map(|k| {
                let columns = run.min(nt - k * run);
                let column = if half == HALF_POSITIVE {
                    nt - 1 - k * run
                } else {
                    k * run
                };
                (column, columns)
            })
            .collect()
    };
    [HALF_POSITIVE, HALF_NEGATIVE]
        .into_iter()
        .flat_map(|half| {
            starts(half)
                .into_iter()
                .map(move |(column, columns)| MarchStep {
                    columns,
                    ..half_step(column, half, first_positive, nd)
                })
        })
        .collect()
}

/// Bytes of one [`MarchStep`].
const STEP_BYTES: usize = std::mem::size_of::<MarchStep>();

/// Device bytes per node of one instance: lower, upper, value, policy.
const BYTES_PER_NODE: u64 = 16;

/// Runs the march to convergence on the GPU, calling `on_pass(passes, residual)` after each pass.
pub fn march(
    gpu: &GpuContext,
    problem: &Problem,
    options: &SolveOptions,
    on_pass: impl FnMut(u32, f32) -> bool,
) -> Result<Solution> {
    let mut solutions = march_many(gpu, &[problem], options, on_pass)?;
    Ok(solutions.remove(0))
}

/// Marches every problem to convergence, in batches of problems on the same grid that fit one
/// storage binding and 1 GiB of device fields; `on_pass(pass, residual)` after each pass of a batch
/// (the largest residual of the instances still marching), returning whether to go on.
pub fn march_many(
    gpu: &GpuContext,
    problems: &[&Problem],
    options: &SolveOptions,
    mut on_pass: impl FnMut(u32, f32) -> bool,
) -> Result<Vec<Solution>> {
    let mut solutions: Vec<Option<Solution>> = vec![None; problems.len()];
    let mut todo: Vec<usize> = (0..problems.len()).collect();
    while let Some(&first) = todo.first() {
        let grid = &problems[first].grid_params;
        let (same, rest): (Vec<usize>, Vec<usize>) = todo.iter().partition(|&&k| {
            bytemuck::bytes_of(&problems[k].grid_params) == bytemuck::bytes_of(grid)
        });
        todo = rest;
        let nodes = problems[first].grid.len() as u64;
        check_fits(gpu, &problems[first].grid, nodes * 4, "the march")?;
        let per_batch = (gpu.max_binding_bytes() / (nodes * 4))
            .min(MAX_BATCH_BYTES / (nodes * BYTES_PER_NODE))
            .min(gpu.limits.max_compute_workgroups_per_dimension as u64)
            .max(1) as usize;
        for batch in same.chunks(per_batch) {
            let members: Vec<&Problem> = batch.iter().map(|&k| problems[k]).collect();
            let out = gpu.scoped("the march", || {
                march_batch(gpu, &members, options, &mut on_pass)
            })?;
            for (&k, solution) in batch.iter().zip(out) {
                solutions[k] = Some(solution);
            }
        }
    }
    solutions
        .into_iter()
        .map(|s| s.ok_or_else(|| Error::Gpu("a march of the batch was lost".into())))
        .collect()
}

/// One batch: problems on one grid, their fields concatenated instance by instance.
fn march_batch(
    gpu: &GpuContext,
    problems: &[&Problem],
    options: &SolveOptions,
    on_pass: &mut impl FnMut(u32, f32) -> bool,
) -> Result<Vec<Solution>> {
    let g = &problems[0].grid_params;
    let (nt, nd) = (g.nt, g.nd);
    let n = problems[0].grid.len();
    let count = problems.len();
    let stage = gpu.pipeline(&MARCH_COLUMN);
    super::work::banded(1);

    let concat = |field: &dyn Fn(&Problem) -> Vec<f32>| -> Vec<f32> {
        problems.iter().flat_map(|p| field(p)).collect()
    };
    let value = concat(&|p| goal_values(g, &p.dp));
    let lower = concat(&|p| p.lower.clone());
    let upper = concat(&|p| p.upper.clone());
    let radial: Vec<[f32; 2]> = problems.iter().flat_map(|p| p.radial.clone()).collect();
    let cones: Vec<_> = problems.iter().map(|p| p.cone).collect();
    let dps: Vec<_> = problems.iter().map(|p| p.dp).collect();
    let first_positive = first_positive(g);

    // The steps of one pass, in order: the positive half right to left, the negative left to
    // right; a column each, or runs of columns (see MarchShape).
    let stride = gpu.limits.min_storage_buffer_offset_alignment.max(32) as usize;
    let rows = (nd - first_positive).max(first_positive);
    let run = if gpu.march_several_columns(rows) {
        let controls = problems.iter().map(|p| p.dp.controls).max().unwrap_or(2);
        columns_per_dispatch(controls, rows, gpu.wg_size).min(nt)
    } else {
        1
    };
    let steps = pass_steps(nt, nd, first_positive, run);
    let mut table = vec![0u8; steps.len() * stride];
    for (k, s) in steps.iter().enumerate() {
        table[k * stride..k * stride + STEP_BYTES].copy_from_slice(bytemuck::bytes_of(s));
    }
    let step_buf = buffers::init(gpu, "steps", &table, wgpu::BufferUsages::STORAGE);
    let grid = buffers::uniform(gpu, "grid", g);
    let cones_buf = buffers::storage(gpu, "cones", &cones);
    let dps_buf = buffers::storage(gpu, "dps", &dps);
    let all: Vec<u32> = (0..count as u32).collect();
    let instances = buffers::storage(gpu, "instances", &all);
    let radial_buf = buffers::storage(gpu, "radial", &radial);
    let lower_buf = buffers::storage(gpu, "lower", &lower);
    let upper_buf = buffers::storage(gpu, "upper", &upper);
    drop((lower, upper));
    let value_buf = buffers::storage(gpu, "value", &value);
    drop(value);
    let policy_buf = buffers::storage(gpu, "policy", &vec![NO_CONTROL; n * count]);
    let rim_buf = buffers::storage(gpu, "rim", &vec![Rim::UNREACHED; nt as usize * count]);
    let residual = buffers::storage(gpu, "residual", &vec![0u32; count]);
    let residual_bytes = 4 * count as u64;
    let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("residual readback"),
        size: residual_bytes,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let step = wgpu::BindingResource::Buffer(wgpu::BufferBinding {
        buffer: &step_buf,
        offset: 0,
        size: wgpu::BufferSize::new(STEP_BYTES as u64),
    });
    let bind_group = buffers::bind_group(
        gpu,
        stage,
        &[
            ("grid", grid.as_entire_binding()),
            ("step", step),
            ("cones", cones_buf.as_entire_binding()),
            ("dps", dps_buf.as_entire_binding()),
            ("instances", instances.as_entire_binding()),
            ("radial", radial_buf.as_entire_binding()),
            ("lower", lower_buf.as_entire_binding()),
            ("upper", upper_buf.as_entire_binding()),
            ("value", value_buf.as_entire_binding()),
            ("policy", policy_buf.as_entire_binding()),
            ("rim", rim_buf.as_entire_binding()),
            ("residual", residual.as_entire_binding()),
        ],
    )?;

    let mut passes = vec![0u32; count];
    let mut residuals = vec![f32::INFINITY; count];
    let mut active = all;
    let mut pass = 0u32;
    while !active.is_empty() {
        if pass > 0 {
            gpu.queue
                .write_buffer(&instances, 0, bytemuck::cast_slice(&active));
            super::work::uploaded(4 * active.len() as u64);
        }
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        encoder.clear_buffer(&residual, 0, None);
        {
            let mut compute = encoder.begin_compute_pass(&Default::default());
            compute.set_pipeline(&stage.pipeline);
            for (k, s) in steps.iter().enumerate() {
                if s.rows == 0 {
                    continue;
                }
                compute.set_bind_group(0, &bind_group, &[(k * stride) as u32]);
                // A run of columns: one workgroup per instance walks all their rows.
                let groups = if s.columns > 1 {
                    1
                } else {
                    s.rows.div_ceil(gpu.wg_size)
                };
                compute.dispatch_workgroups(groups, 1, active.len() as u32);
                super::work::dispatched(1);
            }
        }
        encoder.copy_buffer_to_buffer(&residual, 0, &staging, 0, residual_bytes);
        gpu.queue.submit([encoder.finish()]);
        let mut bits = vec![0u32; count];
        super::cone::read_back(gpu, &staging, residual_bytes, residual_bytes, |_, data| {
            bits.copy_from_slice(bytemuck::cast_slice(data));
        })?;
        if bits.contains(&CUT_SHORT) {
            return Err(gpu.error(&format!(
                "the driver ended the march's loops early ({run} columns a dispatch; a limit on \
                 loop iterations per invocation, as llvmpipe's 65,535); set \
                 PHASEDP_GPU_MARCH=one-column"
            )));
        }
        super::work::read_back(residual_bytes);
        super::work::passed(active.len() as u64);
        pass += 1;
        for &k in &active {
            passes[k as usize] += 1;
            residuals[k as usize] = f32::from_bits(bits[k as usize]);
        }
        let worst = active
            .iter()
            .map(|&k| residuals[k as usize])
            .fold(0.0f32, f32::max);
        active.retain(|&k| {
            passes[k as usize] < options.max_passes && residuals[k as usize] > options.tolerance
        });
        if !on_pass(pass, worst) {
            break;
        }
    }
    let value: Vec<f32> = buffers::read(gpu, &value_buf)?;
    let policy: Vec<u32> = buffers::read(gpu, &policy_buf)?;
    let rims: Vec<Rim> = buffers::read(gpu, &rim_buf)?;
    let columns = nt as usize;
    Ok((0..count)
        .map(|k| Solution {
            method: Method::March,
            value: value[k * n..(k + 1) * n].to_vec(),
            policy: policy[k * n..(k + 1) * n].to_vec(),
            rims: rims[k * columns..(k + 1) * columns].to_vec(),
            passes: passes[k],
            residual: residuals[k],
            converged: residuals[k] <= options.tolerance,
        })
        .collect())
}
