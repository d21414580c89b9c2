//! The march's backup of [`LANES`] nodes of a half-column at a time: the CPU's fast form of
//! [`MarchInputs::backup`] (the shader keeps the scalar form of `shaders/march.wgsl`, one node an
//! invocation).
//!
//! The nodes of a half-column are independent (each reads other columns, the other half and
//! rims fixed for the column), so a batch holds eight of them, one a lane, and runs the whole
//! backup lane by lane: the stage cone, the K spread controls, the edge-landing control and the
//! choice of the best. Every lane does exactly what the scalar [`MarchInputs::backup`]
//! does for its node, with the same f32 operations in the same order (no fused multiply-adds),
//! the branches written as selects, so each value and chosen control is bit for bit the scalar
//! one (`tests/march_lanes.rs`). It applies to a moving node (`θ̇ ≠ 0`) in a column from which
//! no stage can enter the goal ([`MarchInputs::lanes_apply`]). There a stage from `(θ_i, v0)`
//! under `u` either lands on the next column `i + s` (`s` the direction of motion, the same for
//! every node of a half) at `s √(v0² + 2 s u Δθ)`, or reverses back to `(θ_i, −v0)` after
//! `2|v0| / (−s u)`, valued at the mirror node (sampled once per lane). The lanes are plain
//! arrays, which the compiler vectorises (the portable form, [`MarchInputs::backup_lanes_portable`]).
//! On x86-64 with AVX2 (detected at run time, so the binary runs on any x86-64 and on aarch64)
//! the kernel is compiled a second time for AVX2, and the choice of the controls, where the
//! time goes, is written with AVX2 intrinsics (module `avx2`: the same operations, `blendv` for
//! the selects, `vgatherdps` for the landing column's values, which the compiler does not emit
//! from the portable form). Measured in BENCHMARKS.md: 1,384 → 554 instructions a node over the
//! solve phase at 1024², about twice as fast at 4096².

use super::common::{column_index, NO_CONTROL};
use super::march::{MarchInputs, MarchState, Rim};

/// Nodes per batch.
pub const LANES: usize = 8;

/// One lane per node: `[f32; LANES]`.
pub type Lanes = [f32; LANES];

impl MarchInputs<'_> {
    /// Whether the fast form may back up column `i`'s moving nodes: no stage from it can enter
    /// the goal (the goal entries are left to the scalar form).
    pub fn lanes_column(&self, i: u32) -> bool {
        let theta = self.theta(i);
        let dtheta = self.grid.theta_step;
        let near_goal = if self.dp.goal_point == 1 {
            let to_goal = (self.dp.goal_theta - theta).abs();
            to_goal > 0.5 * dtheta && to_goal < 1.5 * dtheta
        } else {
            theta + dtheta >= self.dp.goal_theta
        };
        !near_goal
    }

    /// Whether [`MarchInputs::backup_lanes`] applies at `(θ_i, v0)`: a moving state in a column
    /// of [`MarchInputs::lanes_column`].
    pub fn lanes_apply(&self, i: u32, v0: f32) -> bool {
        v0 != 0.0 && self.lanes_column(i)
    }

    /// [`MarchInputs::backup`] of [`LANES`] nodes of column `i` at once: lane `l` backs up
    /// `(θ_i, v0[l])` with cone `[lower[l], upper[l]]` and gets `(value, control)` bit for bit
    /// as [`MarchInputs::backup`] would. Every lane must move the same way (all `v0 > 0`
    /// or all `v0 < 0`), have a feasible cone and satisfy [`MarchInputs::lanes_apply`]; a batch
    /// with fewer nodes repeats one of them.
    pub fn backup_lanes(
        &self,
        state: &impl MarchState,
        i: u32,
        rims: &[Rim; 3],
        v0: &Lanes,
        lower: &Lanes,
        upper: &Lanes,
    ) -> (Lanes, [u32; LANES]) {
        debug_assert!(v0.iter().all(|&v| v > 0.0) || v0.iter().all(|&v| v < 0.0));
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2 (checked just above).
                return unsafe { backup_lanes_avx2(self, state, i, rims, v0, lower, upper) };
            }
        }
        self.backup_lanes_portable(state, i, rims, v0, lower, upper)
    }

    /// [`MarchInputs::backup_lanes`] in its portable form, which it takes on a CPU without AVX2
    /// (public so that a test can check it against the scalar form on any CPU).
    pub fn backup_lanes_portable(
        &self,
        state: &impl MarchState,
        i: u32,
        rims: &[Rim; 3],
        v0: &Lanes,
        lower: &Lanes,
        upper: &Lanes,
    ) -> (Lanes, [u32; LANES]) {
        backup_lanes_with::<false>(self, state, i, rims, v0, lower, upper)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn backup_lanes_avx2(
    inputs: &MarchInputs,
    state: &impl MarchState,
    i: u32,
    rims: &[Rim; 3],
    v0: &Lanes,
    lower: &Lanes,
    upper: &Lanes,
) -> (Lanes, [u32; LANES]) {
    backup_lanes_with::<true>(inputs, state, i, rims, v0, lower, upper)
}

/// The grid's θ̇ axis, as the samples and the bound lookups read it.
#[derive(Clone, Copy)]
struct Axis {
    theta_dot_min: f32,
    theta_dot_step: f32,
    nd: u32,
}

impl Axis {
    /// [`super::common::grid_coord`] of row `j`, the row converted through i32 (the same float for every row
    /// below 2³¹; AVX2 converts signed integers only).
    #[inline(always)]
    fn coord(&self, j: u32) -> f32 {
        self.theta_dot_min + (j as i32) as f32 * self.theta_dot_step
    }

    /// `(x as u32).min(nd − 2)`: the same row for every x (NaN and below 0 give 0, beyond the
    /// last cell the last), clamped as a float first so that the conversion needs no
    /// saturation (which keeps the lanes from vectorising).
    #[inline(always)]
    fn cell(&self, x: f32) -> u32 {
        // f32::max gives 0 for NaN.
        let clamped = x.max(0.0).min((self.nd - 2) as f32);
        // SAFETY: 0 <= clamped <= nd − 2 (rounded) < 2³¹, so it converts to an i32.
        (unsafe { clamped.to_int_unchecked::<i32>() } as u32).min(self.nd - 2)
    }

    /// `(v − θ̇min) / Δθ̇` as [`MarchInputs::bounds_between`] and the samples compute it.
    #[inline(always)]
    fn position(&self, v: f32) -> f32 {
        (v - self.theta_dot_min) * (1.0 / self.theta_dot_step)
    }

    /// Whether a position lies on the axis.
    #[inline(always)]
    fn holds(&self, x: f32) -> bool {
        x >= 0.0 && x <= (self.nd - 1) as f32
    }
}

/// The whole backup, lane by lane (see [`MarchInputs::backup_lanes`]); the scalar functions each
/// step twins are named beside it. `AVX2`: the stage costs by AVX2 intrinsics (only inside
/// [`backup_lanes_avx2`], on a CPU that has them).
#[inline(always)]
fn backup_lanes_with<const AVX2: bool>(
    inputs: &MarchInputs,
    state: &impl MarchState,
    i: u32,
    rims: &[Rim; 3],
    v0: &Lanes,
    lower_in: &Lanes,
    upper_in: &Lanes,
) -> (Lanes, [u32; LANES]) {
    let grid = inputs.grid;
    let dtheta = grid.theta_step;
    let axis = Axis {
        theta_dot_min: grid.theta_dot_min,
        theta_dot_step: grid.theta_dot_step,
        nd: grid.nd,
    };
    let forward = v0[0] > 0.0;
    let c = if forward { i as i64 + 1 } else { i as i64 - 1 };
    let landing_column = (0..grid.nt as i64)
        .contains(&c)
        .then(|| state.column(c as u32));
    let (lower, upper) = match landing_column {
        Some(_) => {
            stage_cone_lanes::<AVX2>(inputs, &axis, i, c as u32, forward, v0, lower_in, upper_in)
        }
        // No end bounds off the grid: narrow_cone keeps the start's.
        None => (*lower_in, *upper_in),
    };

    // The direction of motion's speed and sign; the mirror's value for reversing stages.
    let sign = if forward { 1.0f32 } else { -1.0 };
    let mut speed = [0.0f32; LANES];
    let mut mirror_v = [0.0f32; LANES];
    for l in 0..LANES {
        speed[l] = if forward { v0[l] } else { -v0[l] };
        mirror_v[l] = -v0[l];
    }
    // A reversal at the first or last column leaves the grid before it returns.
    let reversal_leaves = (forward && i == grid.nt - 1) || (!forward && i == 0);
    let mirror = if reversal_leaves {
        [f32::INFINITY; LANES]
    } else {
        // The mirror lies in the other half of the column being written; `sample_lanes` never
        // loads the node next to rest in the half being written (see MarchInputs::sample_column).
        sample_lanes(&rims[1], &axis, |j| state.value(i, j), &mirror_v)
    };
    let landing = Landing {
        column: landing_column,
        rim: rims[if forward { 2 } else { 0 }],
        axis,
        dtheta,
        sign,
    };

    // The edge that the edge-landing control lands on.
    let edge = if forward {
        rims[2].edge_pos
    } else {
        rims[0].edge_neg
    };
    let choice = Choice {
        landing: &landing,
        speed: &speed,
        mirror: &mirror,
        v0,
        lower: &lower,
        upper: &upper,
        edge,
        forward,
        controls: inputs.dp.controls,
    };
    #[cfg(target_arch = "x86_64")]
    {
        if AVX2 {
            // SAFETY: AVX2 is only asked for from backup_lanes_avx2, run on a CPU that has it.
            return unsafe { avx2::choose(&choice) };
        }
    }
    choose(&choice)
}

/// What the choice of a batch's controls reads: the landing, each lane's speed |v0|, mirror
/// value, θ̇ and stage cone, the edge the edge-landing control aims at, the direction and K.
struct Choice<'a> {
    landing: &'a Landing<'a>,
    speed: &'a Lanes,
    mirror: &'a Lanes,
    v0: &'a Lanes,
    lower: &'a Lanes,
    upper: &'a Lanes,
    edge: f32,
    forward: bool,
    controls: u32,
}

/// `spread_backup` then `edge_backup` of every lane: the best of the K spread controls (the
/// first of equal costs), or the edge-landing control where it does better.
#[inline(always)]
fn choose(choice: &Choice) -> (Lanes, [u32; LANES]) {
    let Choice {
        landing,
        speed,
        mirror,
        v0,
        lower,
        upper,
        edge,
        forward,
        controls,
    } = *choice;
    let (sign, dtheta) = (landing.sign, landing.dtheta);
    let spacing = 1.0 / (controls - 1) as f32;
    let mut best = [f32::INFINITY; LANES];
    let mut best_k = [NO_CONTROL; LANES];
    for k in 0..controls {
        // control(lower, upper, k, K)
        let t = if k + 1 == controls {
            1.0
        } else {
            k as f32 * spacing
        };
        let mut push = [0.0f32; LANES];
        for l in 0..LANES {
            push[l] = sign * (lower[l] * (1.0 - t) + upper[l] * t);
        }
        let cost = stage_costs(landing, speed, mirror, &push);
        for l in 0..LANES {
            let better = cost[l] < best[l];
            best[l] = if better { cost[l] } else { best[l] };
            best_k[l] = if better { k } else { best_k[l] };
        }
    }
    // edge_control: the control that lands exactly on the next column's reachable edge.
    let mut push = [0.0f32; LANES];
    let mut exists = [false; LANES];
    for l in 0..LANES {
        let u = if forward {
            (edge * edge - v0[l] * v0[l]) / (2.0 * dtheta)
        } else {
            (v0[l] * v0[l] - edge * edge) / (2.0 * dtheta)
        };
        exists[l] = u >= lower[l] && u <= upper[l];
        push[l] = sign * if exists[l] { u } else { lower[l] };
    }
    let cost = stage_costs(landing, speed, mirror, &push);
    for l in 0..LANES {
        let better = exists[l] && cost[l] < best[l];
        best[l] = if better { cost[l] } else { best[l] };
        best_k[l] = if better { controls } else { best_k[l] };
    }
    (best, best_k)
}

/// Where a batch's stages land: the next column in the direction of motion (`None`: off the
/// grid) and its rim.
struct Landing<'a> {
    column: Option<&'a [f32]>,
    rim: Rim,
    axis: Axis,
    dtheta: f32,
    /// The direction of motion, ±1.
    sign: f32,
}

/// [`MarchInputs::stage_cost`] of every lane's push `push` (s u, along the direction of motion)
/// from `speed` (|v0|): the landing's time and value, or for a motion that reverses, the time
/// back to the mirror node and `mirror`, its value.
#[inline(always)]
fn stage_costs(landing: &Landing, speed: &Lanes, mirror: &Lanes, push: &Lanes) -> Lanes {
    let dtheta = landing.dtheta;
    let mut reverses = [false; LANES];
    let mut v1 = [0.0f32; LANES];
    let mut time = [0.0f32; LANES];
    for l in 0..LANES {
        // march_stage, in the direction of motion.
        let disc = speed[l] * speed[l] + 2.0 * push[l] * dtheta;
        reverses[l] = disc < 0.0;
        let root = if disc >= 0.0 { disc.sqrt() } else { 0.0 };
        v1[l] = landing.sign * root;
        time[l] = 2.0 * dtheta / (speed[l] + root);
    }
    let landed = match landing.column {
        // SAFETY (the loader): sample_lanes loads rows below nd = column.len().
        Some(column) => sample_lanes(
            &landing.rim,
            &landing.axis,
            |j| unsafe { *column.get_unchecked(j as usize) },
            &v1,
        ),
        None => [f32::INFINITY; LANES],
    };
    let mut cost = [0.0f32; LANES];
    for l in 0..LANES {
        let back = 2.0 * speed[l] / -push[l] + mirror[l];
        cost[l] = if reverses[l] {
            back
        } else {
            time[l] + landed[l]
        };
    }
    cost
}

/// [`MarchInputs::stage_cone`] of every lane: the start's cone narrowed to the bounds where its
/// ends land on column `c` (the next column in the direction of motion, on the grid).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn stage_cone_lanes<const AVX2: bool>(
    inputs: &MarchInputs,
    axis: &Axis,
    i: u32,
    c: u32,
    forward: bool,
    v0: &Lanes,
    lower: &Lanes,
    upper: &Lanes,
) -> (Lanes, Lanes) {
    let dtheta = inputs.grid.theta_step;
    // stage_end_bounds of a motion that reverses: the bounds at rest, between the two columns.
    let (here, there) = (inputs.bounds_between(i, 0.0), inputs.bounds_between(c, 0.0));
    let ends = Ends {
        axis,
        c,
        forward,
        dtheta,
    };
    #[cfg(target_arch = "x86_64")]
    {
        if AVX2 {
            // SAFETY: AVX2 is only asked for from backup_lanes_avx2, run on a CPU that has it.
            return unsafe { avx2::stage_cone(inputs, &ends, (here, there), v0, lower, upper) };
        }
    }
    let end_lower = ends.bound(inputs.lower, (here.0, there.0), v0, lower);
    let end_upper = ends.bound(inputs.upper, (here.1, there.1), v0, upper);
    let (mut lo, mut hi) = ([0.0f32; LANES], [0.0f32; LANES]);
    for l in 0..LANES {
        // narrow_cone
        let a = if end_lower[l] > lower[l] {
            end_lower[l]
        } else {
            lower[l]
        };
        let b = if end_upper[l] < upper[l] {
            end_upper[l]
        } else {
            upper[l]
        };
        let keep = a <= b;
        lo[l] = if keep { a } else { lower[l] };
        hi[l] = if keep { b } else { upper[l] };
    }
    (lo, hi)
}

/// What [`MarchInputs::stage_end_bounds`] reads for a batch: the landing column `c`.
struct Ends<'a> {
    axis: &'a Axis,
    c: u32,
    forward: bool,
    dtheta: f32,
}

impl Ends<'_> {
    /// One component of `stage_end_bounds(i, v0, u)` for every lane: `field` (the L or the U
    /// field) where the stage lands on column `c`, or between `at_rest` (that bound at θ̇ = 0 on
    /// columns i and c) where it reverses.
    #[inline(always)]
    fn bound(&self, field: &[f32], at_rest: (f32, f32), v0: &Lanes, u: &Lanes) -> Lanes {
        let (axis, c, dtheta) = (self.axis, self.c, self.dtheta);
        let (at_here, at_there) = at_rest;
        let mut out = [0.0f32; LANES];
        for l in 0..LANES {
            let disc = if self.forward {
                v0[l] * v0[l] + 2.0 * u[l] * dtheta
            } else {
                v0[l] * v0[l] - 2.0 * u[l] * dtheta
            };
            let root = disc.sqrt();
            let v1 = if self.forward { root } else { -root };
            // bounds_between(c, v1)
            let x = axis.position(v1);
            let on_axis = axis.holds(x);
            // A row for every lane (NaN and below 0 give 0).
            let j = axis.cell(x);
            let w = x - (j as i32) as f32;
            let k = column_index(axis.nd, c, j);
            // SAFETY: c < nt and j <= nd − 2, so k + 1 < nt · nd = field.len().
            let (a, b) = unsafe { (*field.get_unchecked(k), *field.get_unchecked(k + 1)) };
            let between = if on_axis { a + (b - a) * w } else { f32::NAN };
            let turn = (v0[l] * v0[l] / (2.0 * u[l].abs() * dtheta)).min(1.0);
            let at_rest = at_here + (at_there - at_here) * turn;
            out[l] = if disc >= 0.0 { between } else { at_rest };
        }
        out
    }
}

/// [`MarchInputs::sample_column`] on one column for every lane (`load(j)`: the column's value
/// at row j), with selects in place of its branches (each lane's result is the scalar one, bit
/// for bit).
#[inline(always)]
fn sample_lanes(rim: &Rim, axis: &Axis, load: impl Fn(u32) -> f32, v_in: &Lanes) -> Lanes {
    let nd = axis.nd;
    let inv_step = 1.0 / axis.theta_dot_step;
    let mut out = [0.0f32; LANES];
    for l in 0..LANES {
        // snap_to_edges
        let raw = v_in[l];
        let ulps = 8.0 * f32::EPSILON * raw.abs();
        let v = if raw > rim.edge_pos && raw <= rim.edge_pos + ulps {
            rim.edge_pos
        } else if raw < rim.edge_neg && raw >= rim.edge_neg - ulps {
            rim.edge_neg
        } else {
            raw
        };
        let beyond = v > rim.edge_pos || v < rim.edge_neg;
        let x = (v - axis.theta_dot_min) * inv_step;
        let off = !(x >= 0.0 && x <= (nd - 1) as f32);
        // The cell that holds v (a row for every lane).
        let j0 = axis.cell(x);
        let (a0, b0) = (axis.coord(j0), axis.coord(j0 + 1));
        let down = j0 > 0 && v < a0;
        let up = !down && j0 + 2 < nd && v > b0;
        let j = if down {
            j0 - 1
        } else if up {
            j0 + 1
        } else {
            j0
        };
        let mut va = if down {
            axis.coord(j0.saturating_sub(1))
        } else if up {
            b0
        } else {
            a0
        };
        let mut vb = if down {
            a0
        } else if up {
            axis.coord(j0 + 2)
        } else {
            b0
        };
        // j <= nd − 2 (j0 <= nd − 2, and `up` needs j0 + 2 < nd): rows j and j + 1 exist.
        // A node across θ̇ = 0 from v is never loaded (the rim's value at rest replaces it below,
        // `zero_a`, `zero_b`): a reversal samples the other half of the column being written,
        // whose node next to rest lies in the half being written, maybe by another worker. The
        // load moves to the cell's other node, which lies on v's side: a select of the row, so
        // the sample stays branch-free.
        let positive = v >= 0.0;
        let row_a = if positive && va < 0.0 { j + 1 } else { j };
        let row_b = if !positive && vb >= 0.0 { j } else { j + 1 };
        let (mut value_a, mut value_b) = (load(row_a), load(row_b));
        let (node_a, node_b) = (va, vb);
        // v >= 0: the value at 0, the upper edge, the crease; v < 0: the value at 0, the lower edge.
        let zero_a = positive && va < 0.0;
        (va, value_a) = if zero_a {
            (0.0, rim.zero_value)
        } else {
            (va, value_a)
        };
        let edge_b = positive && vb > rim.edge_pos;
        (vb, value_b) = if edge_b {
            (rim.edge_pos, rim.edge_pos_value)
        } else {
            (vb, value_b)
        };
        let crease = positive && rim.crease > va && rim.crease < vb;
        let crease_b = crease && v < rim.crease;
        let crease_a = crease && !crease_b;
        (vb, value_b) = if crease_b {
            (rim.crease, rim.crease_value)
        } else {
            (vb, value_b)
        };
        (va, value_a) = if crease_a {
            (rim.crease, rim.crease_value)
        } else {
            (va, value_a)
        };
        let zero_b = !positive && vb >= 0.0;
        (vb, value_b) = if zero_b {
            (0.0, rim.zero_value)
        } else {
            (vb, value_b)
        };
        let edge_a = !positive && va < rim.edge_neg;
        (va, value_a) = if edge_a {
            (rim.edge_neg, rim.edge_neg_value)
        } else {
            (va, value_a)
        };
        let unreachable = value_a == f32::INFINITY || value_b == f32::INFINITY;
        let on_nodes = va == node_a && vb == node_b;
        let width = vb - va;
        let weight = if on_nodes {
            (v - va) * inv_step
        } else {
            (v - va) / width
        };
        let lerp = value_a + (value_b - value_a) * weight;
        let value = if on_nodes || width > 0.0 {
            lerp
        } else {
            value_a.max(value_b)
        };
        out[l] = if beyond || off || unreachable {
            f32::INFINITY
        } else {
            value
        };
    }
    out
}

/// [`stage_costs`] and [`sample_lanes`] written with AVX2 intrinsics: the same operations in the
/// same order, a select (`blendv`) for every branch, and the node values gathered
/// (`vgatherdps`), which the compiler does not emit for the portable form.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Choice, Ends, Landing, Lanes, MarchInputs, LANES, NO_CONTROL};
    use std::arch::x86_64::*;

    /// See [`super::choose`].
    #[target_feature(enable = "avx2")]
    pub(super) fn choose(choice: &Choice) -> (Lanes, [u32; LANES]) {
        let landing = choice.landing;
        let controls = choice.controls;
        // SAFETY (the loads and stores): each array holds LANES = 8 elements of 4 bytes.
        let load = |a: &Lanes| unsafe { _mm256_loadu_ps(a.as_ptr()) };
        let (speed, mirror) = (load(choice.speed), load(choice.mirror));
        let (lower, upper, v0) = (load(choice.lower), load(choice.upper), load(choice.v0));
        let sign = _mm256_set1_ps(landing.sign);
        let spacing = 1.0 / (controls - 1) as f32;
        let mut best = _mm256_set1_ps(f32::INFINITY);
        let mut best_k = _mm256_set1_epi32(NO_CONTROL as i32);
        let better_of = |best: __m256, best_k: __m256i, cost: __m256, ok: __m256, k: u32| {
            let better = _mm256_and_ps(ok, _mm256_cmp_ps::<_CMP_LT_OQ>(cost, best));
            (
                _mm256_blendv_ps(best, cost, better),
                _mm256_castps_si256(_mm256_blendv_ps(
                    _mm256_castsi256_ps(best_k),
                    _mm256_castsi256_ps(_mm256_set1_epi32(k as i32)),
                    better,
                )),
            )
        };
        let all = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
        for k in 0..controls {
            // control(lower, upper, k, K)
            let t = if k + 1 == controls {
                1.0
            } else {
                k as f32 * spacing
            };
            let u = _mm256_add_ps(
                _mm256_mul_ps(lower, _mm256_set1_ps(1.0 - t)),
                _mm256_mul_ps(upper, _mm256_set1_ps(t)),
            );
            // SAFETY: this function has AVX2.
            let cost = unsafe { stage_costs(landing, speed, mirror, _mm256_mul_ps(sign, u)) };
            (best, best_k) = better_of(best, best_k, cost, all, k);
        }
        // edge_control
        let edge2 = _mm256_set1_ps(choice.edge * choice.edge);
        let v2 = _mm256_mul_ps(v0, v0);
        let span = _mm256_set1_ps(2.0 * landing.dtheta);
        let u = if choice.forward {
            _mm256_div_ps(_mm256_sub_ps(edge2, v2), span)
        } else {
            _mm256_div_ps(_mm256_sub_ps(v2, edge2), span)
        };
        let exists = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GE_OQ>(u, lower),
            _mm256_cmp_ps::<_CMP_LE_OQ>(u, upper),
        );
        let push = _mm256_mul_ps(sign, _mm256_blendv_ps(lower, u, exists));
        // SAFETY: as above.
        let cost = unsafe { stage_costs(landing, speed, mirror, push) };
        (best, best_k) = better_of(best, best_k, cost, exists, controls);
        let mut value = [0.0f32; LANES];
        let mut control = [0u32; LANES];
        // SAFETY: as above.
        unsafe {
            _mm256_storeu_ps(value.as_mut_ptr(), best);
            _mm256_storeu_si256(control.as_mut_ptr().cast(), best_k);
        }
        (value, control)
    }

    /// See [`super::stage_cone_lanes`]: the stage cone of every lane, with `at_rest` the bounds
    /// at θ̇ = 0 on columns i and c.
    #[target_feature(enable = "avx2")]
    pub(super) fn stage_cone(
        inputs: &MarchInputs,
        ends: &Ends,
        at_rest: ((f32, f32), (f32, f32)),
        v0: &Lanes,
        lower: &Lanes,
        upper: &Lanes,
    ) -> (Lanes, Lanes) {
        let (here, there) = at_rest;
        // SAFETY (the loads and stores): each array holds LANES = 8 f32.
        let load = |a: &Lanes| unsafe { _mm256_loadu_ps(a.as_ptr()) };
        let (v0, lower, upper) = (load(v0), load(lower), load(upper));
        // SAFETY: this function has AVX2; the fields hold nt · nd values and c < nt.
        let (end_lower, end_upper) = unsafe {
            (
                end_bound(ends, inputs.lower, (here.0, there.0), v0, lower),
                end_bound(ends, inputs.upper, (here.1, there.1), v0, upper),
            )
        };
        // narrow_cone
        let a = _mm256_blendv_ps(
            lower,
            end_lower,
            _mm256_cmp_ps::<_CMP_GT_OQ>(end_lower, lower),
        );
        let b = _mm256_blendv_ps(
            upper,
            end_upper,
            _mm256_cmp_ps::<_CMP_LT_OQ>(end_upper, upper),
        );
        let keep = _mm256_cmp_ps::<_CMP_LE_OQ>(a, b);
        let (mut lo, mut hi) = ([0.0f32; LANES], [0.0f32; LANES]);
        // SAFETY: as above.
        unsafe {
            _mm256_storeu_ps(lo.as_mut_ptr(), _mm256_blendv_ps(lower, a, keep));
            _mm256_storeu_ps(hi.as_mut_ptr(), _mm256_blendv_ps(upper, b, keep));
        }
        (lo, hi)
    }

    /// See [`super::Ends::bound`].
    ///
    /// # Safety
    /// `field` holds nt · nd values and `ends.c < nt`; and as [`stage_costs`].
    #[inline(always)]
    unsafe fn end_bound(
        ends: &Ends,
        field: &[f32],
        at_rest: (f32, f32),
        v0: __m256,
        u: __m256,
    ) -> __m256 {
        let axis = ends.axis;
        let splat = _mm256_set1_ps;
        let zero = _mm256_setzero_ps();
        let dtheta = splat(ends.dtheta);
        let two = splat(2.0);
        let v2 = _mm256_mul_ps(v0, v0);
        let reach = _mm256_mul_ps(_mm256_mul_ps(two, u), dtheta);
        let disc = if ends.forward {
            _mm256_add_ps(v2, reach)
        } else {
            _mm256_sub_ps(v2, reach)
        };
        let root = _mm256_sqrt_ps(disc);
        let v1 = if ends.forward {
            root
        } else {
            _mm256_xor_ps(root, splat(-0.0))
        };
        // bounds_between(c, v1)
        let x = _mm256_mul_ps(
            _mm256_sub_ps(v1, splat(axis.theta_dot_min)),
            splat(1.0 / axis.theta_dot_step),
        );
        let on_axis = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GE_OQ>(x, zero),
            _mm256_cmp_ps::<_CMP_LE_OQ>(x, splat((axis.nd - 1) as f32)),
        );
        let clamped = _mm256_min_ps(_mm256_max_ps(x, zero), splat((axis.nd - 2) as f32));
        let j = _mm256_min_epu32(
            _mm256_cvttps_epi32(clamped),
            _mm256_set1_epi32((axis.nd - 2) as i32),
        );
        let w = _mm256_sub_ps(x, _mm256_cvtepi32_ps(j));
        let column = field.as_ptr().add(ends.c as usize * axis.nd as usize);
        let (a, b) = (
            _mm256_i32gather_ps::<4>(column, j),
            _mm256_i32gather_ps::<4>(column.add(1), j),
        );
        let between = select(
            on_axis,
            _mm256_add_ps(a, _mm256_mul_ps(_mm256_sub_ps(b, a), w)),
            splat(f32::NAN),
        );
        let magnitude = _mm256_andnot_ps(splat(-0.0), u);
        let turn = _mm256_min_ps(
            _mm256_div_ps(v2, _mm256_mul_ps(_mm256_mul_ps(two, magnitude), dtheta)),
            splat(1.0),
        );
        let (at_here, at_there) = (splat(at_rest.0), splat(at_rest.1));
        let rest = _mm256_add_ps(
            at_here,
            _mm256_mul_ps(_mm256_sub_ps(at_there, at_here), turn),
        );
        select(_mm256_cmp_ps::<_CMP_GE_OQ>(disc, zero), between, rest)
    }

    /// See [`super::stage_costs`]: the cost of every lane's push `push` (s u).
    ///
    /// # Safety
    /// Only inside a function with AVX2 enabled (into which it is inlined), on a CPU that has it.
    #[inline(always)]
    unsafe fn stage_costs(
        landing: &Landing,
        speed: __m256,
        mirror: __m256,
        push: __m256,
    ) -> __m256 {
        let zero = _mm256_setzero_ps();
        let two = _mm256_set1_ps(2.0);
        let dtheta = _mm256_set1_ps(landing.dtheta);
        // march_stage, in the direction of motion.
        let disc = _mm256_add_ps(
            _mm256_mul_ps(speed, speed),
            _mm256_mul_ps(_mm256_mul_ps(two, push), dtheta),
        );
        let reverses = _mm256_cmp_ps::<_CMP_LT_OQ>(disc, zero);
        let forward = _mm256_cmp_ps::<_CMP_GE_OQ>(disc, zero);
        let root = _mm256_and_ps(_mm256_sqrt_ps(disc), forward);
        let v1 = _mm256_mul_ps(_mm256_set1_ps(landing.sign), root);
        let time = _mm256_div_ps(
            _mm256_set1_ps(2.0 * landing.dtheta),
            _mm256_add_ps(speed, root),
        );
        let landed = match landing.column {
            // SAFETY: the column holds nd rows; sample gathers rows below nd.
            Some(column) => unsafe { sample(landing, column.as_ptr(), v1) },
            None => _mm256_set1_ps(f32::INFINITY),
        };
        let minus_push = _mm256_xor_ps(push, _mm256_set1_ps(-0.0));
        let back = _mm256_add_ps(_mm256_div_ps(_mm256_mul_ps(two, speed), minus_push), mirror);
        _mm256_blendv_ps(_mm256_add_ps(time, landed), back, reverses)
    }

    /// `if mask { b } else { a }`, lane by lane.
    ///
    /// # Safety
    /// As [`stage_costs`].
    #[inline(always)]
    unsafe fn select(mask: __m256, b: __m256, a: __m256) -> __m256 {
        _mm256_blendv_ps(a, b, mask)
    }

    /// See [`super::sample_lanes`]: the landing column's value at `v` in every lane.
    ///
    /// # Safety
    /// `column` points at the column's `nd` values; and as [`stage_costs`].
    #[inline(always)]
    unsafe fn sample(landing: &Landing, column: *const f32, v_in: __m256) -> __m256 {
        let rim = &landing.rim;
        let axis = &landing.axis;
        let nd = axis.nd;
        let inv_step = 1.0 / axis.theta_dot_step;
        let splat = _mm256_set1_ps;
        let (zero, inf) = (_mm256_setzero_ps(), splat(f32::INFINITY));
        let (edge_pos, edge_neg) = (splat(rim.edge_pos), splat(rim.edge_neg));
        let lt = |a, b| _mm256_cmp_ps::<_CMP_LT_OQ>(a, b);
        let le = |a, b| _mm256_cmp_ps::<_CMP_LE_OQ>(a, b);
        let gt = |a, b| _mm256_cmp_ps::<_CMP_GT_OQ>(a, b);
        let ge = |a, b| _mm256_cmp_ps::<_CMP_GE_OQ>(a, b);
        let eq = |a, b| _mm256_cmp_ps::<_CMP_EQ_OQ>(a, b);
        let and = |a, b| _mm256_and_ps(a, b);
        let or = |a, b| _mm256_or_ps(a, b);
        let not = |a| _mm256_xor_ps(a, _mm256_castsi256_ps(_mm256_set1_epi32(-1)));
        // snap_to_edges
        let ulps = _mm256_mul_ps(
            splat(8.0 * f32::EPSILON),
            _mm256_andnot_ps(splat(-0.0), v_in),
        );
        let to_pos = and(gt(v_in, edge_pos), le(v_in, _mm256_add_ps(edge_pos, ulps)));
        let to_neg = and(lt(v_in, edge_neg), ge(v_in, _mm256_sub_ps(edge_neg, ulps)));
        let v = select(to_pos, edge_pos, select(to_neg, edge_neg, v_in));
        let beyond = or(gt(v, edge_pos), lt(v, edge_neg));
        let x = _mm256_mul_ps(_mm256_sub_ps(v, splat(axis.theta_dot_min)), splat(inv_step));
        let off = not(and(ge(x, zero), le(x, splat((nd - 1) as f32))));
        // The cell that holds v: Axis::cell (max_ps gives its second operand, 0, for NaN).
        let last_cell = _mm256_set1_epi32((nd - 2) as i32);
        let clamped = _mm256_min_ps(_mm256_max_ps(x, zero), splat((nd - 2) as f32));
        let j0 = _mm256_min_epu32(_mm256_cvttps_epi32(clamped), last_cell);
        let one = _mm256_set1_epi32(1);
        let coord = |j: __m256i| {
            _mm256_add_ps(
                splat(axis.theta_dot_min),
                _mm256_mul_ps(_mm256_cvtepi32_ps(j), splat(axis.theta_dot_step)),
            )
        };
        let (a0, b0) = (coord(j0), coord(_mm256_add_epi32(j0, one)));
        let down = and(
            _mm256_castsi256_ps(_mm256_cmpgt_epi32(j0, _mm256_setzero_si256())),
            lt(v, a0),
        );
        let room = _mm256_castsi256_ps(_mm256_cmpgt_epi32(
            _mm256_set1_epi32(nd as i32),
            _mm256_add_epi32(j0, _mm256_set1_epi32(2)),
        ));
        let up = _mm256_andnot_ps(down, and(room, gt(v, b0)));
        let j = _mm256_add_epi32(
            j0,
            _mm256_sub_epi32(
                _mm256_and_si256(_mm256_castps_si256(up), one),
                _mm256_and_si256(_mm256_castps_si256(down), one),
            ),
        );
        let below = coord(_mm256_sub_epi32(j0, one));
        let above = coord(_mm256_add_epi32(j0, _mm256_set1_epi32(2)));
        let mut va = select(down, below, select(up, b0, a0));
        let mut vb = select(down, a0, select(up, above, b0));
        // SAFETY: 0 <= j <= nd − 2 (j0 <= nd − 2, and `up` needs j0 + 2 < nd), so rows j and
        // j + 1 lie in the column.
        let (mut value_a, mut value_b) = unsafe {
            (
                _mm256_i32gather_ps::<4>(column, j),
                _mm256_i32gather_ps::<4>(column.add(1), j),
            )
        };
        let (node_a, node_b) = (va, vb);
        let positive = ge(v, zero);
        let negative = not(positive);
        let zero_a = and(positive, lt(va, zero));
        va = select(zero_a, zero, va);
        value_a = select(zero_a, splat(rim.zero_value), value_a);
        let edge_b = and(positive, gt(vb, edge_pos));
        vb = select(edge_b, edge_pos, vb);
        value_b = select(edge_b, splat(rim.edge_pos_value), value_b);
        let crease = splat(rim.crease);
        let crease_value = splat(rim.crease_value);
        let in_cell = and(positive, and(gt(crease, va), lt(crease, vb)));
        let crease_b = and(in_cell, lt(v, crease));
        let crease_a = _mm256_andnot_ps(crease_b, in_cell);
        vb = select(crease_b, crease, vb);
        value_b = select(crease_b, crease_value, value_b);
        va = select(crease_a, crease, va);
        value_a = select(crease_a, crease_value, value_a);
        let zero_b = and(negative, ge(vb, zero));
        vb = select(zero_b, zero, vb);
        value_b = select(zero_b, splat(rim.zero_value), value_b);
        let edge_a = and(negative, lt(va, edge_neg));
        va = select(edge_a, edge_neg, va);
        value_a = select(edge_a, splat(rim.edge_neg_value), value_a);
        let unreachable = or(eq(value_a, inf), eq(value_b, inf));
        let on_nodes = and(eq(va, node_a), eq(vb, node_b));
        let width = _mm256_sub_ps(vb, va);
        let offset = _mm256_sub_ps(v, va);
        let weight = select(
            on_nodes,
            _mm256_mul_ps(offset, splat(inv_step)),
            _mm256_div_ps(offset, width),
        );
        let lerp = _mm256_add_ps(
            value_a,
            _mm256_mul_ps(_mm256_sub_ps(value_b, value_a), weight),
        );
        let value = select(
            or(on_nodes, gt(width, zero)),
            lerp,
            _mm256_max_ps(value_a, value_b),
        );
        select(or(beyond, or(off, unreachable)), inf, value)
    }
}
