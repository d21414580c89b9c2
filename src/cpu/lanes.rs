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
//! the landing column's values are one contiguous slice. The lanes are plain arrays: the landing
//! kinematics (a square root and a division per lane) is left for the compiler to vectorise, the
//! interpolation along the landing column is still one lane at a time (its rim cases branch). On
//! x86-64 the kernel is compiled a second time for AVX2 and chosen at run time, so the binary runs
//! on any x86-64 (and on aarch64). Measured (BENCHMARKS.md): 9% fewer instructions in the backup
//! than the scalar form, not the 2× the solver issue asks for; a branch-free interpolation is the
//! next step.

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
            let (cost, reverses) = landing_costs(&landing, speed, sign, &push, used);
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
    used: usize,
) -> ([f32; LANES], [bool; LANES]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { landing_costs_avx2(landing, speed, sign, push, used) };
        }
    }
    landing_costs_portable(landing, speed, sign, push, used)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn landing_costs_avx2(
    landing: &Landing,
    speed: f32,
    sign: f32,
    push: &[f32; LANES],
    used: usize,
) -> ([f32; LANES], [bool; LANES]) {
    landing_costs_portable(landing, speed, sign, push, used)
}

#[inline(always)]
fn landing_costs_portable(
    landing: &Landing,
    speed: f32,
    sign: f32,
    push: &[f32; LANES],
    used: usize,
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
    // The landings (reversing lanes too: their cost is replaced by the caller).
    for l in 0..used {
        cost[l] = time[l] + sample_lane(landing, column, v1[l]);
    }
    (cost, reverses)
}

/// [`MarchInputs::sample_column`] on the landing column, for one lane.
#[inline(always)]
fn sample_lane(landing: &Landing, column: &[f32], v_in: f32) -> f32 {
    let rim = &landing.rim;
    let v = super::march::snap_to_edges(rim, v_in);
    if v > rim.edge_pos || v < rim.edge_neg {
        return f32::INFINITY;
    }
    let inv_step = 1.0 / landing.theta_dot_step;
    let x = (v - landing.theta_dot_min) * inv_step;
    if !(x >= 0.0 && x <= (landing.nd - 1) as f32) {
        return f32::INFINITY;
    }
    let coord =
        |j: u32| super::common::grid_coord(landing.theta_dot_min, landing.theta_dot_step, j);
    let mut j = (x as u32).min(landing.nd - 2);
    let (mut va, mut vb) = (coord(j), coord(j + 1));
    if j > 0 && v < va {
        j -= 1;
        (va, vb) = (coord(j), va);
    } else if j + 2 < landing.nd && v > vb {
        j += 1;
        (va, vb) = (vb, coord(j + 1));
    }
    let (mut value_a, mut value_b) = (column[j as usize], column[j as usize + 1]);
    let (node_a, node_b) = (va, vb);
    if v >= 0.0 {
        if va < 0.0 {
            (va, value_a) = (0.0, rim.zero_value);
        }
        if vb > rim.edge_pos {
            (vb, value_b) = (rim.edge_pos, rim.edge_pos_value);
        }
        if rim.crease > va && rim.crease < vb {
            if v < rim.crease {
                (vb, value_b) = (rim.crease, rim.crease_value);
            } else {
                (va, value_a) = (rim.crease, rim.crease_value);
            }
        }
    } else {
        if vb > 0.0 {
            (vb, value_b) = (0.0, rim.zero_value);
        }
        if va < rim.edge_neg {
            (va, value_a) = (rim.edge_neg, rim.edge_neg_value);
        }
    }
    if value_a == f32::INFINITY || value_b == f32::INFINITY {
        return f32::INFINITY;
    }
    let weight = if va == node_a && vb == node_b {
        (v - va) * inv_step
    } else if vb - va > 0.0 {
        (v - va) / (vb - va)
    } else {
        return value_a.max(value_b);
    };
    value_a + (value_b - value_a) * weight
}
