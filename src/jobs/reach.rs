//! The reach job: time-to-go and time-to-come, the reachable sets, and the funnel of states on
//! some start-to-goal trajectory within a time budget.

use super::solve::{prepare, Prepared};
use super::summary::{to_json, Base, Subject as Key};
use super::{on_backend, secs, with_total, Saved, Timings};
use crate::error::{Error, Result};
use crate::model::tipping::problem::start_cost;
use crate::model::tipping::scenario::Scenario;
use crate::output::{write_field_with, Staged};
use crate::progress::Progress;
use crate::solver::backend::{Backend, BackendInfo};
use crate::solver::dp::{Problem, SolveOptions};
use crate::solver::grid::Grid;
use crate::solver::reach::{Areas, Reach};
use crate::solver::rollout::Rollout;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;
use std::time::Instant;

/// The funnel's time budget.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Budget {
    /// This many seconds.
    Seconds(f64),
    /// This multiple of the grid's optimum V(start).
    Factor(f64),
}

impl Default for Budget {
    fn default() -> Self {
        Budget::Factor(1.25)
    }
}

impl Budget {
    /// Checks that the budget is a positive, finite number.
    pub fn validate(&self) -> Result<()> {
        let (option, x) = match *self {
            Budget::Seconds(b) => ("budget", b),
            Budget::Factor(k) => ("budget_factor", k),
        };
        if x.is_finite() && x > 0.0 {
            Ok(())
        } else {
            Err(Error::option(
                option,
                x,
                "must be a positive, finite number",
            ))
        }
    }
}

/// What a reach ran on: the block's scenario, or a problem of rows.
#[derive(Clone, Debug)]
pub enum Subject {
    /// The block.
    Block(Scenario),
    /// A problem of rows.
    Problem(super::problem::ProblemInput),
}

/// Both fields solved, the sets measured.
#[derive(Clone, Debug)]
pub struct ReachResult {
    /// The scenario (resolved) or the problem.
    pub subject: Subject,
    /// The solver options, resolved.
    pub options: SolveOptions,
    /// The time-to-go problem.
    pub problem: Problem,
    /// Feasibility per node, row-major, 0/1.
    pub feasible: Vec<u8>,
    /// Both fields, column-major.
    pub reach: Reach,
    /// The time-optimal rollout from the start.
    pub rollout: Rollout,
    /// The grid's V(start), s, where the goal can be reached.
    pub start_cost_s: Option<f64>,
    /// The exact grid-free optimum, s, where the one-switch bang-bang plan exists.
    pub t_star_s: Option<f64>,
    /// Why the goal cannot be reached, where it cannot.
    pub unreachable_reason: Option<String>,
    /// With `extrapolate`: the nested grid's solve (its field is the time-to-go's combination).
    pub extrapolation: Option<super::solve::Extrapolation>,
    /// The budget, s (None where the goal cannot be reached and the budget was a factor of a
    /// V(start) that does not exist).
    pub budget: Option<f64>,
    /// The budget as a multiple of the grid's V(start), `start_cost_s`.
    pub factor: Option<f64>,
    /// The sets' areas.
    pub areas: Areas,
    /// The backend that ran the solves.
    pub backend: BackendInfo,
    /// Wall seconds per phase.
    pub timings: Timings,
}

/// Solves time-to-go and time-to-come of `scenario` and measures the sets for `budget`.
pub fn reach(
    scenario: &Scenario,
    options: &SolveOptions,
    budget: Budget,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<ReachResult> {
    let _work = crate::solver::gpu::work::begin();
    budget.validate()?;
    let Prepared {
        options,
        problem,
        feasible,
        t_cone,
    } = prepare(scenario, options, backend, progress, 2, "phasedp reach")?;
    // Checked before solving: time-to-come needs the start on the first column.
    problem.time_to_come(scenario.start.state)?;
    let t = Instant::now();
    let (mut reach, ran) = on_backend(backend, progress, |b| {
        Reach::solve_with(b, &problem, scenario.start.state, &options, progress)
    })?;
    let t_solve = secs(t);
    let mut start_cost = start_cost(&problem, &reach.go, scenario);
    // With `extrapolate`: both fields from the nested grid too, combined.
    let mut extrapolation = None;
    if options.extrapolate {
        let coarse_fields = std::cell::RefCell::new(None);
        let go = super::solve::extrapolate_field(
            scenario,
            &options,
            backend,
            progress,
            &reach.time_to_go,
            start_cost,
            |p, s| {
                let (r, _) = on_backend(backend, progress, |b| {
                    Reach::solve_with(b, &p.problem, s.start.state, &p.options, progress)
                })?;
                let start = crate::model::tipping::problem::start_cost(&p.problem, &r.go, s);
                let value = r.time_to_go.clone();
                // The nested grid's (the first call; the second is the check's third grid).
                if coarse_fields.borrow().is_none() {
                    *coarse_fields.borrow_mut() = Some((p.problem.grid, r.time_to_come));
                }
                Ok((value, start))
            },
        )?;
        if let Some((coarse_grid, come)) = coarse_fields.into_inner() {
            reach.time_to_come = crate::solver::extrapolate::combine(
                &problem.grid,
                &reach.time_to_come,
                &coarse_grid,
                &come,
            )
            .0;
        }
        reach.time_to_go = go.value.clone();
        start_cost = crate::solver::extrapolate::combine_value(
            go.start_cost_s[0],
            go.start_cost_s[1],
            go.quarter_start_cost_s,
        );
        extrapolation = Some(go);
    }
    let rollout =
        crate::solver::rollout::rollout_solution(&problem, &reach.go, scenario.start.state);
    let (budget, factor) = resolve_budget(budget, start_cost);
    let areas = reach.areas(&feasible, funnel_budget(budget, start_cost));
    let extra_seconds = extrapolation
        .as_ref()
        .map(|e: &super::solve::Extrapolation| e.seconds);
    let t = Instant::now();
    let (t_star, unreachable_reason) = super::solve::exact_optimum(scenario, start_cost.is_some());
    let t_exact = secs(t);
    Ok(ReachResult {
        subject: Subject::Block(scenario.clone()),
        options,
        problem,
        feasible,
        reach,
        rollout,
        start_cost_s: start_cost,
        t_star_s: t_star,
        unreachable_reason,
        extrapolation,
        budget,
        factor,
        areas,
        backend: ran.info(),
        timings: vec![
            ("cone".into(), t_cone),
            ("solve".into(), t_solve),
            ("exact_optimum".into(), t_exact),
        ]
        .into_iter()
        .chain(extra_seconds.map(|s| ("extrapolate".to_string(), s)))
        .collect(),
    })
}

/// The budget in seconds and as a factor of V(start), where they exist.
pub(crate) fn resolve_budget(
    budget: Budget,
    start_cost: Option<f64>,
) -> (Option<f64>, Option<f64>) {
    match (budget, start_cost) {
        (Budget::Seconds(b), t) => (Some(b), t.map(|t| b / t)),
        (Budget::Factor(k), Some(t)) => (Some(k * t), Some(k)),
        (Budget::Factor(_), None) => (None, None),
    }
}

/// The budget the funnel is measured with: no start-to-goal trajectory beats the optimum, so a
/// budget below the grid's V(start) (or any budget, where the goal cannot be reached) gives an
/// empty funnel, whatever the sum of the two fields says at single nodes.
pub(crate) fn funnel_budget(budget: Option<f64>, start_cost: Option<f64>) -> f64 {
    match (budget, start_cost) {
        (Some(b), Some(t)) if b >= t => b,
        _ => f64::NEG_INFINITY,
    }
}

impl ReachResult {
    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.problem.grid
    }

    /// The budget the funnel holds to (−inf where it is empty: [`ReachResult::budget`] below the
    /// grid's V(start), or no V(start)).
    pub fn funnel_budget(&self) -> f64 {
        funnel_budget(self.budget, self.start_cost_s)
    }

    /// Whether column-major node `k` is in the funnel.
    pub fn in_funnel(&self, k: usize) -> bool {
        self.reach.in_funnel(k, self.funnel_budget())
    }

    /// A row-major `(ND, NT)` copy of a column-major field.
    fn row_major<T: Copy + Default + Send + Sync>(&self, field: &[T]) -> Vec<T> {
        crate::solver::dp::to_row_major(self.grid(), field, |_, v| v)
    }

    /// Time-to-go, s, row-major `(ND, NT)`.
    pub fn time_to_go(&self) -> Vec<f32> {
        self.row_major(&self.reach.time_to_go)
    }

    /// Time-to-come, s, row-major `(ND, NT)`.
    pub fn time_to_come(&self) -> Vec<f32> {
        self.row_major(&self.reach.time_to_come)
    }

    /// The funnel, row-major `(ND, NT)`, 0/1.
    pub fn funnel(&self) -> Vec<u8> {
        let flags: Vec<u8> = (0..self.grid().len())
            .map(|k| self.in_funnel(k) as u8)
            .collect();
        self.row_major(&flags)
    }

    fn summary_with(&self, timings: &[(String, f64)]) -> Value {
        let subject = match &self.subject {
            Subject::Block(scenario) => Key::Scenario(scenario),
            Subject::Problem(input) => Key::Problem(input.key()),
        };
        let (go, come) = (&self.reach.go, &self.reach.come);
        let size = [self.grid().nt(), self.grid().nd()];
        to_json(&ReachSummary {
            base: Base::new("reach", subject, self.grid(), &self.backend, timings),
            t_star_s: self.t_star_s,
            start_cost_s: self.start_cost_s,
            unreachable_reason: self.unreachable_reason.as_deref(),
            extrapolation: self.extrapolation.as_ref().map(|e| e.summary(size)),
            budget_s: self.budget,
            budget_factor: self.factor,
            funnel_empty: self.areas.funnel.nodes == 0,
            areas: &self.areas,
            solve: ReachSolveKey {
                method: self.options.method,
                passes: [go.passes, come.passes],
                residual_s: [go.residual, come.residual],
                converged: go.converged && come.converged,
            },
        })
    }

    /// What summary.json holds (the timings of the computation so far).
    pub fn summary(&self) -> Value {
        self.summary_with(&with_total(&self.timings, &[]))
    }

    /// The figure's subtitle.
    pub fn subtitle(&self) -> String {
        let (nt, nd) = (self.grid().nt(), self.grid().nd());
        let ms = |t: f64| format!("{:.2} ms", t * 1e3);
        match (self.start_cost_s, self.budget) {
            (Some(v), Some(b)) => format!(
                "{nt}x{nd}: V(start) = {} on the grid{}; budget {}{}; funnel {:.2}% of the feasible area",
                ms(v),
                self.t_star_s
                    .map_or(String::new(), |t| format!(" (exact T* = {})", ms(t))),
                ms(b),
                self.factor
                    .map_or(String::new(), |k| format!(" = {k:.3} V(start)")),
                self.areas.funnel.fraction_of_feasible * 100.0
            ),
            _ => format!("{nt}x{nd}: the goal cannot be reached from the start, so there is no funnel"),
        }
    }

    /// reach.png, as bytes.
    pub fn figure(&self) -> Result<Vec<u8>> {
        crate::output::plot::reach::render(&crate::output::plot::reach::ReachFigure {
            reach: &self.reach,
            feasible: &self.feasible,
            rollout: &self.rollout,
            plane: &match &self.subject {
                Subject::Block(scenario) => crate::output::plot::Plane::of_scenario(scenario),
                Subject::Problem(input) => input.plane(),
            },
            budget: self.budget,
            funnel_budget: self.funnel_budget(),
            subtitle: self.subtitle(),
            reason: self.unreachable_reason.as_deref(),
        })
    }

    /// Per column (stage) of the grid: `[s, controllable lo, hi, reachable lo, hi]`, the least
    /// and greatest velocity of the nodes from which the goal can be reached (TOPP-RA's
    /// controllable set) and of those reachable from the start (its admissible velocities), NaN
    /// where there are none.
    pub fn stage_sets(&self) -> Vec<[f64; 5]> {
        let g = self.grid();
        let nd = g.nd();
        let span = |field: &[f32], i: usize| {
            let finite: Vec<f64> = (0..nd)
                .filter(|&j| field[i * nd + j].is_finite())
                .map(|j| g.theta_dot.coord(j))
                .collect();
            match (finite.first(), finite.last()) {
                (Some(&lo), Some(&hi)) => [lo, hi],
                _ => [f64::NAN; 2],
            }
        };
        (0..g.nt())
            .map(|i| {
                let [c0, c1] = span(&self.reach.time_to_go, i);
                let [r0, r1] = span(&self.reach.time_to_come, i);
                [g.theta.coord(i), c0, c1, r0, r1]
            })
            .collect()
    }

    /// Writes time_to_go.npy, time_to_come.npy, funnel.npy, reach.png and summary.json (and,
    /// for a problem, stage_sets.csv: per stage `s`, the controllable and reachable `ṡ` ranges).
    pub fn save(&self, dir: &Path) -> Result<Saved> {
        let t = Instant::now();
        let png = self.figure()?;
        let t_render = secs(t);
        let t = Instant::now();
        let grid = *self.grid();
        let nd = grid.nd();
        let r = &self.reach;
        let mut out = Staged::new(dir)?;
        write_field_with(&mut out, "time_to_go.npy", &grid, |i, j| {
            r.time_to_go[i * nd + j]
        })?;
        write_field_with(&mut out, "time_to_come.npy", &grid, |i, j| {
            r.time_to_come[i * nd + j]
        })?;
        write_field_with(&mut out, "funnel.npy", &grid, |i, j| {
            self.in_funnel(i * nd + j) as u8
        })?;
        if matches!(self.subject, Subject::Problem(_)) {
            let header = [
                "s",
                "controllable_lo",
                "controllable_hi",
                "reachable_lo",
                "reachable_hi",
            ]
            .map(String::from);
            crate::output::write_csv(
                &mut out,
                "stage_sets.csv",
                &header,
                self.stage_sets()
                    .into_iter()
                    .map(|r| r.into_iter().map(|x| x.to_string())),
            )?;
        }
        out.write_bytes("reach.png", &png)?;
        let t_write = secs(t);
        let timings = with_total(&self.timings, &[("render", t_render), ("write", t_write)]);
        super::commit_with_summary(out, timings, |t| self.summary_with(t))
    }
}

/// Time-to-go, time-to-come, the funnel within `budget`, and per stage the controllable and
/// reachable velocities, of a problem (the start must be at `s[0]`, as every problem's is).
pub fn reach_problem(
    input: &super::problem::ProblemInput,
    size: Option<[usize; 2]>,
    options: &SolveOptions,
    budget: Budget,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<ReachResult> {
    let _work = crate::solver::gpu::work::begin();
    budget.validate()?;
    if options.extrapolate {
        return Err(Error::option(
            "extrapolate",
            "true",
            "is not yet available for a problem of rows",
        ));
    }
    let grid = input.grid(size)?;
    let t = Instant::now();
    let (problem, feasible, options) =
        super::problem::prepare(input, &grid, options, backend, progress)?;
    let t_cone = secs(t);
    let start = input.problem.start;
    problem.time_to_come(start)?;
    let t = Instant::now();
    let (reach, ran) = on_backend(backend, progress, |b| {
        Reach::solve_with(b, &problem, start, &options, progress)
    })?;
    let t_solve = secs(t);
    let start_cost = crate::solver::rollout::start_cost_at(&problem, &reach.go, start);
    let rollout = crate::solver::rollout::rollout_solution(&problem, &reach.go, start);
    let (budget, factor) = resolve_budget(budget, start_cost);
    let areas = reach.areas(&feasible, funnel_budget(budget, start_cost));
    let unreachable_reason = start_cost.is_none().then(|| {
        format!(
            "no path of states inside the cone leads from the start (s, ṡ) = ({}, {}) to the goal on this {}x{} grid",
            start[0],
            start[1],
            grid.nt(),
            grid.nd()
        )
    });
    Ok(ReachResult {
        subject: Subject::Problem(input.clone()),
        options,
        problem,
        feasible,
        reach,
        rollout,
        start_cost_s: start_cost,
        t_star_s: None,
        unreachable_reason,
        extrapolation: None,
        budget,
        factor,
        areas,
        backend: ran.info(),
        timings: vec![("cone".into(), t_cone), ("solve".into(), t_solve)],
    })
}

/// reach's summary.json.
#[derive(Serialize)]
struct ReachSummary<'a> {
    #[serde(flatten)]
    base: Base<'a>,
    t_star_s: Option<f64>,
    start_cost_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    unreachable_reason: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    extrapolation: Option<super::solve::ExtrapolationKey>,
    budget_s: Option<f64>,
    budget_factor: Option<f64>,
    funnel_empty: bool,
    areas: &'a Areas,
    solve: ReachSolveKey,
}

/// `"solve"`: the two marches (time-to-go, time-to-come).
#[derive(Serialize)]
struct ReachSolveKey {
    method: crate::solver::dp::Method,
    passes: [u32; 2],
    residual_s: [f32; 2],
    converged: bool,
}
