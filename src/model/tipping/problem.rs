//! The block as a phase-plane problem for the solver: its [`ConeModel`] (the cone clip's
//! constants), its grid and goal from the scenario, and V(start) where the block can leave it.

use crate::error::Result;
use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;
use crate::solver::cone::{ConeField, ConeModel};
use crate::solver::cpu::common::{ConeParams, DpParams, MODEL_TIPPING};
use crate::solver::dp::{Problem, Solution};
use crate::solver::grid::{Axis, Grid};

impl ConeModel for TippingModel {
    fn cone_params(&self) -> ConeParams {
        ConeParams {
            friction: self.friction as f32,
            gravity: self.gravity as f32,
            accel_x: self.max_accel.x as f32,
            accel_y: self.max_accel.y as f32,
            half_diag: self.half_diag as f32,
            accel_gain: self.accel_gain() as f32,
            min_normal: self.min_normal_accel as f32,
            speed_margin: self.speed_margin as f32,
            model: MODEL_TIPPING,
            ..Default::default()
        }
    }

    /// The corner angle β₀: the table holds the radial direction `r̂(θ)` of [`TippingModel::frame`].
    fn radial_offset(&self) -> f64 {
        self.corner_angle
    }
}

impl Grid {
    /// The grid a scenario asks for.
    pub fn new(scenario: &Scenario) -> Self {
        let g = &scenario.grid;
        Grid {
            theta: Axis {
                min: g.theta[0],
                max: g.theta[1],
                n: g.size[0],
            },
            theta_dot: Axis {
                min: g.theta_dot[0],
                max: g.theta_dot[1],
                n: g.size[1],
            },
        }
    }
}

/// The goal and control settings of a scenario.
pub fn dp_params(scenario: &Scenario) -> DpParams {
    DpParams {
        goal_theta: scenario.goal.theta_min as f32,
        goal_theta_dot_lo: scenario.goal.theta_dot[0] as f32,
        goal_theta_dot_hi: scenario.goal.theta_dot[1] as f32,
        dt: 0.0,
        controls: scenario.dp.controls as u32,
        ..Default::default()
    }
}

impl Problem {
    /// The tipping problem of a scenario over its cone field (copied; see [`Problem::tipping_owned`]).
    pub fn tipping(
        scenario: &Scenario,
        model: &TippingModel,
        field: &ConeField,
    ) -> Result<Problem> {
        Self::tipping_owned(scenario, model, field.clone()).map(|(problem, _)| problem)
    }

    /// [`Problem::tipping`], consuming the field so its row-major bounds are freed as soon as
    /// they are transposed; returns the feasibility flags (row-major) with the problem.
    pub fn tipping_owned(
        scenario: &Scenario,
        model: &TippingModel,
        field: ConeField,
    ) -> Result<(Problem, Vec<u8>)> {
        Problem::of_model(model, dp_params(scenario), field)
    }
}

/// V(start) by the controller's own interpolation, where finite, and None where the start
/// cannot be left at rest ([`TippingModel::start_blocked`]): whatever the grid's interpolation
/// or a curve crawling at θ̈ = 1e-14 makes of an equilibrium, the block does not tip from it.
pub fn start_cost(problem: &Problem, solution: &Solution, scenario: &Scenario) -> Option<f64> {
    if TippingModel::new(scenario)
        .start_blocked(scenario)
        .is_some()
    {
        return None;
    }
    crate::solver::rollout::start_cost_at(problem, solution, scenario.start.state)
}
