//! The jobs on a problem of rows ([`crate::model::rows`], `--problem FILE.npz`,
//! `phasedp.Problem`): the cone field, the solve, reach and the grid-free plan, with the block's
//! output files (`θ` read as `s`) and summary.json's `"problem"` in place of `"scenario"`.

// What the front ends need of the model of rows, re-exported here (the front ends import `jobs`).
pub use crate::model::rows::{npz, Array, Arrays, RowProblem};

use super::summary::{dt_of, to_json, Base, ProblemKey, RolloutKey, Subject};
use super::{on_backend, secs, with_total, Saved, Timings};
use crate::error::{Error, Result};
use crate::output::plot::Plane;
use crate::output::{write_field, write_field_with, Staged};
use crate::progress::Progress;
use crate::solver::backend::{Backend, BackendInfo};
use crate::solver::cone::ConeField;
use crate::solver::dp::{Method, Problem, Solution, SolveOptions};
use crate::solver::grid::Grid;
use crate::solver::rollout::Rollout;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;
use std::time::Instant;

mod plan;
pub use plan::{plan, ProblemPlanResult, CHECK_POINTS_PER_STEP, CHECK_TOLERANCE};

/// Discrete controls per state of a problem's solve (the scenario's default `dp.controls`).
pub const CONTROLS: u32 = 10;

/// A problem with where it came from, as summary.json reports it.
#[derive(Clone, Debug, PartialEq)]
pub struct ProblemInput {
    /// The problem, validated.
    pub problem: RowProblem,
    /// The file it was read from, or `arrays` for one made in memory.
    pub file: String,
    /// The file's SHA-256 (hex), where it came from a file.
    pub sha256: Option<String>,
}

impl ProblemInput {
    /// The problem in the `.npz` file at `path`.
    pub fn load(path: &Path) -> Result<ProblemInput> {
        let loaded = crate::model::rows::npz::load(path)?;
        Ok(ProblemInput {
            problem: loaded.problem,
            file: path.display().to_string(),
            sha256: Some(loaded.sha256),
        })
    }

    /// A problem made in memory.
    pub fn in_memory(problem: RowProblem) -> ProblemInput {
        ProblemInput {
            problem,
            file: "arrays".into(),
            sha256: None,
        }
    }

    /// summary.json's `"problem"`.
    pub(crate) fn key(&self) -> ProblemKey<'_> {
        ProblemKey::of(&self.problem, &self.file, self.sha256.as_deref())
    }

    /// The plane the figures draw: `s` and `ṡ`, the start and the goal.
    pub fn plane(&self) -> Plane {
        let p = &self.problem;
        Plane {
            line: format!(
                "{}, {} row{} at {} stage points",
                short_name(&self.file),
                p.rows,
                if p.rows == 1 { "" } else { "s" },
                p.stages()
            ),
            x_label: "path coordinate  s".into(),
            y_label: "path velocity  ds/dt".into(),
            accel: "s''",
            infeasible: "infeasible: no s'' satisfies every row",
            start: p.start,
            goal_min: p.goal[0],
            goal_dot: [p.goal[1], p.goal[2]],
        }
    }

    /// The grid: `size` (a `--grid`) or the problem's own or the default.
    pub fn grid(&self, size: Option<[usize; 2]>) -> Result<Grid> {
        let grid = self.problem.grid_of(size);
        for n in [grid.nt(), grid.nd()] {
            if !(2..=crate::model::rows::MAX_AXIS_NODES).contains(&n) {
                return Err(Error::option(
                    "grid",
                    format!("{}x{}", grid.nt(), grid.nd()),
                    format!(
                        "each size must be a whole number of nodes from 2 to {}",
                        crate::model::rows::MAX_AXIS_NODES
                    ),
                ));
            }
        }
        Ok(grid)
    }
}

/// The file name without its directories, for titles.
fn short_name(file: &str) -> &str {
    Path::new(file)
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or(file)
}

/// The keys every summary of a problem's job has.
fn base<'a>(
    command: &'a str,
    input: &'a ProblemInput,
    grid: &Grid,
    backend: &'a BackendInfo,
    timings: &'a [(String, f64)],
) -> Base<'a> {
    Base::new(
        command,
        Subject::Problem(input.key()),
        grid,
        backend,
        timings,
    )
}

/// The cone field of a problem.
#[derive(Clone, Debug)]
pub struct ProblemConeResult {
    /// The problem.
    pub input: ProblemInput,
    /// The field, row-major `(ND, NT)`.
    pub field: ConeField,
    /// `[L, U]` at the start in f64.
    pub at_start: Option<(f64, f64)>,
    /// The backend that ran it.
    pub backend: BackendInfo,
    /// Wall seconds per phase.
    pub timings: Timings,
}

/// Evaluates the cone field of a problem on `backend` (grid `size`, else the problem's own).
pub fn cone(
    input: &ProblemInput,
    size: Option<[usize; 2]>,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<ProblemConeResult> {
    let _work = crate::solver::gpu::work::begin();
    let grid = input.grid(size)?;
    let t = Instant::now();
    let (field, ran) = on_backend(backend, progress, |b| b.cone_field(&input.problem, &grid))?;
    let [s0, v0] = input.problem.start;
    Ok(ProblemConeResult {
        input: input.clone(),
        field,
        at_start: input.problem.bounds(s0, v0),
        backend: ran.info(),
        timings: vec![("cone".into(), secs(t))],
    })
}

impl ProblemConeResult {
    fn summary_with(&self, timings: &[(String, f64)]) -> Value {
        to_json(&ProblemConeSummary {
            base: base(
                "cone",
                &self.input,
                &self.field.grid,
                &self.backend,
                timings,
            ),
            feasible_fraction: self.field.feasible_fraction(),
            lower_at_start: self.at_start.map(|b| b.0),
            upper_at_start: self.at_start.map(|b| b.1),
        })
    }

    /// What summary.json holds.
    pub fn summary(&self) -> Value {
        self.summary_with(&with_total(&self.timings, &[]))
    }

    /// cone.png, as bytes.
    pub fn figure(&self) -> Result<Vec<u8>> {
        crate::output::plot::cone::render(&self.field, &self.input.plane())
    }

    /// Writes lower.npy, upper.npy, feasible.npy, cone.png and summary.json into `dir`.
    pub fn save(&self, dir: &Path) -> Result<Saved> {
        let t = Instant::now();
        let png = self.figure()?;
        let t_render = secs(t);
        let t = Instant::now();
        let grid = self.field.grid;
        let mut out = Staged::new(dir)?;
        write_field(&mut out, "lower.npy", &grid, &self.field.lower)?;
        write_field(&mut out, "upper.npy", &grid, &self.field.upper)?;
        write_field(&mut out, "feasible.npy", &grid, &self.field.feasible)?;
        out.write_bytes("cone.png", &png)?;
        let timings = with_total(&self.timings, &[("render", t_render), ("write", secs(t))]);
        super::commit_with_summary(out, timings, |t| self.summary_with(t))
    }
}

/// A solved problem: the cost-to-go, the feedback rollout from the start.
#[derive(Clone, Debug)]
pub struct ProblemSolveResult {
    /// The problem.
    pub input: ProblemInput,
    /// The options, resolved.
    pub options: SolveOptions,
    /// What the solver read.
    pub problem: Problem,
    /// Feasibility per node, row-major.
    pub feasible: Vec<u8>,
    /// The solution, column-major.
    pub solution: Solution,
    /// The feedback rollout from the start.
    pub rollout: Rollout,
    /// V(start), s, where the goal can be reached.
    pub start_cost_s: Option<f64>,
    /// The backend that ran the solve.
    pub backend: BackendInfo,
    /// Wall seconds per phase.
    pub timings: Timings,
}

/// The solver's problem of `input` on `grid`, after checking the options and memory.
pub(crate) fn prepare(
    input: &ProblemInput,
    grid: &Grid,
    options: &SolveOptions,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<(Problem, Vec<u8>, SolveOptions)> {
    let p = &input.problem;
    options.validate(grid, Some([p.goal[1], p.goal[2]]))?;
    crate::solver::cone::check_host_memory(
        grid,
        crate::solver::cone::HOST_BYTES_PER_NODE + crate::solver::dp::SOLVE_BYTES_PER_NODE,
        "the solve",
    )?;
    let (field, _) = on_backend(backend, progress, |b| b.cone_field(p, grid))?;
    let (mut problem, feasible) = Problem::of_model(p, p.dp_params(CONTROLS), field)?;
    let mut options = *options;
    if options.method == Method::ValueIteration {
        let dt = options.dt.unwrap_or_else(|| {
            crate::solver::dp::default_dt(grid, Some(problem.dp.goal_theta_dot()))
        });
        options.dt = Some(dt);
        problem.dp.dt = dt;
    }
    Ok((problem, feasible, options))
}

/// Solves the cost-to-go of a problem and rolls the controller out from the start.
pub fn solve(
    input: &ProblemInput,
    size: Option<[usize; 2]>,
    options: &SolveOptions,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<ProblemSolveResult> {
    let _work = crate::solver::gpu::work::begin();
    if options.extrapolate {
        return Err(Error::option(
            "extrapolate",
            "true",
            "is not yet available for a problem of rows",
        ));
    }
    let grid = input.grid(size)?;
    let t = Instant::now();
    let (problem, feasible, options) = prepare(input, &grid, options, backend, progress)?;
    let t_cone = secs(t);
    let t = Instant::now();
    let (solution, ran) = on_backend(backend, progress, |b| {
        b.solve_with(&problem, &options, progress)
    })?;
    let t_solve = secs(t);
    let t = Instant::now();
    let start = input.problem.start;
    let start_cost_s = crate::solver::rollout::start_cost_at(&problem, &solution, start);
    let rollout = crate::solver::rollout::rollout_solution(&problem, &solution, start);
    Ok(ProblemSolveResult {
        input: input.clone(),
        options,
        problem,
        feasible,
        solution,
        rollout,
        start_cost_s,
        backend: ran.info(),
        timings: vec![
            ("cone".into(), t_cone),
            ("solve".into(), t_solve),
            ("rollout".into(), secs(t)),
        ],
    })
}

impl ProblemSolveResult {
    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.problem.grid
    }

    /// Why the goal cannot be reached, where it cannot.
    pub fn unreachable_reason(&self) -> Option<String> {
        self.start_cost_s.is_none().then(|| {
            format!(
                "no path of states inside the cone leads from the start (s, ṡ) = ({}, {}) to the goal on this {}x{} grid",
                self.input.problem.start[0],
                self.input.problem.start[1],
                self.grid().nt(),
                self.grid().nd()
            )
        })
    }

    /// The cost-to-go, s, row-major `(ND, NT)` (+inf: unreachable).
    pub fn value(&self) -> Vec<f32> {
        self.solution.value_row_major(&self.problem)
    }

    /// The chosen `s̈`, row-major `(ND, NT)` (NaN: no control).
    pub fn policy(&self) -> Vec<f32> {
        self.solution.policy_theta_ddot(&self.problem)
    }

    fn summary_with(&self, timings: &[(String, f64)]) -> Value {
        let s = &self.solution;
        to_json(&ProblemSolveSummary {
            base: base("solve", &self.input, self.grid(), &self.backend, timings),
            start_cost_s: self.start_cost_s.map(|c| c as f32),
            unreachable_reason: self.unreachable_reason(),
            solve: ProblemSolveKey {
                method: self.options.method,
                passes: s.passes,
                residual_s: s.residual,
                converged: s.converged,
                tolerance_s: self.options.tolerance,
                controls: self.problem.dp.controls,
                dt_s: dt_of(self.options.method, self.problem.dp.dt),
            },
            rollout: RolloutKey::of(&self.rollout),
        })
    }

    /// What summary.json holds.
    pub fn summary(&self) -> Value {
        self.summary_with(&with_total(&self.timings, &[]))
    }

    /// cost_to_go.png, as bytes.
    pub fn figure(&self) -> Result<Vec<u8>> {
        let subtitle = format!(
            "{} on {}x{} ({}): V(start) = {}, {} pass{}",
            self.options.method,
            self.grid().nt(),
            self.grid().nd(),
            self.backend.kind,
            self.start_cost_s
                .map_or("unreachable".to_string(), |c| format!("{:.4} s", c)),
            self.solution.passes,
            if self.solution.passes == 1 { "" } else { "es" }
        );
        let reason = self.unreachable_reason();
        crate::output::plot::cost_to_go::render(&crate::output::plot::cost_to_go::CostToGoFigure {
            grid: self.grid(),
            value: &self.solution.value,
            feasible: &self.feasible,
            rollout: &self.rollout,
            plane: &self.input.plane(),
            subtitle,
            reason: reason.as_deref(),
        })
    }

    /// Writes cost_to_go.npy, policy.npy, trajectory.csv (`t, s, s_dot, s_ddot`),
    /// cost_to_go.png and summary.json.
    pub fn save(&self, dir: &Path) -> Result<Saved> {
        let t = Instant::now();
        let png = self.figure()?;
        let t_render = secs(t);
        let t = Instant::now();
        let grid = *self.grid();
        let nd = grid.nd();
        let mut out = Staged::new(dir)?;
        let value = &self.solution.value;
        write_field_with(&mut out, "cost_to_go.npy", &grid, |i, j| value[i * nd + j])?;
        write_field_with(&mut out, "policy.npy", &grid, |i, j| {
            self.solution.theta_ddot(&self.problem, i * nd + j)
        })?;
        let header = ["t", "s", "s_dot", "s_ddot"].map(String::from);
        crate::output::write_csv(
            &mut out,
            "trajectory.csv",
            &header,
            self.rollout.samples.iter().map(|p| {
                [p.t, p.theta, p.theta_dot, p.theta_ddot]
                    .into_iter()
                    .map(|x| x.to_string())
            }),
        )?;
        out.write_bytes("cost_to_go.png", &png)?;
        let timings = with_total(&self.timings, &[("render", t_render), ("write", secs(t))]);
        super::commit_with_summary(out, timings, |t| self.summary_with(t))
    }
}

/// A problem's cone summary.json.
#[derive(Serialize)]
struct ProblemConeSummary<'a> {
    #[serde(flatten)]
    base: Base<'a>,
    feasible_fraction: f64,
    lower_at_start: Option<f64>,
    upper_at_start: Option<f64>,
}

/// A problem's solve summary.json.
#[derive(Serialize)]
struct ProblemSolveSummary<'a> {
    #[serde(flatten)]
    base: Base<'a>,
    start_cost_s: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    unreachable_reason: Option<String>,
    solve: ProblemSolveKey,
    rollout: RolloutKey,
}

/// `"solve"` of a problem's solve.
#[derive(Serialize)]
struct ProblemSolveKey {
    method: Method,
    passes: u32,
    residual_s: f32,
    converged: bool,
    tolerance_s: f32,
    controls: u32,
    dt_s: Option<f32>,
}
