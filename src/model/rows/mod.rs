//! A phase-plane problem given by its constraint rows: a state `(s, ṡ)`, the control `s̈`, and
//! `m` rows `a_k(s)·s̈ + b_k(s)·ṡ² + d_k(s)·ṡ + c_k(s) <= 0` that hold at every instant,
//! tabulated at stage points and linear in `s` between them (that is their definition: the cone
//! at any state is exact). The form of time-optimal path parameterisation (a robot path `q(s)`
//! under joint velocity, acceleration and torque limits) with a `d·ṡ` term (viscous friction).
//!
//! The solver reads it through [`ConeModel`]: the row table at the grid's columns, clipped by
//! `rows_clip` (`shaders/common.wgsl`, `column_cone.wgsl` and their CPU twin).

pub mod npz;
pub mod plan;
mod table;

use crate::error::{Error, Result};
use crate::solver::cone::ConeModel;
use crate::solver::cpu::common::{ConeParams, DpParams, MODEL_ROWS};
use crate::solver::grid::{Axis, Grid};

/// The most rows a problem may have (each is read at every state of every stage).
pub const MAX_ROWS: usize = 64;
/// The most stage points a problem may have.
pub const MAX_STAGES: usize = 100_000;
/// The grid when the problem names none: `(NT, ND)`.
pub const DEFAULT_GRID: [usize; 2] = [1025, 1025];
/// The most nodes along either grid axis of a problem (as a scenario's `grid.size`).
pub const MAX_AXIS_NODES: usize = 1 << 20;

/// A problem of rows, validated ([`RowProblem::new`]).
#[derive(Clone, Debug, PartialEq)]
pub struct RowProblem {
    /// Stage points, strictly increasing, at least 2.
    pub s: Vec<f64>,
    /// Rows per stage point, `m`.
    pub rows: usize,
    /// `a` at every stage point, `(N, m)` row-major: stage `i`, row `k` at `i·m + k`.
    pub a: Vec<f64>,
    /// `b`, the `ṡ²` coefficient, as `a`.
    pub b: Vec<f64>,
    /// `c`, the constant, as `a`.
    pub c: Vec<f64>,
    /// `d`, the `ṡ` coefficient, as `a` (zeros where the file has none).
    pub d: Vec<f64>,
    /// `(s0, ṡ0)`, `s0 = s[0]`.
    pub start: [f64; 2],
    /// `(s_goal, ṡ_lo, ṡ_hi)`: reach `s >= s_goal` with `ṡ_lo <= ṡ <= ṡ_hi`.
    pub goal: [f64; 3],
    /// The grid's `ṡ` axis.
    pub sdot_range: [f64; 2],
    /// The grid `(NT, ND)` the problem asks for, if any.
    pub grid: Option<[usize; 2]>,
}

/// The arrays of a problem as given, before validation: shapes are checked by
/// [`RowProblem::new`].
#[derive(Clone, Debug, Default)]
pub struct Arrays {
    /// `s`, shape `(N,)`.
    pub s: Array,
    /// `a`, `(N, m)`.
    pub a: Array,
    /// `b`, `(N, m)`.
    pub b: Array,
    /// `c`, `(N, m)`.
    pub c: Array,
    /// `d`, `(N, m)`, optional.
    pub d: Option<Array>,
    /// `start`, `(2,)`.
    pub start: Array,
    /// `goal`, `(3,)`.
    pub goal: Array,
    /// `sdot_range`, `(2,)`.
    pub sdot_range: Array,
    /// `grid`, `(2,)` whole numbers, optional.
    pub grid: Option<Array>,
}

/// An array of f64 in C order with its shape.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Array {
    /// The shape.
    pub shape: Vec<usize>,
    /// The values, C order.
    pub data: Vec<f64>,
}

impl Array {
    /// A one-dimensional array.
    pub fn vector(data: Vec<f64>) -> Array {
        Array {
            shape: vec![data.len()],
            data,
        }
    }
}

/// The error of a problem from `source`.
pub fn problem_error(source: &str, message: impl Into<String>) -> Error {
    Error::Problem {
        source_name: source.to_string(),
        message: message.into(),
    }
}

fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

impl RowProblem {
    /// The problem of `arrays`, validated; `source` names them in errors (a file name, or
    /// `arrays`). Every refusal is one sentence naming the array and what is allowed.
    pub fn new(arrays: Arrays, source: &str) -> Result<RowProblem> {
        let err = |message: String| problem_error(source, message);
        let Arrays {
            s,
            a,
            b,
            c,
            d,
            start,
            goal,
            sdot_range,
            grid,
        } = arrays;
        if s.shape.len() != 1 || !(2..=MAX_STAGES).contains(&s.shape[0]) {
            return Err(err(format!(
                "array `s` has shape {}; it must be (N,) with N from 2 to {MAX_STAGES} stage points",
                shape_text(&s.shape)
            )));
        }
        let n = s.shape[0];
        let m = match a.shape.as_slice() {
            [rows, m] if *rows == n && (1..=MAX_ROWS).contains(m) => *m,
            _ => {
                return Err(err(format!(
                    "array `a` has shape {}; it must be (N, m) = ({n}, m) with m from 1 to {MAX_ROWS} rows",
                    shape_text(&a.shape)
                )))
            }
        };
        let d = d.unwrap_or(Array {
            shape: vec![n, m],
            data: vec![0.0; n * m],
        });
        for (name, array) in [("b", &b), ("c", &c), ("d", &d)] {
            if array.shape != [n, m] {
                return Err(err(format!(
                    "array `{name}` has shape {}; it must be ({n}, {m}), the shape of `a`",
                    shape_text(&array.shape)
                )));
            }
        }
        for (name, array, len) in [
            ("start", &start, 2),
            ("goal", &goal, 3),
            ("sdot_range", &sdot_range, 2),
        ] {
            if array.shape != [len] {
                return Err(err(format!(
                    "array `{name}` has shape {}; it must be ({len},)",
                    shape_text(&array.shape)
                )));
            }
        }
        for (name, array) in [
            ("s", &s),
            ("a", &a),
            ("b", &b),
            ("c", &c),
            ("d", &d),
            ("start", &start),
            ("goal", &goal),
            ("sdot_range", &sdot_range),
        ] {
            if let Some(k) = array.data.iter().position(|v| !v.is_finite()) {
                return Err(err(format!(
                    "array `{name}` holds {} at element {k}; every value must be finite",
                    array.data[k]
                )));
            }
        }
        if let Some(i) = (1..n).find(|&i| s.data[i] <= s.data[i - 1]) {
            return Err(err(format!(
                "array `s` must be strictly increasing, and s[{i}] = {} follows s[{}] = {}",
                s.data[i],
                i - 1,
                s.data[i - 1]
            )));
        }
        let grid = match grid {
            None => None,
            Some(g) => {
                let whole = g.shape == [2]
                    && g.data
                        .iter()
                        .all(|&v| v.fract() == 0.0 && (2.0..=MAX_AXIS_NODES as f64).contains(&v));
                if !whole {
                    return Err(err(format!(
                        "array `grid` = {:?} is not allowed: it must be (NT, ND), two whole numbers of nodes from 2 to {MAX_AXIS_NODES}",
                        g.data
                    )));
                }
                Some([g.data[0] as usize, g.data[1] as usize])
            }
        };
        let problem = RowProblem {
            s: s.data,
            rows: m,
            a: a.data,
            b: b.data,
            c: c.data,
            d: d.data,
            start: [start.data[0], start.data[1]],
            goal: [goal.data[0], goal.data[1], goal.data[2]],
            sdot_range: [sdot_range.data[0], sdot_range.data[1]],
            grid,
        };
        problem.check_states(source)?;
        Ok(problem)
    }

    /// The checks of the start, goal and ṡ axis against the stage points and the cone.
    fn check_states(&self, source: &str) -> Result<()> {
        let err = |message: String| problem_error(source, message);
        let (first, last) = (self.s[0], *self.s.last().unwrap());
        let [v_lo, v_hi] = self.sdot_range;
        if v_lo >= v_hi {
            return Err(err(format!(
                "array `sdot_range` = [{v_lo}, {v_hi}] must be increasing (the grid's ṡ axis)"
            )));
        }
        let [s0, v0] = self.start;
        if (s0 - first).abs() > 1e-9 * (1.0 + first.abs()) {
            return Err(err(format!(
                "the start's s0 = {s0} must be s[0] = {first}, where the stage points begin"
            )));
        }
        if !(v_lo..=v_hi).contains(&v0) {
            return Err(err(format!(
                "the start's ṡ0 = {v0} is outside `sdot_range` [{v_lo}, {v_hi}]"
            )));
        }
        let [s_goal, g_lo, g_hi] = self.goal;
        if !(s_goal > first && s_goal <= last) {
            return Err(err(format!(
                "the goal's s_goal = {s_goal} must lie after s[0] = {first} and at most s[-1] = {last}"
            )));
        }
        if g_lo > g_hi || g_hi < v_lo || g_lo > v_hi {
            return Err(err(format!(
                "the goal's ṡ range [{g_lo}, {g_hi}] must be increasing (or one value) and meet `sdot_range` [{v_lo}, {v_hi}]"
            )));
        }
        if self.bounds(s0, v0).is_none() {
            return Err(err(format!(
                "the start (s, ṡ) = ({s0}, {v0}) is outside the cone: no s̈ satisfies every row there{}",
                self.failing_row(s0, v0)
                    .map_or(String::new(), |k| format!(" (row {k} fails)"))
            )));
        }
        Ok(())
    }

    /// The problem with `row` (`[a, b, d, c]`) added at every stage point, or None where it
    /// has [`MAX_ROWS`] rows already.
    pub fn with_row(&self, row: [f64; 4]) -> Option<RowProblem> {
        let m = self.rows;
        if m >= MAX_ROWS {
            return None;
        }
        let widen = |table: &[f64], value: f64| -> Vec<f64> {
            table
                .chunks_exact(m)
                .flat_map(|stage| stage.iter().copied().chain(std::iter::once(value)))
                .collect()
        };
        let [a, b, d, c] = row;
        Some(RowProblem {
            rows: m + 1,
            a: widen(&self.a, a),
            b: widen(&self.b, b),
            c: widen(&self.c, c),
            d: widen(&self.d, d),
            ..self.clone()
        })
    }

    /// Number of stage points.
    pub fn stages(&self) -> usize {
        self.s.len()
    }

    /// Calls `f` with each row `[a, b, d, c]` at `s` (clamped to the stage points), linear
    /// between them, f64; stops where `f` returns false.
    pub(crate) fn each_row_at(&self, s: f64, mut f: impl FnMut([f64; 4]) -> bool) {
        let n = self.s.len();
        // The stage interval [s_i, s_i+1] that holds s.
        let i = self.s.partition_point(|&x| x <= s).clamp(1, n - 1) - 1;
        let w = ((s - self.s[i]) / (self.s[i + 1] - self.s[i])).clamp(0.0, 1.0);
        let m = self.rows;
        let lerp = |t: &[f64], k: usize| t[i * m + k] + (t[(i + 1) * m + k] - t[i * m + k]) * w;
        for k in 0..m {
            let row = [
                lerp(&self.a, k),
                lerp(&self.b, k),
                lerp(&self.d, k),
                lerp(&self.c, k),
            ];
            if !f(row) {
                return;
            }
        }
    }

    /// The rows `[a, b, d, c]` at `s` (clamped to the stage points), linear between them, f64.
    pub fn rows_at(&self, s: f64) -> Vec<[f64; 4]> {
        let mut rows = Vec::with_capacity(self.rows);
        self.each_row_at(s, |row| {
            rows.push(row);
            true
        });
        rows
    }

    /// `[L, U]` of `s̈` at `(s, ṡ)` in f64: the interval every row allows, None where it is
    /// empty or unbounded (the solver's rule, `rows_clip`).
    pub fn bounds(&self, s: f64, sdot: f64) -> Option<(f64, f64)> {
        let (mut lower, mut upper) = (f64::NEG_INFINITY, f64::INFINITY);
        let mut empty = false;
        self.each_row_at(s, |[a, b, d, c]| {
            let rest = (b * sdot + d) * sdot + c;
            if a > 0.0 {
                upper = upper.min(-rest / a);
            } else if a < 0.0 {
                lower = lower.max(-rest / a);
            } else if rest > 0.0 {
                empty = true;
            }
            !empty
        });
        (!empty && lower <= upper && lower.is_finite() && upper.is_finite())
            .then_some((lower, upper))
    }

    /// The first row with `a = 0` that fails at `(s, ṡ)`, if any: no `s̈` can satisfy it.
    fn failing_row(&self, s: f64, sdot: f64) -> Option<usize> {
        self.rows_at(s)
            .iter()
            .position(|&[a, b, d, c]| a == 0.0 && (b * sdot + d) * sdot + c > 0.0)
    }

    /// The largest row value at `(s, ṡ, s̈)`, each row divided by its scale
    /// `|a|·|s̈| + |b|·ṡ² + |d|·|ṡ| + |c|` (0 where the scale is): ≤ 0 where every row holds.
    pub fn worst_row(&self, s: f64, sdot: f64, sddot: f64) -> f64 {
        let mut worst = f64::NEG_INFINITY;
        self.each_row_at(s, |[a, b, d, c]| {
            let value = a * sddot + (b * sdot + d) * sdot + c;
            let scale = (a * sddot).abs() + (b * sdot * sdot).abs() + (d * sdot).abs() + c.abs();
            worst = worst.max(if scale > 0.0 { value / scale } else { 0.0 });
            true
        });
        worst
    }

    /// The grid: `(NT, ND)` nodes from `size` (a command's `--grid`), else the problem's own,
    /// else [`DEFAULT_GRID`], over `[s[0], s[-1]] × sdot_range`.
    pub fn grid_of(&self, size: Option<[usize; 2]>) -> Grid {
        let [nt, nd] = size.or(self.grid).unwrap_or(DEFAULT_GRID);
        Grid {
            theta: Axis {
                min: self.s[0],
                max: *self.s.last().unwrap(),
                n: nt,
            },
            theta_dot: Axis {
                min: self.sdot_range[0],
                max: self.sdot_range[1],
                n: nd,
            },
        }
    }

    /// The goal with `controls` controls per state.
    pub fn dp_params(&self, controls: u32) -> DpParams {
        DpParams {
            goal_theta: self.goal[0] as f32,
            goal_theta_dot_lo: self.goal[1] as f32,
            goal_theta_dot_hi: self.goal[2] as f32,
            controls,
            ..Default::default()
        }
    }
}

impl ConeModel for RowProblem {
    fn cone_params(&self) -> ConeParams {
        ConeParams {
            model: MODEL_ROWS,
            row_count: self.rows as u32,
            ..Default::default()
        }
    }

    fn radial_offset(&self) -> f64 {
        0.0
    }

    /// The rows at each column's `s`, interpolated in f64 between the stage points and rounded.
    fn row_table(&self, grid: &Grid) -> Vec<[f32; 4]> {
        (0..grid.nt())
            .flat_map(|i| self.rows_at(grid.theta.coord(i)))
            .map(|row| row.map(|x| x as f32))
            .collect()
    }
}
