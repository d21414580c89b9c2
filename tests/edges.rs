//! The physical edges: scenarios built to violate each tipping threshold, goals that cannot be
//! reached for reasons other than the start, and the names `t_star_s` (the exact optimum) and
//! `start_cost_s` (the grid's value) meaning one thing in every command.

use phasedp::jobs;
use phasedp::model::tipping::scenario::Scenario;
use phasedp::progress::Silent;
use phasedp::solver::backend::Backend;
use phasedp::solver::dp::SolveOptions;

mod common;

fn solve(s: &Scenario) -> jobs::solve::SolveResult {
    jobs::solve::solve(s, &SolveOptions::default(), &Backend::Cpu, &Silent).unwrap()
}

/// Random blocks that fail exactly one of docs/model.md's thresholds (μ > l/w, a1 > (l/w)(g − a2))
/// are unreachable from rest, and the reason names the failing threshold with the scenario's
/// numbers; a block that fails both names μ (friction decides first: without it no palm motion
/// helps).
#[test]
fn the_unreachable_reason_names_the_threshold_that_fails() {
    let mut rng = common::rng();
    use rand::Rng;
    for _ in 0..6 {
        let mut s = common::random_scenario(&mut rng);
        s.grid.size = [65, 65];
        let (l, w) = (s.block.length, s.block.width);
        let ratio = l / w;
        let threshold = ratio * (s.world.gravity - s.palm.max_accel[1]);
        let mut low_mu = s.clone();
        low_mu.contact.friction = ratio * rng.random_range(0.3..0.99);
        let mut low_a1 = s.clone();
        low_a1.palm.max_accel[0] = threshold * rng.random_range(0.3..0.99);
        for (case, needs, value) in [
            (
                &low_mu,
                "μ > l/w",
                // Printed to 6 significant digits.
                format!("μ = {}", phasedp::text::sig6(low_mu.contact.friction)),
            ),
            (
                &low_a1,
                "a1 > (l/w)(g − a2)",
                format!(
                    "a1 = {} m/s²",
                    phasedp::text::sig6(low_a1.palm.max_accel[0])
                ),
            ),
        ] {
            let r = solve(case);
            assert_eq!(r.start_cost_s, None, "{case:?}");
            let reason = r.unreachable_reason.clone().expect("a reason");
            assert!(reason.contains(needs), "{reason}");
            assert!(reason.contains(&value), "{reason}");
            assert_eq!(r.summary()["unreachable_reason"], reason.as_str());
        }
        // The scenario itself tips; where the exact plan exists (a random block may still lose
        // contact on the way up) the grid reaches the goal too, and there is no reason at all.
        let r = solve(&s);
        if let (Some((t, _, _)), Some(reason)) =
            (common::bang_bang_optimum(&s), &r.unreachable_reason)
        {
            // A coarse grid can miss a narrow corridor: then it says so, with the exact plan.
            assert!(reason.contains("on this grid"), "{s:?}: {reason}");
            assert!(reason.contains(&format!("{t:.6} s")), "{reason}");
        }
        assert_eq!(r.start_cost_s.is_none(), r.unreachable_reason.is_some());
    }
}

/// Reasons beyond the start: a block wider than it is long cannot be braked into a standing goal
/// with a low speed limit when friction is low (L > 0 near the goal), and a start moving
/// backwards leaves the grid before it can turn.
#[test]
fn reasons_past_the_start_follow_the_curves() {
    let mut wide = Scenario::default();
    wide.grid.size = [129, 129];
    wide.block.width = 0.2;
    wide.contact.friction = 0.6857;
    let reason = solve(&wide).unreachable_reason.expect("unreachable");
    assert!(reason.contains("braking curve"), "{reason}");
    assert!(reason.contains("cannot be slowed"), "{reason}");

    let mut backwards = Scenario::default();
    backwards.grid.size = [129, 129];
    backwards.start.state = [0.0, -2.0];
    let reason = solve(&backwards).unreachable_reason.expect("unreachable");
    assert!(reason.contains("leaves the grid at θ = 0 rad"), "{reason}");
}

/// `t_star_s` is the exact grid-free optimum wherever it appears (solve, reach, plan: the same
/// number), and `start_cost_s` the grid's value, a little above it (the march is first order and
/// never optimistic by more than the grid's error; scenarios whose plan dips below the goal's
/// speed, where the grid's error is larger, have their own test in tests/solve.rs).
#[test]
fn t_star_is_the_exact_optimum_and_start_cost_the_grid_value() {
    let mut rng = common::rng();
    for k in 0..3 {
        let mut s = if k == 0 {
            Scenario::default()
        } else {
            common::random_scenario_without_dip(&mut rng)
        };
        s.grid.size = [513, 513];
        let Some((exact, _, _)) = common::bang_bang_optimum(&s) else {
            continue;
        };
        let solved = solve(&s).summary();
        let reached = jobs::reach::reach(
            &s,
            &SolveOptions::default(),
            jobs::reach::Budget::Factor(1.25),
            &Backend::Cpu,
            &Silent,
        )
        .unwrap();
        let planned = jobs::plan::plan(&s, &Default::default(), &Backend::Cpu, &Silent).unwrap();
        let reached_summary = reached.summary();
        // One T* in every summary: solve's and reach's the optimum's plan of OPTIMUM_STEPS
        // (within 6.4e-8 of the finer one, measured), plan's its own time-optimal plan.
        for summary in [&solved, &reached_summary, &planned.summary()] {
            let t = summary["t_star_s"].as_f64().unwrap();
            assert!((t - exact).abs() <= 2e-7 * exact, "{t} vs {exact}");
        }
        for summary in [&solved, &reached_summary] {
            let v = summary["start_cost_s"].as_f64().unwrap();
            assert!(
                v != exact && (v / exact - 1.0).abs() < 0.02,
                "{v} vs {exact}"
            );
        }
        // The budget is a multiple of the grid's value, so a factor of 1 keeps the optimal path.
        let b = reached_summary["budget_s"].as_f64().unwrap();
        let v = reached_summary["start_cost_s"].as_f64().unwrap();
        assert!((b - 1.25 * v).abs() < 1e-9 * b);
    }
}

/// policy_palm.npy against the model, at every node with a control of a small grid of random
/// scenarios: the palm acceleration reproduces the policy's θ̈ through the block's dynamics
/// (written out here from docs/model.md, not through the library's polygon), lies in the palm's
/// box and keeps the contact force in the friction cone; NaN exactly where there is no control.
#[test]
fn policy_palm_reproduces_the_policy_within_the_box_and_the_cone() {
    let mut rng = common::rng();
    for k in 0..3 {
        let mut s = if k == 0 {
            Scenario::default()
        } else {
            common::random_scenario(&mut rng)
        };
        s.grid.size = [97, 89];
        let r = solve(&s);
        let (nt, nd) = (r.grid().nt(), r.grid().nd());
        let palm = r.policy_palm();
        let policy = r.policy();
        assert_eq!(palm.len(), nt * nd * 2);
        let (l, w) = (s.block.length, s.block.width);
        let d = 0.5 * l.hypot(w);
        let corner = w.atan2(l);
        let (g, mu, [a1, a2]) = (s.world.gravity, s.contact.friction, s.palm.max_accel);
        let mut checked = 0;
        for j in 0..nd {
            for i in 0..nt {
                let (theta, theta_dot) = (r.grid().theta.coord(i), r.grid().theta_dot.coord(j));
                let want = policy[j * nt + i] as f64;
                let [q1, q2] = [
                    palm[(j * nt + i) * 2] as f64,
                    palm[(j * nt + i) * 2 + 1] as f64,
                ];
                if want.is_nan() {
                    assert!(q1.is_nan() && q2.is_nan(), "({i}, {j})");
                    continue;
                }
                // s = q̈ − θ̇² d r̂ + (0, g); θ̈ = −(3/(4d)) ν·s; f/m = s − ¾ (ν·s) ν.
                let (sin, cos) = (theta + corner).sin_cos();
                let (rx, ry, nx, ny) = (cos, sin, -sin, cos);
                let sx = q1 - theta_dot * theta_dot * d * rx;
                let sy = q2 - theta_dot * theta_dot * d * ry + g;
                let ns = nx * sx + ny * sy;
                let theta_ddot = -0.75 / d * ns;
                let (fx, fy) = (sx - 0.75 * ns * nx, sy - 0.75 * ns * ny);
                let scale = 0.75 / d * (g + a1 + a2 + theta_dot * theta_dot * d);
                // The policy itself lies in the cone (the march's edge control included).
                let b = phasedp::model::TippingModel::new(&s)
                    .bounds(theta, theta_dot)
                    .expect("a control only where feasible");
                assert!(
                    want >= b.lower - 1e-5 * scale && want <= b.upper + 1e-5 * scale,
                    "({i}, {j}): the policy's θ̈ {want} is outside [{}, {}]",
                    b.lower,
                    b.upper
                );
                assert!(
                    (theta_ddot - want).abs() <= 2e-5 * scale,
                    "({i}, {j}): θ̈ {theta_ddot} vs the policy's {want}"
                );
                let tol = 1e-5 * (g + a1 + a2);
                assert!(
                    q1.abs() <= a1 + tol && q2.abs() <= a2 + tol,
                    "({i}, {j}): {q1}, {q2}"
                );
                assert!(
                    fy >= -tol && fx.abs() <= mu * fy + tol,
                    "({i}, {j}): f = {fx}, {fy}"
                );
                checked += 1;
            }
        }
        assert!(checked > 0 || r.start_cost_s.is_none(), "{checked}");
    }
}

/// The least-norm choice against a brute-force search over β, and the near-home member against
/// every other member of a slow plan (it minimises the mean square distance of the palm from
/// its start, and all of them pass the physics check).
#[test]
fn least_norm_and_near_home_members_are_what_they_say() {
    use phasedp::model::tipping::family::{beta_at, least_norm_beta, mean_square_travel};
    use phasedp::model::TippingModel;
    let mut rng = common::rng();
    use rand::Rng;
    for _ in 0..3 {
        let s = common::random_scenario(&mut rng);
        let model = TippingModel::new(&s);
        for _ in 0..200 {
            let theta = rng.random_range(0.0..1.5);
            let theta_dot = rng.random_range(-10.0..10.0);
            let Some(b) = model.bounds(theta, theta_dot) else {
                continue;
            };
            let alpha = rng.random_range(b.lower..=b.upper) / model.accel_gain();
            let Some((lo, hi)) = model.beta_interval(theta, theta_dot, alpha) else {
                continue;
            };
            let frame = model.frame(theta);
            let norm = |beta: f64| {
                let q = model.palm_accel(
                    &frame,
                    theta_dot,
                    model.nullspace_point(&frame, alpha, beta),
                );
                q.length()
            };
            let chosen = norm(least_norm_beta(&model, theta, theta_dot, lo, hi));
            let best = (0..=2000)
                .map(|k| norm(beta_at(lo, hi, k as f64 / 2000.0)))
                .fold(f64::INFINITY, f64::min);
            assert!(chosen <= best + 1e-9 * (1.0 + best), "{chosen} vs {best}");
        }
    }
    let options = jobs::plan::PlanOptions {
        duration: Some(1.0),
        ..Default::default()
    };
    let p = jobs::plan::plan(&Scenario::default(), &options, &Backend::Cpu, &Silent).unwrap();
    assert!(p.passed());
    let near = p
        .members
        .iter()
        .find(|m| m.name == jobs::plan::NEAR_HOME)
        .expect("the near-home member");
    assert!(p
        .members
        .iter()
        .any(|m| m.name == "least palm acceleration"));
    let travel = mean_square_travel(near);
    for m in p.members.iter().filter(|m| m.name != near.name) {
        assert!(
            travel <= mean_square_travel(m),
            "{}: {} < {travel}",
            m.name,
            mean_square_travel(m)
        );
    }
}

/// `--slide-distance`: the plan slides exactly the asked-for distance, the physics simulation
/// slides the same (its slip velocity integrated, to 1%) and passes, and slide.png is written;
/// where no slide holds (the canonical μ = 1.5 leaves the friction edge outside the palm's box
/// for most of the plan), one sentence says how far a slide can go, exit 2.
#[test]
fn a_slide_of_a_given_distance_is_what_the_simulation_slides() {
    for (mu, distance, kind) in [
        (1.3, 0.005, "friction_edge"),
        (1.3, 0.01, "friction_edge"),
        (1.35, 0.004, "friction_edge"),
        // The canonical block slides micrometres, on the time-optimal plan itself.
        (1.5, 5e-6, "time_optimal"),
    ] {
        let mut s = Scenario::default();
        s.contact.friction = mu;
        let options = jobs::plan::PlanOptions {
            slide_distance: Some(distance),
            ..Default::default()
        };
        let p = jobs::plan::plan(&s, &options, &Backend::Cpu, &Silent).unwrap();
        assert!(
            p.passed(),
            "μ {mu}: {:?}",
            p.checks.iter().map(|c| &c.failures).collect::<Vec<_>>()
        );
        let slide = p.slide.expect("a slide");
        assert!((slide.distance.abs() - distance).abs() < 1e-9 * distance);
        let check = p.checks.last().unwrap();
        assert!(check.slip_knots > 0);
        let simulated = check.simulated_slide_m;
        assert!(
            (simulated - slide.distance).abs() < 0.01 * distance,
            "μ {mu}: simulated {simulated} vs planned {}",
            slide.distance
        );
        // The rolling members do not slide.
        for c in &p.checks[..p.checks.len() - 1] {
            assert!(
                c.simulated_slide_m.abs() < 1e-9,
                "{}: {}",
                c.name,
                c.simulated_slide_m
            );
        }
        let dir = tempfile::tempdir().unwrap();
        p.save(dir.path()).unwrap();
        assert!(dir.path().join("slide.png").exists());
        let summary: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join("summary.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(summary["plan"]["kind"], kind);
    }
    let dir = tempfile::tempdir().unwrap();
    let o = common::phasedp(dir.path(), &["plan", "--slide-distance", "0.05", "--quiet"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--slide-distance") && err.contains("0.05 m"),
        "{err}"
    );
    for bad in ["0", "-0.01", "20", "nan"] {
        let o = common::phasedp(dir.path(), &["plan", "--slide-distance", bad, "--quiet"]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
    }
    assert!(!dir.path().join("out").exists());
}
