//! The solve job: the time-optimal cost-to-go and feedback controller, and the rollout from the
//! start.

use super::{
    base_summary, check_start, finite_or_null, on_backend, secs, with_total, Saved, Timings,
};
use crate::backend::{Backend, BackendInfo};
use crate::dp::{Method, Problem, Solution, SolveOptions};
use crate::error::Result;
use crate::grid::Grid;
use crate::model::TippingModel;
use crate::output::{write_field_with, Staged};
use crate::progress::Progress;
use crate::rollout::Rollout;
use crate::scenario::Scenario;
use serde_json::{json, Map, Value};
use std::path::Path;
use std::time::Instant;

/// A solved scenario: the problem (cone field column-major), its solution, the rollout.
#[derive(Clone, Debug)]
pub struct SolveResult {
    /// The scenario, resolved.
    pub scenario: Scenario,
    /// The options, resolved (value iteration's dt filled in).
    pub options: SolveOptions,
    /// The problem the solver read.
    pub problem: Problem,
    /// Feasibility per node, row-major `(ND, NT)`, 0/1.
    pub feasible: Vec<u8>,
    /// The solution, column-major.
    pub solution: Solution,
    /// The feedback rollout from the start.
    pub rollout: Rollout,
    /// V(start), s (the grid's value), where the goal can be reached.
    pub start_cost_s: Option<f64>,
    /// The exact grid-free optimum, s, where the one-switch bang-bang plan exists
    /// ([`crate::bang_bang::optimum`]).
    pub t_star_s: Option<f64>,
    /// Why the goal cannot be reached, where it cannot ([`crate::plan::unreachable_reason`]).
    pub unreachable_reason: Option<String>,
    /// The backend that ran the solve.
    pub backend: BackendInfo,
    /// Wall seconds per phase.
    pub timings: Timings,
}

/// A scenario turned into a problem: what `solve`, `reach` and the plan's DP fallback share.
pub(crate) struct Prepared {
    pub options: SolveOptions,
    pub problem: Problem,
    pub feasible: Vec<u8>,
    pub t_cone: f64,
}

/// Validates the scenario and the options, checks memory for `fields` solved fields, evaluates
/// the cone field and builds the problem.
pub(crate) fn prepare(
    scenario: &Scenario,
    options: &SolveOptions,
    backend: &Backend,
    progress: &dyn Progress,
    fields: usize,
    what: &str,
) -> Result<Prepared> {
    scenario.validate()?;
    let model = TippingModel::new(scenario);
    let grid = Grid::new(scenario);
    options.validate(&grid, Some(scenario.goal.theta_dot))?;
    check_start(&model, scenario)?;
    crate::cone::check_host_memory(
        &grid,
        crate::cone::HOST_BYTES_PER_NODE + fields * crate::dp::SOLVE_BYTES_PER_NODE,
        what,
    )?;
    let t = Instant::now();
    let (field, _) = on_backend(backend, progress, |b| b.cone_field(&model, &grid))?;
    let t_cone = secs(t);
    let (mut problem, feasible) = Problem::tipping_owned(scenario, &model, field)?;
    let mut options = *options;
    if options.method == Method::ValueIteration {
        let dt = options.dt.unwrap_or_else(|| crate::dp::default_dt(&grid));
        options.dt = Some(dt);
        problem.dp.dt = dt;
    }
    Ok(Prepared {
        options,
        problem,
        feasible,
        t_cone,
    })
}

/// The exact grid-free optimum T* (where the one-switch plan exists) and, where the grid finds
/// the goal unreachable (`reachable` false), why.
pub(crate) fn exact_optimum(scenario: &Scenario, reachable: bool) -> (Option<f64>, Option<String>) {
    let t_star = crate::bang_bang::optimum(scenario).map(|b| b.time);
    let reason = (!reachable)
        .then(|| crate::plan::unreachable_reason(&TippingModel::new(scenario), scenario));
    (t_star, reason)
}

/// Solves the cost-to-go of `scenario` and rolls the controller out from the start.
pub fn solve(
    scenario: &Scenario,
    options: &SolveOptions,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<SolveResult> {
    let Prepared {
        options,
        problem,
        feasible,
        t_cone,
    } = prepare(scenario, options, backend, progress, 1, "phasedp solve")?;
    let t = Instant::now();
    let (solution, ran) = on_backend(backend, progress, |b| {
        b.solve_with(&problem, &options, progress)
    })?;
    let t_solve = secs(t);
    let t = Instant::now();
    let start_cost_s = crate::rollout::start_cost(&problem, &solution, scenario);
    let rollout = crate::rollout::rollout_solution(&problem, &solution, scenario.start.state);
    let t_rollout = secs(t);
    let t = Instant::now();
    let (t_star_s, unreachable_reason) = exact_optimum(scenario, start_cost_s.is_some());
    let t_exact = secs(t);
    Ok(SolveResult {
        scenario: scenario.clone(),
        options,
        problem,
        feasible,
        solution,
        rollout,
        start_cost_s,
        t_star_s,
        unreachable_reason,
        backend: ran.info(),
        timings: vec![
            ("cone".into(), t_cone),
            ("solve".into(), t_solve),
            ("rollout".into(), t_rollout),
            ("exact_optimum".into(), t_exact),
        ],
    })
}

impl SolveResult {
    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.problem.grid
    }

    /// The cost-to-go, s, row-major `(ND, NT)` as cost_to_go.npy holds it (+inf: unreachable).
    pub fn value(&self) -> Vec<f32> {
        self.solution.value_row_major(&self.problem)
    }

    /// The chosen θ̈, rad/s², row-major `(ND, NT)` as policy.npy holds it (NaN: no control).
    pub fn policy(&self) -> Vec<f32> {
        self.solution.policy_theta_ddot(&self.problem)
    }

    /// The palm acceleration `(q̈1, q̈2)` (m/s²) for the policy's θ̈ at column-major node `k`,
    /// with the least-norm β ([`crate::family::palm_command`]); NaN where there is no control.
    pub fn palm_command_at(&self, k: usize) -> [f32; 2] {
        self.palm_command_with(&TippingModel::new(&self.scenario), k)
    }

    fn palm_command_with(&self, model: &TippingModel, k: usize) -> [f32; 2] {
        let grid = self.grid();
        let (i, j) = (k / grid.nd(), k % grid.nd());
        let theta_ddot = self.solution.theta_ddot(&self.problem, k) as f64;
        crate::family::palm_command(
            model,
            grid.theta.coord(i),
            grid.theta_dot.coord(j),
            theta_ddot,
        )
        .map_or([f32::NAN; 2], |q| [q.x as f32, q.y as f32])
    }

    /// The palm commands of every node, row-major `(ND, NT, 2)` as policy_palm.npy holds them.
    pub fn policy_palm(&self) -> Vec<f32> {
        use rayon::prelude::*;
        let (nt, nd) = (self.grid().nt(), self.grid().nd());
        let model = TippingModel::new(&self.scenario);
        let mut out = vec![0f32; nt * nd * 2];
        out.par_chunks_mut(nt * 2).enumerate().for_each(|(j, row)| {
            for (i, pair) in row.chunks_exact_mut(2).enumerate() {
                pair.copy_from_slice(&self.palm_command_with(&model, i * nd + j));
            }
        });
        out
    }

    fn summary_with(&self, timings: &[(String, f64)]) -> Map<String, Value> {
        let mut map = base_summary("solve", &self.scenario, self.grid(), &self.backend, timings);
        let s = &self.solution;
        map.insert(
            "start_cost_s".into(),
            self.start_cost_s.map_or(Value::Null, |c| json!(c as f32)),
        );
        map.insert(
            "t_star_s".into(),
            self.t_star_s.map_or(Value::Null, |t| json!(t)),
        );
        super::insert_reason(&mut map, self.unreachable_reason.as_deref());
        map.insert(
            "policy_palm".into(),
            json!({
                "file": "policy_palm.npy",
                "shape": [self.grid().nd(), self.grid().nt(), 2],
                "meaning": "the palm acceleration (q̈1, q̈2) in m/s² that gives the policy's θ̈ at each node, NaN where there is no control",
                "beta": "the nullspace coordinate β of least |q̈|, kept within 2% of the ends of its interval (the plan's family member `least palm acceleration`)",
            }),
        );
        map.insert(
            "solve".into(),
            json!({
                "method": self.options.method,
                "passes": s.passes,
                "residual_s": finite_or_null(s.residual as f64),
                "converged": s.converged,
                "tolerance_s": self.options.tolerance,
                "dt_s": if self.options.method == Method::ValueIteration { json!(self.problem.dp.dt) } else { Value::Null },
                "bytes_per_node": crate::cone::HOST_BYTES_PER_NODE + crate::dp::SOLVE_BYTES_PER_NODE,
            }),
        );
        map.insert(
            "rollout".into(),
            json!({"duration_s": self.rollout.duration(), "reached_goal": self.rollout.reached_goal, "samples": self.rollout.samples.len()}),
        );
        map
    }

    /// What summary.json holds (the timings of the computation so far).
    pub fn summary(&self) -> Value {
        Value::Object(self.summary_with(&with_total(&self.timings, &[])))
    }

    /// The figure's subtitle.
    pub fn subtitle(&self) -> String {
        format!(
            "{} on {}x{} ({}): V(start) = {}, {} pass{}",
            match self.options.method {
                Method::March => "march",
                Method::ValueIteration => "value iteration",
            },
            self.grid().nt(),
            self.grid().nd(),
            self.backend.kind,
            self.start_cost_s
                .map_or("unreachable".to_string(), |c| format!("{:.2} ms", c * 1e3)),
            self.solution.passes,
            if self.solution.passes == 1 { "" } else { "es" }
        )
    }

    /// Writes cost_to_go.npy, policy.npy, policy_palm.npy, trajectory.csv, cost_to_go.png and
    /// summary.json.
    pub fn save(&self, dir: &Path) -> Result<Saved> {
        let t = Instant::now();
        let png = crate::plot::cost_to_go::render(&crate::plot::cost_to_go::CostToGoFigure {
            grid: self.grid(),
            value: &self.solution.value,
            feasible: &self.feasible,
            rollout: &self.rollout,
            scenario: &self.scenario,
            subtitle: self.subtitle(),
            reason: self.unreachable_reason.as_deref(),
        })?;
        let t_render = secs(t);
        let t = Instant::now();
        let grid = *self.grid();
        let nd = grid.nd();
        let mut out = Staged::new(dir)?;
        write_field_with(&mut out, "cost_to_go.npy", &grid, |i, j| {
            self.solution.value[i * nd + j]
        })?;
        write_field_with(&mut out, "policy.npy", &grid, |i, j| {
            self.solution.theta_ddot(&self.problem, i * nd + j)
        })?;
        let model = TippingModel::new(&self.scenario);
        crate::output::write_pairs_with(&mut out, "policy_palm.npy", &grid, |i, j| {
            self.palm_command_with(&model, i * nd + j)
        })?;
        write_trajectory(&mut out, "trajectory.csv", &self.rollout)?;
        out.write_bytes("cost_to_go.png", &png)?;
        let t_write = secs(t);
        let timings = with_total(&self.timings, &[("render", t_render), ("write", t_write)]);
        super::commit_with_summary(out, timings, |t| Value::Object(self.summary_with(t)))
    }
}

/// A rollout as trajectory.csv: `t, theta, theta_dot, theta_ddot`.
pub(crate) fn write_trajectory(out: &mut Staged, name: &str, rollout: &Rollout) -> Result<()> {
    let header = ["t", "theta", "theta_dot", "theta_ddot"].map(String::from);
    crate::output::write_csv(
        out,
        name,
        &header,
        rollout.samples.iter().map(|p| {
            [p.t, p.theta, p.theta_dot, p.theta_ddot]
                .into_iter()
                .map(|x| x.to_string())
        }),
    )
}
