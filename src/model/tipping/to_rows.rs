//! The block as a problem of rows (`Scenario::to_problem`): its cone, after β is eliminated, is
//! a polygon in `(θ̈, θ̇²)` at each θ, whose edges are rows `a·θ̈ + b·θ̇² + c <= 0`.
//!
//! With `s = α â + β r̂` (`θ̈ = k α`, `â = −ν`) and the box's centre `(0, g) − θ̇² d r̂`, each
//! constraint of the polygon (the palm box's four sides, the two friction lines, the normal-force
//! floor) is linear in `(α, β, x = θ̇²)`: `A α + P β − q1 x − q0 >= 0` with `P = p·r̂`. Eliminating
//! β (Fourier–Motzkin) pairs each constraint with `P_i >= 0` with each one with `P_j <= 0`:
//! `(−P_j)·con_i + P_i·con_j`, a row free of β, which the pair implies, and together the rows
//! are exactly the projection. A pair's row stands in one slot of the table at every stage
//! point; where its signs do not allow it, the slot holds `0 <= 1`. So that a slot is one
//! constraint over each stage interval, the stage points include every θ where some `P`
//! changes sign (the box's `x` sides at `θ + β₀ = π/2`, the friction lines where
//! `tan(θ + β₀) = ±1/μ`): between stage points the rows are then the polygon's own edges, linear
//! in θ to second order in the spacing.

use crate::error::{Error, Result};
use crate::model::rows::{Array, Arrays, RowProblem, MAX_STAGES};
use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;
use glam::DVec2;

/// One constraint `A α + P β − q1 x − q0 >= 0` at a θ.
#[derive(Clone, Copy, Debug)]
struct Constraint {
    alpha: f64,
    beta: f64,
    x: f64,
    constant: f64,
}

/// The polygon's constraints at θ: `h·s >= k` with `s = −α ν + β r̂ + (0, g) − x d r̂ − (0, g)`
/// written on the shifted point, the palm box `|s − c| <= a` with `c = (0, g) − x d r̂`.
fn constraints(model: &TippingModel, theta: f64) -> Vec<Constraint> {
    let frame = model.frame(theta);
    let (r, nu) = (frame.radial, frame.normal);
    let a = model.max_accel;
    let g = DVec2::new(0.0, model.gravity);
    // h·s >= k + h·(x-dependent part): s = −α ν + β r̂ and the box in terms of s.
    // A β coefficient within rounding of zero is zero: at a stage point put where it changes
    // sign, the pairs of both sides are valid there.
    let on = |h: DVec2, k: f64, per_x: f64, at_g: f64| {
        let beta = h.dot(r);
        Constraint {
            alpha: -h.dot(nu),
            beta: if beta.abs() <= 1e-12 * h.length() {
                0.0
            } else {
                beta
            },
            x: per_x,
            constant: k + at_g,
        }
    };
    let d = model.half_diag;
    let mut out = Vec::with_capacity(7);
    // s_x <= c_x + a1, c_x = −x d r_x: −s_x >= x d r_x − a1.
    out.push(on(-DVec2::X, -a.x, d * r.x, 0.0));
    // s_x >= c_x − a1: s_x >= −x d r_x − a1.
    out.push(on(DVec2::X, -a.x, -d * r.x, 0.0));
    // s_y <= c_y + a2, c_y = g − x d r_y: −s_y >= x d r_y − g − a2.
    out.push(on(-DVec2::Y, -a.y, d * r.y, -g.y));
    // s_y >= c_y − a2: s_y >= g − a2 − x d r_y.
    out.push(on(DVec2::Y, -a.y, -d * r.y, g.y));
    for h in model.friction_normals(&frame) {
        out.push(on(h, 0.0, 0.0, 0.0));
    }
    if model.min_normal_accel > 0.0 {
        let h = crate::model::tipping::contact_map(nu, DVec2::Y);
        out.push(on(h, model.min_normal_accel, 0.0, 0.0));
    }
    out
}

/// The rows `[a, b, d, c]` at θ: one slot per unordered pair of constraints, its β-free
/// combination where the signs of `P` allow one, else `0 <= 1`.
fn rows_at(model: &TippingModel, theta: f64) -> Vec<[f64; 4]> {
    let cons = constraints(model, theta);
    let k = model.accel_gain();
    let mut out = Vec::with_capacity(cons.len() * (cons.len() - 1) / 2);
    for i in 0..cons.len() {
        for j in i + 1..cons.len() {
            let (p, q) = if cons[i].beta >= 0.0 && cons[j].beta <= 0.0 {
                (cons[i], cons[j])
            } else if cons[j].beta >= 0.0 && cons[i].beta <= 0.0 {
                (cons[j], cons[i])
            } else {
                out.push([0.0, 0.0, 0.0, -1.0]);
                continue;
            };
            // (−P_q) con_p + P_p con_q >= 0, free of β; as a row `<= 0` in (θ̈ = k α, x).
            let (wp, wq) = (-q.beta, p.beta);
            if wp == 0.0 && wq == 0.0 {
                out.push([0.0, 0.0, 0.0, -1.0]);
                continue;
            }
            let alpha = wp * p.alpha + wq * q.alpha;
            let x = -(wp * p.x + wq * q.x);
            let constant = -(wp * p.constant + wq * q.constant);
            out.push([-alpha / k, -x, 0.0, -constant]);
        }
    }
    out
}

impl Scenario {
    /// The block as a problem of rows over `stages` equal stage points from the start's θ to the
    /// grid's top (and every θ where a row changes, added): the cone of its margins, the start,
    /// the goal and the grid. A speed margin is not a row (its braking bound is another state's)
    /// and is refused.
    pub fn to_problem(&self, stages: usize) -> Result<RowProblem> {
        self.validate()?;
        if self.margin.speed != 0.0 {
            return Err(Error::option(
                "stages",
                stages,
                "a scenario with a speed margin (margin.speed) has no rows: the margin's braking bound is a faster state's; set it to 0",
            ));
        }
        let model = TippingModel::new(self);
        let (theta0, theta1) = (self.start.state[0], self.grid.theta[1]);
        if !(2..=MAX_STAGES - 8).contains(&stages) || theta1 <= theta0 {
            return Err(Error::option(
                "stages",
                stages,
                format!(
                    "must be from 2 to {} stage points over θ from the start {theta0} to the grid's top {theta1} rad",
                    MAX_STAGES - 8
                ),
            ));
        }
        let mut s: Vec<f64> = (0..stages)
            .map(|i| theta0 + (theta1 - theta0) * i as f64 / (stages - 1) as f64)
            .collect();
        s[stages - 1] = theta1;
        // Where a constraint's β coefficient changes sign: θ + β₀ = π/2 (the box's x sides) and
        // tan(θ + β₀) = ±1/μ (the friction lines; h·r̂ = ∓cos + μ sin, M r̂ = r̂).
        let mu = model.friction;
        let phases = [
            std::f64::consts::FRAC_PI_2,
            (1.0 / mu).atan(),
            std::f64::consts::PI - (1.0 / mu).atan(),
        ];
        let spacing = (theta1 - theta0) / (stages - 1) as f64;
        for phase in phases {
            let theta = phase - model.corner_angle;
            if theta > theta0 && theta < theta1 {
                // A crossing within rounding of a stage point is that point.
                if let Some(near) = s.iter_mut().find(|p| (**p - theta).abs() < 1e-9 * spacing) {
                    *near = theta;
                } else {
                    s.push(theta);
                }
            }
        }
        s.sort_by(f64::total_cmp);
        let rows: Vec<Vec<[f64; 4]>> = s.iter().map(|&theta| rows_at(&model, theta)).collect();
        let m = rows[0].len();
        let column = |k: usize| -> Array {
            Array {
                shape: vec![s.len(), m],
                data: rows
                    .iter()
                    .flat_map(|r| r.iter().map(move |row| row[k]))
                    .collect(),
            }
        };
        let g = &self.goal;
        RowProblem::new(
            Arrays {
                s: Array::vector(s.clone()),
                a: column(0),
                b: column(1),
                c: column(3),
                d: Some(column(2)),
                start: Array::vector(self.start.state.to_vec()),
                goal: Array::vector(vec![g.theta_min, g.theta_dot[0], g.theta_dot[1]]),
                sdot_range: Array::vector(self.grid.theta_dot.to_vec()),
                grid: Some(Array::vector(
                    self.grid.size.iter().map(|&n| n as f64).collect(),
                )),
            },
            "the scenario's rows",
        )
    }
}
