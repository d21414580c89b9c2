//! The march's backup of the K spread controls, [`LANES`] controls at a time: the CPU's fast
//! form of [`MarchInputs::backup`] (the shader keeps the scalar form of `shaders/march.wgsl`).
//!
//! It computes exactly what the scalar [`MarchInputs::stage_cost`] computes, with the same
//! operations in the same order (no fused multiply-adds), so every cost is bit-for-bit the
//! scalar one (`tests/cpu_twin.rs` compares them at every node): only where it applies, a node
//! moving (`θ̇ ≠ 0`) in a column from which no stage can enter the goal. There a stage from
//! `(θ_i, v0)` under `u` either lands on the next column `i + s` (`s` the direction of motion) at
//! `s √(v0² + 2 s u Δθ)`, or reverses back to `(θ_i, −v0)` after `2|v0| / (−s u)`: the value at
//! the mirror node is the same for every reversing control, so it is sampled once per node, and
//! the landing column's values are one contiguous slice. The lanes are plain arrays, the
//! interpolation along the landing column written with selects in place of its branches, which
//! the compiler vectorises (gathering the two node values per lane). On x86-64 the kernel is
//! compiled a second time for AVX2 and chosen at run time, so the binary runs on any x86-64 (and
//! on aarch64). Measured (BENCHMARKS.md): the solve phase takes 15% fewer instructions than before
//! the stage cone was added, but the same wall time as the scalar form of this code (gathers, and
//! the stage cone's reads of a second column), not the 2× the solver issue asks for.

use super::common::control;
use super::march::{MarchInputs, MarchState, Rim};

/// Controls per batch.
pub const LANES: usize = 8;

/// What one node's batch of stages reads: the landing column and its rim, and the grid.
#[derive(Clone, Copy)]
struct Landing<'a> {
    /// The landing column's values (`None`: it lies off the grid).
    column: Option<&'a [f32]>,
    rim: Rim,
    theta_dot_min: f32,
    theta_dot_step: f32,
    nd: u32,
    dtheta: f32,
}

impl MarchInputs<'_> {
    /// Whether [`MarchInputs::spread_costs`] applies at `(θ_i, v0)`: a moving state in a column
    /// from which no stage enters the goal (the goal entries are left to the scalar form).
    pub fn lanes_apply(&self, i: u32, v0: f32) -> bool {
        let theta = self.theta(i);
        let dtheta = self.grid.theta_step;
        let near_goal = if self.dp.goal_point == 1 {
            let to_goal = (self.dp.goal_theta - theta).abs();
            to_goal > 0.5 * dtheta && to_goal < 1.5 * dtheta
        } else {
            theta + dtheta >= self.dp.goal_theta
        };
        v0 != 0.0 && !near_goal
    }

    /// The costs of the K spread controls over `[lower, upper]` from `(θ_i, v0)` into `costs`
    /// (length K), each equal to `stage_cost(state, i, rims, v0, control(lower, upper, k, K)).0`
    /// where [`MarchInputs::lanes_apply`] holds.
    #[allow(clippy::too_many_arguments)]
    pub fn spread_costs(
        &self,
        state: &impl MarchState,
        i: u32,
        rims: &[Rim; 3],
        v0: f32,
        lower: f32,
        upper: f32,
        costs: &mut [f32],
    ) {
        let controls = self.dp.controls;
        let forward = v0 > 0.0;
        let (speed, sign) = if forward {
            (v0, 1.0f32)
        } else {
            (-v0, -1.0f32)
        };
        let c = if forward { i as i64 + 1 } else { i as i64 - 1 };
        let landing = Landing {
            column: (0..self.grid.nt as i64)
                .contains(&c)
                .then(|| state.column(c as u32)),
            rim: rims[if forward { 2 } else { 0 }],
            theta_dot_min: self.grid.theta_dot_min,
            theta_dot_step: self.grid.theta_dot_step,
            nd: self.grid.nd,
            dtheta: self.grid.theta_step,
        };
        // A reversal at the first or last column leaves the grid before it returns.
        let reversal_leaves = (forward && i == self.grid.nt - 1) || (!forward && i == 0);
        let mut mirror: Option<f32> = None;
        for start in (0..controls).step_by(LANES) {
            let mut push = [0.0f32; LANES];
            for (l, p) in push.iter_mut().enumerate() {
                let k = (start + l as u32).min(controls - 1);
                // The push along the direction of motion: s u.
                *p = sign * control(lower, upper, k, controls);
            }
            let used = (controls - start).min(LANES as u32) as usize;
            let (cost, reverses) = landing_costs(&landing, speed, sign, &push);
            for l in 0..used {
                let k = start as usize + l;
                costs[k] = if !reverses[l] {
                    cost[l]
                } else if reversal_leaves {
                    f32::INFINITY
                } else {
                    let back = *mirror
                        .get_or_insert_with(|| self.sample_column(state, i as i32, &rims[1], -v0));
                    2.0 * speed / -push[l] + back
                };
            }
        }
    }
}

/// The costs of the landing stages of one batch (+inf where the column is off the grid) and
/// which of them reverse (their costs are left to the caller).
fn landing_costs(
    landing: &Landing,
    speed: f32,
    sign: f32,
    push: &[f32; LANES],
) -> ([f32; LANES], [bool; LANES]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { landing_costs_avx2(landing, speed, sign, push) };
        }
    }
    landing_costs_portable(landing, speed, sign, push)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn landing_costs_avx2(
    landing: &Landing,
    speed: f32,
    sign: f32,
    push: &[f32; LANES],
) -> ([f32; LANES], [bool; LANES]) {
    landing_costs_portable(landing, speed, sign, push)
}

#[inline(always)]
fn landing_costs_portable(
    landing: &Landing,
    speed: f32,
    sign: f32,
    push: &[f32; LANES],
) -> ([f32; LANES], [bool; LANES]) {
    let mut cost = [f32::INFINITY; LANES];
    let mut reverses = [false; LANES];
    let dtheta = landing.dtheta;
    let mut v1 = [0.0f32; LANES];
    let mut time = [0.0f32; LANES];
    for l in 0..LANES {
        // march_stage, in the direction of motion.
        let disc = speed * speed + 2.0 * push[l] * dtheta;
        reverses[l] = disc < 0.0;
        let root = if disc >= 0.0 { disc.sqrt() } else { 0.0 };
        v1[l] = sign * root;
        time[l] = 2.0 * dtheta / (speed + root);
    }
    let Some(column) = landing.column else {
        return (cost, reverses);
    };
    // The landings (reversing lanes too: their cost is replaced by the caller), every lane:
    // branch-free, so a batch costs the same however many controls it holds.
    let value = sample_lanes(landing, column, &v1);
    for l in 0..LANES {
        cost[l] = time[l] + value[l];
    }
    (cost, reverses)
}

/// [`MarchInputs::sample_column`] on the landing column for every lane, with selects in place of
/// its branches (each lane's result is the scalar one, bit for bit).
#[inline(always)]
fn sample_lanes(landing: &Landing, column: &[f32], v_in: &[f32; LANES]) -> [f32; LANES] {
    let rim = &landing.rim;
    let nd = landing.nd;
    let inv_step = 1.0 / landing.theta_dot_step;
    let coord =
        |j: u32| super::common::grid_coord(landing.theta_dot_min, landing.theta_dot_step, j);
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
        let x = (v - landing.theta_dot_min) * inv_step;
        let off = !(x >= 0.0 && x <= (nd - 1) as f32);
        // The cell that holds v (x as u32 saturates, so j is a row for every lane).
        let j0 = (x as u32).min(nd - 2);
        let (a0, b0) = (coord(j0), coord(j0 + 1));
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
            coord(j0.saturating_sub(1))
        } else if up {
            b0
        } else {
            a0
        };
        let mut vb = if down {
            a0
        } else if up {
            coord(j0 + 2)
        } else {
            b0
        };
        // SAFETY: j <= nd − 2 (j0 <= nd − 2, and `up` needs j0 + 2 < nd), so j + 1 < nd =
        // column.len().
        let (mut value_a, mut value_b) = unsafe {
            (
                *column.get_unchecked(j as usize),
                *column.get_unchecked(j as usize + 1),
            )
        };
        let (node_a, node_b) = (va, vb);
        let positive = v >= 0.0;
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
