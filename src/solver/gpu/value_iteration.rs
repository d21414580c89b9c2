//! Dispatch of stage `vi_sweep` (shaders/value_iteration.wgsl): Jacobi sweeps with ping-pong
//! value buffers, several sweeps per submission, the residual read after each submission.

use super::buffers;
use super::context::GpuContext;
use crate::error::Result;
use crate::solver::cpu::common::DpParams;
use crate::solver::cpu::march::NO_CONTROL;
use crate::solver::dp::{Method, Problem, Solution, SolveOptions};
use crate::solver::stages::VI_SWEEP;

/// Sweeps encoded per submission (the residual is that of the last one).
const SWEEPS_PER_SUBMIT: u32 = 8;

/// Value iteration to convergence on the GPU, calling `on_pass(sweeps, residual)` per submission.
/// A field too large for one binding is swept in bands of columns (see [`ViBands`]).
pub fn value_iteration(
    gpu: &GpuContext,
    problem: &Problem,
    options: &SolveOptions,
    on_pass: impl FnMut(u32, f32) -> bool,
) -> Result<Solution> {
    let bands = ViBands::new(problem, gpu.max_binding_bytes())?;
    super::work::banded(bands.count() as u64);
    gpu.scoped("value iteration", || {
        value_iteration_scoped(gpu, problem, &bands, options, on_pass)
    })
}

/// The columns of a value-iteration field split into bands that fit one binding: band `b`
/// sweeps its own columns and holds, beside them, the `reach` columns on either side that one
/// step of `dt` can land between (copied in from the bands that own them after every sweep).
pub struct ViBands {
    nt: u32,
    nd: u32,
    /// Columns each band owns (the last may own fewer).
    width: u32,
    /// Columns held beside a band's own on either side.
    reach: u32,
}

impl ViBands {
    /// The bands for `problem` within `max_binding` bytes per buffer; an error naming the limit
    /// where not even one column and its reach fit.
    pub fn new(problem: &Problem, max_binding: u64) -> Result<ViBands> {
        let (nt, nd) = (problem.grid_params.nt, problem.grid_params.nd);
        let column_bytes = nd as u64 * 4;
        if nt as u64 * column_bytes <= max_binding {
            return Ok(ViBands {
                nt,
                nd,
                width: nt,
                reach: 0,
            });
        }
        // The farthest a step lands, in columns: |θ̇| dt + ½ |u| dt² over the grid, and one
        // more for the bilinear sample's second column.
        let g = &problem.grid_params;
        let dt = problem.dp.dt as f64;
        let speed = (g.theta_dot_min.abs() as f64)
            .max((g.theta_dot_min + (g.nd - 1) as f32 * g.theta_dot_step).abs() as f64);
        let accel = problem
            .lower
            .iter()
            .chain(&problem.upper)
            .filter(|u| u.is_finite())
            .fold(0.0f64, |m, &u| m.max(u.abs() as f64));
        let step = (speed * dt + 0.5 * accel * dt * dt) / g.theta_step as f64;
        let reach = (step.ceil() as u64 + 1).min(nt as u64) as u32;
        let held = max_binding / column_bytes;
        if held < 2 * reach as u64 + 1 {
            return Err(crate::solver::cone::too_large(
                &problem.grid,
                format!(
                    "value iteration needs {} columns of {column_bytes} bytes in one buffer (one \
                     step of dt = {} s reaches {reach} columns) but the GPU binds at most {max_binding} bytes; \
                     use the march, the CPU backend or a smaller grid",
                    2 * reach + 1,
                    problem.dp.dt
                ),
            ));
        }
        Ok(ViBands {
            nt,
            nd,
            width: (held - 2 * reach as u64).min(nt as u64) as u32,
            reach,
        })
    }

    /// How many bands.
    pub fn count(&self) -> usize {
        self.nt.div_ceil(self.width) as usize
    }

    /// The columns band `b` sweeps.
    fn own(&self, b: usize) -> std::ops::Range<u32> {
        let start = b as u32 * self.width;
        start..(start + self.width).min(self.nt)
    }

    /// The columns band `b`'s buffers hold.
    fn held(&self, b: usize) -> std::ops::Range<u32> {
        let own = self.own(b);
        own.start.saturating_sub(self.reach)..(own.end + self.reach).min(self.nt)
    }

    /// Band `b`'s columns of a column-major field.
    fn cut<'a, T>(&self, b: usize, field: &'a [T]) -> &'a [T] {
        let (held, nd) = (self.held(b), self.nd as usize);
        &field[held.start as usize * nd..held.end as usize * nd]
    }

    /// Byte offset of column `c` in band `b`'s buffers.
    fn offset(&self, b: usize, c: u32) -> u64 {
        (c - self.held(b).start) as u64 * self.nd as u64 * 4
    }

    /// Runs `(owner, first column, columns)` of band `b`'s held columns it does not own.
    fn borrowed(&self, b: usize) -> Vec<(usize, u32, u32)> {
        let (own, held) = (self.own(b), self.held(b));
        let mut runs: Vec<(usize, u32, u32)> = Vec::new();
        for c in (held.start..own.start).chain(own.end..held.end) {
            let owner = (c / self.width) as usize;
            match runs.last_mut() {
                Some((o, first, len)) if *o == owner && *first + *len == c => *len += 1,
                _ => runs.push((owner, c, 1)),
            }
        }
        runs
    }
}

///
/// Long for a reason: the bands' uploads, sweeps and readbacks in submission order.
fn value_iteration_scoped(
    gpu: &GpuContext,
    problem: &Problem,
    bands: &ViBands,
    options: &SolveOptions,
    mut on_pass: impl FnMut(u32, f32) -> bool,
) -> Result<Solution> {
    let g = &problem.grid_params;
    let (nt, nd) = (g.nt as usize, g.nd as usize);
    let max_groups = gpu.limits.max_compute_workgroups_per_dimension;
    if g.nt > max_groups || g.nd.div_ceil(gpu.wg_size) > max_groups {
        return Err(crate::solver::cone::too_large(
            &problem.grid,
            format!("value iteration dispatches one workgroup row per column and the GPU allows at most {max_groups}"),
        ));
    }
    let stage = gpu.pipeline(&VI_SWEEP);
    let cone = buffers::uniform(gpu, "cone", &problem.cone);
    let grid = buffers::uniform(gpu, "grid", g);
    let residual = buffers::storage(gpu, "residual", &[0u32]);
    struct Band {
        values: [wgpu::Buffer; 2],
        policy: wgpu::Buffer,
        bind_groups: [wgpu::BindGroup; 2],
    }
    let band_list = (0..bands.count())
        .map(|b| {
            let held = bands.held(b);
            let nodes = held.len() * nd;
            let dp = buffers::uniform(
                gpu,
                "dp",
                &DpParams {
                    band_column: held.start,
                    band_first: bands.own(b).start,
                    ..problem.dp
                },
            );
            let lower = buffers::storage(gpu, "lower", bands.cut(b, &problem.lower));
            let upper = buffers::storage(gpu, "upper", bands.cut(b, &problem.upper));
            let values = [
                buffers::storage(gpu, "value_a", &vec![f32::INFINITY; nodes]),
                buffers::storage(gpu, "value_b", &vec![f32::INFINITY; nodes]),
            ];
            let policy = buffers::storage(gpu, "policy", &vec![NO_CONTROL; nodes]);
            let group = |from: usize| {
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
            let bind_groups = [group(0)?, group(1)?];
            Ok(Band {
                values,
                policy,
                bind_groups,
            })
        })
        .collect::<Result<Vec<Band>>>()?;
    let (mut sweeps, mut res, mut current) = (0u32, f32::INFINITY, 0usize);
    while sweeps < options.max_passes && res > options.tolerance {
        let batch = SWEEPS_PER_SUBMIT.min(options.max_passes - sweeps);
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        for b in 0..batch {
            if b + 1 == batch {
                encoder.clear_buffer(&residual, 0, None);
            }
            {
                let mut pass = encoder.begin_compute_pass(&Default::default());
                pass.set_pipeline(&stage.pipeline);
                for (k, band) in band_list.iter().enumerate() {
                    pass.set_bind_group(0, &band.bind_groups[current], &[]);
                    pass.dispatch_workgroups(
                        g.nd.div_ceil(gpu.wg_size),
                        bands.own(k).len() as u32,
                        1,
                    );
                    super::work::dispatched(1);
                }
            }
            current = 1 - current;
            // The columns each band holds but does not own, from the bands that own them.
            for (k, band) in band_list.iter().enumerate() {
                for (owner, first, columns) in bands.borrowed(k) {
                    encoder.copy_buffer_to_buffer(
                        &band_list[owner].values[current],
                        bands.offset(owner, first),
                        &band.values[current],
                        bands.offset(k, first),
                        columns as u64 * nd as u64 * 4,
                    );
                }
            }
        }
        gpu.queue.submit([encoder.finish()]);
        res = buffers::residual(gpu, &residual)?;
        sweeps += batch;
        super::work::passed(batch as u64);
        if !on_pass(sweeps, res) {
            break;
        }
    }
    let mut value = vec![0.0f32; nt * nd];
    let mut policy = vec![NO_CONTROL; nt * nd];
    for (k, band) in band_list.iter().enumerate() {
        let (own, held) = (bands.own(k), bands.held(k));
        let from = (own.start - held.start) as usize * nd;
        let (to, len) = (own.start as usize * nd, own.len() * nd);
        let band_value: Vec<f32> = buffers::read(gpu, &band.values[current])?;
        let band_policy: Vec<u32> = buffers::read(gpu, &band.policy)?;
        value[to..to + len].copy_from_slice(&band_value[from..from + len]);
        policy[to..to + len].copy_from_slice(&band_policy[from..from + len]);
    }
    Ok(Solution {
        method: Method::ValueIteration,
        value,
        policy,
        rims: Vec::new(),
        passes: sweeps,
        residual: res,
        converged: res <= options.tolerance,
    })
}
