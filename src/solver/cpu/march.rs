//! Twin of `shaders/march.wgsl`: stage `march_column`, the fast Bellman solver's backup of one
//! half-column, with the same bindings in the same order.
//!
//! θ is the stage variable: for θ̇ > 0 every trajectory moves right, so column `i` depends only on
//! column `i + 1` (and, through a motion that reverses before reaching it, on its own mirror node
//! `(θ_i, −θ̇)`); for θ̇ < 0, on column `i − 1`. A positive pass marches the columns right to left
//! updating the θ̇ >= 0 nodes, a negative pass left to right updating the θ̇ < 0 nodes.
//!
//! Each column also carries a [`Rim`]: special points of the column computed exactly by the same
//! stage kinematics, between which values are interpolated linearly (see [`MarchInputs::sample_column`]):
//! - the outer edges of the reachable set in each half (the fastest state that can still brake into
//!   the set reachable at the next column), so the edge is never smeared to the nearest node;
//! - the crease of the cost-to-go along the full-`L` arc into the goal corner `(θg, θ̇max_goal)`,
//!   which the optimal path rides;
//! - the value at θ̇ = 0, where the two halves meet.
//!
//! Values are stored column-major (`value[i · ND + j]`), so a column is contiguous.

use super::common::{
    column_cone, column_index, control, follow_stage, goal_entry, grid_coord, in_goal, point_entry,
    ConeParams, DpParams, GridParams, Landing, LANES,
};
use bytemuck::{Pod, Zeroable};

/// Which half-columns one call (one dispatch on the GPU) updates: `columns` consecutive columns
/// from `column` on, in the half's direction of march (the CPU driver always asks for one).
/// Keep in sync with shaders/march.wgsl: MarchStep.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct MarchStep {
    /// The column updated.
    pub column: u32,
    /// [`HALF_POSITIVE`] or [`HALF_NEGATIVE`].
    pub half: u32,
    /// The half's first row.
    pub row_start: u32,
    /// The half's number of rows.
    pub rows: u32,
    /// How many columns, `column` first (descending in [`HALF_POSITIVE`], ascending in
    /// [`HALF_NEGATIVE`]).
    pub columns: u32,
    /// The first column the GPU's field buffers hold (a band of a field too large for one
    /// binding); 0 here, where the field is held whole.
    pub band_column: u32,
    /// How many columns per instance the GPU's field buffers hold; 0 here (unused on the CPU).
    pub band_columns: u32,
    /// Padding to 32 bytes.
    pub _pad: u32,
}
const _: () = assert!(std::mem::size_of::<MarchStep>() == 32);

/// The θ̇ >= 0 nodes (marched right to left).
pub const HALF_POSITIVE: u32 = 0;
/// The θ̇ < 0 nodes (marched left to right).
pub const HALF_NEGATIVE: u32 = 1;
pub use super::common::NO_CONTROL;
pub use super::stage::{in_cone, may_enter_goal, narrow_cone, stage_brake, stage_sag, StageCone};

/// The special points of one column (θ̇ in rad/s, values in s; +inf: unreachable, NaN: absent).
/// Keep in sync with shaders/march.wgsl: Rim.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Rim {
    /// Largest reachable θ̇ >= 0 (0 if none).
    pub edge_pos: f32,
    /// The value there.
    pub edge_pos_value: f32,
    /// θ̇ of the crease (the full-`L` arc into the goal corner), or NaN.
    pub crease: f32,
    /// The value there.
    pub crease_value: f32,
    /// Most negative reachable θ̇ (0 if none).
    pub edge_neg: f32,
    /// The value there.
    pub edge_neg_value: f32,
    /// The value at θ̇ = 0.
    pub zero_value: f32,
    /// Bit `1 << half` set once that half's edge (and crease) are known: they depend on the
    /// cone alone, not on the values, so a later pass takes them as they are instead of
    /// bisecting again (only the rim's values are computed anew).
    pub geometry: u32,
}
const _: () = assert!(std::mem::size_of::<Rim>() == 32);

impl Rim {
    /// Nothing reachable yet.
    pub const UNREACHED: Rim = Rim {
        edge_pos: 0.0,
        edge_pos_value: f32::INFINITY,
        crease: f32::NAN,
        crease_value: f32::INFINITY,
        edge_neg: 0.0,
        edge_neg_value: f32::INFINITY,
        zero_value: f32::INFINITY,
        geometry: 0,
    };
}

/// The most bisection levels of a rim's point: every normal f32 speed in `(0, s_max]` is a
/// candidate, searched by its bits
/// ([`largest_speed_where`](super::rim::largest_speed_where)), 30 levels below 20 rad/s.
pub const RIM_LEVELS: u32 = 31;

/// The bits of the largest subnormal f32: the "none" of
/// [`largest_speed_where`](super::rim::largest_speed_where) (its probes are normal floats,
/// whose arithmetic a GPU does not flush to zero).
pub const BELOW_NORMAL: u32 = 0x007f_ffff;

/// The read-only inputs of the march, in the shader's binding order.
#[derive(Clone, Copy, Debug)]
pub struct MarchInputs<'a> {
    /// The model's constants of the cone clip.
    pub cone: &'a ConeParams,
    /// The grid.
    pub grid: &'a GridParams,
    /// Goal and controls.
    pub dp: &'a DpParams,
    /// `(cos(θ_i+β), sin(θ_i+β))` per column.
    pub radial: &'a [[f32; 2]],
    /// The row table ([`crate::solver::cpu::common::MODEL_ROWS`]): `cone.row_count` rows
    /// `[a, b, d, c]` per column; empty for the other models.
    pub rows: &'a [[f32; 4]],
    /// `L` per node, column-major, NaN where infeasible.
    pub lower: &'a [f32],
    /// `U` per node, column-major.
    pub upper: &'a [f32],
}

/// Read access to the values and rims while a column is written.
pub trait MarchState {
    /// Value of node `(i, j)`.
    fn value(&self, i: u32, j: u32) -> f32;
    /// The values of column `i`, which must not be the column being written.
    fn column(&self, i: u32) -> &[f32];
    /// Rim of column `i`.
    fn rim(&self, i: u32) -> Rim;
}

impl MarchInputs<'_> {
    /// θ of column `i`, rad.
    pub fn theta(&self, i: u32) -> f32 {
        grid_coord(self.grid.theta_min, self.grid.theta_step, i)
    }

    /// θ̇ of row `j`, rad/s.
    pub fn theta_dot(&self, j: u32) -> f32 {
        grid_coord(self.grid.theta_dot_min, self.grid.theta_dot_step, j)
    }

    /// `[L, U]` at column `i` and velocity `v`, by the model's clip ([`column_cone`]).
    pub fn cone_at(&self, i: u32, v: f32) -> crate::solver::cpu::common::ConeBounds {
        column_cone(self.cone, self.radial, self.rows, i as usize, v)
    }

    pub(super) fn theta_dot_max(&self) -> f32 {
        self.theta_dot(self.grid.nd - 1)
    }

    /// The value at `(θ_c, v)` by linear interpolation between the column's nodes and its rim
    /// points; +inf outside the rim's edges, outside the grid, or next to an unreachable node.
    pub fn sample_column(&self, state: &impl MarchState, c: i32, rim: &Rim, v: f32) -> f32 {
        if c < 0 || c >= self.grid.nt as i32 {
            return f32::INFINITY;
        }
        // The edge-landing control lands on an edge up to the rounding of its square root.
        let v = snap_to_edges(rim, v);
        if v > rim.edge_pos || v < rim.edge_neg {
            return f32::INFINITY;
        }
        let inv_step = 1.0 / self.grid.theta_dot_step;
        let x = (v - self.grid.theta_dot_min) * inv_step;
        if !(x >= 0.0 && x <= (self.grid.nd - 1) as f32) {
            return f32::INFINITY;
        }
        // x >= 0: truncation is floor.
        let mut j = (x as u32).min(self.grid.nd - 2);
        let (mut va, mut vb) = (self.theta_dot(j), self.theta_dot(j + 1));
        // Rounding of x may put v a hair outside its cell; the cell must hold v.
        if j > 0 && v < va {
            j -= 1;
            (va, vb) = (self.theta_dot(j), va);
        } else if j + 2 < self.grid.nd && v > vb {
            j += 1;
            (va, vb) = (vb, self.theta_dot(j + 1));
        }
        let c = c as u32;
        // A node across θ̇ = 0 from v is never read (the rim's value at rest stands for it
        // below): a reversal samples the other half of the column being written, whose node
        // next to rest lies in the half being written.
        let read = |row: u32, across: bool| {
            if across {
                f32::NAN
            } else {
                state.value(c, row)
            }
        };
        let positive = v >= 0.0;
        let (mut value_a, mut value_b) = (
            read(j, positive && va < 0.0),
            read(j + 1, !positive && vb >= 0.0),
        );
        let (node_a, node_b) = (va, vb);
        if positive {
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
            // At or above θ̇ = 0 the rim's value, never the node there: a reversal lands here
            // from the positive half of the column being written (a node another worker, or
            // another GPU invocation, may be writing at the same time; it is not read above).
            if vb >= 0.0 {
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

    /// Cost of control `u` from `(θ_i, v0)` in a stage cone whose braking bound rises to
    /// `brake` ([`StageCone`]): to the goal if the stage enters it, else the stage time plus the
    /// value where it lands ([`follow_stage`]). `rims` are those of columns `i − 1, i, i + 1`
    /// (`rims[1]`: this column's fresh rim).
    #[allow(clippy::too_many_arguments)]
    pub fn stage_cost(
        &self,
        state: &impl MarchState,
        i: u32,
        rims: &[Rim; 3],
        v0: f32,
        u: f32,
        brake: f32,
    ) -> (f32, Landing) {
        let theta = self.theta(i);
        let (u, land) = follow_stage(v0, u, brake, self.grid.theta_step);
        if self.dp.goal_point == 1 {
            let t = point_entry(self.dp, theta, v0, u, self.grid.theta_step);
            if t >= 0.0 {
                return (t, land);
            }
        } else if theta + self.grid.theta_step >= self.dp.goal_theta {
            let t = goal_entry(self.dp, theta, v0, u, land.time);
            if t >= 0.0 {
                return (t, land);
            }
        }
        if land.time == f32::INFINITY {
            return (f32::INFINITY, land);
        }
        // A reversal at the first or last column leaves the grid before it returns.
        if land.dcol == 0 && ((v0 > 0.0 && i == self.grid.nt - 1) || (v0 < 0.0 && i == 0)) {
            return (f32::INFINITY, land);
        }
        let c = i as i32 + land.dcol;
        let rim = &rims[(land.dcol + 1) as usize];
        (land.time + self.sample_column(state, c, rim, land.v1), land)
    }

    /// The rims of columns `i − 1, i, i + 1`, with this column's own `rim_i`.
    pub fn neighbour_rims(&self, state: &impl MarchState, i: u32, rim_i: &Rim) -> [Rim; 3] {
        let prev = if i > 0 {
            state.rim(i - 1)
        } else {
            Rim::UNREACHED
        };
        let next = if i + 1 < self.grid.nt {
            state.rim(i + 1)
        } else {
            Rim::UNREACHED
        };
        [prev, *rim_i, next]
    }

    /// The best of the K controls at `(θ_i, v0)` with cone `[lower, upper]`: (value, control
    /// index), every control by the scalar [`MarchInputs::stage_cost`]: the shader's form, and
    /// the reference the fast form ([`MarchInputs::backup_lanes`], eight nodes at a time) is
    /// tested against. The march uses it for single states (the rim's points) and where the
    /// fast form does not apply.
    pub fn backup(
        &self,
        state: &impl MarchState,
        i: u32,
        rims: &[Rim; 3],
        v0: f32,
        lower: f32,
        upper: f32,
    ) -> (f32, u32) {
        let cone = self.stage_cone(i, v0, lower, upper);
        let best = self.spread_backup(state, i, rims, v0, &cone);
        let best = self.edge_backup(state, i, rims, v0, &cone, best);
        match self.goal_follow(i, v0, lower) {
            Some(f) if f.enters(self.dp) && f.time < best.0 => (f.time, self.dp.controls + 1),
            _ => best,
        }
    }

    /// The best of the K spread controls over the stage cone by the scalar `stage_cost`.
    fn spread_backup(
        &self,
        state: &impl MarchState,
        i: u32,
        rims: &[Rim; 3],
        v0: f32,
        cone: &StageCone,
    ) -> (f32, u32) {
        let mut best = (f32::INFINITY, NO_CONTROL);
        for k in 0..self.dp.controls {
            let u = control(cone.lower, cone.upper, k, self.dp.controls);
            let (cost, _) = self.stage_cost(state, i, rims, v0, u, cone.brake);
            if cost < best.0 {
                best = (cost, k);
            }
        }
        best
    }

    /// `best` of the spread controls, or the edge-landing control where it does better.
    fn edge_backup(
        &self,
        state: &impl MarchState,
        i: u32,
        rims: &[Rim; 3],
        v0: f32,
        cone: &StageCone,
        mut best: (f32, u32),
    ) -> (f32, u32) {
        // One more: the control that lands exactly on the next column's reachable edge. Where the
        // window between reversing and overshooting is narrower than the spacing of the K
        // controls (a weak brake, a fine grid), it is the only one that gets through.
        let u = edge_control(rims, v0, cone.lower, cone.upper, self.grid.theta_step);
        if !u.is_nan() {
            let (cost, _) = self.stage_cost(state, i, rims, v0, u, cone.brake);
            if cost < best.0 {
                best = (cost, self.dp.controls);
            }
        }
        best
    }

    /// The bounds at column `c` and velocity `v` by linear interpolation between the column's
    /// nodes: `(L, U)`, NaN where `v` is off the grid or next to an infeasible node.
    pub fn bounds_between(&self, c: u32, v: f32) -> (f32, f32) {
        let x = (v - self.grid.theta_dot_min) * (1.0 / self.grid.theta_dot_step);
        if !(x >= 0.0 && x <= (self.grid.nd - 1) as f32) {
            return (f32::NAN, f32::NAN);
        }
        // x >= 0: truncation is floor.
        let j = (x as u32).min(self.grid.nd - 2);
        let w = x - j as f32;
        let k = column_index(self.grid.nd, c, j);
        let lerp = |a: f32, b: f32| a + (b - a) * w;
        (
            lerp(self.lower[k], self.lower[k + 1]),
            lerp(self.upper[k], self.upper[k + 1]),
        )
    }

    /// The cone a stage from `(θ_i, v0)` spreads its controls over: the start's
    /// `[lower, upper]` narrowed towards the bounds where its ends land on the next column (`L`
    /// where `lower` lands, `U` where `upper` lands), so that the control stays in the cone at
    /// both ends of the stage. Without it a stage brakes with the start's `L` into a column where
    /// braking is weaker (or pushes with a `U` that is gone by the landing), and the values come
    /// out below the exact optimum. A landing off the grid or next to an infeasible node, or a
    /// narrowing that would leave no control, keeps the start's bounds.
    ///
    /// A moving stage that cannot enter the goal ([`MarchInputs::lanes_column`]) narrows
    /// halfway ([`narrow_cone`] with `follow`): its lowest controls follow the braking bound
    /// along the stage, from the start's to the end's (`brake`), which lands them as their mean
    /// does ([`follow_stage`]). Holding the end's bound throughout instead gave away
    /// `(L1 − L0) Δθ` of `v²` per column, whole cells of θ̇ where the motion is slow (docs/model.md,
    /// "Slow passages"). The followed line is moved by its chord's sag where the bound is
    /// concave ([`stage_sag`], from [`MarchInputs::behind_bound`]). Stages that may enter the
    /// goal, and stages from rest, hold a constant control within both ends' bounds.
    pub fn stage_cone(&self, i: u32, v0: f32, lower: f32, upper: f32) -> StageCone {
        let end_lower = self.stage_end_bounds(i, v0, lower).0;
        let end_upper = self.stage_end_bounds(i, v0, upper).1;
        let follow = v0 != 0.0 && !may_enter_goal(self.dp, self.theta(i), self.grid.theta_step);
        let (lo, hi) = narrow_cone(lower, upper, end_lower, end_upper, follow);
        let brake = stage_brake(follow, v0, (lower, upper), (lo, hi), (end_lower, end_upper));
        let behind = if brake.is_nan() {
            f32::NAN
        } else {
            self.behind_bound(i, v0, if v0 > 0.0 { lower } else { upper })
        };
        let (lower, upper, brake) = stage_sag(v0, (lower, upper), (lo, hi), brake, behind);
        StageCone {
            lower,
            upper,
            brake,
        }
    }

    /// The braking bound `u` (`L` moving right, `U` moving left) at the column behind the stage
    /// (`i − 1` moving right, `i + 1` moving left), where a stage braking by `u` would have
    /// started to arrive at `(θ_i, v0)`; NaN off the grid, next to an infeasible node, or where
    /// no such stage is (it would have reversed). [`stage_sag`] reads the bound's curvature from
    /// it, the stage's start and its end.
    pub fn behind_bound(&self, i: u32, v0: f32, u: f32) -> f32 {
        let dtheta = self.grid.theta_step;
        let (b, disc) = if v0 > 0.0 {
            (i as i64 - 1, v0 * v0 - 2.0 * u * dtheta)
        } else {
            (i as i64 + 1, v0 * v0 + 2.0 * u * dtheta)
        };
        if b < 0 || b >= self.grid.nt as i64 || disc.is_nan() || disc < 0.0 {
            return f32::NAN;
        }
        let root = disc.sqrt();
        let (l, u) = self.bounds_between(b as u32, if v0 > 0.0 { root } else { -root });
        if v0 > 0.0 {
            l
        } else {
            u
        }
    }

    /// The bounds at the end of the stage of control `u` from `(θ_i, v0)`: where it lands on the
    /// next column, or, for a motion that reverses, at its turning point (at rest, `v0² / 2|u|`
    /// towards the next column: the bounds at rest interpolated between the two columns); NaN off
    /// the grid or next to an infeasible node.
    pub fn stage_end_bounds(&self, i: u32, v0: f32, u: f32) -> (f32, f32) {
        let dtheta = self.grid.theta_step;
        // Where march_stage lands (without its stage time).
        let forward = v0 > 0.0 || (v0 == 0.0 && u > 0.0);
        if !(forward || v0 < 0.0 || u < 0.0) {
            return (f32::NAN, f32::NAN); // at rest with no push: no stage
        }
        let disc = if forward {
            v0 * v0 + 2.0 * u * dtheta
        } else {
            v0 * v0 - 2.0 * u * dtheta
        };
        let c = if forward { i as i64 + 1 } else { i as i64 - 1 };
        if c < 0 || c >= self.grid.nt as i64 {
            return (f32::NAN, f32::NAN);
        }
        if disc >= 0.0 {
            let v1 = if forward { disc.sqrt() } else { -disc.sqrt() };
            return self.bounds_between(c as u32, v1);
        }
        let turn = (v0 * v0 / (2.0 * u.abs() * dtheta)).min(1.0);
        let (here, there) = (
            self.bounds_between(i, 0.0),
            self.bounds_between(c as u32, 0.0),
        );
        (
            here.0 + (there.0 - here.0) * turn,
            here.1 + (there.1 - here.1) * turn,
        )
    }

    /// The value of the state `(θ_i, v)` on the rim: in the goal, or the best control there.
    pub(super) fn point_value(&self, state: &impl MarchState, i: u32, rim: &Rim, v: f32) -> f32 {
        let theta = self.theta(i);
        if in_goal(self.dp, theta, v) {
            return 0.0;
        }
        let b = self.cone_at(i, v);
        if b.feasible == 0 {
            return f32::INFINITY;
        }
        self.backup(
            state,
            i,
            &self.neighbour_rims(state, i, rim),
            v,
            b.lower,
            b.upper,
        )
        .0
    }

    /// Stage `march_column` for the nodes `rows` of column `step.column` in `step.half`: writes
    /// the value and policy of each node through `write` (which also sees the old value). Nodes
    /// for which `unchanged(j, v0, lower, upper)` holds are left as they are (the CPU driver's shortcut
    /// in later passes: their inputs did not change, so neither would they).
    pub fn march_column(
        &self,
        state: &impl MarchState,
        step: &MarchStep,
        rim_i: &Rim,
        rows: impl Iterator<Item = u32>,
        unchanged: impl Fn(u32, f32, f32, f32) -> bool,
        mut write: impl FnMut(u32, f32, u32, f32),
    ) {
        let i = step.column;
        let theta = self.theta(i);
        let nd = self.grid.nd as usize;
        let rims = self.neighbour_rims(state, i, rim_i);
        let lanes_column = self.lanes_column(i);
        // Nodes waiting for the fast form, LANES at a time (the nodes of a half-column do not
        // read one another, so the order of the writes does not matter).
        let mut batch = Batch::default();
        for j in rows {
            let v0 = self.theta_dot(j);
            if (v0 >= 0.0) != (step.half == HALF_POSITIVE) {
                continue;
            }
            let k = i as usize * nd + j as usize;
            let (lower, upper) = (self.lower[k], self.upper[k]);
            if unchanged(j, v0, lower, upper) {
                continue;
            }
            // Beyond the column's own exact edge every control overshoots the reachable set.
            let beyond_edge = v0 > rim_i.edge_pos || v0 < rim_i.edge_neg;
            let (value, policy) = if in_goal(self.dp, theta, v0) {
                (0.0, NO_CONTROL)
            } else if lower.is_nan() || beyond_edge {
                (f32::INFINITY, NO_CONTROL)
            } else if lanes_column && v0 != 0.0 {
                let l = batch.len;
                (batch.row[l], batch.v0[l], batch.lower[l], batch.upper[l]) = (j, v0, lower, upper);
                batch.len += 1;
                if batch.len == LANES {
                    self.flush(state, i, &rims, &mut batch, &mut write);
                }
                continue;
            } else {
                self.backup(state, i, &rims, v0, lower, upper)
            };
            write(j, value, policy, state.value(i, j));
        }
        if batch.len > 0 {
            self.flush(state, i, &rims, &mut batch, &mut write);
        }
    }
}

impl MarchInputs<'_> {
    /// Backs up the nodes waiting in `batch` (the unused lanes repeat the first) and writes them.
    fn flush(
        &self,
        state: &impl MarchState,
        i: u32,
        rims: &[Rim; 3],
        batch: &mut Batch,
        write: &mut impl FnMut(u32, f32, u32, f32),
    ) {
        let n = batch.len;
        for l in n..LANES {
            (batch.v0[l], batch.lower[l], batch.upper[l]) =
                (batch.v0[0], batch.lower[0], batch.upper[0]);
        }
        let (value, policy) =
            self.backup_lanes(state, i, rims, &batch.v0, &batch.lower, &batch.upper);
        for l in 0..n {
            let j = batch.row[l];
            write(j, value[l], policy[l], state.value(i, j));
        }
        batch.len = 0;
    }
}

/// Nodes of one half-column waiting for [`MarchInputs::backup_lanes`].
#[derive(Default)]
struct Batch {
    len: usize,
    row: [u32; LANES],
    v0: [f32; LANES],
    lower: [f32; LANES],
    upper: [f32; LANES],
}

/// The step of column `column` over `half`, whose rows are `[0, first_positive)` (θ̇ < 0) or
/// `[first_positive, nd)`.
pub fn half_step(column: u32, half: u32, first_positive: u32, nd: u32) -> MarchStep {
    let (row_start, end) = if half == HALF_POSITIVE {
        (first_positive, nd)
    } else {
        (0, first_positive)
    };
    MarchStep {
        column,
        half,
        row_start,
        rows: end - row_start,
        columns: 1,
        band_column: 0,
        band_columns: 0,
        _pad: 0,
    }
}

/// The control (rad/s², within `[lower, upper]`) that takes `(θ_i, v0)` exactly to the reachable
/// edge of the next column in the direction of motion (`rims[2].edge_pos` moving right,
/// `rims[0].edge_neg` moving left); at rest, the push onto `rims[2].edge_pos` where it lies in
/// the cone, else the pull onto `rims[0].edge_neg`; NaN where no such control lies in the cone.
/// Policy index K (one past the spread controls) stands for it.
///
/// From rest it is often the only way in: where the reachable set narrows to a passage slower
/// than the K controls' spacing can land in (`sqrt(2 u Δθ)` for the least positive control),
/// every spread control overshoots it, and a dip slower than one θ̇ cell was unreachable.
pub fn edge_control(rims: &[Rim; 3], v0: f32, lower: f32, upper: f32, dtheta: f32) -> f32 {
    let in_cone = |u: f32| in_cone(u, lower, upper);
    if v0 > 0.0 {
        let e = rims[2].edge_pos;
        in_cone((e * e - v0 * v0) / (2.0 * dtheta))
    } else if v0 < 0.0 {
        let e = rims[0].edge_neg;
        in_cone((v0 * v0 - e * e) / (2.0 * dtheta))
    } else {
        let (right, left) = (rims[2].edge_pos, rims[0].edge_neg);
        let push = if right > 0.0 {
            in_cone(right * right / (2.0 * dtheta))
        } else {
            f32::NAN
        };
        if !push.is_nan() || left >= 0.0 {
            push
        } else {
            in_cone(-(left * left) / (2.0 * dtheta))
        }
    }
}

/// `v`, or the rim's edge it lies within 8 ulp of (outside the edge).
pub fn snap_to_edges(rim: &Rim, v: f32) -> f32 {
    let ulps = 8.0 * f32::EPSILON * v.abs();
    if v > rim.edge_pos && v <= rim.edge_pos + ulps {
        rim.edge_pos
    } else if v < rim.edge_neg && v >= rim.edge_neg - ulps {
        rim.edge_neg
    } else {
        v
    }
}
