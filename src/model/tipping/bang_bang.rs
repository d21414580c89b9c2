//! The exact continuous-time optimum of the tipping problem where it is bang-bang with one
//! switch: full U from the start, full L into the goal corner `(θg, θ̇max_goal)`. No grid: the
//! time-optimal plan of [`crate::model::tipping::plan::time_optimal_in`] (RK4 in time on the f64
//! model, [`OPTIMUM_STEPS`]). The reference the DP is checked against.

use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;

/// Steps of the plan behind [`optimum`]. Its duration converges at second order in the step
/// (the switch and the goal's entry are found between steps): measured against
/// [`crate::model::tipping::plan::time_optimal`] (20000 steps, error-checked at half of them),
/// at most 6.4e-8 relative over 30 random scenarios in about 4 ms, where that takes 60 ms
/// (2 cores): the summary's `t_star_s` and every test's reference need no more.
pub const OPTIMUM_STEPS: f64 = 4000.0;

/// The step of the pass that sizes [`OPTIMUM_STEPS`], s.
const OPTIMUM_SIZING_STEP: f64 = 1e-3;

/// The one-switch bang-bang optimum.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BangBang {
    /// Total time, s.
    pub time: f64,
    /// The switch state `(θ rad, θ̇ rad/s)` (where the plan enters the goal, if it needs no
    /// braking).
    pub switch: [f64; 2],
}

/// The exact continuous-time bang-bang optimum of a tipping scenario, independent of any grid;
/// `None` if a curve loses contact before the curves meet or the forward curve passes above the
/// goal (the one-switch form does not apply), and where the start cannot be left at rest
/// ([`TippingModel::start_blocked`]: a curve crawling at θ̈ = 1e-14 is no optimum).
pub fn optimum(s: &Scenario) -> Option<BangBang> {
    let model = TippingModel::new(s);
    if model.start_blocked(s).is_some() {
        return None;
    }
    let (plan, _) =
        crate::model::tipping::plan::time_optimal_in(&model, s, OPTIMUM_STEPS, OPTIMUM_SIZING_STEP)
            .ok()?;
    let end = plan.points.last()?;
    Some(BangBang {
        time: plan.duration(),
        switch: plan.switch.unwrap_or([end.theta, end.theta_dot]),
    })
}
