//! The time-optimal cost-to-go by Bellman backups: the problem both solvers read, and their
//! solution.

use crate::error::{Error, Result};
use crate::solver::cone::{grid_params, radial_table, ConeField, ConeModel};
use crate::solver::cpu::common::{ConeParams, DpParams, GridParams, MODEL_DOUBLE_INTEGRATOR};
use crate::solver::cpu::march::{MarchInputs, MarchState, Rim, NO_CONTROL};
use crate::solver::grid::Grid;
use serde::Serialize;

/// Which Bellman solver runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// θ as the stage variable: a few passes of column marches with exact edges and crease.
    #[default]
    March,
    /// The paper's method: Jacobi sweeps of fixed-dt backups with bilinear interpolation.
    ValueIteration,
}

impl Method {
    /// Every method, as the command line spells it.
    pub const ALL: [Method; 2] = [Method::March, Method::ValueIteration];

    /// The name on the command line and in summary.json: `march`, `value-iteration`.
    pub fn name(self) -> &'static str {
        match self {
            Method::March => "march",
            Method::ValueIteration => "value-iteration",
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Method {
    type Err = Error;

    fn from_str(text: &str) -> Result<Method> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == text.trim())
            .ok_or_else(|| Error::option("method", text, "must be `march` or `value-iteration`"))
    }
}

/// Everything a Bellman stage reads: the model's constants, grid, goal, and the cone field stored
/// column-major (`k = i · ND + j`), so that a column is contiguous.
#[derive(Clone, Debug)]
pub struct Problem {
    /// The model's constants (or the double integrator's bound).
    pub cone: ConeParams,
    /// The grid.
    pub grid: Grid,
    /// The grid as the stages read it.
    pub grid_params: GridParams,
    /// Goal set, number of controls, value iteration's dt.
    pub dp: DpParams,
    /// `(cos(θ_i+β), sin(θ_i+β))` per column.
    pub radial: Vec<[f32; 2]>,
    /// The row table of a model of rows ([`ConeModel::row_table`]), empty for the others.
    pub rows: Vec<[f32; 4]>,
    /// `L` per node, column-major, NaN where infeasible.
    pub lower: Vec<f32>,
    /// `U` per node, column-major.
    pub upper: Vec<f32>,
    /// The model's [`ConeModel::radial_offset`] (the block's geometric β₀ of docs/model.md),
    /// rad, to evaluate the cone between columns (0 for the double integrator).
    pub corner_angle: f64,
    /// For time-to-come's mirrored problem, `θmin + θmax`: its state θ is the original's
    /// `θmin + θmax − θ`.
    pub reflect: Option<f64>,
    /// Whether `lower` and `upper` are exactly `cone_clip(cone, radial[i], θ̇_j)` at every node
    /// (as [`Problem::of_model`], [`Problem::double_integrator`] and [`Problem::time_to_come`]
    /// make them): then the GPU march builds them on the device (stage `march_init`) instead of
    /// uploading them. Set it false after changing them.
    pub bounds_from_cone: bool,
}

/// Transposes a row-major `(ND, NT)` field to column-major.
pub fn to_column_major<T: Copy + Send + Sync>(grid: &Grid, row_major: &[T]) -> Vec<T> {
    use rayon::prelude::*;
    let (nt, nd) = (grid.nt(), grid.nd());
    let mut out = Vec::with_capacity(nt * nd);
    out.par_extend(
        (0..nt * nd)
            .into_par_iter()
            .map(|k| row_major[(k % nd) * nt + k / nd]),
    );
    out
}

/// Transposes a column-major field to row-major `(ND, NT)`, mapping each element (`f(c, value)`
/// with `c` the column-major index). In bands of 32 rows, one band per task: a column's 32
/// values are read contiguously and written to 32 rows whose cache lines the next columns reuse
/// (element by element with a stride of ND it was ~20 ns per node at 4096²).
pub fn to_row_major<T: Copy + Send + Sync, U: Copy + Default + Send>(
    grid: &Grid,
    column_major: &[T],
    f: impl Fn(usize, T) -> U + Sync,
) -> Vec<U> {
    use rayon::prelude::*;
    const BAND: usize = 32;
    let (nt, nd) = (grid.nt(), grid.nd());
    let mut out = vec![U::default(); nt * nd];
    out.par_chunks_mut(BAND * nt)
        .enumerate()
        .for_each(|(band, rows)| {
            let j0 = band * BAND;
            let count = rows.len() / nt;
            for i in 0..nt {
                let base = i * nd + j0;
                for r in 0..count {
                    let c = base + r;
                    rows[r * nt + i] = f(c, column_major[c]);
                }
            }
        });
    out
}

impl Problem {
    /// The problem of a model with goal and controls `dp` over its cone field, consuming the
    /// field so its row-major bounds are freed as soon as they are transposed; returns the
    /// feasibility flags (row-major) with the problem. (The block's: `Problem::tipping` in
    /// `model/tipping/problem.rs`.)
    pub fn of_model(
        model: &dyn ConeModel,
        dp: DpParams,
        field: ConeField,
    ) -> Result<(Problem, Vec<u8>)> {
        let ConeField {
            grid,
            lower,
            upper,
            feasible,
        } = field;
        let lower_cm = to_column_major(&grid, &lower);
        drop(lower);
        let upper_cm = to_column_major(&grid, &upper);
        drop(upper);
        let problem = Problem {
            cone: model.cone_params(),
            grid,
            grid_params: grid_params(&grid, 0, grid.nd()),
            dp,
            radial: radial_table(model, &grid),
            rows: model.row_table(&grid),
            lower: lower_cm,
            upper: upper_cm,
            corner_angle: model.radial_offset(),
            reflect: None,
            bounds_from_cone: true,
        };
        problem.check_goal_covers_a_node()?;
        Ok((problem, feasible))
    }

    /// The double integrator `θ̈ = u`, `|u| <= accel`, on `grid`, with the scenario's goal form.
    pub fn double_integrator(
        grid: Grid,
        accel: f32,
        goal_theta: f64,
        goal_theta_dot: [f64; 2],
        controls: u32,
    ) -> Problem {
        let cone = ConeParams {
            accel_x: accel,
            model: MODEL_DOUBLE_INTEGRATOR,
            ..Default::default()
        };
        let n = grid.len();
        Problem {
            cone,
            grid,
            grid_params: grid_params(&grid, 0, grid.nd()),
            dp: DpParams {
                goal_theta: goal_theta as f32,
                goal_theta_dot_lo: goal_theta_dot[0] as f32,
                goal_theta_dot_hi: goal_theta_dot[1] as f32,
                controls,
                ..Default::default()
            },
            radial: vec![[1.0, 0.0]; grid.nt()],
            rows: Vec::new(),
            lower: vec![-accel; n],
            upper: vec![accel; n],
            corner_angle: 0.0,
            reflect: None,
            bounds_from_cone: true,
        }
    }

    /// `[L, U]` at any state (between columns too), by the same f32 cone clip as the nodes.
    /// For a model of rows the rows are interpolated linearly between the two columns around
    /// `theta` (exact where no stage point of the problem lies between them).
    pub fn bounds_at(&self, theta: f32, theta_dot: f32) -> crate::solver::cpu::common::ConeBounds {
        use crate::solver::cpu::common::{rows_clip, MODEL_ROWS};
        if self.cone.model == MODEL_ROWS {
            let m = self.cone.row_count as usize;
            let x = ((theta as f64 - self.grid.theta.min) / self.grid.theta.step())
                .clamp(0.0, (self.grid.nt() - 1) as f64);
            let i = (x.floor() as usize).min(self.grid.nt().saturating_sub(2));
            let w = (x - i as f64) as f32;
            let row = |c: usize, k: usize| self.rows[c * m + k];
            let between: Vec<[f32; 4]> = (0..m)
                .map(|k| {
                    let (r0, r1) = (row(i, k), row((i + 1).min(self.grid.nt() - 1), k));
                    std::array::from_fn(|q| r0[q] + (r1[q] - r0[q]) * w)
                })
                .collect();
            return rows_clip(&self.cone, &between, theta_dot);
        }
        let theta = self.reflect.map_or(theta as f64, |r| r - theta as f64);
        let (sin, cos) = (theta + self.corner_angle).sin_cos();
        let radial = glam::Vec2::new(cos as f32, sin as f32);
        crate::solver::cpu::common::cone_clip(&self.cone, radial, theta_dot)
    }

    /// Time-to-come as a cost-to-go: the least time from the start to `(θ, θ̇)` is the
    /// least time to go from `(θmin + θmax − θ, θ̇)` to the mirrored start in the system
    /// reversed in time and reflected in θ, whose bounds are `[−U, −L]` of the original at the
    /// reflected state. The start is the point it is (the mirrored goal has
    /// [`DpParams::goal_point`] set): the march's first stage out of it is the exact stage from
    /// the start to each state of the next column, as time-to-go's last stage enters the goal
    /// exactly. The start must lie at `θ = θmin`, within the grid's θ̇ range. Column `i` of the
    /// result is column `NT − 1 − i` of the original grid.
    pub fn time_to_come(&self, start: [f64; 2]) -> Result<Problem> {
        let g = &self.grid;
        if (start[0] - g.theta.min).abs() > 1e-9 * (1.0 + g.theta.min.abs()) {
            return Err(Error::invalid(
                "start.state",
                format!("[{}, {}]", start[0], start[1]),
                format!(
                    "time-to-come needs the start at the grid's first column, θ = {} rad",
                    g.theta.min
                ),
            ));
        }
        if !(g.theta_dot.min..=g.theta_dot.max).contains(&start[1]) {
            return Err(Error::invalid(
                "start.state",
                format!("[{}, {}]", start[0], start[1]),
                format!(
                    "time-to-come needs the start's θ̇ within the grid's range [{}, {}] rad/s",
                    g.theta_dot.min, g.theta_dot.max
                ),
            ));
        }
        let (nt, nd) = (g.nt(), g.nd());
        let mut lower = vec![0.0f32; nt * nd];
        let mut upper = vec![0.0f32; nt * nd];
        for i in 0..nt {
            let from = (nt - 1 - i) * nd;
            for j in 0..nd {
                lower[i * nd + j] = -self.upper[from + j];
                upper[i * nd + j] = -self.lower[from + j];
            }
        }
        let mut radial = self.radial.clone();
        radial.reverse();
        let m = (self.cone.row_count as usize).max(1);
        let rows: Vec<[f32; 4]> = self.rows.chunks(m).rev().flatten().copied().collect();
        let mut cone = self.cone;
        cone.mirror = 1;
        // The start is a point, the mirrored problem's goal: the march enters it exactly (the
        // stage onto the last column that ends at θ̇ = s), as time-to-go enters its goal set.
        let mut dp = self.dp;
        let last = crate::solver::cpu::common::grid_coord(
            self.grid_params.theta_min,
            self.grid_params.theta_step,
            self.grid_params.nt - 1,
        );
        dp.goal_theta = last;
        dp.goal_theta_dot_lo = start[1] as f32;
        dp.goal_theta_dot_hi = start[1] as f32;
        dp.goal_point = 1;
        let problem = Problem {
            cone,
            grid: *g,
            grid_params: self.grid_params,
            dp,
            radial,
            rows,
            lower,
            upper,
            corner_angle: self.corner_angle,
            reflect: Some(g.theta.min + g.theta.max),
            bounds_from_cone: self.bounds_from_cone,
        };
        Ok(problem)
    }

    /// The goal value iteration solves for: a point goal (time-to-come's start) cannot be hit
    /// by its fixed time steps, so it is widened to the start's cell, `θ >= θg − Δθ` and
    /// `|θ̇ − s| <= Δθ̇` (a cell of head start: value iteration is first order at best).
    pub fn value_iteration_dp(&self) -> DpParams {
        let mut dp = self.dp;
        if dp.goal_point == 1 {
            let (dtheta, dv) = (
                self.grid.theta.step() as f32,
                self.grid.theta_dot.step() as f32,
            );
            dp.goal_theta -= dtheta;
            dp.goal_theta_dot_lo -= dv;
            dp.goal_theta_dot_hi += dv;
            dp.goal_point = 0;
        }
        dp
    }

    /// The march's view of the problem.
    pub fn march_inputs(&self) -> MarchInputs<'_> {
        MarchInputs {
            cone: &self.cone,
            grid: &self.grid_params,
            dp: &self.dp,
            radial: &self.radial,
            rows: &self.rows,
            lower: &self.lower,
            upper: &self.upper,
        }
    }

    fn check_goal_covers_a_node(&self) -> Result<()> {
        let g = &self.grid;
        let covered = (0..g.nt()).any(|i| g.theta.coord(i) as f32 >= self.dp.goal_theta)
            && (0..g.nd()).any(|j| {
                let v = g.theta_dot.coord(j) as f32;
                v >= self.dp.goal_theta_dot_lo && v <= self.dp.goal_theta_dot_hi
            });
        if covered {
            Ok(())
        } else {
            Err(Error::invalid(
                "goal",
                format!(
                    "θ >= {}, θ̇ in [{}, {}]",
                    self.dp.goal_theta, self.dp.goal_theta_dot_lo, self.dp.goal_theta_dot_hi
                ),
                "the goal set must contain at least one grid node; widen goal.theta_dot or refine grid.size",
            ))
        }
    }
}

/// A solved cost-to-go, column-major.
#[derive(Clone, Debug)]
pub struct Solution {
    /// The method that produced it.
    pub method: Method,
    /// Cost-to-go per node, s (+inf: the goal cannot be reached).
    pub value: Vec<f32>,
    /// Index of the chosen control per node ([`NO_CONTROL`] where none).
    pub policy: Vec<u32>,
    /// The march's per-column rims (empty for value iteration).
    pub rims: Vec<Rim>,
    /// Passes (march: rounds of both halves; value iteration: sweeps).
    pub passes: u32,
    /// Largest change of value in the last pass, s.
    pub residual: f32,
    /// Whether the residual fell below the tolerance.
    pub converged: bool,
}

impl Solution {
    /// The chosen θ̈ (rad/s², NaN where none) at column-major node `c`.
    pub fn theta_ddot(&self, problem: &Problem, c: usize) -> f32 {
        self.control_of(problem, c, self.policy[c])
    }

    /// θ̈ of policy index `k` at node `c`: one of the K spread controls, or (index K) the march's
    /// control that lands exactly on the next column's reachable edge
    /// ([`crate::solver::cpu::march::edge_control`], from the converged rims), value
    /// iteration's exact arc onto a goal at one speed
    /// ([`crate::solver::cpu::value_iteration::goal_arc`]); or (index K + 1, the march's) the
    /// braking bound followed into the goal, its mean
    /// ([`crate::solver::cpu::march::MarchInputs::goal_follow`]).
    fn control_of(&self, problem: &Problem, c: usize, k: u32) -> f32 {
        let g = &problem.grid_params;
        let nd = g.nd as usize;
        let (i, j) = (c / nd, (c % nd) as u32);
        let v0 = crate::solver::cpu::common::grid_coord(g.theta_dot_min, g.theta_dot_step, j);
        // The march spreads its controls over the stage cone.
        let (lower, upper) = match (self.method, k) {
            (_, NO_CONTROL) => return f32::NAN,
            (Method::March, _) => {
                let cone = problem.march_inputs().stage_cone(
                    i as u32,
                    v0,
                    problem.lower[c],
                    problem.upper[c],
                );
                (cone.lower, cone.upper)
            }
            (Method::ValueIteration, _) => (problem.lower[c], problem.upper[c]),
        };
        let controls = problem.dp.controls;
        match k {
            k if k < controls => crate::solver::cpu::common::control(lower, upper, k, controls),
            _ if self.method == Method::ValueIteration => {
                let theta =
                    crate::solver::cpu::common::grid_coord(g.theta_min, g.theta_step, i as u32);
                // The node chose the arc, so its duration held: only its θ̈ is asked for.
                let dp = DpParams {
                    dt: f32::INFINITY,
                    ..problem.value_iteration_dp()
                };
                crate::solver::cpu::value_iteration::goal_arc(g, &dp, theta, v0, lower, upper)
                    .map_or(f32::NAN, |(u, _)| u)
            }
            k if k == controls + 1 => problem
                .march_inputs()
                .goal_follow(i as u32, v0, problem.lower[c])
                .map_or(f32::NAN, |f| f.theta_ddot),
            _ => {
                let rim = |col: Option<usize>| {
                    col.and_then(|col| self.rims.get(col).copied())
                        .unwrap_or(crate::solver::cpu::march::Rim::UNREACHED)
                };
                let rims = [rim(i.checked_sub(1)), rim(Some(i)), rim(i.checked_add(1))];
                crate::solver::cpu::march::edge_control(&rims, v0, lower, upper, g.theta_step)
            }
        }
    }

    /// The chosen θ̈ per node (rad/s², NaN where none), row-major `(ND, NT)` as policy.npy holds it.
    pub fn policy_theta_ddot(&self, problem: &Problem) -> Vec<f32> {
        to_row_major(&problem.grid, &self.policy, |c, k| {
            self.control_of(problem, c, k)
        })
    }

    /// The cost-to-go row-major `(ND, NT)`, as cost_to_go.npy holds it.
    pub fn value_row_major(&self, problem: &Problem) -> Vec<f32> {
        to_row_major(&problem.grid, &self.value, |_, v| v)
    }
}

/// A solution's values and rims as the march's stages read them.
pub struct SolutionState<'a> {
    /// Column-major values.
    pub value: &'a [f32],
    /// Rims per column.
    pub rims: &'a [Rim],
    /// Nodes per column.
    pub nd: usize,
}

impl MarchState for SolutionState<'_> {
    fn value(&self, i: u32, j: u32) -> f32 {
        self.value[i as usize * self.nd + j as usize]
    }
    fn column(&self, i: u32) -> &[f32] {
        &self.value[i as usize * self.nd..(i as usize + 1) * self.nd]
    }
    fn rim(&self, i: u32) -> Rim {
        self.rims[i as usize]
    }
}

/// Bytes of host memory per node a solve holds at its peak besides the feasibility flags: L and U
/// (column-major, the row-major copies freed), the value and the policy index. Outputs are
/// written row by row from these, with no full copy.
pub const SOLVE_BYTES_PER_NODE: usize = 4 + 4 + 4 + 4;

/// How a solve runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveOptions {
    /// Which solver.
    pub method: Method,
    /// Converged when the largest change of value in a pass is at most this, s.
    pub tolerance: f32,
    /// Stop after this many passes (march rounds, or value-iteration sweeps) even if not converged.
    pub max_passes: u32,
    /// Value iteration's time step, s (None: the default rule of [`default_dt`]).
    pub dt: Option<f32>,
    /// Worker threads of the CPU march (None: every core; a sweep runs points side by side on
    /// one thread each instead).
    pub threads: Option<usize>,
    /// Solve `solve` and `reach` on the grid and on the nested grid of `(N + 1)/2` nodes per
    /// axis too, and report Richardson's `2 V_h − V_2h` ([`crate::solver::extrapolate`]).
    pub extrapolate: bool,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions::for_method(Method::March)
    }
}

/// The most passes a solve may be asked for (value iteration's sweeps included).
pub const MAX_PASSES: u32 = 10_000_000;

impl SolveOptions {
    /// The defaults of `method`: tolerance 1e-7 s, at most 50 march passes or 100 000 sweeps,
    /// value iteration's dt by [`default_dt`].
    pub fn for_method(method: Method) -> SolveOptions {
        SolveOptions {
            method,
            tolerance: 1e-7,
            max_passes: match method {
                Method::March => 50,
                Method::ValueIteration => 100_000,
            },
            dt: None,
            threads: None,
            extrapolate: false,
        }
    }

    /// Checks every option against its allowed range, naming the first that is not.
    /// `goal_theta_dot`: the goal set's θ̇ range (rad/s), which sets value iteration's least step
    /// ([`least_dt`]; not checked without it).
    pub fn validate(&self, grid: &Grid, goal_theta_dot: Option<[f64; 2]>) -> Result<()> {
        if self.extrapolate
            && crate::solver::extrapolate::coarse_size([grid.nt(), grid.nd()]).is_none()
        {
            return Err(Error::option(
                "extrapolate",
                format!("on a {}x{} grid", grid.nt(), grid.nd()),
                format!(
                    "needs an odd number of nodes, at least 5, along both axes, so that the grid of (N + 1)/2 nodes shares every other node: try a grid of {}x{}",
                    (grid.nt() | 1).max(5),
                    (grid.nd() | 1).max(5)
                ),
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(Error::option(
                "tolerance",
                self.tolerance,
                "must be a positive number of seconds",
            ));
        }
        if !(1..=MAX_PASSES).contains(&self.max_passes) {
            return Err(Error::option(
                "max_passes",
                self.max_passes,
                format!("must be a whole number from 1 to {MAX_PASSES}"),
            ));
        }
        if let Some(dt) = self.dt {
            if self.method == Method::March {
                return Err(Error::option(
                    "dt",
                    format!("{dt} s"),
                    "applies only to value iteration (method value-iteration; the march has no time step)",
                ));
            }
            if !(dt.is_finite() && dt > 0.0) {
                return Err(Error::option(
                    "dt",
                    format!("{dt} s"),
                    "must be a positive number of seconds",
                ));
            }
            let least = goal_theta_dot.map_or(0.0, |goal| least_dt(grid, goal));
            if (dt as f64) < least {
                return Err(Error::option(
                    "dt",
                    format!("{dt} s"),
                    format!(
                        "must be at least {least:.3e} s on this grid, the time a state entering the goal at its fastest takes to cross one θ cell (the default is {:.3e} s)",
                        default_dt(grid, goal_theta_dot)
                    ),
                ));
            }
        }
        if self.threads == Some(0) {
            return Err(Error::option(
                "threads",
                0,
                "must be at least 1 (or none: every core)",
            ));
        }
        Ok(())
    }
}

/// The least value-iteration step a user may ask for: the time a state entering the goal at the
/// goal's fastest θ̇ takes to cross one θ cell (the grid's fastest θ̇ when the goal is at rest).
/// With a shorter step the states beside the goal land inside their own cell, whose +inf corners
/// outweigh its reachable ones, and the values hardly leave the goal (canonical 257², dt = 1 ms:
/// 132 finite nodes, V(start) unreachable).
pub fn least_dt(grid: &Grid, goal_theta_dot: [f64; 2]) -> f64 {
    let fastest = grid.theta_dot.min.abs().max(grid.theta_dot.max.abs());
    let entry = goal_theta_dot[0].abs().max(goal_theta_dot[1].abs());
    let speed = if entry > 0.0 {
        entry.min(fastest)
    } else {
        fastest
    };
    grid.theta.step() / speed.max(1e-9)
}

/// Value iteration's default time step for a grid whose goal enters at `goal_theta_dot` (rad/s;
/// None: no goal to respect): the step that moves the fastest state of the grid by
/// `2 sqrt(NT)` cells of θ, and never below [`least_dt`], the least step a user may ask for (one
/// rule: the default is always a step [`SolveOptions::validate`] accepts). Bilinear interpolation
/// smears the value by a fraction of a cell at every step, so the step must span many cells, but
/// holding a control for `dt` costs O(dt) at the switch; growing the step like the square root of
/// the resolution lets both errors fall as the grid is refined (canonical scenario, V(0,0) − T*:
/// +1.4% at 257², +1.0% at 513², +0.70% at 1025²; half this step, +0.77% and +0.55% at 513²
/// and 1025² in twice the sweeps, and at 257² below the least step). On
/// coarse grids with a fast goal the least step is the larger (canonical 65²: 2.454e-2 s against
/// 1.979e-2 s).
pub fn default_dt(grid: &Grid, goal_theta_dot: Option<[f64; 2]>) -> f32 {
    let speed = grid
        .theta_dot
        .min
        .abs()
        .max(grid.theta_dot.max.abs())
        .max(1e-9);
    let cells = 2.0 * (grid.nt() as f64).sqrt();
    let least = goal_theta_dot.map_or(0.0, |goal| least_dt(grid, goal));
    let dt = (cells * grid.theta.step() / speed).max(least) as f32;
    // Rounded to f32 the least step may fall a hair below itself.
    if (dt as f64) < least {
        dt.next_up()
    } else {
        dt
    }
}
