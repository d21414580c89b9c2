//! Plans of a given duration (the search between the optimum and the slowest plan rolling
//! contact allows), and a plan from a feedback controller.

use super::*;

/// Why no plan of the asked-for duration exists.
#[derive(Clone, Debug, PartialEq)]
pub enum DurationError {
    /// Below the optimum T* (s).
    BelowOptimum {
        /// T*, s.
        optimum: f64,
    },
    /// No cruise speed gives it while keeping rolling contact.
    BeyondReach {
        /// The longest duration found, s.
        longest: f64,
        /// Why slower plans fail.
        reason: String,
    },
    /// The time-optimal curves themselves fail.
    NoOptimum(CurveFailure),
}

impl std::fmt::Display for DurationError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            DurationError::BelowOptimum { optimum } => write!(
                f,
                "must be at least the time-optimal duration T* = {optimum:.6} s"
            ),
            DurationError::BeyondReach { longest, reason } => write!(
                f,
                "is beyond what rolling contact allows here: the longest plan found takes {longest:.6} s ({reason})"
            ),
            DurationError::NoOptimum(e) => write!(f, "has no plan: {e}"),
        }
    }
}

/// The plan that takes exactly `duration` seconds (to a bisection tolerance of 1e-10 relative).
pub fn with_duration(
    model: &TippingModel,
    s: &Scenario,
    duration: f64,
) -> Result<Plan, DurationError> {
    let optimum = time_optimal(model, s);
    let (t_star, top) = match &optimum {
        Ok(p) => {
            if duration < p.duration() - 10.0 * p.integration_error_s.max(1e-12) {
                return Err(DurationError::BelowOptimum {
                    optimum: p.duration(),
                });
            }
            // The optimum's top speed: any cap at or above it changes nothing.
            let top = p.points.iter().map(|q| q.theta_dot).fold(0.0f64, f64::max);
            (p.duration(), top)
        }
        // Without a one-switch optimum, capped plans may still exist below the grid's top speed.
        Err(_) => (0.0, s.grid.theta_dot[1]),
    };
    // Accelerating and braking take about as long as in the optimum: resolve them as finely.
    let cruise = (duration / STEPS_PER_PLAN).clamp(1e-7, 1e-3);
    let turn = match &optimum {
        Ok(p) => p.step,
        Err(_) => cruise,
    }
    .min(cruise)
    .min(MAX_TURN_STEP);
    let steps = Steps { turn, cruise };
    let t_max = 1.5 * duration + 0.01;
    let back = backward_curve(model, s, steps.turn, t_max);
    let attempt = |cap: f64| match &back {
        Ok(back) => connect_to(model, s, ForwardRule::Upper, cap, steps, t_max, back),
        Err(e) => Err(e.clone()),
    };
    // Bisection on the cap: too slow (or stopping) counts as longer than asked; a failure
    // (contact lost, no cruise) as a cap too high.
    let (mut lo, mut hi) = (0.0, top);
    let mut best: Option<Plan> = None;
    let mut longest = t_star;
    let mut last_failure: Option<CurveFailure> = None;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        match attempt(mid) {
            Ok(plan) => {
                let d = plan.duration();
                let close = (d - duration).abs() <= 1e-10 * duration;
                if d > duration {
                    lo = mid;
                } else {
                    hi = mid;
                    longest = longest.max(d);
                }
                let better = best
                    .as_ref()
                    .is_none_or(|b| (b.duration() - duration).abs() > (d - duration).abs());
                if better {
                    best = Some(plan);
                }
                if close {
                    break;
                }
            }
            Err(CurveFailure::TooSlow) => lo = mid,
            Err(e) => {
                hi = mid;
                last_failure = Some(e);
            }
        }
        if hi - lo <= 1e-15 * top {
            break;
        }
    }
    let mut plan = best
        .filter(|b| (b.duration() - duration).abs() <= 1e-6 * duration)
        .ok_or_else(|| match (&optimum, last_failure) {
            (Err(e), _) if longest == 0.0 => DurationError::NoOptimum(e.clone()),
            (_, failure) => DurationError::BeyondReach {
                longest,
                reason: failure.map_or("no cruise speed gives that duration".into(), |e| {
                    e.to_string()
                }),
            },
        })?;
    if let PlanKind::FixedDuration { cruise_speed } = plan.kind {
        if let Ok(fine) = connect(model, s, cruise_speed, steps.halved(), t_max) {
            plan.integration_error_s = (fine.duration() - plan.duration()).abs();
        }
    }
    Ok(plan)
}

/// A controller as a plan (the DP's, for when the curves fail): every `h` seconds the
/// controller's θ̈ at the time and state (`choose(t, θ, θ̇)`, or the previous one where it has
/// none) is held,
/// clipped into `[L, U]` along the step
/// as the state moves (so every sample's θ̈ is feasible where it is), and integrated by RK4. Each
/// step is two samples; consecutive steps share a time. `Err` names where the controller gives
/// out.
pub fn from_controller(
    model: &TippingModel,
    s: &Scenario,
    h: f64,
    t_max: f64,
    choose: impl Fn(f64, f64, f64) -> Option<f64>,
) -> Result<Plan, String> {
    let (theta_goal, [v_lo, v_hi]) = (s.goal.theta_min, s.goal.theta_dot);
    let in_goal = |x: [f64; 2]| x[0] >= theta_goal && x[1] >= v_lo && x[1] <= v_hi;
    let at = |x: [f64; 2]| format!("(θ, θ̇) = ({:.4}, {:.4})", x[0], x[1]);
    let mut x = s.start.state;
    let mut t = 0.0;
    let mut points = Vec::new();
    let mut last: Option<f64> = None;
    while !in_goal(x) {
        if t > t_max {
            return Err(format!(
                "the DP controller does not reach the goal within {t_max} s"
            ));
        }
        // Between the DP's nodes the state can graze the edge of its reachable set, where the
        // controller has no finite choice: keep the last control there (clipped as always).
        let held = choose(t, x[0], x[1])
            .or(last)
            .ok_or_else(|| format!("the DP controller has no control at {}", at(x)))?;
        last = Some(held);
        let leaves = || {
            format!(
                "the DP controller leaves the feasible region near {}",
                at(x)
            )
        };
        // The held control, or full braking where it would leave the feasible region (at the
        // fast edge of the region the cone closes, and only slowing down stays inside).
        let (brake, mut y) = [false, true]
            .into_iter()
            .find_map(|brake| {
                let field = move |l: f64, u: f64, _v: f64| if brake { l } else { held.clamp(l, u) };
                rk4_step(model, x, h, 1.0, &field).map(|y| (brake, y))
            })
            .ok_or_else(leaves)?;
        let field = move |l: f64, u: f64, _v: f64| if brake { l } else { held.clamp(l, u) };
        let mut dt = h;
        if x[0] < theta_goal && y[0] >= theta_goal {
            // Crossing θg: land on it (one secant step) if the speed there is a goal speed;
            // otherwise carry on braking past θg.
            let f = (theta_goal - x[0]) / (y[0] - x[0]);
            let z = rk4_step(model, x, f * h, 1.0, &field).ok_or_else(leaves)?;
            if in_goal([theta_goal, z[1]]) {
                dt = f * h;
                y = [theta_goal, z[1]];
            }
        }
        if y[0] > s.grid.theta[1] {
            return Err(format!(
                "the DP controller runs past θ = {} rad without entering the goal",
                s.grid.theta[1]
            ));
        }
        let u_at = |x: [f64; 2]| field_at(model, x, &field).ok_or_else(leaves);
        points.push(PlanPoint {
            t,
            theta: x[0],
            theta_dot: x[1],
            theta_ddot: u_at(x)?,
        });
        t += dt;
        points.push(PlanPoint {
            t,
            theta: y[0],
            theta_dot: y[1],
            theta_ddot: u_at(y)?,
        });
        x = y;
    }
    let curve: Vec<[f64; 2]> = points.iter().map(|p| [p.theta, p.theta_dot]).collect();
    Ok(Plan {
        points,
        switch: None,
        kind: PlanKind::DpRollout,
        forward_curve: curve,
        backward_curve: Vec::new(),
        step: h,
        cruise_step: h,
        integration_error_s: 0.0,
        integration: super::Integration::Time,
    })
}
