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

pub use super::common::LANES;
use super::common::{column_index, rising_stage_time, tangents_hold, NO_CONTROL};
use super::march::{stage_sag, MarchInputs, MarchState, Rim};

/// One lane per node: `[f32; LANES]`.
pub type Lanes = [f32; LANES];

impl MarchInputs<'_> {
    /// Whether the fast form may back up column `i`'s moving nodes: no stage from it can enter
    /// the goal (the goal entries are left to the scalar form).
    pub fn lanes_column(&self, i: u32) -> bool {
        !super::march::may_enter_goal(self.dp, self.theta(i), self.grid.theta_step)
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
    let (lower, upper, brake) = match landing_column {
        Some(_) => {
            stage_cone_lanes::<AVX2>(inputs, &axis, i, c as u32, forward, v0, lower_in, upper_in)
        }
        // No end bounds off the grid: narrow_cone keeps the start's, and no bound is followed.
        None => (*lower_in, *upper_in, [f32::NAN; LANES]),
    };

    // The direction of motion's speed and sign; the mirror's value for reversing stages; the
    // followed brake as a push.
    let sign = if forward { 1.0f32 } else { -1.0 };
    let mut speed = [0.0f32; LANES];
    let mut mirror_v = [0.0f32; LANES];
    let mut floor = [0.0f32; LANES];
    for l in 0..LANES {
        speed[l] = if forward { v0[l] } else { -v0[l] };
        mirror_v[l] = -v0[l];
        floor[l] = sign * brake[l];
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
        floor: &floor,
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
    /// The followed brake as a push (`s · brake`), NaN where none is.
    floor: &'a Lanes,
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
        floor,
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
        let cost = stage_costs(landing, speed, mirror, floor, &push);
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
    let cost = stage_costs(landing, speed, mirror, floor, &push);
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
/// from `speed` (|v0|), whose cone's brake is `floor` (s · brake, NaN where none is followed):
/// the landing's time and value, or for a motion that reverses, the time back to the mirror
/// node and `mirror`, its value.
#[inline(always)]
fn stage_costs(
    landing: &Landing,
    speed: &Lanes,
    mirror: &Lanes,
    floor: &Lanes,
    push_in: &Lanes,
) -> Lanes {
    let dtheta = landing.dtheta;
    let mut reverses = [false; LANES];
    let mut v1 = [0.0f32; LANES];
    let mut time = [0.0f32; LANES];
    let mut push = [0.0f32; LANES];
    for l in 0..LANES {
        // follow_stage, in the direction of motion: march_stage, or, where the push lies below
        // the followed brake, its landing with rising_stage_time (the brake itself, constant,
        // where it would reverse or the tangents do not hold).
        let rise = floor[l] - push_in[l];
        let disc_in = speed[l] * speed[l] + 2.0 * push_in[l] * dtheta;
        let tangents = tangents_hold(dtheta, speed[l], push_in[l], rise);
        let held = rise > 0.0 && (disc_in < 0.0 || !tangents);
        push[l] = if held { floor[l] } else { push_in[l] };
        let disc = if held {
            speed[l] * speed[l] + 2.0 * push[l] * dtheta
        } else {
            disc_in
        };
        reverses[l] = disc < 0.0;
        let root = if disc >= 0.0 { disc.sqrt() } else { 0.0 };
        v1[l] = landing.sign * root;
        time[l] = if rise > 0.0 && !held {
            rising_stage_time(dtheta, speed[l], root, push[l], rise)
        } else {
            2.0 * dtheta / (speed[l] + root)
        };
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

/// [`MarchInputs::stage_cone`] of every lane: the start's cone narrowed halfway to the bounds
/// where its ends land on column `c` (the next column in the direction of motion, on the grid),
/// and the brake its lowest controls follow, both moved by the brake's sag ([`stage_sag`])
/// (every lane moves, in a column whose stages cannot enter the goal: `follow`).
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
) -> (Lanes, Lanes, Lanes) {
    let (mut lo, mut hi, mut brake) =
        narrow_lanes::<AVX2>(inputs, axis, i, c, forward, v0, lower, upper);
    // stage_sag, lane by lane with the scalar functions (only lanes that follow read behind).
    for l in 0..LANES {
        let behind = if brake[l].is_nan() {
            f32::NAN
        } else {
            inputs.behind_bound(i, v0[l], if forward { lower[l] } else { upper[l] })
        };
        (lo[l], hi[l], brake[l]) = stage_sag(
            v0[l],
            (lower[l], upper[l]),
            (lo[l], hi[l]),
            brake[l],
            behind,
        );
    }
    (lo, hi, brake)
}

/// The narrowing of [`stage_cone_lanes`] before [`stage_sag`]:
/// [`narrow_cone`](super::march::narrow_cone) with `follow` and
/// [`stage_brake`](super::march::stage_brake), every lane.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn narrow_lanes<const AVX2: bool>(
    inputs: &MarchInputs,
    axis: &Axis,
    i: u32,
    c: u32,
    forward: bool,
    v0: &Lanes,
    lower: &Lanes,
    upper: &Lanes,
) -> (Lanes, Lanes, Lanes) {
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
    let (mut lo, mut hi, mut brake) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
    for l in 0..LANES {
        // narrow_cone, with follow
        let a = if end_lower[l] > lower[l] {
            0.5 * (lower[l] + end_lower[l])
        } else {
            lower[l]
        };
        let b = if end_upper[l] < upper[l] {
            0.5 * (upper[l] + end_upper[l])
        } else {
            upper[l]
        };
        let keep = a <= b;
        lo[l] = if keep { a } else { lower[l] };
        hi[l] = if keep { b } else { upper[l] };
        // stage_brake
        brake[l] = if forward && lo[l] != lower[l] {
            end_lower[l]
        } else if !forward && hi[l] != upper[l] {
            end_upper[l]
        } else {
            f32::NAN
        };
    }
    (lo, hi, brake)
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
mod avx2;
