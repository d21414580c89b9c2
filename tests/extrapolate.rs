//! `--extrapolate`: Richardson's 2 V_h − V_2h from the grid and its nested grid, against the
//! exact grid-free optimum on the canonical and random scenarios at two sizes.

use phasedp::jobs;
use phasedp::progress::Silent;
use phasedp::solver::backend::Backend;
use phasedp::solver::dp::SolveOptions;

mod common;

#[test]
fn extrapolated_start_cost_is_far_closer_to_the_exact_optimum() {
    let mut rng = common::rng();
    let mut cases = vec![phasedp::model::tipping::scenario::Scenario::default()];
    while cases.len() < 3 {
        let s = common::random_scenario(&mut rng);
        // The exact plan must stay inside the grid's θ̇ range (its peak speed is at the switch),
        // or the grid's problem is not the exact one.
        if common::bang_bang_optimum(&s).is_some_and(|(_, _, v)| v < 0.9 * s.grid.theta_dot[1]) {
            cases.push(s);
        }
    }
    let options = SolveOptions {
        extrapolate: true,
        ..Default::default()
    };
    for base in &cases {
        let exact = common::bang_bang_optimum(base).unwrap().0;
        for n in [513, 1025] {
            let mut s = base.clone();
            s.grid.size = [n, n];
            let r = jobs::solve::solve(&s, &options, &Backend::Cpu, &Silent).unwrap();
            let e = r.extrapolation.as_ref().expect("extrapolated");
            assert_eq!(e.coarse_size, [n.div_ceil(2), n.div_ceil(2)]);
            let fine = e.start_cost_s[0].unwrap() / exact - 1.0;
            let Some(coarse) = e.start_cost_s[1].map(|v| v / exact - 1.0) else {
                // The nested grid does not reach the goal from the start (a slow block whose
                // optimum dips through a funnel thinner than its cell): nothing to combine.
                println!("nested grid unreachable: grid {fine:e}, {s:?}");
                assert_eq!(r.start_cost_s, e.start_cost_s[0]);
                assert!(*base != phasedp::model::tipping::scenario::Scenario::default());
                continue;
            };
            let ext = r.start_cost_s.unwrap() / exact - 1.0;
            let summary = r.summary();
            if summary["extrapolation"]["start_cost_combined"] != true {
                // The third grid did not show first order: the grid's value stands.
                println!("not combined: grid {fine:e}, nested grid {coarse:e}, {s:?}");
                assert_eq!(r.start_cost_s, e.start_cost_s[0]);
                assert!(*base != phasedp::model::tipping::scenario::Scenario::default());
                continue;
            }
            // Closer than the grid's own value wherever combined, and on the canonical scenario
            // within 0.01% at 1025².
            println!("{n}: grid {fine:e}, extrapolated {ext:e}");
            assert!(
                ext.abs() < 0.6 * fine.abs(),
                "{n}: extrapolated {ext:e}, grid {fine:e}, {s:?}"
            );
            if n == 1025 && *base == phasedp::model::tipping::scenario::Scenario::default() {
                assert!(ext.abs() < 1e-4, "canonical: {ext:e}");
            }
            let summary = r.summary();
            assert_eq!(
                summary["extrapolation"]["fine_start_cost_s"],
                e.start_cost_s[0].unwrap()
            );
            if n == 1025 {
                let reach = jobs::reach::reach(
                    &s,
                    &options,
                    jobs::reach::Budget::Factor(1.25),
                    &Backend::Cpu,
                    &Silent,
                )
                .unwrap();
                assert_eq!(reach.start_cost_s, r.start_cost_s);
                assert_eq!(reach.reach.time_to_go, r.value_column_major());
            }
        }
    }
}

#[test]
fn extrapolate_needs_odd_sizes_and_is_refused_by_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let o = common::phasedp(
        dir.path(),
        &["solve", "--extrapolate", "--grid", "64x65", "--quiet"],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("a grid of 65x65"));
    let o = common::phasedp(
        dir.path(),
        &[
            "sweep",
            "--extrapolate",
            "--vary",
            "contact.friction=1.3:1.5:2",
            "--grid",
            "65x65",
            "--quiet",
        ],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(!dir.path().join("out").exists());
}
