//! Dispatch of stage `march_column` (shaders/march.wgsl): one dispatch per column and half,
//! a whole pass encoded in one command buffer, the column and half picked by a dynamic offset
//! into a table of steps. Batched: the problems of one grid march together, every dispatch
//! backing up the same half-column of each of them (`z` = instance), so a batch costs the
//! dispatches of its slowest problem; an instance leaves the batch once it has converged (or
//! used its passes), and its passes and residual are its own, as if it had run alone.

use super::buffers::{self, check_fits};
use super::context::GpuContext;
use crate::error::{Error, Result};
use crate::solver::cpu::common::{first_positive, goal_values};
use crate::solver::cpu::march::{
    half_step, MarchStep, Rim, HALF_NEGATIVE, HALF_POSITIVE, NO_CONTROL, RIM_LEVELS,
};
use crate::solver::dp::{Method, Problem, Solution, SolveOptions};
use crate::solver::stages::{MARCH_COLUMN, MARCH_INIT};

/// The most device memory one batch's fields take (the batch is split beyond it).
const MAX_BATCH_BYTES: u64 = 1 << 30;

/// What a dispatch of several columns adds to the residual when its loops ended before its
/// last column (`residual` holds value changes' bits otherwise, never this NaN's).
/// Keep in sync with shaders/march.wgsl: CUT_SHORT.
const CUT_SHORT: u32 = u32::MAX;

/// The loop iterations one invocation may make in a dispatch of several columns. llvmpipe ends
/// every loop of an invocation once it has iterated 65,535 times in all, silently (found with
/// the polygon clip of the time: a run of 129 columns at 129 × 41 stopped after 108 of them, and
/// after 40 with the rim computed twice); this keeps within half of that.
const LOOP_BUDGET: u32 = 1 << 15;

/// An upper bound on invocation 0's loop iterations per column: the rim (two bisections of
/// `RIM_LEVELS` levels, and up to four point values, each K + 1 stages whose goal test walks 5
/// candidates; `cone_clip` has no loop) and its share of the rows (`chunks` rows, each K + 1
/// stages). At K = 10: 382 a column with one slice of rows, 1,454 with 17; measured on llvmpipe
/// (runs over 1025 columns that were or were not cut short): between 82 and 109, and between
/// 218 and 328.
fn loop_iterations_per_column(controls: u32, chunks: u32) -> u32 {
    let stage = 1 + 5;
    let rim = 2 * (RIM_LEVELS + 1) + 4 * (controls + 1) * stage;
    rim + chunks * ((controls + 1) * stage + 1) + 1
}

/// How many columns a dispatch of several columns walks, for K = `controls` and half-columns
/// of up to `rows` rows in workgroups of `wg_size`: as many as keep invocation 0 within
/// `LOOP_BUDGET` loop iterations (llvmpipe ends every loop of an invocation after 65,535 in all).
pub fn columns_per_dispatch(controls: u32, rows: u32, wg_size: u32) -> u32 {
    let per_column = loop_iterations_per_column(controls, rows.div_ceil(wg_size).max(1));
    (LOOP_BUDGET / per_column).max(1)
}

/// One pass's steps in order, each with the band whose buffers it binds: the positive half
/// right to left, then the negative left to right, at most `run` columns a step and never
/// across a band's edge.
pub(crate) fn pass_steps(
    bands: &Bands,
    nd: u32,
    first_positive: u32,
    run: u32,
) -> Vec<(usize, MarchStep)> {
    let mut steps = Vec::new();
    for half in [HALF_POSITIVE, HALF_NEGATIVE] {
        let order: Vec<usize> = if half == HALF_POSITIVE {
            (0..bands.count()).rev().collect()
        } else {
            (0..bands.count()).collect()
        };
        for b in order {
            let own = bands.interior(b);
            let held = bands.held(b);
            let width = own.len() as u32;
            for k in 0..width.div_ceil(run) {
                let columns = run.min(width - k * run);
                let column = if half == HALF_POSITIVE {
                    own.end - 1 - k * run
                } else {
                    own.start + k * run
                };
                let step = MarchStep {
                    columns,
                    band_column: held.start,
                    band_columns: held.len() as u32,
                    ..half_step(column, half, first_positive, nd)
                };
                steps.push((b, step));
            }
        }
    }
    steps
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
        // A field that does not fit one binding is marched alone, in bands of columns, each
        // with its neighbours' edge columns: at least three columns must fit.
        let column_bytes = grid.nd as u64 * 4;
        check_fits(
            gpu,
            &problems[first].grid,
            3 * column_bytes,
            "the march (three columns)",
        )?;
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
///
/// Long for a reason: one batch's uploads, bind groups, passes and readback in submission order,
/// which is the order the device runs them.
fn march_batch(
    gpu: &GpuContext,
    problems: &[&Problem],
    options: &SolveOptions,
    on_pass: &mut impl FnMut(u32, f32) -> bool,
) -> Result<Vec<Solution>> {
    let g = &problems[0].grid_params;
    let (nt, nd) = (g.nt, g.nd);
    let count = problems.len();
    let stage = gpu.pipeline(&MARCH_COLUMN);
    let bands = Bands::new(nt, nd, count, gpu.max_binding_bytes());
    super::work::banded(bands.count() as u64);

    let radial: Vec<[f32; 2]> = problems.iter().flat_map(|p| p.radial.clone()).collect();
    let row_table = buffers::non_empty(problems.iter().flat_map(|p| p.rows.clone()).collect());
    let cones: Vec<_> = problems.iter().map(|p| p.cone).collect();
    let dps: Vec<_> = problems.iter().map(|p| p.dp).collect();
    let first_positive = first_positive(g);

    // The steps of one pass, in order: the positive half right to left, the negative left to
    // right; a column each, or runs of columns (see MarchShape), a run never leaving its band.
    let stride = gpu.limits.min_storage_buffer_offset_alignment.max(32) as usize;
    let rows = (nd - first_positive).max(first_positive);
    let run = if gpu.march_several_columns(rows) {
        let controls = problems.iter().map(|p| p.dp.controls).max().unwrap_or(2);
        gpu.march_run_columns
            .unwrap_or_else(|| columns_per_dispatch(controls, rows, gpu.wg_size))
            .clamp(1, nt)
    } else {
        1
    };
    let steps = pass_steps(&bands, nd, first_positive, run);
    // Where every problem's bounds are its cone's, stage march_init builds the fields on the
    // device (one dispatch per band, its step after the pass's in the table); else they are
    // uploaded.
    let max_groups = gpu.limits.max_compute_workgroups_per_dimension;
    let on_device = problems.iter().all(|p| p.bounds_from_cone)
        && nd.div_ceil(gpu.wg_size) <= max_groups
        && (0..bands.count()).all(|b| bands.held(b).len() as u32 <= max_groups)
        && count as u32 <= max_groups;
    let init_steps: Vec<MarchStep> = (0..bands.count())
        .map(|b| MarchStep {
            band_column: bands.held(b).start,
            band_columns: bands.held(b).len() as u32,
            ..MarchStep::default()
        })
        .collect();
    let table_steps: Vec<&MarchStep> = steps.iter().map(|(_, s)| s).chain(&init_steps).collect();
    let mut table = vec![0u8; table_steps.len() * stride];
    for (k, s) in table_steps.iter().enumerate() {
        table[k * stride..k * stride + STEP_BYTES].copy_from_slice(bytemuck::bytes_of(*s));
    }
    let step_buf = buffers::init(gpu, "steps", &table, wgpu::BufferUsages::STORAGE);
    let grid = buffers::uniform(gpu, "grid", g);
    let cones_buf = buffers::storage(gpu, "cones", &cones);
    let dps_buf = buffers::storage(gpu, "dps", &dps);
    let all: Vec<u32> = (0..count as u32).collect();
    let instances = buffers::storage(gpu, "instances", &all);
    let radial_buf = buffers::storage(gpu, "radial", &radial);
    let rows_buf = buffers::storage(gpu, "rows", &row_table);
    let rim_buf = buffers::storage(gpu, "rim", &vec![Rim::UNREACHED; nt as usize * count]);
    let residual = buffers::storage(gpu, "residual", &vec![0u32; count]);
    let residual_bytes = 4 * count as u64;
    let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("residual readback"),
        size: residual_bytes,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    // Each band's four fields, every instance's columns of the band one after another.
    let fields: Vec<BandFields> = if on_device {
        (0..bands.count())
            .map(|b| {
                let bytes = (bands.held(b).len() * nd as usize * count * 4) as u64;
                BandFields {
                    lower: buffers::empty(gpu, "lower", bytes),
                    upper: buffers::empty(gpu, "upper", bytes),
                    value: buffers::empty(gpu, "value", bytes),
                    policy: buffers::empty(gpu, "policy", bytes),
                }
            })
            .collect()
    } else {
        uploaded_fields(gpu, problems, &bands)
    };
    let step = wgpu::BindingResource::Buffer(wgpu::BufferBinding {
        buffer: &step_buf,
        offset: 0,
        size: wgpu::BufferSize::new(STEP_BYTES as u64),
    });
    // A band's buffers by name; each stage (march_column, march_init) binds those it declares.
    let bind = |stage: &super::context::StagePipeline, f: &BandFields| {
        let all = [
            ("grid", grid.as_entire_binding()),
            ("step", step.clone()),
            ("cones", cones_buf.as_entire_binding()),
            ("dps", dps_buf.as_entire_binding()),
            ("instances", instances.as_entire_binding()),
            ("radial", radial_buf.as_entire_binding()),
            ("rows", rows_buf.as_entire_binding()),
            ("lower", f.lower.as_entire_binding()),
            ("upper", f.upper.as_entire_binding()),
            ("value", f.value.as_entire_binding()),
            ("policy", f.policy.as_entire_binding()),
            ("rim", rim_buf.as_entire_binding()),
            ("residual", residual.as_entire_binding()),
        ];
        let named: Vec<_> = all
            .into_iter()
            .filter(|(name, _)| stage.stage.bindings.iter().any(|b| b.name == *name))
            .collect();
        buffers::bind_group(gpu, stage, &named)
    };
    let bind_groups = fields
        .iter()
        .map(|f| bind(stage, f))
        .collect::<Result<Vec<_>>>()?;
    if on_device {
        let init = gpu.pipeline(&MARCH_INIT);
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        {
            let mut compute = encoder.begin_compute_pass(&Default::default());
            compute.set_pipeline(&init.pipeline);
            for (b, f) in fields.iter().enumerate() {
                let group = bind(init, f)?;
                compute.set_bind_group(0, &group, &[((steps.len() + b) * stride) as u32]);
                compute.dispatch_workgroups(
                    nd.div_ceil(gpu.wg_size),
                    bands.held(b).len() as u32,
                    count as u32,
                );
                super::work::dispatched(1);
            }
        }
        gpu.queue.submit([encoder.finish()]);
    }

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
        // One compute pass per stretch of steps in one band; after it, the band's edge columns
        // are copied into its neighbours' copies (the next band's stages land on them).
        let mut k = 0;
        while k < steps.len() {
            let band = steps[k].0;
            let end = (k..steps.len())
                .find(|&e| steps[e].0 != band)
                .unwrap_or(steps.len());
            {
                let mut compute = encoder.begin_compute_pass(&Default::default());
                compute.set_pipeline(&stage.pipeline);
                for (e, (_, s)) in steps.iter().enumerate().take(end).skip(k) {
                    if s.rows == 0 {
                        continue;
                    }
                    compute.set_bind_group(0, &bind_groups[band], &[(e * stride) as u32]);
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
            for (column, to) in bands.edges_to_share(band) {
                for instance in 0..count {
                    encoder.copy_buffer_to_buffer(
                        &fields[band].value,
                        bands.offset(band, instance, column),
                        &fields[to].value,
                        bands.offset(to, instance, column),
                        column_bytes(nd),
                    );
                }
            }
            k = end;
        }
        encoder.copy_buffer_to_buffer(&residual, 0, &staging, 0, residual_bytes);
        gpu.queue.submit([encoder.finish()]);
        let mut bits = vec![0u32; count];
        super::buffers::read_back(gpu, &staging, residual_bytes, residual_bytes, |_, data| {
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
    let n = nt as usize * nd as usize;
    let mut value = vec![vec![0.0f32; n]; count];
    let mut policy = vec![vec![NO_CONTROL; n]; count];
    for (b, f) in fields.iter().enumerate() {
        let band_value: Vec<f32> = buffers::read(gpu, &f.value)?;
        let band_policy: Vec<u32> = buffers::read(gpu, &f.policy)?;
        for k in 0..count {
            bands.keep_interior(b, k, &band_value, &mut value[k]);
            bands.keep_interior(b, k, &band_policy, &mut policy[k]);
        }
    }
    let rims: Vec<Rim> = buffers::read(gpu, &rim_buf)?;
    let columns = nt as usize;
    Ok(value
        .into_iter()
        .zip(policy)
        .enumerate()
        .map(|(k, (value, policy))| Solution {
            method: Method::March,
            value,
            policy,
            rims: rims[k * columns..(k + 1) * columns].to_vec(),
            passes: passes[k],
            residual: residuals[k],
            converged: residuals[k] <= options.tolerance,
        })
        .collect())
}

/// Each band's four fields uploaded from the problems: every instance's columns of the band one
/// after another.
fn uploaded_fields(gpu: &GpuContext, problems: &[&Problem], bands: &Bands) -> Vec<BandFields> {
    let g = &problems[0].grid_params;
    let goals: Vec<Vec<f32>> = problems.iter().map(|p| goal_values(g, &p.dp)).collect();
    let lowers: Vec<&[f32]> = problems.iter().map(|p| p.lower.as_slice()).collect();
    let uppers: Vec<&[f32]> = problems.iter().map(|p| p.upper.as_slice()).collect();
    let goal_slices: Vec<&[f32]> = goals.iter().map(Vec::as_slice).collect();
    (0..bands.count())
        .map(|b| {
            let cut = |per_instance: &[&[f32]]| -> Vec<f32> {
                per_instance
                    .iter()
                    .flat_map(|f| bands.columns_of(b, f).iter().copied())
                    .collect()
            };
            let nodes = bands.held(b).len() * g.nd as usize * problems.len();
            BandFields {
                lower: buffers::storage(gpu, "lower", &cut(&lowers)),
                upper: buffers::storage(gpu, "upper", &cut(&uppers)),
                value: buffers::storage(gpu, "value", &cut(&goal_slices)),
                policy: buffers::storage(gpu, "policy", &vec![NO_CONTROL; nodes]),
            }
        })
        .collect()
}

/// One band's field buffers.
struct BandFields {
    lower: wgpu::Buffer,
    upper: wgpu::Buffer,
    value: wgpu::Buffer,
    policy: wgpu::Buffer,
}

/// Bytes of one column of `nd` nodes.
fn column_bytes(nd: u32) -> u64 {
    nd as u64 * 4
}

/// The field's columns split into bands that fit one storage binding (one band when the whole
/// field fits): band `b` owns the columns `interior(b)` and holds `held(b)`, its own and the
/// column beside them on either side, whose values the host copies in from the band that owns
/// them after every stretch of dispatches in that band (`edges_to_share`).
pub(crate) struct Bands {
    nt: u32,
    nd: u32,
    /// Columns each band owns (the last may own fewer).
    width: u32,
}

impl Bands {
    /// Bands for `count` instances of an `nt` × `nd` field, binding at most `max_binding` bytes.
    pub(crate) fn new(nt: u32, nd: u32, count: usize, max_binding: u64) -> Bands {
        let whole = nt as u64 * column_bytes(nd) * count as u64;
        let width = if whole <= max_binding {
            nt
        } else {
            let held = max_binding / (column_bytes(nd) * count as u64);
            (held.saturating_sub(2) as u32).clamp(1, nt)
        };
        Bands { nt, nd, width }
    }

    /// How many bands.
    pub(crate) fn count(&self) -> usize {
        self.nt.div_ceil(self.width) as usize
    }

    /// The columns band `b` owns.
    pub(crate) fn interior(&self, b: usize) -> std::ops::Range<u32> {
        let start = b as u32 * self.width;
        start..(start + self.width).min(self.nt)
    }

    /// The columns band `b`'s buffers hold: its own and one beside them on either side.
    pub(crate) fn held(&self, b: usize) -> std::ops::Range<u32> {
        let own = self.interior(b);
        own.start.saturating_sub(1)..(own.end + 1).min(self.nt)
    }

    /// Band `b`'s columns of one instance's column-major field.
    fn columns_of<'a>(&self, b: usize, field: &'a [f32]) -> &'a [f32] {
        let held = self.held(b);
        let nd = self.nd as usize;
        &field[held.start as usize * nd..held.end as usize * nd]
    }

    /// The byte offset of column `c` of `instance` in band `b`'s buffers.
    fn offset(&self, b: usize, instance: usize, c: u32) -> u64 {
        let held = self.held(b);
        (instance as u64 * held.len() as u64 + (c - held.start) as u64) * column_bytes(self.nd)
    }

    /// (column, band) pairs: band `b`'s edge columns that a neighbour band also holds.
    fn edges_to_share(&self, b: usize) -> Vec<(u32, usize)> {
        let own = self.interior(b);
        let mut out = Vec::new();
        if b > 0 {
            out.push((own.start, b - 1));
        }
        if b + 1 < self.count() {
            out.push((own.end - 1, b + 1));
        }
        out
    }

    /// Copies band `b`'s own columns of `instance` from `band` (its buffer's contents) into
    /// `field` (the instance's whole column-major field).
    fn keep_interior<T: Copy>(&self, b: usize, instance: usize, band: &[T], field: &mut [T]) {
        let (own, held, nd) = (self.interior(b), self.held(b), self.nd as usize);
        let base = instance * held.len() * nd;
        let from = base + (own.start - held.start) as usize * nd;
        let len = own.len() * nd;
        field[own.start as usize * nd..own.start as usize * nd + len]
            .copy_from_slice(&band[from..from + len]);
    }
}
