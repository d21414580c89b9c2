//! The exact continuous-time optimum of the tipping problem where it is bang-bang with one
//! switch: full U from the start, full L into the goal corner `(θg, θ̇max_goal)`. No grid: RK4 in
//! time on the f64 model with a 10 µs step. The reference the DP is checked against.

use crate::model::TippingModel;
use crate::scenario::Scenario;

/// The one-switch bang-bang optimum.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BangBang {
    /// Total time, s.
    pub time: f64,
    /// The switch state `(θ rad, θ̇ rad/s)`.
    pub switch: [f64; 2],
}

/// The exact continuous-time bang-bang optimum of a tipping scenario, independent of any grid:
/// full U from the start (RK4 in time, f64 reference model), full L backwards in time from the
/// goal corner `(θg, θ̇max_goal)`, switching where the two curves meet; None if a curve loses contact first or the full-L arc turns back to θ̇ <= 0
/// before the curves meet (the one-switch form does not apply).
pub fn optimum(s: &Scenario) -> Option<BangBang> {
    let model = TippingModel::new(s);
    let dt = 1e-5;
    let rk4 = |x: [f64; 2], sign: f64, upper: bool| -> Option<[f64; 2]> {
        let f = |x: [f64; 2]| -> Option<[f64; 2]> {
            let b = model.bounds(x[0], x[1])?;
            Some([sign * x[1], sign * if upper { b.upper } else { b.lower }])
        };
        let k1 = f(x)?;
        let k2 = f([x[0] + 0.5 * dt * k1[0], x[1] + 0.5 * dt * k1[1]])?;
        let k3 = f([x[0] + 0.5 * dt * k2[0], x[1] + 0.5 * dt * k2[1]])?;
        let k4 = f([x[0] + dt * k3[0], x[1] + dt * k3[1]])?;
        Some([
            x[0] + dt / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x[1] + dt / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        ])
    };
    // Backward from the goal corner: θ decreases, θ̇ increases (L < 0). Record θ̇(θ) and time.
    let mut back = vec![(s.goal.theta_min, s.goal.theta_dot[1], 0.0)];
    let mut x = [s.goal.theta_min, s.goal.theta_dot[1]];
    let mut t = 0.0;
    while x[0] > s.start.state[0] && t < 10.0 {
        match rk4(x, -1.0, false) {
            Some(y) => x = y,
            None => break,
        }
        if x[1] <= 0.0 {
            // The full-L arc into the corner turns back (L > 0 there: the palm cannot slow the
            // block down): no single-switch bang-bang reaches the corner from the left.
            return None;
        }
        t += dt;
        back.push((x[0], x[1], t));
    }
    back.reverse(); // increasing θ
    let curve_at = |theta: f64| -> Option<(f64, f64)> {
        let k = back.partition_point(|p| p.0 < theta);
        if k == 0 || k >= back.len() {
            return None;
        }
        let (a, b) = (back[k - 1], back[k]);
        let f = (theta - a.0) / (b.0 - a.0);
        Some((a.1 + f * (b.1 - a.1), a.2 + f * (b.2 - a.2)))
    };
    let mut x = s.start.state;
    let mut t = 0.0;
    let mut prev: Option<([f64; 2], f64)> = None;
    while t < 10.0 {
        // Past the goal without meeting the braking arc, or falling back: no one-switch plan.
        if x[0] > s.goal.theta_min || (t > 0.0 && x[1] < 0.0) {
            return None;
        }
        if let Some((v_b, t_b)) = curve_at(x[0]) {
            if x[1] >= v_b {
                // Interpolate the crossing between the last two forward steps.
                if let Some((px, pt)) = prev {
                    if let Some((pv_b, pt_b)) = curve_at(px[0]) {
                        let (g0, g1) = (px[1] - pv_b, x[1] - v_b);
                        let f = g0 / (g0 - g1);
                        let theta = px[0] + f * (x[0] - px[0]);
                        let theta_dot = px[1] + f * (x[1] - px[1]);
                        return Some(BangBang {
                            time: pt + f * (t - pt) + pt_b + f * (t_b - pt_b),
                            switch: [theta, theta_dot],
                        });
                    }
                }
                return Some(BangBang {
                    time: t + t_b,
                    switch: x,
                });
            }
        }
        prev = Some((x, t));
        x = rk4(x, 1.0, true)?;
        t += dt;
    }
    None
}
