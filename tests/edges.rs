//! The physical edges: scenarios built to violate each tipping threshold, goals that cannot be
//! reached for reasons other than the start, and the names `t_star_s` (the exact optimum) and
//! `start_cost_s` (the grid's value) meaning one thing in every command.

use phasedp::backend::Backend;
use phasedp::dp::SolveOptions;
use phasedp::jobs;
use phasedp::progress::Silent;
use phasedp::scenario::Scenario;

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
                format!("μ = {}", low_mu.contact.friction),
            ),
            (
                &low_a1,
                "a1 > (l/w)(g − a2)",
                format!("a1 = {} m/s²", low_a1.palm.max_accel[0]),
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
/// never optimistic by more than the grid's error).
#[test]
fn t_star_is_the_exact_optimum_and_start_cost_the_grid_value() {
    let mut rng = common::rng();
    for k in 0..3 {
        let mut s = if k == 0 {
            Scenario::default()
        } else {
            common::random_scenario(&mut rng)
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
        for summary in [&solved, &reached_summary, &planned.summary()] {
            let t = summary["t_star_s"].as_f64().unwrap();
            assert!((t - exact).abs() <= 1e-9 * exact, "{t} vs {exact}");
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
