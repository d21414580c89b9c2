//! Reachability: time-to-go and time-to-come, the backward and forward reachable sets, and the
//! funnel of states on some start-to-goal trajectory of total time at most a budget `T`.

use crate::error::Result;
use crate::solver::backend::Backend;
use crate::solver::dp::{Problem, Solution, SolveOptions};
use crate::solver::grid::Grid;
use serde::Serialize;

/// Time-to-go and time-to-come at every node, column-major (`k = i · ND + j`), +inf where not
/// reachable.
#[derive(Clone, Debug)]
pub struct Reach {
    /// The grid.
    pub grid: Grid,
    /// Least time from the node to the goal set, s.
    pub time_to_go: Vec<f32>,
    /// Least time from the start to the node, s.
    pub time_to_come: Vec<f32>,
    /// The time-to-go solution (its rims and policy serve the rollout).
    pub go: Solution,
    /// The time-to-come solution, on the mirrored grid.
    pub come: Solution,
}

/// Node counts and areas of the sets, in rad²/s and as a fraction of the feasible area.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SetArea {
    /// Nodes in the set.
    pub nodes: usize,
    /// Area, rad²/s (nodes × Δθ × Δθ̇).
    pub area: f64,
    /// Fraction of the feasible area.
    pub fraction_of_feasible: f64,
}

/// The sets' areas.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Areas {
    /// Rolling contact can be kept.
    pub feasible: SetArea,
    /// The goal can be reached (time-to-go finite).
    pub backward_reachable: SetArea,
    /// Reachable from the start (time-to-come finite).
    pub forward_reachable: SetArea,
    /// Both.
    pub both: SetArea,
    /// Reachable from the start within the budget.
    pub forward_within_budget: SetArea,
    /// Able to reach the goal within the budget.
    pub backward_within_budget: SetArea,
    /// On some start-to-goal trajectory of total time within the budget.
    pub funnel: SetArea,
}

impl Reach {
    /// Solves both fields with the backend and solver options given.
    pub fn solve(
        backend: &Backend,
        problem: &Problem,
        start: [f64; 2],
        options: &SolveOptions,
        mut on_pass: impl FnMut(u32, f32),
    ) -> Result<Reach> {
        let go = backend.solve(problem, options, &mut on_pass)?;
        let mirrored = problem.time_to_come(start)?;
        let come = backend.solve(&mirrored, options, &mut on_pass)?;
        Ok(Self::from_solutions(problem, go, come))
    }

    /// [`Reach::solve`] reporting to `progress` and stopping when it is cancelled; on a GPU the
    /// two marches run as one batch ([`Backend::solve_many`]).
    pub fn solve_with(
        backend: &Backend,
        problem: &Problem,
        start: [f64; 2],
        options: &SolveOptions,
        progress: &dyn crate::progress::Progress,
    ) -> Result<Reach> {
        let mirrored = problem.time_to_come(start)?;
        let mut both = backend.solve_many(&[problem, &mirrored], options, progress)?;
        let come = both.pop().expect("two solutions");
        let go = both.pop().expect("two solutions");
        Ok(Self::from_solutions(problem, go, come))
    }

    /// Time-to-come read back from the mirrored grid (column `i` is its column `NT − 1 − i`).
    fn from_solutions(problem: &Problem, go: Solution, come: Solution) -> Reach {
        let (nt, nd) = (problem.grid.nt(), problem.grid.nd());
        let mut time_to_come = vec![f32::INFINITY; nt * nd];
        for i in 0..nt {
            let from = (nt - 1 - i) * nd;
            time_to_come[i * nd..(i + 1) * nd].copy_from_slice(&come.value[from..from + nd]);
        }
        Reach {
            grid: problem.grid,
            time_to_go: go.value.clone(),
            time_to_come,
            go,
            come,
        }
    }

    /// Whether column-major node `k` lies on some start-to-goal trajectory of total time <= `budget` s.
    pub fn in_funnel(&self, k: usize, budget: f64) -> bool {
        (self.time_to_come[k] as f64 + self.time_to_go[k] as f64) <= budget
    }

    /// The areas of every set for `budget` (s), given the row-major feasibility flags.
    pub fn areas(&self, feasible: &[u8], budget: f64) -> Areas {
        let g = &self.grid;
        let (nt, nd) = (g.nt(), g.nd());
        let cell = g.theta.step() * g.theta_dot.step();
        let feasible_nodes = feasible.iter().filter(|&&f| f == 1).count();
        let set = |test: &dyn Fn(usize) -> bool| {
            let nodes = (0..nt * nd).filter(|&k| test(k)).count();
            SetArea {
                nodes,
                area: nodes as f64 * cell,
                fraction_of_feasible: nodes as f64 / feasible_nodes.max(1) as f64,
            }
        };
        let go = |k: usize| self.time_to_go[k] as f64;
        let come = |k: usize| self.time_to_come[k] as f64;
        Areas {
            feasible: set(&|k| feasible[(k % nd) * nt + k / nd] == 1),
            backward_reachable: set(&|k| go(k).is_finite()),
            forward_reachable: set(&|k| come(k).is_finite()),
            both: set(&|k| go(k).is_finite() && come(k).is_finite()),
            forward_within_budget: set(&|k| come(k) <= budget),
            backward_within_budget: set(&|k| go(k) <= budget),
            funnel: set(&|k| self.in_funnel(k, budget)),
        }
    }
}
