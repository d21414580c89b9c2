//! The f64 reference model against an independent computation: the raw rigid-body equations
//! (Newton, Euler about the centre of mass, rolling kinematics) solved as a 5×5 linear system,
//! then a linear program over the palm acceleration by vertex enumeration in q̈-space. Neither
//! the closed form of the contact constraint of docs/model.md (section 3) nor the polygon clipping of the model is used here.

use glam::DVec2;
use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use rand::Rng;
use std::f64::consts::FRAC_PI_2;

mod common;
use common::random_scenario;

/// Scenario constants for the independent computation.
struct Raw {
    l: f64,
    w: f64,
    m: f64,
    mu: f64,
    g: f64,
    a: [f64; 2],
}

impl Raw {
    fn new(s: &Scenario) -> Raw {
        Raw {
            l: s.block.length,
            w: s.block.width,
            m: s.block.mass,
            mu: s.contact.friction,
            g: s.world.gravity,
            a: s.palm.max_accel,
        }
    }

    /// Pivot-to-centre vector r(θ) and its left normal n(θ), from the block's corners.
    fn geometry(&self, theta: f64) -> (DVec2, DVec2) {
        // Pivot at the corner that touches the palm; the centre is half a length along the body's
        // x axis and half a width along its y axis.
        let body_x = DVec2::new(theta.cos(), theta.sin());
        let body_y = DVec2::new(-theta.sin(), theta.cos());
        let r = 0.5 * self.l * body_x + 0.5 * self.w * body_y;
        (r, DVec2::new(-r.y, r.x))
    }

    /// Solves the rigid-body equations for θ̈ and f/m at palm acceleration q̈.
    fn dynamics(&self, theta: f64, theta_dot: f64, qdd: DVec2) -> (f64, DVec2) {
        let (r, n) = self.geometry(theta);
        let inertia = self.m * (self.l * self.l + self.w * self.w) / 12.0;
        // Unknowns [c̈x, c̈y, θ̈, fx, fy].
        let mut a = [
            [self.m, 0.0, 0.0, -1.0, 0.0, 0.0],
            [0.0, self.m, 0.0, 0.0, -1.0, -self.m * self.g],
            [0.0, 0.0, inertia, -r.y, r.x, 0.0],
            [
                1.0,
                0.0,
                -n.x,
                0.0,
                0.0,
                qdd.x - theta_dot * theta_dot * r.x,
            ],
            [
                0.0,
                1.0,
                -n.y,
                0.0,
                0.0,
                qdd.y - theta_dot * theta_dot * r.y,
            ],
        ];
        let x = gauss(&mut a);
        (x[2], DVec2::new(x[3], x[4]) / self.m)
    }

    /// `[L, U]` by vertex enumeration of the LP over q̈, or None if infeasible.
    fn bounds(&self, theta: f64, theta_dot: f64) -> Option<(f64, f64)> {
        // Affine maps q̈ -> θ̈ and q̈ -> f/m, read off three solves.
        let (t0, f0) = self.dynamics(theta, theta_dot, DVec2::ZERO);
        let (tx, fx) = self.dynamics(theta, theta_dot, DVec2::X);
        let (ty, fy) = self.dynamics(theta, theta_dot, DVec2::Y);
        let (gt, gfx, gfy) = (
            DVec2::new(tx - t0, ty - t0),
            DVec2::new(fx.x - f0.x, fy.x - f0.x),
            DVec2::new(fx.y - f0.y, fy.y - f0.y),
        );
        // Constraints c·q̈ >= k.
        let mut cons: Vec<(DVec2, f64)> = vec![
            (DVec2::X, -self.a[0]),
            (-DVec2::X, -self.a[0]),
            (DVec2::Y, -self.a[1]),
            (-DVec2::Y, -self.a[1]),
        ];
        // μ fy − fx >= 0 and μ fy + fx >= 0.
        cons.push((self.mu * gfy - gfx, -(self.mu * f0.y - f0.x)));
        cons.push((self.mu * gfy + gfx, -(self.mu * f0.y + f0.x)));
        let mut best: Option<(f64, f64)> = None;
        for p in 0..cons.len() {
            for q in p + 1..cons.len() {
                let (c1, k1) = cons[p];
                let (c2, k2) = cons[q];
                let det = c1.x * c2.y - c1.y * c2.x;
                if det.abs() < 1e-12 * c1.length() * c2.length() {
                    continue;
                }
                let v = DVec2::new(k1 * c2.y - k2 * c1.y, c1.x * k2 - c2.x * k1) / det;
                let scale = 1.0 + v.length();
                if cons
                    .iter()
                    .all(|&(c, k)| c.dot(v) - k >= -1e-10 * scale * c.length().max(1.0))
                {
                    let val = t0 + gt.dot(v);
                    best = Some(match best {
                        None => (val, val),
                        Some((lo, hi)) => (lo.min(val), hi.max(val)),
                    });
                }
            }
        }
        best
    }
}

fn gauss(a: &mut [[f64; 6]; 5]) -> [f64; 5] {
    for col in 0..5 {
        let piv = (col..5)
            .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
            .unwrap();
        a.swap(col, piv);
        for row in 0..5 {
            if row != col {
                let f = a[row][col] / a[col][col];
                let pivot_row = a[col];
                for (x, p) in a[row].iter_mut().zip(pivot_row).skip(col) {
                    *x -= f * p;
                }
            }
        }
    }
    std::array::from_fn(|i| a[i][5] / a[i][i])
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn canonical_rest_matches_the_linear_program_values() {
    let model = TippingModel::new(&Scenario::default());
    let b = model.bounds(0.0, 0.0).unwrap();
    // Values of the issue, computed there by a linear program over s; 1e-6 relative.
    assert!(
        (b.lower - -237.2476).abs() <= 1e-6 * 237.2476,
        "L = {}",
        b.lower
    );
    assert!(
        (b.upper - 61.22449).abs() <= 1e-6 * 61.22449,
        "U = {}",
        b.upper
    );
    let raw = Raw::new(&Scenario::default()).bounds(0.0, 0.0).unwrap();
    assert!(
        close(b.lower, raw.0, 1e-9) && close(b.upper, raw.1, 1e-9),
        "{raw:?}"
    );
}

fn check_states(scenario: &Scenario, states: &[(f64, f64)]) -> (usize, usize) {
    let model = TippingModel::new(scenario);
    let raw = Raw::new(scenario);
    let (mut feasible, mut infeasible) = (0, 0);
    for &(theta, theta_dot) in states {
        match (model.bounds(theta, theta_dot), raw.bounds(theta, theta_dot)) {
            (Some(b), Some((lo, hi))) => {
                feasible += 1;
                assert!(
                    close(b.lower, lo, 1e-8) && close(b.upper, hi, 1e-8),
                    "({theta}, {theta_dot}): model [{}, {}], LP [{lo}, {hi}]",
                    b.lower,
                    b.upper
                );
            }
            (None, None) => infeasible += 1,
            (m, r) => panic!("({theta}, {theta_dot}): feasibility differs: model {m:?}, LP {r:?}"),
        }
    }
    (feasible, infeasible)
}

#[test]
fn reference_matches_the_linear_program_over_the_plane() {
    let scenario = Scenario::default();
    let model = TippingModel::new(&scenario);
    let mut states = Vec::new();
    for a in 0..=40 {
        for b in 0..=40 {
            states.push((
                a as f64 / 40.0 * FRAC_PI_2,
                -20.0 + b as f64 + 0.013 * a as f64,
            ));
        }
    }
    // Near θ + β = π/2: the centre of mass straight above the pivot.
    let upright = FRAC_PI_2 - model.corner_angle;
    for d in [-1e-3, -1e-6, 0.0, 1e-6, 1e-3] {
        for theta_dot in [-15.0, -3.0, 0.0, 0.5, 7.0, 15.0] {
            states.push((upright + d, theta_dot));
        }
    }
    // Infeasible: spinning too fast for the palm to hold the pivot down.
    states.extend([(0.0, 19.0), (0.8, 17.0), (1.2, -19.5), (upright, 20.0)]);
    let (feasible, infeasible) = check_states(&scenario, &states);
    assert!(
        feasible > 1000 && infeasible > 100,
        "{feasible} feasible, {infeasible} infeasible"
    );
    for (theta, theta_dot) in [(0.0, 19.0), (0.8, 17.0), (1.2, -19.5)] {
        assert!(model.bounds(theta, theta_dot).is_none());
    }
}

#[test]
fn reference_matches_the_linear_program_for_random_scenarios() {
    let mut rng = common::rng();
    for _ in 0..20 {
        let scenario = random_scenario(&mut rng);
        let states: Vec<(f64, f64)> = (0..300)
            .map(|_| {
                (
                    rng.random_range(0.0..FRAC_PI_2),
                    rng.random_range(-25.0..25.0),
                )
            })
            .collect();
        check_states(&scenario, &states);
    }
}

#[test]
fn brute_force_samples_stay_inside_the_bounds_and_reach_them() {
    let mut rng = common::rng();
    let scenario = Scenario::default();
    let model = TippingModel::new(&scenario);
    let raw = Raw::new(&scenario);
    for &(theta, theta_dot) in &[
        (0.0, 0.0),
        (0.5, 8.0),
        (0.9, -12.0),
        (1.3, 3.0),
        (0.2, 16.0),
    ] {
        let b = model.bounds(theta, theta_dot).unwrap();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for _ in 0..200_000 {
            let q = DVec2::new(
                rng.random_range(-raw.a[0]..=raw.a[0]),
                rng.random_range(-raw.a[1]..=raw.a[1]),
            );
            let (tdd, f) = raw.dynamics(theta, theta_dot, q);
            if f.x.abs() <= raw.mu * f.y {
                lo = lo.min(tdd);
                hi = hi.max(tdd);
            }
        }
        let width = b.upper - b.lower;
        assert!(lo >= b.lower - 1e-9 * width && hi <= b.upper + 1e-9 * width);
        // 200k samples come within 2% of the width of each end.
        assert!(
            lo - b.lower < 0.02 * width && b.upper - hi < 0.02 * width,
            "{lo} {hi} {b:?}"
        );
    }
}

#[test]
fn nullspace_interval_keeps_theta_ddot_and_contact() {
    let scenario = Scenario::default();
    let model = TippingModel::new(&scenario);
    let raw = Raw::new(&scenario);
    for &(theta, theta_dot) in &[(0.0, 0.0), (0.4, 10.0), (0.9, -5.0), (1.4, 2.0)] {
        let b = model.bounds(theta, theta_dot).unwrap();
        for frac in [0.0, 0.3, 0.7, 1.0] {
            let theta_ddot = b.lower + frac * (b.upper - b.lower);
            let alpha = theta_ddot / model.accel_gain();
            let (b0, b1) = model.beta_interval(theta, theta_dot, alpha).unwrap();
            let frame = model.frame(theta);
            for beta in [b0, 0.5 * (b0 + b1), b1] {
                let s = model.nullspace_point(&frame, alpha, beta);
                let q = model.palm_accel(&frame, theta_dot, s);
                let (tdd, f) = raw.dynamics(theta, theta_dot, q);
                let tol = 1e-9 * (1.0 + q.length());
                assert!(close(tdd, theta_ddot, 1e-9), "θ̈ {tdd} vs {theta_ddot}");
                assert!(q.x.abs() <= raw.a[0] + tol && q.y.abs() <= raw.a[1] + tol);
                assert!(f.x.abs() <= raw.mu * f.y + tol);
            }
            // Just outside the interval some constraint fails.
            for beta in [b0 - 1e-3, b1 + 1e-3] {
                let s = model.nullspace_point(&frame, alpha, beta);
                let q = model.palm_accel(&frame, theta_dot, s);
                let (_, f) = raw.dynamics(theta, theta_dot, q);
                let ok =
                    q.x.abs() <= raw.a[0] && q.y.abs() <= raw.a[1] && f.x.abs() <= raw.mu * f.y;
                assert!(!ok, "β = {beta} outside [{b0}, {b1}] still feasible");
            }
        }
    }
    // Outside [L, U] no β works.
    let b = model.bounds(0.3, 4.0).unwrap();
    assert!(model
        .beta_interval(0.3, 4.0, (b.upper + 1.0) / model.accel_gain())
        .is_none());
}

#[test]
fn the_nullspace_interval_at_a_bound_survives_a_constraint_nearly_along_r() {
    // A random scenario's time-optimal plan brakes at θ̈ = L through θ + β ≈ π/2, where the palm
    // box's x edge is nearly parallel to r̂: rounding once made the one-point interval empty.
    let mut s = Scenario::default();
    s.block.length = 0.18308930232753007;
    s.block.width = 0.11715572070436878;
    s.contact.friction = 2.5251919022970664;
    s.palm.max_accel = [12.432116507546615, 3.1046042533062503];
    s.world.gravity = 8.636319527778603;
    let model = TippingModel::new(&s);
    let (theta, theta_dot) = (1.0015660111634122, 8.893630753231738);
    let b = model.bounds(theta, theta_dot).unwrap();
    for theta_ddot in [b.lower, b.upper] {
        let alpha = theta_ddot / model.accel_gain();
        let (lo, hi) = model
            .beta_interval(theta, theta_dot, alpha)
            .expect("an interval at a bound of the cone");
        assert!(lo <= hi);
        let frame = model.frame(theta);
        for beta in [lo, hi] {
            let s_vec = model.nullspace_point(&frame, alpha, beta);
            let q = model.palm_accel(&frame, theta_dot, s_vec);
            assert!(q.x.abs() <= s.palm.max_accel[0] * (1.0 + 1e-9), "{q}");
            assert!(q.y.abs() <= s.palm.max_accel[1] * (1.0 + 1e-9), "{q}");
        }
    }
}
