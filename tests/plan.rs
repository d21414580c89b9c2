//! Phase-plane plans, the nullspace family and the physics check, against the issue's optimum,
//! the DP, and a rigid-body simulation that knows nothing of the planner.

mod common;

use glam::DVec2;
use phasedp::model::tipping::family::{self, Knot, Member, Schedule};
use phasedp::model::tipping::physics::{self, Body, BodyState, Mode};
use phasedp::model::tipping::plan;
use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::solver::backend::Backend;
use phasedp::solver::dp::{Method, Problem, Solution, SolveOptions};

/// The issue's exact optimum of the canonical scenario.
const T_STAR: f64 = 0.241947;

/// The march on an `n × n` grid of `s`, on the CPU.
fn dp_solve(s: &Scenario, n: usize) -> (Problem, Solution) {
    let mut s = s.clone();
    s.grid.size = [n, n];
    let model = TippingModel::new(&s);
    let grid = phasedp::solver::grid::Grid::new(&s);
    let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
    let (problem, _) = Problem::tipping_owned(&s, &model, field).unwrap();
    let options = SolveOptions {
        method: Method::March,
        tolerance: 1e-7,
        max_passes: 50,
        dt: None,
        threads: None,
        extrapolate: false,
    };
    let solution = Backend::Cpu.solve(&problem, &options, |_, _| {}).unwrap();
    (problem, solution)
}

fn dp_start_cost(s: &Scenario, n: usize) -> f64 {
    let (problem, solution) = dp_solve(s, n);
    let [a, b] = s.start.state;
    phasedp::solver::rollout::choice(&problem, &solution, a as f32, b as f32)
        .unwrap()
        .cost as f64
}

#[test]
fn time_optimal_plan_matches_the_issue_optimum_and_the_dp() {
    let s = Scenario::default();
    let model = TippingModel::new(&s);
    let p = plan::time_optimal(&model, &s).unwrap();
    let rel = (p.duration() - T_STAR).abs() / T_STAR;
    println!(
        "plan {:.7} s vs T* {T_STAR}: {rel:.2e} relative; integration error {:.2e} s",
        p.duration(),
        p.integration_error_s
    );
    assert!(rel < 1e-4);
    assert!(p.integration_error_s < 1e-7);
    let [a, b] = p.switch.unwrap();
    assert!((a - 0.83758).abs() < 1e-4 && (b - 14.2894).abs() < 1e-3);
    // The DP's V(start) at 257² is first-order accurate from above (+0.26% in the solver's tests).
    let v = dp_start_cost(&s, 257);
    println!(
        "DP V(start) at 257²: {v:.6} s ({:+.3}%)",
        (v / p.duration() - 1.0) * 100.0
    );
    assert!(v >= p.duration() * (1.0 - 1e-3) && v <= p.duration() * 1.01);
}

#[test]
fn time_optimal_plan_agrees_with_the_dp_and_passes_the_physics_check_on_random_scenarios() {
    let mut rng = common::rng();
    let mut checked = 0;
    for _ in 0..12 {
        // A plan that dips below the goal's speed costs the grid more (tests/solve.rs).
        let s = common::random_scenario_without_dip(&mut rng);
        let model = TippingModel::new(&s);
        let Ok(p) = plan::time_optimal(&model, &s) else {
            continue;
        };
        let v = dp_start_cost(&s, 513);
        println!(
            "plan {:.5} s, DP 513² {v:.5} s ({:+.3}%)",
            p.duration(),
            (v / p.duration() - 1.0) * 100.0
        );
        // Within the grid's error at 513²: the march is first order from above (its stage cone
        // never brakes harder than the block can, so it is never below the exact optimum by more
        // than rounding), and above by up to 1.6% on short plans (seed 398860900204176525:
        // 0.14427 s against 0.14204 s).
        assert!(
            v >= p.duration() * (1.0 - 1e-3) && v <= p.duration() * 1.03,
            "DP {v} s against the plan's {} s",
            p.duration()
        );
        // Its palm motions replay in the rigid-body simulation.
        check_family(&s, &p);
        checked += 1;
        if checked == 3 {
            break;
        }
    }
    assert!(
        checked >= 2,
        "too few random scenarios had a one-switch plan"
    );
}

/// Where the one-switch curves meet, the envelopes over θ (another integration: in θ̇² over θ,
/// each held at the maximum velocity curve) give the same optimum.
#[test]
fn the_envelopes_give_the_one_switch_optimum_where_the_curves_meet() {
    let mut rng = common::rng();
    let mut compared = 0;
    let mut scenarios = vec![Scenario::default()];
    while compared < 5 {
        let s = scenarios
            .pop()
            .unwrap_or_else(|| common::random_scenario(&mut rng));
        let model = TippingModel::new(&s);
        let Ok(curves) = plan::time_optimal(&model, &s) else {
            continue;
        };
        if curves.integration != plan::Integration::Time {
            continue;
        }
        let unused = plan::CurveFailure::TooSlow;
        let envelopes = plan::envelope::time_optimal(&model, &s, unused).unwrap();
        let rel = (envelopes.duration() / curves.duration() - 1.0).abs();
        println!(
            "curves {:.9} s, envelopes {:.9} s ({rel:.1e}; errors {:.1e}, {:.1e} s)",
            curves.duration(),
            envelopes.duration(),
            curves.integration_error_s,
            envelopes.integration_error_s
        );
        // Measured: 1.5e-10 … 1.2e-9 (the envelopes' times by the rows' `step_time`; with the
        // trapezoid in θ̇ they were 2e-7 … 1.6e-6 short).
        assert!(rel < 1e-8, "{s:?}");
        compared += 1;
    }
}

/// A block whose optimum follows the maximum velocity curve: the one-switch curves fail, the
/// envelopes plan it, every palm motion replays in the rigid body, and the DP's V(start) lies
/// above it by no more than the grid's error (the DP knows nothing of the curve).
#[test]
fn a_plan_along_the_maximum_velocity_curve_is_found_and_replays() {
    let s = common::rides_the_limit();
    let model = TippingModel::new(&s);
    let steps = plan::Steps {
        turn: 1e-5,
        cruise: 1e-5,
    };
    let curves = plan::connect(&model, &s, f64::INFINITY, steps, 60.0);
    assert!(
        matches!(
            curves,
            Err(plan::CurveFailure::Infeasible {
                curve: "forward",
                ..
            })
        ),
        "{curves:?}"
    );
    let p = plan::time_optimal(&model, &s).unwrap();
    assert_eq!(p.integration, plan::Integration::Envelopes);
    println!(
        "plan {:.6} s (error {:.1e} s), {} samples",
        p.duration(),
        p.integration_error_s,
        p.points.len()
    );
    assert!(p.integration_error_s < 1e-6);
    // It touches the curve (a state a little faster loses rolling contact), where the
    // one-switch forward curve ran into it.
    let on_curve = p
        .points
        .iter()
        .filter(|q| model.bounds(q.theta, q.theta_dot * (1.0 + 1e-6)).is_none())
        .count();
    println!("{on_curve} samples on the curve");
    assert!(on_curve > 0);
    check_family(&s, &p);
    let v = dp_start_cost(&s, 513);
    println!(
        "DP V(start) at 513²: {v:.6} s ({:+.3}%)",
        (v / p.duration() - 1.0) * 100.0
    );
    assert!(v >= p.duration() * (1.0 - 1e-3) && v <= p.duration() * 1.03);
}

fn check_family(s: &Scenario, plan: &plan::Plan) {
    let model = TippingModel::new(s);
    let body = Body::new(s);
    for schedule in family::default_schedules(5)
        .into_iter()
        .chain([Schedule::Table(vec![(0.0, 0.2), (1.0, 0.9), (2.0, 0.4)])])
    {
        let m = family::member(&model, plan, &schedule, &schedule.label());
        let c = physics::check_member(&model, &body, &m);
        println!(
            "  {}: passed {} θ err {:.2e} margin {:.3e} fn {:.4} N {:?}",
            c.name,
            c.passed,
            c.max_theta_error_rad,
            c.min_friction_margin,
            c.min_normal_force_n,
            c.failures
        );
        assert!(c.passed, "{}: {:?}", c.name, c.failures);
        assert!(c.max_theta_error_rad <= physics::THETA_TOLERANCE);
        assert!(c.min_normal_force_n >= 0.0);
        assert!(c.min_friction_margin >= -physics::STICK_SLACK);
        // Every member gives the plan's θ(t) and stays within the palm's bounds.
        assert!(c.max_palm_accel_ratio.iter().all(|&r| r <= 1.0 + 1e-9));
    }
}

#[test]
fn a_plan_of_2_5_s_passes_the_physics_check_canonical_and_random() {
    let s = Scenario::default();
    let model = TippingModel::new(&s);
    let p = plan::with_duration(&model, &s, 2.5).unwrap();
    println!(
        "canonical: {:.9} s, integration error {:.2e} s",
        p.duration(),
        p.integration_error_s
    );
    assert!((p.duration() - 2.5).abs() < 1e-6);
    check_family(&s, &p);

    let mut rng = common::rng();
    let mut checked = 0;
    for _ in 0..20 {
        let s = common::random_scenario(&mut rng);
        let model = TippingModel::new(&s);
        match plan::with_duration(&model, &s, 2.5) {
            Ok(p) => {
                println!(
                    "random (l {:.3}, w {:.3}, μ {:.2}, g {:.2}, a {:.2} {:.2}): {:.9} s",
                    s.block.length,
                    s.block.width,
                    s.contact.friction,
                    s.world.gravity,
                    s.palm.max_accel[0],
                    s.palm.max_accel[1],
                    p.duration()
                );
                assert!((p.duration() - 2.5).abs() < 1e-6);
                check_family(&s, &p);
                checked += 1;
            }
            Err(e) => println!("random scenario without a 2.5 s plan: {e}"),
        }
        if checked == 3 {
            break;
        }
    }
    assert!(
        checked >= 2,
        "too few random scenarios allowed a 2.5 s plan"
    );
}

#[test]
fn durations_below_the_optimum_are_refused() {
    let s = Scenario::default();
    let model = TippingModel::new(&s);
    match plan::with_duration(&model, &s, 0.2) {
        Err(plan::DurationError::BelowOptimum { optimum }) => {
            assert!((optimum - T_STAR).abs() < 1e-5)
        }
        other => panic!("expected BelowOptimum, got {other:?}"),
    }
    // Just above the optimum is fine and exact.
    let p = plan::with_duration(&model, &s, 0.25).unwrap();
    assert!((p.duration() - 0.25).abs() < 1e-9);
}

#[test]
fn a_member_pushed_outside_its_interval_fails() {
    let s = Scenario::default();
    let model = TippingModel::new(&s);
    let body = Body::new(&s);
    let p = plan::with_duration(&model, &s, 2.5).unwrap();
    // Below β_min: the normal force goes negative (the block separates) or friction gives out.
    let m = family::member(&model, &p, &Schedule::Constant(-1.0), "pushed below");
    let c = physics::check_member(&model, &body, &m);
    println!("{:?}", c.failures);
    assert!(!c.passed);
    assert!(c
        .failures
        .iter()
        .any(|f| f.contains("separates") || f.contains("slips")));
    // Above β_max: past the palm's acceleration bound.
    let m = family::member(&model, &p, &Schedule::Constant(1.5), "pushed above");
    let c = physics::check_member(&model, &body, &m);
    println!("{:?}", c.failures);
    assert!(!c.passed);
}

#[test]
fn the_sliding_plan_slips_where_planned_and_sticks_elsewhere() {
    let s = Scenario::default();
    let model = TippingModel::new(&s);
    let body = Body::new(&s);
    let p = plan::time_optimal(&model, &s).unwrap();
    let base = family::member(&model, &p, &Schedule::Constant(0.5), "rolling");
    let (sliding, slide) = family::sliding_member(&model, &base).expect("a stretch with room");
    println!("{slide:?}");
    assert!(
        slide.distance.abs() > 0.0
            && slide.t.0 > slide.stretch.t.0
            && slide.t.2 < slide.stretch.t.1
    );
    let c = physics::check_member(&model, &body, &sliding);
    println!("{c:?}");
    assert!(c.passed, "{:?}", c.failures);
    assert!(c.slip_knots > 0 && c.mode_mismatches == 0);
    // The simulation slides exactly where the plan does (to a knot at each end).
    let planned = sliding
        .knots
        .iter()
        .filter(|k| k.slip_vel.abs() > physics::PLANNED_SLIP_SPEED)
        .count();
    assert!((c.slip_knots as i64 - planned as i64).abs() <= 2);
    // Moving the palm the other way reverses the relative velocity, so kinetic friction pushes
    // the block the other way and θ leaves the plan (besides the palm passing its bound).
    let mut wrong = sliding.clone();
    for (k, b) in wrong.knots.iter_mut().zip(&base.knots) {
        k.palm = 2.0 * b.palm - k.palm;
        k.palm_vel = 2.0 * b.palm_vel - k.palm_vel;
        k.palm_acc = 2.0 * b.palm_acc - k.palm_acc;
        k.slip_vel = -k.slip_vel;
    }
    let c = physics::check_member(&model, &body, &wrong);
    println!("{:?}", c.failures);
    assert!(!c.passed);
    assert!(c
        .failures
        .iter()
        .any(|f| f.contains("drifts") || f.contains("sticks") || f.contains("separates")));
}

#[test]
fn the_dp_rollout_as_a_plan_passes_the_physics_check() {
    let s = Scenario::default();
    let model = TippingModel::new(&s);
    let (problem, solution) = dp_solve(&s, 513);
    let p = plan::from_controller(&model, &s, 1e-5, 5.0, |_, a, b| {
        phasedp::solver::rollout::choice(&problem, &solution, a as f32, b as f32)
            .map(|c| c.theta_ddot as f64)
    })
    .unwrap();
    println!("DP rollout plan: {:.6} s", p.duration());
    assert!(p.duration() >= T_STAR * (1.0 - 1e-3) && p.duration() < T_STAR * 1.02);
    let body = Body::new(&s);
    let m = family::member(&model, &p, &Schedule::Constant(0.5), "dp");
    let c = physics::check_member(&model, &body, &m);
    println!("{c:?}");
    assert!(c.passed, "{:?}", c.failures);
}

/// A palm motion of constant acceleration `acc` from rest at the origin, knots every `h`.
fn constant_palm(acc: DVec2, h: f64, steps: usize) -> Member {
    let knots = (0..=steps)
        .map(|k| {
            let t = k as f64 * h;
            Knot {
                t,
                theta: 0.0,
                theta_dot: 0.0,
                beta: 0.0,
                beta_min: 0.0,
                beta_max: 0.0,
                pivot: DVec2::ZERO,
                pivot_vel: DVec2::ZERO,
                pivot_acc: DVec2::ZERO,
                palm: 0.5 * t * t * acc,
                palm_vel: t * acc,
                palm_acc: acc,
                slip_vel: 0.0,
            }
        })
        .collect();
    Member {
        name: "test".into(),
        knots,
    }
}

/// The block resting on its tipping corner at angle θ, at rest, the corner at the origin.
fn on_corner(body: &Body, theta: f64) -> BodyState {
    let rho = {
        let c = body.corners()[0];
        let (s, co) = theta.sin_cos();
        DVec2::new(co * c.x - s * c.y, s * c.x + co * c.y)
    };
    BodyState {
        centre: -rho,
        angle: theta,
        velocity: DVec2::ZERO,
        spin: 0.0,
    }
}

#[test]
fn simulation_conserves_energy_when_the_block_pivots_on_a_still_palm() {
    let s = Scenario::default();
    let body = Body::new(&s);
    let energy = |b: &BodyState| {
        0.5 * body.mass * b.velocity.length_squared()
            + 0.5 * body.inertia * b.spin * b.spin
            + body.mass * body.gravity * b.centre.y
    };
    // Below its balance angle the block falls back about its corner: no work is done on it.
    let start = on_corner(&body, 0.6);
    let run = physics::simulate(&body, &constant_palm(DVec2::ZERO, 1e-4, 1500), start);
    let e0 = energy(&start);
    let mut worst: f64 = 0.0;
    for (b, c) in &run {
        if b.angle < 0.05 {
            break;
        }
        assert_eq!(c.mode, Mode::Stick);
        worst = worst.max((energy(b) - e0).abs() / (body.mass * body.gravity * 0.1));
    }
    println!(
        "energy drift {worst:.2e} of m g (0.1 m); final angle {:.3}",
        run.last().unwrap().0.angle
    );
    assert!(
        run.last().unwrap().0.angle < 0.5,
        "the block must fall back"
    );
    assert!(worst < 1e-9);
}

#[test]
fn simulation_separates_under_a_palm_falling_faster_than_gravity() {
    let s = Scenario::default();
    let body = Body::new(&s);
    let palm = constant_palm(DVec2::new(0.0, -2.0 * s.world.gravity), 1e-4, 100);
    let run = physics::simulate(&body, &palm, on_corner(&body, 0.4));
    assert!(run.iter().all(|(_, c)| c.mode == Mode::Separated));
    // Free flight: the centre falls with g.
    let (b, _) = run.last().unwrap();
    let t = 100.0 * 1e-4;
    let fall = on_corner(&body, 0.4).centre.y - b.centre.y;
    assert!((fall - 0.5 * s.world.gravity * t * t).abs() < 1e-12);
}

#[test]
fn simulation_slides_with_kinetic_friction_when_the_cone_is_too_narrow() {
    let mut s = Scenario::default();
    s.contact.friction = 0.2;
    let body = Body::new(&s);
    let palm = constant_palm(DVec2::new(12.0, 0.0), 1e-4, 50);
    let run = physics::simulate(&body, &palm, on_corner(&body, 0.3));
    for (_, c) in &run {
        assert_eq!(c.mode, Mode::Slip);
        assert!((c.force.x.abs() - 0.2 * c.force.y).abs() < 1e-12 * c.force.y);
        // The palm runs ahead to +x, so friction on the block points +x.
        assert!(c.force.x > 0.0);
    }
}
