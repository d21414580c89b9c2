//! The exact continuous-time optimum of the tipping problem where it is bang-bang with one
//! switch: full U from the start, full L into the goal corner `(θg, θ̇max_goal)`. No grid: the
//! time-optimal plan of [`crate::model::tipping::plan::time_optimal`] (RK4 in time on the f64 model). The
//! reference the DP is checked against.

use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;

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
    let plan = crate::model::tipping::plan::time_optimal(&model, s).ok()?;
    let end = plan.points.last()?;
    Some(BangBang {
        time: plan.duration(),
        switch: plan.switch.unwrap_or([end.theta, end.theta_dot]),
    })
}
