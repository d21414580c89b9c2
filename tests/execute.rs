//! Closed-loop execution on the independent rigid body (`phasedp execute`): slow plans that fall
//! over open loop stand up in closed loop, every family member, on the canonical block and on
//! generated ones; batches with start, friction and sensor errors; margins against the bang-bang
//! optimum of the reduced scenario; the command line's files and refusals.

mod common;

use phasedp::jobs::execute::{execute, ExecuteRequest, ExecuteResult, Margins};
use phasedp::model::tipping::execute::ExecuteOptions;
use phasedp::model::tipping::scenario::Scenario;
use phasedp::progress::Silent;
use phasedp::solver::backend::Backend;

fn request(duration: Option<f64>, execute: ExecuteOptions) -> ExecuteRequest {
    ExecuteRequest::new(duration, 5, execute, false)
}

fn run(s: &Scenario, duration: Option<f64>, execute_options: ExecuteOptions) -> ExecuteResult {
    let mut s = s.clone();
    s.grid.size = [129, 129];
    execute(
        &s,
        &request(duration, execute_options),
        &Backend::Cpu,
        &Silent,
    )
    .expect("executes")
}

/// Every member of a nominal run: the goal, |θ − θ_plan| ≤ `tolerance` rad, no slip, no lift-off.
fn assert_nominal(r: &ExecuteResult, what: &str, tolerance: f64) {
    assert_eq!(
        r.runs.len(),
        7,
        "{what}: 5 members + least norm + near home"
    );
    for x in &r.runs {
        assert!(x.succeeded, "{what}: {} failed: {}", x.member, x.ended);
        assert!(
            x.max_theta_error_rad <= tolerance,
            "{what}: {} drifts {:.2e} rad from the plan",
            x.member,
            x.max_theta_error_rad
        );
        assert!(x.min_normal_force_n > 0.0 && !x.lifted_off, "{what}");
    }
}

#[test]
fn slow_plans_fall_open_loop_and_stand_in_closed_loop() {
    for duration in [1.0, 2.5] {
        let r = run(
            &Scenario::default(),
            Some(duration),
            ExecuteOptions::default(),
        );
        // The target on the canonical block: within 1e-3 rad of the plan's clock.
        assert_nominal(&r, &format!("{duration} s"), 1e-3);
        // Open loop the same palm motion amplifies a 1e-6 rad/s error by orders of magnitude:
        // the block on its corner is an inverted pendulum (the rate is near sqrt(3g/(4d)) on
        // the order of 10 /s for this block).
        let rate = r.growth_rate_per_s().expect("a growth rate");
        let d = 0.5 * 0.1f64.hypot(0.08);
        let pendulum = (0.75 * 9.81 / d).sqrt();
        assert!(
            rate > 0.3 * pendulum && rate < 3.0 * pendulum,
            "{duration} s: growth {rate} /s against the pendulum's {pendulum} /s"
        );
        let end_error = r
            .open_loop
            .iter()
            .filter_map(|(_, g)| g.map(|g| g.1))
            .fold(0.0, f64::max);
        assert!(
            end_error > 1e-6 * (0.5 * rate * duration).exp(),
            "{duration} s: open-loop error at the end {end_error:.2e} rad"
        );
    }
}

#[test]
fn generated_blocks_stand_up_in_closed_loop() {
    let mut rng = common::rng();
    let mut tried = 0;
    while tried < 3 {
        let s = common::random_scenario(&mut rng);
        let model = phasedp::model::TippingModel::new(&s.with_recommended_margins());
        let Ok(optimum) =
            phasedp::model::tipping::plan::time_optimal(&model, &s.with_recommended_margins())
        else {
            continue;
        };
        // A slow plan: three times the optimum (or what the block allows).
        let duration = 3.0 * optimum.duration();
        if phasedp::model::tipping::plan::with_duration(
            &model,
            &s.with_recommended_margins(),
            duration,
        )
        .is_err()
        {
            continue;
        }
        tried += 1;
        let r = run(&s, Some(duration), ExecuteOptions::default());
        // Where a member's β rides a friction edge at the start, the command backs off there
        // (docs/model.md §11) and the block lags the plan's clock by up to a few 1e-2 rad (seed
        // 4499135430736256335: 2.0e-2 rad); the law follows the curve, not the clock.
        assert_nominal(&r, &format!("{s:?} at {duration} s"), 0.05);
    }
}

#[test]
fn batches_with_start_friction_and_sensor_errors_succeed() {
    for duration in [1.0, 2.5] {
        let options = ExecuteOptions {
            trials: 100,
            seed: 11,
            start_error: [0.01, 0.1],
            model_error: vec![("contact.friction".into(), -0.05)],
            ..ExecuteOptions::default()
        };
        let r = run(&Scenario::default(), Some(duration), options);
        // A trial succeeds when every member does.
        let trials_ok = (0..100)
            .filter(|&t| r.runs.iter().filter(|x| x.trial == t).all(|x| x.succeeded))
            .count();
        assert!(trials_ok >= 99, "{duration} s: {trials_ok} of 100 trials");
    }
    // Sensor noise and a delay of one period on the 1 s plan.
    let options = ExecuteOptions {
        trials: 20,
        seed: 5,
        noise: [1e-4, 1e-3],
        delay: 1e-3,
        ..ExecuteOptions::default()
    };
    let r = run(&Scenario::default(), Some(1.0), options);
    assert!(r.runs.iter().all(|x| x.succeeded), "noise and delay");
}

#[test]
fn the_time_optimal_plan_with_margins_executes_and_the_limit_must_leave_the_plan() {
    let r = run(&Scenario::default(), None, ExecuteOptions::default());
    for x in &r.runs {
        assert!(x.succeeded, "{}: {}", x.member, x.ended);
    }
    // The default margins cost at most 5% of the optimum here.
    let slower = r.plan.plan.duration() / r.t_star_limit_s.unwrap();
    assert!(slower > 1.0 && slower <= 1.05, "{slower}");
    // At the limit (no margins) the plan has no slack: the sampled controller can only keep
    // rolling by leaving the plan, several times further than with margins.
    let mut s = Scenario::default();
    s.grid.size = [129, 129];
    let mut limit = request(None, ExecuteOptions::default());
    limit.margins = Margins::AsSet;
    let l = execute(&s, &limit, &Backend::Cpu, &Silent).unwrap();
    assert!(l.margins.0.is_none());
    let worst = |r: &ExecuteResult| {
        r.runs
            .iter()
            .map(|x| x.max_theta_error_rad)
            .fold(0.0, f64::max)
    };
    assert!(
        worst(&l) > 2.0 * worst(&r),
        "limit {} against margins {}",
        worst(&l),
        worst(&r)
    );
}

/// The speed margin leaves braking for a block that runs ahead of the plan: on a block whose
/// plan turns from the normal-force floor into braking at −294 rad/s², every member stands up
/// under both laws with the recommended margins (without the speed margin none did under
/// tracking), at about 2% of the limit's time.
#[test]
fn a_speed_margin_keeps_braking_for_a_block_that_runs_ahead() {
    let s = common::hard_brake();
    let r = run(&s, None, ExecuteOptions::default());
    assert!(r.margins.0.speed > 0.0);
    assert_nominal(&r, "tracked", 0.02);
    let slower = r.plan.plan.duration() / r.t_star_limit_s.unwrap();
    println!("tracked: plan {slower:.4} × the limit");
    assert!(slower > 1.0 && slower <= 1.05, "{slower}");
    let r = run_policy(&s, 513, ExecuteOptions::default());
    for x in &r.runs {
        assert!(x.succeeded, "policy: {} failed: {}", x.member, x.ended);
    }
}

#[test]
fn margins_plan_the_optimum_of_the_reduced_scenario() {
    // With only friction and palm margins, the plan is the bang-bang optimum of a scenario whose
    // μ and palm bounds are reduced (computed here without the margin keys).
    let mut rng = common::rng();
    for _ in 0..4 {
        let mut s = common::random_scenario(&mut rng);
        s.margin.friction = 0.08;
        s.margin.palm_accel = 0.03;
        let mut reduced = s.without_margins();
        reduced.contact.friction *= 0.92;
        reduced.palm.max_accel = reduced.palm.max_accel.map(|a| a * 0.97);
        let a = common::bang_bang_optimum(&s).map(|x| x.0);
        let b = common::bang_bang_optimum(&reduced).map(|x| x.0);
        match (a, b) {
            (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-9 * b, "{a} against {b}"),
            (None, None) => {}
            other => panic!("{other:?}"),
        }
    }
    // A normal-force margin keeps the polygon's normal force above it at every vertex.
    let mut s = Scenario::default();
    s.margin.normal_force = 0.3;
    let model = phasedp::model::TippingModel::new(&s);
    for (theta, theta_dot) in [(0.3, 2.0), (0.8, 10.0), (1.2, 4.0)] {
        let frame = model.frame(theta);
        for v in model.polygon(theta, theta_dot).iter() {
            let fy = model.force_per_mass(&frame, *v).y * s.block.mass;
            assert!(fy >= 0.3 - 1e-9, "({theta}, {theta_dot}): {fy} N");
        }
    }
}

#[test]
fn the_command_writes_its_files_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    common::run_ok(
        dir.path(),
        &["execute", "--duration", "1", "--quiet", "--grid", "65x65"],
    );
    let out = dir.path().join("out");
    let csv = std::fs::read_to_string(out.join("execution.csv")).unwrap();
    assert!(csv.starts_with(
        "trial,member,t,theta,theta_dot,theta_plan,palm_x,palm_y,normal_force_n,friction_margin,mode"
    ));
    let png = image::open(out.join("execution.png")).unwrap();
    assert_eq!((png.width(), png.height()), (1100, 1000));
    let s = common::summary_json(&out);
    assert_eq!(s["command"], "execute");
    assert_eq!(s["execution"]["controller"], "track");
    assert_eq!(s["execution"]["runs"], 7);
    assert_eq!(s["execution"]["success_rate"], 1.0);
    assert_eq!(s["margins"]["source"], "recommended");
    assert_eq!(s["physics_check"]["windowed"], true);
    assert!(s["growth_rate_per_s"].as_f64().unwrap() > 1.0);
    common::assert_bad_inputs(
        dir.path(),
        &["execute", "--quiet"],
        &[
            (&["--period", "0"], "--period"),
            (&["--trials", "0"], "--trials"),
            (&["--start-error", "0.1"], "--start-error"),
            (&["--model-error", "contact.frction=-0.05"], "--model-error"),
            (&["--model-error", "contact.friction=-0.9"], "--model-error"),
            (&["--set", "margin.friction=1.2"], "margin.friction"),
            (&["--slide"], "slide"),
        ],
        Some(&out),
    );
}

/// The time-optimal policy (`controller policy`) on a solve of `grid`: every member.
fn run_policy(s: &Scenario, grid: usize, extra: ExecuteOptions) -> ExecuteResult {
    let mut s = s.clone();
    s.grid.size = [grid, grid];
    let options = ExecuteOptions {
        controller: phasedp::model::tipping::execute::Controller::Policy,
        ..extra
    };
    execute(&s, &request(None, options), &Backend::Cpu, &Silent).expect("executes")
}

#[test]
fn the_time_optimal_policy_stands_the_block_up() {
    // The canonical block, every member, and with start errors and μ 5% lower than planned.
    let r = run_policy(&Scenario::default(), 513, ExecuteOptions::default());
    for x in &r.runs {
        assert!(x.succeeded, "canonical: {} failed: {}", x.member, x.ended);
        assert!(
            !x.lifted_off && x.max_slip_m <= 1e-5,
            "canonical: {}",
            x.member
        );
    }
    // The policy is time-optimal: it stands the block up about as fast as the plan with the
    // same margins (the grid's value is within a few 1e-3 s of it).
    let slowest = r.runs.iter().map(|x| x.time_s).fold(0.0, f64::max);
    let planned = r.plan.plan.duration();
    println!("policy: slowest run {slowest:.4} s, plan {planned:.4} s");
    assert!(
        (slowest - planned).abs() <= 0.05 * planned,
        "{slowest} s against {planned} s"
    );
    let options = ExecuteOptions {
        trials: 20,
        seed: 3,
        start_error: [0.01, 0.1],
        model_error: vec![("contact.friction".into(), -0.05)],
        ..ExecuteOptions::default()
    };
    let r = run_policy(&Scenario::default(), 513, options);
    let ok = r.runs.iter().filter(|x| x.succeeded).count();
    println!("policy with errors: {ok} of {}", r.runs.len());
    assert!(
        ok * 100 >= 99 * r.runs.len(),
        "{ok} of {} runs",
        r.runs.len()
    );
    // The block whose plan slows to 0.1 rad/s on its way into the goal (CI's seed
    // 6934187602316193195: every run lay flat again while the 513² solve did not reach the start,
    // before the march followed the rising brake), then generated blocks whose plan with margins
    // exists.
    let mut rng = common::rng();
    let mut tried = 0;
    let mut slow = Some(common::slow_dip().without_margins());
    while tried < 4 {
        let s = slow
            .take()
            .unwrap_or_else(|| common::random_scenario(&mut rng));
        let planned = s.with_recommended_margins();
        // A dip below 0.1 rad/s (with the margins) is under 1.3 of the 513² grid's cells of
        // θ̇: the policy's solve may not pass it (tests/solve.rs measures how dips are solved).
        if common::dip_speed(&planned).is_some_and(|v| v < 0.1) {
            continue;
        }
        let model = phasedp::model::TippingModel::new(&planned);
        if phasedp::model::tipping::plan::time_optimal(&model, &planned).is_err() {
            continue;
        }
        tried += 1;
        let r = run_policy(&s, 513, ExecuteOptions::default());
        let ok = r.runs.iter().filter(|x| x.succeeded).count();
        println!("{s:?}: {ok} of {}", r.runs.len());
        for x in &r.runs {
            assert!(x.succeeded, "{s:?}: {} failed: {}", x.member, x.ended);
        }
    }
}

/// A measurement delay the controller knows is predicted over from its own commands: a period of
/// delay with sensor noise on the time-optimal plan (without the prediction every run failed: 0 of 140 in `execute --trials 20 --seed 4 --delay 0.001 --noise 1e-4,1e-2`), ten
/// periods with the block's length and width 3% off on the 1 s plan.
#[test]
fn a_known_measurement_delay_is_predicted_over() {
    let options = ExecuteOptions {
        trials: 10,
        seed: 4,
        noise: [1e-4, 1e-2],
        delay: 1e-3,
        ..ExecuteOptions::default()
    };
    let r = run(&Scenario::default(), None, options);
    let ok = r.runs.iter().filter(|x| x.succeeded).count();
    assert_eq!(ok, r.runs.len(), "time-optimal plan, 1 ms delay and noise");
    let options = ExecuteOptions {
        trials: 5,
        seed: 4,
        delay: 1e-2,
        model_error: vec![("block.length".into(), 0.03), ("block.width".into(), -0.03)],
        ..ExecuteOptions::default()
    };
    let r = run(&Scenario::default(), Some(1.0), options);
    for x in &r.runs {
        assert!(
            x.succeeded,
            "1 s plan, 10 ms delay: {} failed: {}",
            x.member, x.ended
        );
    }
}
