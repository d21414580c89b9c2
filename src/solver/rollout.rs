//! The feedback controller rolled out from the start with continuous state: at each state the
//! control is chosen by the same backup the solver uses, evaluated at that state (not at the
//! nearest node), and applied with exact constant-acceleration kinematics.

use crate::solver::cpu::common::GridParams;
use crate::solver::cpu::common::{
    control, follow_stage, goal_entry, grid_coord, in_goal, march_stage,
};
use crate::solver::cpu::goal::follow_into_goal;
use crate::solver::cpu::march::MarchState;
use crate::solver::cpu::march::{edge_control, may_enter_goal, narrow_cone, stage_brake, Rim};
use crate::solver::cpu::value_iteration::{
    bilinear_sample, edge_sample, goal_arc, held_stage_cost,
};
use crate::solver::dp::{Problem, Solution, SolutionState};

/// One row of `trajectory.csv`: the state at `t` and the θ̈ applied from there on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// s.
    pub t: f64,
    /// rad.
    pub theta: f64,
    /// rad/s.
    pub theta_dot: f64,
    /// rad/s² (NaN on the last row).
    pub theta_ddot: f64,
}

/// A rollout: its samples and whether it entered the goal.
#[derive(Clone, Debug, PartialEq)]
pub struct Rollout {
    /// The samples, from the start.
    pub samples: Vec<Sample>,
    /// Whether the goal set was entered.
    pub reached_goal: bool,
}

impl Rollout {
    /// Duration, s.
    pub fn duration(&self) -> f64 {
        self.samples.last().map_or(0.0, |s| s.t)
    }
}

/// What the best control at a state does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Choice {
    /// Cost-to-go from the state, s (+inf: unreachable).
    pub cost: f32,
    /// The control, rad/s².
    pub theta_ddot: f32,
    /// Time to the next decision point (the next column, the reversal, or the goal entry), s.
    pub time: f32,
    /// The state there.
    pub next: (f32, f32),
    /// Whether the goal is entered at the next point.
    pub enters_goal: bool,
}

/// The march's backup at a continuous state `(θ, v0)`.
///
/// Long for a reason: the march's backup at any state, step by step as the twin kernel does it, so
/// the two can be read side by side.
pub fn march_choice(problem: &Problem, solution: &Solution, theta: f32, v0: f32) -> Option<Choice> {
    let inputs = problem.march_inputs();
    let g = &problem.grid_params;
    let state = SolutionState {
        value: &solution.value,
        rims: &solution.rims,
        nd: g.nd as usize,
    };
    let dp = &problem.dp;
    if in_goal(dp, theta, v0) {
        return Some(Choice {
            cost: 0.0,
            theta_ddot: 0.0,
            time: 0.0,
            next: (theta, v0),
            enters_goal: true,
        });
    }
    let col = |c: i64| grid_coord(g.theta_min, g.theta_step, c as u32);
    // The column at or left of θ; a state within 1e-4 of a cell (or 8 ulp) of a column is on it
    // (the rollout lands on columns up to f32 rounding).
    let x = (theta - g.theta_min) / g.theta_step;
    let on_column = (x - x.round()).abs() * g.theta_step
        <= (1e-4 * g.theta_step).max(8.0 * f32::EPSILON * theta.abs());
    let c_left = (if on_column { x.round() } else { x.floor() } as i64).clamp(0, g.nt as i64 - 1);
    let theta = if on_column { col(c_left) } else { theta };
    // A state on a column's reachable edge up to rounding (where the edge-landing control put
    // it) is on the edge: a hair beyond it every control would overshoot the next edge.
    let v0 = if on_column {
        let rim = state.rim(c_left as u32);
        let near = |e: f32| (v0 - e).abs() <= 1e-5 * (1.0 + e.abs());
        if v0 > rim.edge_pos && near(rim.edge_pos) {
            rim.edge_pos
        } else if v0 < rim.edge_neg && near(rim.edge_neg) {
            rim.edge_neg
        } else {
            v0
        }
    } else {
        v0
    };
    let bounds = problem.bounds_at(theta, v0);
    if bounds.feasible == 0 {
        return None;
    }
    let mut best: Option<Choice> = None;
    // The K spread controls, then the one that lands on the next column's edge (as the march).
    let next_column = if v0 > 0.0 {
        c_left + 1
    } else if on_column {
        c_left - 1
    } else {
        c_left
    };
    // The target column and stage length of a control (as the march's stages).
    let target_of = |u: f32| {
        let right = v0 > 0.0 || (v0 == 0.0 && u > 0.0);
        let target = if right {
            c_left + 1
        } else if on_column {
            c_left - 1
        } else {
            c_left
        };
        // On a column a stage covers the grid's step, as the march's stages (the difference of
        // two column coordinates is rounded differently).
        let dtheta = if on_column || target < 0 || target >= g.nt as i64 {
            g.theta_step
        } else {
            (col(target) - theta).abs()
        };
        (target, dtheta)
    };
    // The march's stage cone: the bounds narrowed to those where the extreme controls land.
    let end = |u: f32| {
        let (target, dtheta) = target_of(u);
        let land = march_stage(v0, u, dtheta);
        if land.time == f32::INFINITY || !(0..g.nt as i64).contains(&target) {
            return (f32::NAN, f32::NAN);
        }
        if land.dcol != 0 {
            return inputs.bounds_between(target as u32, land.v1);
        }
        // A reversal turns between here and the target column, at rest (as the march's).
        let turn = (v0 * v0 / (2.0 * u.abs() * dtheta)).min(1.0);
        let here = problem.bounds_at(theta, 0.0);
        let there = inputs.bounds_between(target as u32, 0.0);
        (
            here.lower + (there.0 - here.lower) * turn,
            here.upper + (there.1 - here.upper) * turn,
        )
    };
    let follow = v0 != 0.0 && !may_enter_goal(dp, theta, g.theta_step);
    let ends = (end(bounds.lower).0, end(bounds.upper).1);
    let (lower, upper) = narrow_cone(bounds.lower, bounds.upper, ends.0, ends.1, follow);
    let brake = stage_brake(
        follow,
        v0,
        (bounds.lower, bounds.upper),
        (lower, upper),
        ends,
    );
    // Within rounding of the cone: the march found its edges with its own rounding.
    let slack = 1e-5 * (lower.abs() + upper.abs());
    let rim_of = |c: i64| {
        if (0..g.nt as i64).contains(&c) {
            state.rim(c as u32)
        } else {
            Rim::UNREACHED
        }
    };
    // The control onto `rims`' edge over the stage to `target` (`target_of`'s length).
    let edge_onto = |rims: [Rim; 3], target: i64| {
        if !(0..g.nt as i64).contains(&target) {
            return f32::NAN;
        }
        let dtheta = if on_column {
            g.theta_step
        } else {
            (col(target) - theta).abs()
        };
        edge_control(&rims, v0, lower - slack, upper + slack, dtheta)
    };
    let none = Rim::UNREACHED;
    let edge_u = if v0 != 0.0 {
        edge_onto([rim_of(next_column); 3], next_column)
    } else {
        // At rest the push onto the right's edge, else the pull onto the left's (as the march).
        let right = edge_onto([none, none, rim_of(c_left + 1)], c_left + 1);
        let left_column = if on_column { c_left - 1 } else { c_left };
        if right.is_nan() {
            edge_onto([rim_of(left_column), none, none], left_column)
        } else {
            right
        }
    };
    for k in 0..=dp.controls {
        let u = if k < dp.controls {
            control(lower, upper, k, dp.controls)
        } else {
            edge_u
        };
        if u.is_nan() {
            continue;
        }
        let (target, dtheta) = target_of(u);
        let (u, land) = follow_stage(v0, u, brake, dtheta);
        let t_goal = goal_entry(dp, theta, v0, u, land.time);
        let choice = if t_goal >= 0.0 {
            let next = (
                theta + v0 * t_goal + 0.5 * u * t_goal * t_goal,
                v0 + u * t_goal,
            );
            Choice {
                cost: t_goal,
                theta_ddot: u,
                time: t_goal,
                next,
                enters_goal: true,
            }
        } else if land.time == f32::INFINITY {
            continue;
        } else if land.dcol == 0 {
            // Back to (θ, −v0), between columns unless θ is on one.
            let sample = |c: i64| {
                inputs.sample_column(
                    &state,
                    c as i32,
                    &state.rim(c.clamp(0, g.nt as i64 - 1) as u32),
                    land.v1,
                )
            };
            let value = if on_column {
                sample(c_left)
            } else {
                let f = (theta - col(c_left)) / g.theta_step;
                let (a, b) = (sample(c_left), sample(c_left + 1));
                if a.is_finite() && b.is_finite() {
                    a + (b - a) * f
                } else {
                    f32::INFINITY
                }
            };
            Choice {
                cost: land.time + value,
                theta_ddot: u,
                time: land.time,
                next: (theta, land.v1),
                enters_goal: false,
            }
        } else {
            if target < 0 || target >= g.nt as i64 {
                continue;
            }
            let value =
                inputs.sample_column(&state, target as i32, &state.rim(target as u32), land.v1);
            Choice {
                cost: land.time + value,
                theta_ddot: u,
                time: land.time,
                next: (col(target), land.v1),
                enters_goal: false,
            }
        };
        if choice.cost < best.map_or(f32::INFINITY, |b| b.cost) {
            best = Some(choice);
        }
    }
    // The braking bound followed into the goal (policy index K + 1, as the march).
    let (_, dtheta) = target_of(bounds.lower);
    let end_lower = end(bounds.lower).0;
    match follow_into_goal(dp, theta, dtheta, v0, bounds.lower, end_lower) {
        Some(f) if f.enters(dp) && f.time < best.map_or(f32::INFINITY, |b| b.cost) => {
            Some(Choice {
                cost: f.time,
                theta_ddot: f.theta_ddot,
                time: f.time,
                next: (dp.goal_theta, f.theta_dot),
                enters_goal: true,
            })
        }
        _ => best,
    }
}

/// Value iteration's backup at a continuous state: the K spread controls held for `dt`, and the
/// exact arc onto a goal at one speed ([`goal_arc`]), the landings read as the solve reads them
/// ([`edge_sample`]).
pub fn vi_choice(
    problem: &Problem,
    solution: &Solution,
    theta: f32,
    theta_dot: f32,
) -> Option<Choice> {
    vi_choice_read(problem, solution, theta, theta_dot, edge_sample)
}

/// The rollout's choice on value iteration's solution: the best landing read conservatively
/// ([`bilinear_sample`]: a cell of room from the edge of the reachable set), and the solve's
/// own reading only where every control lands within a cell of that edge. Read as the solve
/// reads, the rollout rides the edge and, between nodes, can land where no control is left
/// (canonical 65²: stuck at 0.17 s, short of the goal).
pub fn vi_rollout_choice(
    problem: &Problem,
    solution: &Solution,
    theta: f32,
    theta_dot: f32,
) -> Option<Choice> {
    vi_choice_read(problem, solution, theta, theta_dot, bilinear_sample)
        .or_else(|| vi_choice(problem, solution, theta, theta_dot))
}

/// [`vi_choice`] with the landings read by `sample`.
fn vi_choice_read(
    problem: &Problem,
    solution: &Solution,
    theta: f32,
    theta_dot: f32,
    sample: fn(&GridParams, &[f32], f32, f32) -> f32,
) -> Option<Choice> {
    let dp = &problem.dp;
    if in_goal(dp, theta, theta_dot) {
        return Some(Choice {
            cost: 0.0,
            theta_ddot: 0.0,
            time: 0.0,
            next: (theta, theta_dot),
            enters_goal: true,
        });
    }
    let bounds = problem.bounds_at(theta, theta_dot);
    if bounds.feasible == 0 {
        return None;
    }
    let mut best: Option<Choice> = None;
    for k in 0..dp.controls {
        let u = control(bounds.lower, bounds.upper, k, dp.controls);
        let grid = &problem.grid_params;
        let (cost, next, enters_goal) = held_stage_cost(grid, dp, theta, theta_dot, u, |x, y| {
            sample(grid, &solution.value, x, y)
        });
        let time = if enters_goal { cost } else { dp.dt };
        if cost < best.map_or(f32::INFINITY, |b| b.cost) {
            best = Some(Choice {
                cost,
                theta_ddot: u,
                time,
                next,
                enters_goal,
            });
        }
    }
    let arc = goal_arc(
        &problem.grid_params,
        dp,
        theta,
        theta_dot,
        bounds.lower,
        bounds.upper,
    );
    if let Some((u, time)) = arc {
        if time < best.map_or(f32::INFINITY, |b| b.cost) {
            best = Some(Choice {
                cost: time,
                theta_ddot: u,
                time,
                next: (dp.goal_theta, dp.goal_theta_dot_lo),
                enters_goal: true,
            });
        }
    }
    best
}

/// Rolls the controller out from `start` until the goal is entered, contact would be lost, or
/// `max_steps` decisions were made.
pub fn rollout(
    start: [f64; 2],
    max_steps: usize,
    choose: impl Fn(f32, f32) -> Option<Choice>,
) -> Rollout {
    let (mut theta, mut v) = (start[0] as f32, start[1] as f32);
    let mut t = 0.0f64;
    let mut samples = Vec::new();
    let sample = |t: f64, theta: f32, v: f32, u: f32| Sample {
        t,
        theta: theta as f64,
        theta_dot: v as f64,
        theta_ddot: u as f64,
    };
    for _ in 0..max_steps {
        let Some(choice) = choose(theta, v).filter(|c| c.cost.is_finite()) else {
            break;
        };
        if !(choice.time == 0.0 && choice.enters_goal) {
            samples.push(sample(t, theta, v, choice.theta_ddot));
            t += choice.time as f64;
            (theta, v) = choice.next;
        }
        if choice.enters_goal {
            samples.push(sample(t, theta, v, f32::NAN));
            return Rollout {
                samples,
                reached_goal: true,
            };
        }
    }
    samples.push(sample(t, theta, v, f32::NAN));
    Rollout {
        samples,
        reached_goal: false,
    }
}

/// The solver's backup at a continuous state, for the solution's method.
pub fn choice(
    problem: &Problem,
    solution: &Solution,
    theta: f32,
    theta_dot: f32,
) -> Option<Choice> {
    match solution.method {
        crate::solver::dp::Method::March => march_choice(problem, solution, theta, theta_dot),
        crate::solver::dp::Method::ValueIteration => vi_choice(problem, solution, theta, theta_dot),
    }
}

/// Controls a sampled-data [`period_choice`] tries, spread evenly over the bounds it is given.
pub const PERIOD_CONTROLS: u32 = 33;

/// The best θ̈ (rad/s²) to hold for a control period of `period` seconds from `(θ, θ̇)`, among
/// [`PERIOD_CONTROLS`] spread over the solve's own cone there, narrowed to `[lower, upper]` (the
/// caller's, which may be another model's: a controller with more room than the solve keeps
/// that room for its corrections): the one that minimises the period plus the solution's value where
/// the held motion lands (bilinear, +inf next to an unreachable node), or the time to the goal
/// where the motion enters it within the period. `None` where every control lands outside the
/// solve's reachable set.
///
/// A controller that holds its command for a period must choose by the period's outcome: the
/// march's own choice ([`choice`]) looks one column ahead (a tenth of a millisecond at the
/// block's top speed), and held for a millisecond its last full push carries the block past the
/// braking curve, where no control is left.
pub fn period_choice(
    problem: &Problem,
    solution: &Solution,
    state: [f64; 2],
    bounds: [f64; 2],
    period: f64,
) -> Option<f64> {
    let dp = crate::solver::cpu::common::DpParams {
        dt: period as f32,
        ..problem.dp
    };
    let (theta, theta_dot) = (state[0] as f32, state[1] as f32);
    let (mut lower, mut upper) = (bounds[0] as f32, bounds[1] as f32);
    let own = problem.bounds_at(theta, theta_dot);
    if own.feasible == 1 && own.lower.max(lower) <= own.upper.min(upper) {
        (lower, upper) = (own.lower.max(lower), own.upper.min(upper));
    }
    let mut best: Option<(f32, f32)> = None;
    for k in 0..PERIOD_CONTROLS {
        let u = control(lower, upper, k, PERIOD_CONTROLS);
        let (cost, _, _) =
            held_stage_cost(&problem.grid_params, &dp, theta, theta_dot, u, |x, y| {
                bilinear_sample(&problem.grid_params, &solution.value, x, y)
            });
        if cost.is_finite() && best.is_none_or(|(c, _)| cost < c) {
            best = Some((cost, u));
        }
    }
    best.map(|(_, u)| u as f64)
}

/// Rolls the solution's feedback controller out from `start`.
pub fn rollout_solution(problem: &Problem, solution: &Solution, start: [f64; 2]) -> Rollout {
    let steps = match solution.method {
        crate::solver::dp::Method::March => 8 * (problem.grid.nt() + problem.grid.nd()),
        crate::solver::dp::Method::ValueIteration => 200_000,
    };
    rollout(start, steps, |theta, v| match solution.method {
        crate::solver::dp::Method::March => march_choice(problem, solution, theta, v),
        crate::solver::dp::Method::ValueIteration => vi_rollout_choice(problem, solution, theta, v),
    })
}

/// V(start) by the controller's own interpolation, where finite (the block's, which knows
/// when its start cannot be left at rest: `model::tipping::problem::start_cost`).
pub fn start_cost_at(problem: &Problem, solution: &Solution, start: [f64; 2]) -> Option<f64> {
    let [a, b] = start;
    choice(problem, solution, a as f32, b as f32)
        .map(|c| c.cost as f64)
        .filter(|c| c.is_finite())
}
