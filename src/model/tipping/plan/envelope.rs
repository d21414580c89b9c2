//! The time-optimal plan where the maximum velocity curve takes part: where the forward curve
//! of [`super::connect`] runs into the infeasible region before it meets the backward curve
//! (a block whose braking bound dips, or a speed margin, caps θ̇ on the way), the plan touches
//! or follows the curve and may switch more than once.
//!
//! The profile is the least of two envelopes over θ in `x = θ̇²` (`dx/dθ = 2θ̈`): `R(θ)`, the
//! greatest `x` reachable from the start (full U, held down at the maximum velocity curve where
//! the cone closes), and `C(θ)`, the greatest from which the goal corner can still be reached
//! (full L backwards from it, held down at the same curve). A profile is feasible where its
//! slope stays in the cone; the pointwise maximum of two feasible profiles is feasible and a
//! faster profile takes less time (`T = ∫ dθ / θ̇`), so the optimum is the greatest feasible
//! profile, `min(R, C)` (the argument of `model::rows::plan`, whose problems are rows; here the
//! cone is the f64 model's own). Each envelope is stepped by RK4 over equal steps of θ, every
//! stage held at the curve; switches between U and L are found inside their step by bisection.

use super::{CurveFailure, Integration, Plan, PlanKind, PlanPoint};
use crate::model::tipping::scenario::Scenario;
use crate::model::{Bounds, TippingModel};

/// Equal steps of θ from the start to the goal.
pub const ENVELOPE_STEPS: usize = 20_000;
/// Halvings of a step at most.
const MAX_DEPTH: u32 = 12;
/// Step doubling's tolerance on `x = θ̇²`, relative to `1 + x`.
const STEP_TOLERANCE: f64 = 1e-12;
/// A step whose θ̈ changes by more than this share of `1 + |θ̈|` gets samples inside it.
const SAMPLE_CHANGE: f64 = 0.01;
/// The most samples added inside one step.
const MAX_INNER_SAMPLES: usize = 64;

/// Which edge of the cone a stretch of the profile follows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Edge {
    /// Full U: the envelope reachable from the start.
    Upper,
    /// Full L: the envelope from which the goal is reached.
    Lower,
    /// On the maximum velocity curve.
    Limit,
}

/// The block's cone in `(θ, x = θ̇²)` for `θ̇ >= 0`, with the maximum velocity curve.
struct Envelopes<'a> {
    model: &'a TippingModel,
    /// The greatest `x` looked at: the grid's top speed, squared.
    top: f64,
}

impl Envelopes<'_> {
    fn bounds(&self, theta: f64, x: f64) -> Option<Bounds> {
        self.model.bounds(theta, x.max(0.0).sqrt())
    }

    /// `x` held down to the maximum velocity curve at `theta`, with the cone there: `x` itself
    /// where it is inside, else the greatest inside state below it (bisection from rest, whose
    /// state must be inside; the feasible `x` at one θ is an interval, the polygon's centre
    /// moving linearly in `x`).
    fn held(&self, theta: f64, x: f64) -> Option<(f64, Bounds)> {
        let x = x.clamp(0.0, self.top);
        if let Some(b) = self.bounds(theta, x) {
            return Some((x, b));
        }
        let (mut lo, mut hi) = (0.0, x);
        let mut inside = self.bounds(theta, 0.0)?;
        for _ in 0..64 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            match self.bounds(theta, mid) {
                Some(b) => (lo, inside) = (mid, b),
                None => hi = mid,
            }
        }
        Some((lo, inside))
    }

    /// `dx/dθ = 2θ̈` on `edge` at the held state.
    fn slope(&self, theta: f64, x: f64, edge: Edge) -> Option<f64> {
        let (_, b) = self.held(theta, x)?;
        Some(
            2.0 * if edge == Edge::Upper {
                b.upper
            } else {
                b.lower
            },
        )
    }

    /// A step of `h` (negative: backwards) on `edge` by RK4 with step doubling: one step against
    /// two half steps, halved until they agree to [`STEP_TOLERANCE`] (at most [`MAX_DEPTH`]
    /// times). A speed margin's braking bound rises steeply where the faster block nears its
    /// own maximum velocity curve (by hundreds of rad/s² within a step of 1e-4 rad).
    fn step(&self, theta: f64, x: f64, h: f64, edge: Edge) -> Option<f64> {
        self.step_within(theta, x, h, edge, 0)
    }

    fn step_within(&self, theta: f64, x: f64, h: f64, edge: Edge, depth: u32) -> Option<f64> {
        let whole = self.rk4(theta, x, h, edge)?;
        let half = self.rk4(theta, x, h / 2.0, edge)?;
        let halves = self.rk4(theta + h / 2.0, half, h / 2.0, edge)?;
        if (whole - halves).abs() <= STEP_TOLERANCE * (1.0 + halves.abs()) || depth >= MAX_DEPTH {
            return Some(halves);
        }
        let mid = self.step_within(theta, x, h / 2.0, edge, depth + 1)?;
        self.step_within(theta + h / 2.0, mid, h / 2.0, edge, depth + 1)
    }

    /// One RK4 step of `h` (negative: backwards) on `edge`, every stage held; the end held too.
    /// `None` where a stage has no state (rest itself outside the cone) or `x` falls below rest.
    fn rk4(&self, theta: f64, x: f64, h: f64, edge: Edge) -> Option<f64> {
        let k1 = self.slope(theta, x, edge)?;
        let k2 = self.slope(theta + h / 2.0, x + h / 2.0 * k1, edge)?;
        let k3 = self.slope(theta + h / 2.0, x + h / 2.0 * k2, edge)?;
        let k4 = self.slope(theta + h, x + h * k3, edge)?;
        let y = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        if y < 0.0 {
            return None;
        }
        self.held(theta + h, y).map(|(y, _)| y)
    }

    /// The envelope from `x0` at `thetas[0]` along `thetas` on `edge`: NaN from where no state
    /// is left.
    fn envelope(&self, thetas: &[f64], x0: f64, edge: Edge) -> Vec<f64> {
        let mut out = vec![f64::NAN; thetas.len()];
        let Some((mut x, _)) = self.held(thetas[0], x0) else {
            return out;
        };
        out[0] = x;
        for q in 1..thetas.len() {
            match self.step(thetas[q - 1], x, thetas[q] - thetas[q - 1], edge) {
                Some(y) => x = y,
                None => return out,
            }
            out[q] = x;
        }
        out
    }

    /// The edge a profile state follows: the limit where a state a little faster is outside
    /// the cone, else the lower of the two envelopes.
    fn edge_at(&self, theta: f64, x: f64, reach: f64, control: f64) -> Edge {
        if self.bounds(theta, x * (1.0 + 1e-9) + 1e-12).is_none() {
            Edge::Limit
        } else if reach <= control {
            Edge::Upper
        } else {
            Edge::Lower
        }
    }

    /// θ̈ on `edge` at a state inside the cone (the limit's is set from its chords).
    fn theta_ddot(&self, theta: f64, x: f64, edge: Edge) -> f64 {
        let b = self.held(theta, x).map_or(
            Bounds {
                lower: 0.0,
                upper: 0.0,
            },
            |(_, b)| b,
        );
        match edge {
            Edge::Upper => b.upper,
            Edge::Lower => b.lower,
            Edge::Limit => 0.0f64.clamp(b.lower, b.upper),
        }
    }
}

/// `states` with samples added inside each step on U or L whose θ̈ changes by more than
/// [`SAMPLE_CHANGE`] (the palm is interpolated between samples, so θ̈ must be nearly linear
/// between them): R stepped forward from the step's start, or C backward from its end.
fn with_inner_samples(env: &Envelopes, states: Vec<(f64, f64, Edge)>) -> Vec<(f64, f64, Edge)> {
    let mut out = Vec::with_capacity(states.len() + 64);
    for k in 0..states.len() {
        let (theta_b, x_b, edge) = states[k];
        if let Some(&(theta_a, x_a, edge_a)) = k.checked_sub(1).map(|j| &states[j]) {
            let (u_a, u_b) = (
                env.theta_ddot(theta_a, x_a, edge),
                env.theta_ddot(theta_b, x_b, edge),
            );
            let change = (u_b - u_a).abs() / (SAMPLE_CHANGE * (1.0 + u_a.abs().max(u_b.abs())));
            if edge_a == edge && edge != Edge::Limit && theta_b > theta_a && change > 1.0 {
                let pieces = (change.ceil() as usize).min(MAX_INNER_SAMPLES);
                for p in 1..pieces {
                    let theta = theta_a + (theta_b - theta_a) * p as f64 / pieces as f64;
                    let x = match edge {
                        Edge::Upper => env.step(theta_a, x_a, theta - theta_a, edge),
                        _ => env.step(theta_b, x_b, theta - theta_b, edge),
                    };
                    if let Some(x) = x {
                        out.push((theta, x, edge));
                    }
                }
            }
        }
        out.push((theta_b, x_b, edge));
    }
    out
}

/// A profile's samples, where it first switches to L, and the envelopes R and C as curves
/// `(θ, θ̇)` (C from the goal back).
type Profile = (Vec<PlanPoint>, Option<[f64; 2]>, [Vec<[f64; 2]>; 2]);

/// One profile over `steps` equal steps of θ: its samples and where it first switches from U
/// to L; `None` where the start cannot reach the goal along the envelopes.
fn profile(model: &TippingModel, s: &Scenario, steps: usize) -> Option<Profile> {
    let [theta0, v0] = s.start.state;
    let (theta_goal, [lo, hi]) = (s.goal.theta_min, s.goal.theta_dot);
    if v0 < 0.0 || hi < 0.0 || theta_goal <= theta0 {
        return None;
    }
    let top = s.grid.theta_dot[0].abs().max(s.grid.theta_dot[1].abs());
    let env = Envelopes {
        model,
        top: top * top,
    };
    let h = (theta_goal - theta0) / steps as f64;
    let thetas: Vec<f64> = (0..=steps)
        .map(|k| {
            if k == steps {
                theta_goal
            } else {
                theta0 + k as f64 * h
            }
        })
        .collect();
    let reversed: Vec<f64> = thetas.iter().rev().copied().collect();
    let (reach, mut control) = rayon::join(
        || env.envelope(&thetas, v0 * v0, Edge::Upper),
        || env.envelope(&reversed, hi * hi, Edge::Lower),
    );
    control.reverse();
    let n = thetas.len();
    // The start controllable, the goal's least speed reached, and no rest on the way.
    let controllable = control[0] >= v0 * v0 * (1.0 - 1e-12);
    let arrives = reach[n - 1] >= lo * lo * (1.0 - 1e-12);
    let x: Vec<f64> = (0..n).map(|q| reach[q].min(control[q])).collect();
    let lost =
        |q: usize| reach[q].is_nan() || control[q].is_nan() || (q > 0 && q < n - 1 && x[q] <= 0.0);
    if !controllable || !arrives || (0..n).any(lost) {
        return None;
    }
    let edges: Vec<Edge> = (0..n)
        .map(|q| env.edge_at(thetas[q], x[q], reach[q], control[q]))
        .collect();
    // Samples `(θ, x, edge)`, two where the edge changes inside a step (one with each edge),
    // found by bisection on the edge of the profile there: R forward from the step's start, C
    // backward from its end.
    let mut states: Vec<(f64, f64, Edge)> = Vec::with_capacity(n + 16);
    let mut switch = None;
    for q in 0..n {
        if q > 0 && edges[q - 1] != edges[q] {
            let (a, b) = (thetas[q - 1], thetas[q]);
            let at = |theta: f64| -> Option<(Edge, f64)> {
                let r = env.step(a, reach[q - 1], theta - a, Edge::Upper)?;
                let c = env.step(b, control[q], theta - b, Edge::Lower)?;
                let x = r.min(c);
                Some((env.edge_at(theta, x, r, c), x))
            };
            let (mut lo, mut hi) = (a, b);
            for _ in 0..52 {
                let mid = 0.5 * (lo + hi);
                match at(mid) {
                    Some((edge, _)) if edge == edges[q - 1] => lo = mid,
                    _ => hi = mid,
                }
            }
            if let Some((edge, xs)) = at(hi).filter(|_| hi > a && hi < b) {
                states.push((hi, xs, edges[q - 1]));
                states.push((hi, xs, edge));
                if edges[q - 1] != Edge::Lower && edge == Edge::Lower {
                    switch.get_or_insert([hi, xs.sqrt()]);
                }
            }
        }
        states.push((thetas[q], x[q], edges[q]));
    }
    let states = with_inner_samples(&env, states);
    // θ̈ of each sample: its edge's; on the limit the chord to the next sample's state, kept in
    // the cone without the speed margin (a chord along the margin's own curve is what the block
    // does there). Where the edge changes at a sample it is doubled, arriving with the step
    // before's θ̈ (the plan's θ̈ jumps there, and the palm is interpolated between samples).
    // The times: each step's `∫ dθ / θ̇` over the cubic of `θ̇²` through its ends and slopes
    // (`model::rows::plan::step_time`, exact at a start from rest; the trapezoid in θ̇,
    // `2Δθ / (θ̇a + θ̇b)`, was 6e-4 s short on a block that leaves rest with U = 0.048 rad/s²
    // rising by 1700 rad/s² per rad).
    let chord = |(theta, xs): (f64, f64), (theta_b, x_b): (f64, f64)| {
        let slope = (x_b - xs) / (2.0 * (theta_b - theta));
        model
            .limit_bounds(theta, xs.sqrt())
            .map_or(slope, |b| slope.clamp(b.lower, b.upper))
    };
    let theta_ddot = |k: usize| {
        let (theta, xs, edge) = states[k];
        let next = states[k + 1..].iter().find(|p| p.0 > theta);
        let previous = states[..k].iter().rev().find(|p| p.0 < theta);
        let arriving = states.get(k + 1).is_some_and(|p| p.0 == theta);
        match (edge, next, previous) {
            // The first of a doubled sample arrives on the chord before it.
            (Edge::Limit, _, Some(&(theta_a, x_a, _))) if arriving => {
                chord((theta_a, x_a), (theta, xs))
            }
            (Edge::Limit, Some(&(theta_b, x_b, _)), _) => chord((theta, xs), (theta_b, x_b)),
            _ => env.theta_ddot(theta, xs, edge),
        }
    };
    let mut points: Vec<PlanPoint> = Vec::with_capacity(states.len() + 16);
    let mut t = 0.0;
    for (k, &(theta, xs, edge)) in states.iter().enumerate() {
        let theta_dot = xs.sqrt();
        let before = k.checked_sub(1).map(|j| states[j]);
        // θ̈ with which the step before arrives here (its own edge's).
        let arriving = before.map_or(0.0, |(theta_a, x_a, edge_a)| match edge_a {
            Edge::Limit => chord((theta_a, x_a), (theta, xs)),
            _ => env.theta_ddot(theta, xs, edge_a),
        });
        if let Some(prev) = points.last() {
            if theta > prev.theta {
                let (h, x_a) = (theta - prev.theta, prev.theta_dot * prev.theta_dot);
                t += crate::model::rows::plan::step_time(h, x_a, xs, prev.theta_ddot, arriving);
            }
        }
        if before.is_some_and(|b| b.2 != edge && b.0 < theta) {
            points.push(PlanPoint {
                t,
                theta,
                theta_dot,
                theta_ddot: arriving,
            });
        }
        points.push(PlanPoint {
            t,
            theta,
            theta_dot,
            theta_ddot: theta_ddot(k),
        });
    }
    let curve = |values: &[f64], order: &mut dyn Iterator<Item = usize>| -> Vec<[f64; 2]> {
        order
            .filter(|&q| values[q].is_finite())
            .map(|q| [thetas[q], values[q].sqrt()])
            .collect()
    };
    let forward = curve(&reach, &mut (0..n));
    let backward = curve(&control, &mut (0..n).rev());
    Some((points, switch, [forward, backward]))
}

/// Steps of [`optimum`]: the envelopes converge at second order, 2e-5 relative at this count.
pub const OPTIMUM_STEPS: usize = 4000;

/// The optimum's duration by the envelopes ([`OPTIMUM_STEPS`]), for a scenario whose start can
/// be left; `None` where they find no plan.
pub fn optimum(s: &Scenario) -> Option<f64> {
    let model = TippingModel::new(s);
    if model.start_blocked(s).is_some() {
        return None;
    }
    profile(&model, s, OPTIMUM_STEPS).and_then(|(points, _, _)| points.last().map(|p| p.t))
}

/// The time-optimal plan by the envelopes ([`ENVELOPE_STEPS`]), its error measured against
/// twice the steps; `failure` (the curves' own) where the envelopes find no plan either.
pub fn time_optimal(
    model: &TippingModel,
    s: &Scenario,
    failure: CurveFailure,
) -> Result<Plan, CurveFailure> {
    let (points, switch, [forward_curve, backward_curve]) =
        profile(model, s, ENVELOPE_STEPS).ok_or(failure.clone())?;
    let fine = profile(model, s, 2 * ENVELOPE_STEPS).ok_or(failure)?.0;
    let duration = points.last().map_or(0.0, |p| p.t);
    let fine_duration = fine.last().map_or(0.0, |p| p.t);
    Ok(Plan {
        step: duration / ENVELOPE_STEPS as f64,
        points,
        switch,
        kind: PlanKind::TimeOptimal,
        forward_curve,
        backward_curve,
        cruise_step: 0.0,
        integration_error_s: (fine_duration - duration).abs(),
        integration: Integration::Envelopes,
    })
}
