//! The solve job: the time-optimal cost-to-go and feedback controller, and the rollout from the
//! start.

use super::summary::{dt_of, to_json, Base, RolloutKey, Subject};
use super::{check_start, on_backend, secs, with_total, Saved, Timings};
use crate::error::Result;
use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;
use crate::output::{write_field_with, Staged};
use crate::progress::Progress;
use crate::solver::backend::{Backend, BackendInfo};
use crate::solver::dp::{Method, Problem, Solution, SolveOptions};
use crate::solver::grid::Grid;
use crate::solver::rollout::Rollout;
use serde::Serialize;
use serde_json::Value;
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
    /// ([`crate::model::tipping::bang_bang::optimum`]).
    pub t_star_s: Option<f64>,
    /// Why the goal cannot be reached, where it cannot ([`crate::model::tipping::plan::unreachable_reason`]).
    pub unreachable_reason: Option<String>,
    /// With `extrapolate`: the nested grid's solve and the combined field.
    pub extrapolation: Option<Extrapolation>,
    /// The backend that ran the solve.
    pub backend: BackendInfo,
    /// Wall seconds per phase.
    pub timings: Timings,
}

/// The Richardson extrapolation of a solve ([`crate::solver::extrapolate`]).
#[derive(Clone, Debug)]
pub struct Extrapolation {
    /// The nested grid's size `[NT, ND]`.
    pub coarse_size: [usize; 2],
    /// `2 V_h − V_2h` where trusted, else V_h, column-major, s.
    pub value: Vec<f32>,
    /// Nodes where the combination was made.
    pub combined_nodes: usize,
    /// V(start) on the fine grid and on the nested grid, s.
    pub start_cost_s: [Option<f64>; 2],
    /// V(start) on the grid nested in the nested grid (cells four times the fine ones), where
    /// its size is odd too: the check of first order ([`crate::solver::extrapolate::combine_value`]).
    pub quarter_start_cost_s: Option<Option<f64>>,
    /// The nested grid's wall seconds: cone and solve.
    pub seconds: f64,
}

impl Extrapolation {
    /// The summary.json object.
    pub(crate) fn summary(&self, fine_size: [usize; 2]) -> ExtrapolationKey {
        use crate::solver::extrapolate::{combine_value, MAX_CORRECTION};
        let [fine, coarse] = self.start_cost_s;
        ExtrapolationKey {
            grids: [fine_size, self.coarse_size],
            fine_start_cost_s: fine,
            coarse_start_cost_s: coarse,
            quarter_start_cost_s: self.quarter_start_cost_s.flatten(),
            start_cost_combined: combine_value(fine, coarse, self.quarter_start_cost_s) != fine,
            combined_nodes: self.combined_nodes,
            rule: format!("2 V_h − V_2h at the nodes the grids share (corrections interpolated bilinearly between them), where both values are finite at every shared node used and each correction is at most {}% of the fine value plus 1 µs; elsewhere the fine value", MAX_CORRECTION * 100.0),
        }
    }
}

/// `"extrapolation"`: the Richardson check of `solve` and `reach`.
#[derive(Serialize)]
pub(crate) struct ExtrapolationKey {
    grids: [[usize; 2]; 2],
    fine_start_cost_s: Option<f64>,
    coarse_start_cost_s: Option<f64>,
    quarter_start_cost_s: Option<f64>,
    start_cost_combined: bool,
    combined_nodes: usize,
    rule: String,
}

/// Solves the nested grid of `scenario` and combines its field with the fine one (`fine`,
/// column-major, with V(start) `fine_start`).
pub(crate) fn extrapolate_field(
    scenario: &Scenario,
    options: &SolveOptions,
    backend: &Backend,
    progress: &dyn Progress,
    fine: &[f32],
    fine_start: Option<f64>,
    solve: impl Fn(&Prepared, &Scenario) -> Result<(Vec<f32>, Option<f64>)>,
) -> Result<Extrapolation> {
    let t = Instant::now();
    let size = scenario.grid.size;
    let coarse_size = crate::solver::extrapolate::coarse_size(size).ok_or_else(|| {
        crate::error::Error::option("extrapolate", "(grid)", "needs odd grid sizes")
    })?;
    let mut coarse = scenario.clone();
    coarse.grid.size = coarse_size;
    let options = SolveOptions {
        extrapolate: false,
        ..*options
    };
    let prepared = prepare(&coarse, &options, backend, progress, 1, "extrapolate")?;
    let (coarse_value, coarse_start) = solve(&prepared, &coarse)?;
    // The third grid, for the check of first order at the start.
    let quarter_start_cost_s = match crate::solver::extrapolate::coarse_size(coarse_size) {
        Some(quarter_size) => {
            let mut quarter = scenario.clone();
            quarter.grid.size = quarter_size;
            let prepared = prepare(&quarter, &options, backend, progress, 1, "extrapolate")?;
            Some(solve(&prepared, &quarter)?.1)
        }
        None => None,
    };
    let (value, combined_nodes) = crate::solver::extrapolate::combine(
        &Grid::new(scenario),
        fine,
        &prepared.problem.grid,
        &coarse_value,
    );
    Ok(Extrapolation {
        coarse_size,
        value,
        combined_nodes,
        start_cost_s: [fine_start, coarse_start],
        quarter_start_cost_s,
        seconds: secs(t),
    })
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
    crate::solver::cone::check_host_memory(
        &grid,
        crate::solver::cone::HOST_BYTES_PER_NODE + fields * crate::solver::dp::SOLVE_BYTES_PER_NODE,
        what,
    )?;
    let t = Instant::now();
    let (field, _) = on_backend(backend, progress, |b| b.cone_field(&model, &grid))?;
    let t_cone = secs(t);
    let (mut problem, feasible) = Problem::tipping_owned(scenario, &model, field)?;
    let mut options = *options;
    if options.method == Method::ValueIteration {
        let dt = options
            .dt
            .unwrap_or_else(|| crate::solver::dp::default_dt(&grid, Some(scenario.goal.theta_dot)));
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

/// The exact grid-free optimum T* (the one-switch plan, else the envelopes' where the maximum
/// velocity curve takes part) and, where the grid finds the goal unreachable (`reachable`
/// false), why.
pub(crate) fn exact_optimum(scenario: &Scenario, reachable: bool) -> (Option<f64>, Option<String>) {
    let t_star = crate::model::tipping::bang_bang::optimum(scenario)
        .map(|b| b.time)
        .or_else(|| crate::model::tipping::plan::envelope::optimum(scenario));
    let reason = (!reachable).then(|| {
        crate::model::tipping::plan::unreachable_reason(&TippingModel::new(scenario), scenario)
    });
    (t_star, reason)
}

/// Solves the cost-to-go of `scenario` and rolls the controller out from the start.
pub fn solve(
    scenario: &Scenario,
    options: &SolveOptions,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<SolveResult> {
    let _work = crate::solver::gpu::work::begin();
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
    let start_cost_s = crate::model::tipping::problem::start_cost(&problem, &solution, scenario);
    let rollout =
        crate::solver::rollout::rollout_solution(&problem, &solution, scenario.start.state);
    let t_rollout = secs(t);
    let t = Instant::now();
    let (t_star_s, unreachable_reason) = exact_optimum(scenario, start_cost_s.is_some());
    let t_exact = secs(t);
    let extrapolation = if options.extrapolate {
        Some(extrapolate_field(
            scenario,
            &options,
            backend,
            progress,
            &solution.value,
            start_cost_s,
            |p, s| {
                let (sol, _) = on_backend(backend, progress, |b| {
                    b.solve_with(&p.problem, &p.options, progress)
                })?;
                let start = crate::model::tipping::problem::start_cost(&p.problem, &sol, s);
                Ok((sol.value, start))
            },
        )?)
    } else {
        None
    };
    let start_cost_s = match &extrapolation {
        Some(e) => crate::solver::extrapolate::combine_value(
            e.start_cost_s[0],
            e.start_cost_s[1],
            e.quarter_start_cost_s,
        ),
        None => start_cost_s,
    };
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
        timings: {
            let mut t = vec![
                ("cone".into(), t_cone),
                ("solve".into(), t_solve),
                ("rollout".into(), t_rollout),
                ("exact_optimum".into(), t_exact),
            ];
            if let Some(e) = &extrapolation {
                t.push(("extrapolate".into(), e.seconds));
            }
            t
        },
        extrapolation,
    })
}

impl SolveResult {
    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.problem.grid
    }

    /// The cost-to-go, s, row-major `(ND, NT)` as cost_to_go.npy holds it (+inf: unreachable).
    pub fn value(&self) -> Vec<f32> {
        match &self.extrapolation {
            Some(e) => crate::solver::dp::to_row_major(self.grid(), &e.value, |_, v| v),
            None => self.solution.value_row_major(&self.problem),
        }
    }

    /// The cost-to-go column-major: the extrapolated field with `extrapolate`, else the solve's.
    pub fn value_column_major(&self) -> &[f32] {
        self.extrapolation
            .as_ref()
            .map_or(&self.solution.value, |e| &e.value)
    }

    /// The chosen θ̈, rad/s², row-major `(ND, NT)` as policy.npy holds it (NaN: no control).
    pub fn policy(&self) -> Vec<f32> {
        self.solution.policy_theta_ddot(&self.problem)
    }

    /// The palm acceleration `(q̈1, q̈2)` (m/s²) for the policy's θ̈ at column-major node `k`,
    /// with the least-norm β ([`crate::model::tipping::family::palm_command`]); NaN where there is no control.
    pub fn palm_command_at(&self, k: usize) -> [f32; 2] {
        self.palm_command_with(&TippingModel::new(&self.scenario), k)
    }

    fn palm_command_with(&self, model: &TippingModel, k: usize) -> [f32; 2] {
        self.palm_command_for(model, k, self.solution.theta_ddot(&self.problem, k))
    }

    /// The palm command at column-major node `k` for the policy's θ̈ there, `theta_ddot`.
    fn palm_command_for(&self, model: &TippingModel, k: usize, theta_ddot: f32) -> [f32; 2] {
        let grid = self.grid();
        let (i, j) = (k / grid.nd(), k % grid.nd());
        let theta_ddot = theta_ddot as f64;
        crate::model::tipping::family::palm_command(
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

    fn summary_with(&self, timings: &[(String, f64)]) -> Value {
        let s = &self.solution;
        let (nt, nd) = (self.grid().nt(), self.grid().nd());
        to_json(&SolveSummary {
            base: Base::new(
                "solve",
                Subject::Scenario(&self.scenario),
                self.grid(),
                &self.backend,
                timings,
            ),
            start_cost_s: self.start_cost_s.map(|c| c as f32),
            t_star_s: self.t_star_s,
            unreachable_reason: self.unreachable_reason.as_deref(),
            extrapolation: self.extrapolation.as_ref().map(|e| e.summary(self.scenario.grid.size)),
            policy_palm: PolicyPalmKey {
                file: "policy_palm.npy",
                shape: [nd, nt, 2],
                meaning: "the palm acceleration (q̈1, q̈2) in m/s² that gives the policy's θ̈ at each node, NaN where there is no control",
                beta: "the nullspace coordinate β of least |q̈|, kept within 2% of the ends of its interval (the plan's family member `least palm acceleration`)",
            },
            solve: SolveKey {
                method: self.options.method,
                passes: s.passes,
                residual_s: s.residual,
                converged: s.converged,
                tolerance_s: self.options.tolerance,
                dt_s: dt_of(self.options.method, self.problem.dp.dt),
                bytes_per_node: crate::solver::cone::HOST_BYTES_PER_NODE + crate::solver::dp::SOLVE_BYTES_PER_NODE,
            },
            rollout: RolloutKey::of(&self.rollout),
        })
    }

    /// What summary.json holds (the timings of the computation so far).
    pub fn summary(&self) -> Value {
        self.summary_with(&with_total(&self.timings, &[]))
    }

    /// The figure's subtitle.
    pub fn subtitle(&self) -> String {
        format!(
            "{} on {}x{} ({}): V(start) = {}{}, {} pass{}",
            match self.options.method {
                Method::March => "march",
                Method::ValueIteration => "value iteration",
            },
            self.grid().nt(),
            self.grid().nd(),
            self.backend.kind,
            self.start_cost_s
                .map_or("unreachable".to_string(), |c| format!("{:.3} ms", c * 1e3)),
            self.extrapolation
                .as_ref()
                .map_or(String::new(), |e| format!(
                    " (Richardson with {}x{})",
                    e.coarse_size[0], e.coarse_size[1]
                )),
            self.solution.passes,
            if self.solution.passes == 1 { "" } else { "es" }
        )
    }

    /// cost_to_go.png, as bytes.
    pub fn figure(&self) -> Result<Vec<u8>> {
        crate::output::plot::cost_to_go::render(&crate::output::plot::cost_to_go::CostToGoFigure {
            grid: self.grid(),
            value: self.value_column_major(),
            feasible: &self.feasible,
            rollout: &self.rollout,
            plane: &crate::output::plot::Plane::of_scenario(&self.scenario),
            subtitle: self.subtitle(),
            reason: self.unreachable_reason.as_deref(),
        })
    }

    /// Writes cost_to_go.npy, policy.npy, policy_palm.npy, trajectory.csv, cost_to_go.png and
    /// summary.json.
    pub fn save(&self, dir: &Path) -> Result<Saved> {
        let t = Instant::now();
        let png = self.figure()?;
        let t_render = secs(t);
        let t = Instant::now();
        let grid = *self.grid();
        let nd = grid.nd();
        let mut out = Staged::new(dir)?;
        let value = self.value_column_major();
        write_field_with(&mut out, "cost_to_go.npy", &grid, |i, j| value[i * nd + j])?;
        let model = TippingModel::new(&self.scenario);
        crate::output::write_field_and_pairs_with(
            &mut out,
            ["policy.npy", "policy_palm.npy"],
            &grid,
            |i, j| {
                let theta_ddot = self.solution.theta_ddot(&self.problem, i * nd + j);
                (
                    theta_ddot,
                    self.palm_command_for(&model, i * nd + j, theta_ddot),
                )
            },
        )?;
        write_trajectory(&mut out, "trajectory.csv", &self.rollout)?;
        out.write_bytes("cost_to_go.png", &png)?;
        let t_write = secs(t);
        let timings = with_total(&self.timings, &[("render", t_render), ("write", t_write)]);
        super::commit_with_summary(out, timings, |t| self.summary_with(t))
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

/// solve's summary.json.
#[derive(Serialize)]
struct SolveSummary<'a> {
    #[serde(flatten)]
    base: Base<'a>,
    start_cost_s: Option<f32>,
    t_star_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    unreachable_reason: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    extrapolation: Option<ExtrapolationKey>,
    policy_palm: PolicyPalmKey,
    solve: SolveKey,
    rollout: RolloutKey,
}

/// `"policy_palm"`: what policy_palm.npy holds.
#[derive(Serialize)]
struct PolicyPalmKey {
    file: &'static str,
    shape: [usize; 3],
    meaning: &'static str,
    beta: &'static str,
}

/// `"solve"`: how the Bellman backups ran.
#[derive(Serialize)]
struct SolveKey {
    method: Method,
    passes: u32,
    residual_s: f32,
    converged: bool,
    tolerance_s: f32,
    dt_s: Option<f32>,
    bytes_per_node: usize,
}
