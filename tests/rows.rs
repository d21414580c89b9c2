//! Problems given by constraint rows (`model::rows`): the cone against a brute-force search,
//! the solve against closed forms, GPU against CPU, and the file's refusals.

mod common;

use common::{random_rows as random_problem, rows_arrays as arrays};
use phasedp::model::rows::plan::time_optimal;
use phasedp::model::rows::{npz, RowProblem};
use phasedp::solver::backend::Backend;
use phasedp::solver::cone::ConeModel;
use phasedp::solver::dp::{default_dt, Method, Problem, SolveOptions};
use phasedp::solver::rollout::start_cost_at;
use rand::SeedableRng;

/// `|s̈| <= accel` and `ṡ <= cap`, as rows `[a, b, d, c]`.
fn capped_integrator(accel: f64, cap: f64) -> impl Fn(f64) -> Vec<[f64; 4]> {
    move |_| {
        vec![
            [1.0, 0.0, 0.0, -accel],
            [-1.0, 0.0, 0.0, -accel],
            [0.0, 1.0, 0.0, -cap * cap],
        ]
    }
}

/// V(start) of the march on the CPU at `n`² nodes (10 controls), the problem's own start.
fn march_start_cost(problem: &RowProblem, n: usize) -> f64 {
    let grid = problem.grid_of(Some([n, n]));
    let field = Backend::Cpu.cone_field(problem, &grid).unwrap();
    let (dp_problem, _) = Problem::of_model(problem, problem.dp_params(10), field).unwrap();
    let solution = Backend::Cpu
        .solve(&dp_problem, &SolveOptions::default(), |_, _| {})
        .unwrap();
    start_cost_at(&dp_problem, &solution, problem.start).unwrap()
}

/// The least time from rest to rest over `length` with `|s̈| <= accel`, `ṡ <= cap`.
fn capped_rest_to_rest(length: f64, accel: f64, cap: f64) -> f64 {
    if length >= cap * cap / accel {
        length / cap + cap / accel
    } else {
        2.0 * (length / accel).sqrt()
    }
}

/// `[L, U]` by brute force: every row's boundary `s̈ = −(b ṡ² + d ṡ + c)/a` is a candidate, and
/// the least and greatest candidates that satisfy every row (to a relative 1e-12) are the bounds.
fn brute_force(rows: &[[f64; 4]], sdot: f64) -> Option<(f64, f64)> {
    let holds = |u: f64| {
        rows.iter().all(|&[a, b, d, c]| {
            let value = a * u + b * sdot * sdot + d * sdot + c;
            value
                <= 1e-12
                    * (a.abs() * u.abs() + (b * sdot * sdot).abs() + (d * sdot).abs() + c.abs())
        })
    };
    let candidates: Vec<f64> = rows
        .iter()
        .filter(|r| r[0] != 0.0)
        .map(|&[a, b, d, c]| -(b * sdot * sdot + d * sdot + c) / a)
        .filter(|&u| holds(u))
        .collect();
    let lower = candidates.iter().cloned().fold(f64::INFINITY, f64::min);
    let upper = candidates.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    // Unbounded on a side: some direction from a candidate stays feasible forever.
    let bounded =
        lower.is_finite() && !holds(lower - 1.0 - lower.abs()) && !holds(upper + 1.0 + upper.abs());
    (bounded && lower <= upper).then_some((lower, upper))
}

#[test]
fn the_cone_of_rows_matches_a_brute_force_search_at_every_node() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let (mut nodes, mut feasible) = (0, 0);
    for _ in 0..20 {
        let problem = random_problem(&mut rng);
        let grid = problem.grid_of(Some([33, 41]));
        let field = Backend::Cpu.cone_field(&problem, &grid).unwrap();
        for i in 0..grid.nt() {
            let rows = problem.rows_at(grid.theta.coord(i));
            for j in 0..grid.nd() {
                let sdot = grid.theta_dot.coord(j);
                let k = grid.index(i, j);
                nodes += 1;
                match brute_force(&rows, sdot) {
                    Some((lower, upper)) => {
                        feasible += 1;
                        assert_eq!(field.feasible[k], 1, "node ({i}, {j})");
                        let tol = 1e-5 * (1.0 + lower.abs().max(upper.abs()));
                        assert!(
                            (field.lower[k] as f64 - lower).abs() <= tol,
                            "L at ({i}, {j}): {} vs {lower}",
                            field.lower[k]
                        );
                        assert!(
                            (field.upper[k] as f64 - upper).abs() <= tol,
                            "U at ({i}, {j}): {} vs {upper}",
                            field.upper[k]
                        );
                    }
                    // f32 rounding may open or close a cone that is empty or a point to 1e-6.
                    None => {
                        let f64_bounds = problem.bounds(grid.theta.coord(i), sdot);
                        assert!(
                            field.feasible[k] == 0
                                || f64_bounds
                                    .is_some_and(|(l, u)| (u - l).abs() < 1e-5 * (1.0 + u.abs())),
                            "node ({i}, {j}) feasible in the field, not by brute force"
                        );
                    }
                }
            }
        }
    }
    println!("{feasible} of {nodes} nodes feasible");
    assert!(
        feasible > nodes / 4 && feasible < nodes,
        "{feasible} of {nodes}"
    );
}

#[test]
fn the_capped_double_integrator_solves_to_its_closed_form_from_above() {
    let (length, accel, cap) = (1.0, 1.0, 0.5);
    let exact = capped_rest_to_rest(length, accel, cap);
    for (n, tolerance) in [(513, 0.02), (1025, 0.005)] {
        let problem = RowProblem::new(
            arrays(
                &[0.0, length],
                capped_integrator(accel, cap),
                [0.0, 0.0],
                [length, 0.0, 0.0],
                [0.0, 0.6],
            ),
            "arrays",
        )
        .unwrap();
        let v = march_start_cost(&problem, n);
        let error = v / exact - 1.0;
        println!("{n}²: V(start) {v:.6} s against {exact:.6} s ({error:+.3e})");
        assert!(error >= -1e-6, "{n}²: below the optimum");
        assert!(error <= tolerance, "{n}²: {error:+.3e}");
    }
}

/// Random rows by both methods, and value iteration on a drag problem that stops at its end
/// (its nodes enter the goal along [`goal_arc`]'s exact arcs too).
///
/// [`goal_arc`]: phasedp::solver::cpu::value_iteration::goal_arc
#[test]
fn gpu_and_cpu_agree_to_the_bit_on_rows() {
    let Some(gpu) = common::gpu() else { return };
    let gpu = Backend::Gpu(Box::new(gpu));
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let drag = |_: f64| vec![[1.0, 0.0, 0.8, -1.0], [-1.0, 0.0, -0.8, -1.0]];
    let stops = RowProblem::new(
        arrays(&[0.0, 1.0], drag, [0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0]),
        "arrays",
    )
    .unwrap();
    let mut cases: Vec<(RowProblem, Vec<Method>)> = (0..3)
        .map(|_| (random_problem(&mut rng), Method::ALL.to_vec()))
        .collect();
    cases.push((stops, vec![Method::ValueIteration]));
    for (problem, methods) in cases {
        let grid = problem.grid_of(Some([65, 49]));
        let cpu_field = Backend::Cpu.cone_field(&problem, &grid).unwrap();
        let gpu_field = gpu.cone_field(&problem, &grid).unwrap();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&cpu_field.lower), bits(&gpu_field.lower));
        assert_eq!(bits(&cpu_field.upper), bits(&gpu_field.upper));
        let (dp_problem, _) =
            Problem::of_model(&problem, problem.dp_params(10), cpu_field).unwrap();
        for method in methods {
            let options = SolveOptions::for_method(method);
            let cpu = Backend::Cpu
                .solve(&dp_problem, &options, |_, _| {})
                .unwrap();
            let on_gpu = gpu.solve(&dp_problem, &options, |_, _| {}).unwrap();
            assert_eq!(bits(&cpu.value), bits(&on_gpu.value), "{method}");
            assert_eq!(cpu.policy, on_gpu.policy, "{method}");
            assert!(
                cpu.value
                    .iter()
                    .filter(|v| v.is_finite() && **v > 0.0)
                    .count()
                    > 100,
                "{method}"
            );
            if method == Method::ValueIteration && problem.goal[1] == problem.goal[2] {
                assert!(
                    cpu.policy.contains(&dp_problem.dp.controls),
                    "no arc chosen"
                );
            }
        }
    }
}

#[test]
fn a_problem_survives_a_round_trip_through_its_file() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let mut problem = random_problem(&mut rng);
    problem.grid = Some([65, 33]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.npz");
    npz::save(&problem, &path).unwrap();
    let loaded = npz::load(&path).unwrap();
    assert_eq!(loaded.problem, problem);
    assert_eq!(loaded.sha256.len(), 64);
    assert_eq!(problem.cone_params().row_count, 6);
}

#[test]
fn the_grid_free_plan_of_the_capped_integrator_is_its_closed_form() {
    use phasedp::model::rows::plan::{constraint_check, time_optimal};
    let (length, accel, cap) = (1.0, 1.0, 0.5);
    let problem = RowProblem::new(
        arrays(
            &[0.0, length],
            capped_integrator(accel, cap),
            [0.0, 0.0],
            [length, 0.0, 0.0],
            [0.0, 0.6],
        ),
        "arrays",
    )
    .unwrap();
    for steps in [1000, 8000, 64000] {
        let profile = time_optimal(&problem, steps).unwrap();
        let exact = capped_rest_to_rest(length, accel, cap);
        let check = constraint_check(&problem, &profile, 10);
        assert_eq!(
            profile.check.to_bits(),
            check.to_bits(),
            "the refinement's own reading"
        );
        println!(
            "{steps} steps: T {:.12} against {exact:.12} ({:+.3e}), {} switches {:?}, check {check:.3e}",
            profile.duration,
            profile.duration / exact - 1.0,
            profile.switches.len(),
            profile.switches.iter().map(|s| (s.s, s.from, s.to)).collect::<Vec<_>>()
        );
        // Full push to the cap at s = v²/2a, the cap, full brake from 1 − v²/2a.
        let at = [
            cap * cap / (2.0 * accel),
            length - cap * cap / (2.0 * accel),
        ];
        assert!(
            (profile.duration / exact - 1.0).abs() < 1e-8,
            "{steps} steps"
        );
        assert_eq!(profile.switches.len(), 2);
        for (switch, s) in profile.switches.iter().zip(at) {
            assert!(
                (switch.s - s).abs() < 1e-8,
                "switch at {} against {s}",
                switch.s
            );
        }
        assert!(check <= 1e-9, "{steps} steps: check {check:e}");
    }
}

/// The grid-free plan against the grid DP on problems whose rows vary along `s` (an
/// acceleration limit that narrows and widens, a velocity cap that dips): the DP's V(start) is
/// an upper bound of the optimum, so the plan is at most it, and within 1% of it at 513².
#[test]
fn the_grid_free_plan_is_below_the_dp_and_close_to_it() {
    let stages: Vec<f64> = (0..=40).map(|i| i as f64 / 40.0).collect();
    for (k, (wave, dip)) in [(0.5, 0.2), (0.3, 0.6), (0.7, 0.4)].into_iter().enumerate() {
        let rows = move |s: f64| {
            let accel = 1.0 + wave * (7.0 * s).sin();
            let cap = 0.6 - dip * 0.5 * (1.0 + (9.0 * s).cos()) * 0.5;
            vec![
                [1.0, 0.0, 0.0, -accel],
                [-1.0, 0.1, 0.0, -accel],
                [0.0, 1.0, 0.0, -cap * cap],
            ]
        };
        let problem = RowProblem::new(
            arrays(&stages, rows, [0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.7]),
            "arrays",
        )
        .unwrap();
        let profile = time_optimal(&problem, 4096).unwrap();
        let v = march_start_cost(&problem, 513);
        println!(
            "problem {k}: plan {:.6} s, DP at 513² {v:.6} s ({:+.3e}), {} switch points",
            profile.duration,
            v / profile.duration - 1.0,
            profile.switches.len()
        );
        assert!(
            profile.duration <= v * (1.0 + 1e-6),
            "the plan is above the DP's bound"
        );
        assert!(
            v <= profile.duration * 1.01,
            "DP {v} against the plan {}",
            profile.duration
        );
    }
}

/// The plan converges in its integration steps on fixed rows: the duration moves by less than
/// 1e-8 relative from 1024 to 16384 steps, and the constraint check falls at second order
/// (measured 4.8e-8, 3.0e-9, 1.9e-10 at 1024, 4096, 16384 steps).
#[test]
fn the_plan_converges_in_its_steps() {
    use phasedp::model::rows::plan::{constraint_check, time_optimal};
    let stages: Vec<f64> = (0..=40).map(|i| i as f64 / 40.0).collect();
    let rows = |s: f64| {
        let accel = 1.0 + 0.5 * (7.0 * s).sin();
        let cap = 0.6 - 0.1 * (1.0 + (9.0 * s).cos()) * 0.5;
        vec![
            [1.0, 0.0, 0.0, -accel],
            [-1.0, 0.1, 0.0, -accel],
            [0.0, 1.0, 0.0, -cap * cap],
        ]
    };
    let problem = RowProblem::new(
        arrays(&stages, rows, [0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.7]),
        "arrays",
    )
    .unwrap();
    let plans: Vec<_> = [1024, 4096, 16384]
        .iter()
        .map(|&steps| time_optimal(&problem, steps).unwrap())
        .collect();
    let checks: Vec<f64> = plans
        .iter()
        .map(|p| constraint_check(&problem, p, 10))
        .collect();
    for (plan, check) in plans.iter().zip(&checks) {
        assert_eq!(plan.check.to_bits(), check.to_bits());
    }
    println!(
        "durations {:?}, checks {checks:?}",
        plans.iter().map(|p| p.duration).collect::<Vec<_>>()
    );
    assert!((plans[0].duration / plans[2].duration - 1.0).abs() < 1e-8);
    // Samples are added until the rows hold between them (to 1e-9), at any step count.
    assert!(checks.iter().all(|&c| c <= 1e-9), "{checks:?}");
}

/// The least time from rest to rest over `length` with `|s̈ + k ṡ| <= accel`: full push, then
/// full brake (a linear system with real eigenvalues switches once). Over a push from rest to
/// `v` the path covers `∫ w dw / (A − k w) = −v/k − (A/k²) ln(1 − k v / A)` in
/// `−ln(1 − k v / A) / k`; a brake from `v` to rest `v/k − (A/k²) ln(1 + k v / A)` in
/// `ln(1 + k v / A) / k`; the switch speed where the two lengths add to `length`, by bisection.
fn drag_rest_to_rest(length: f64, accel: f64, k: f64) -> f64 {
    let push = |v: f64| -v / k - accel / (k * k) * (1.0 - k * v / accel).ln();
    let brake = |v: f64| v / k - accel / (k * k) * (1.0 + k * v / accel).ln();
    let (mut lo, mut hi) = (0.0, accel / k);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if push(mid) + brake(mid) < length {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let v = 0.5 * (lo + hi);
    (-(1.0 - k * v / accel).ln() + (1.0 + k * v / accel).ln()) / k
}

/// V(start) by `method` on the CPU at `n`² nodes (10 controls); value iteration's step is
/// `dt_scale` times the default rule's.
fn start_cost(problem: &RowProblem, n: usize, method: Method, dt_scale: f32) -> Option<f64> {
    let grid = problem.grid_of(Some([n, n]));
    let field = Backend::Cpu.cone_field(problem, &grid).unwrap();
    let (mut p, _) = Problem::of_model(problem, problem.dp_params(10), field).unwrap();
    p.dp.dt = default_dt(&grid, Some(p.dp.goal_theta_dot())) * dt_scale;
    let options = SolveOptions::for_method(method);
    let solution = Backend::Cpu.solve(&p, &options, |_, _| {}).unwrap();
    start_cost_at(&p, &solution, problem.start)
}

/// A `d·ṡ` term (viscous drag: `|s̈ + k ṡ| <= A`), which TOPP's `x = ṡ²` form cannot hold: the
/// grid-free plan against the closed form of [`drag_rest_to_rest`], and the march on a fine grid
/// an upper bound within 1% (measured: plan 2.1081756518 s, closed form 2.1081756580 s, march at
/// 1025² 2.1098 s).
#[test]
fn a_drag_term_is_solved_alike_by_the_plan_the_closed_form_and_the_march() {
    let (accel, drag) = (1.0, 0.8);
    let rows = move |_: f64| vec![[1.0, 0.0, drag, -accel], [-1.0, 0.0, -drag, -accel]];
    let problem = RowProblem::new(
        arrays(&[0.0, 1.0], rows, [0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0]),
        "arrays",
    )
    .unwrap();
    let exact = drag_rest_to_rest(1.0, accel, drag);
    let plan = time_optimal(&problem, 4096).unwrap().duration;
    let march = start_cost(&problem, 1025, Method::March, 1.0).unwrap();
    println!("drag: plan {plan:.10} s, closed form {exact:.10} s, march 1025² {march:.6} s");
    assert!(
        (plan / exact - 1.0).abs() < 1e-7,
        "plan {plan} against the closed form {exact}"
    );
    assert!(
        exact <= march * (1.0 + 1e-6),
        "closed form {exact} above the march {march}"
    );
    assert!(
        march <= exact * 1.01,
        "march {march} against the closed form {exact}"
    );
}

/// Drag, push and a speed cap that all vary along s (no closed form): the plan against value
/// iteration, the paper's fixed-step method, which shares with the plan only the rows' cone, and
/// against the march. Value iteration is first order in its step (here half the default
/// rule's) and not monotone in the grid; measured +1.25% at 513² and +0.83% at 1025², both
/// above the plan, the march +0.096% at 1025².
#[test]
fn a_drag_that_varies_along_s_is_planned_to_what_value_iteration_converges_to() {
    let rows = |s: f64| {
        let drag = 0.4 + 0.8 * s;
        let push = 1.2 - 0.5 * s;
        let cap: f64 = 0.75;
        vec![
            [1.0, 0.0, drag, -push],
            [-1.0, 0.0, -drag, -push],
            [0.0, 1.0, 0.0, -cap * cap],
        ]
    };
    let stages: Vec<f64> = (0..=8).map(|i| i as f64 / 8.0).collect();
    let problem = RowProblem::new(
        arrays(&stages, rows, [0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0]),
        "arrays",
    )
    .unwrap();
    let plan = time_optimal(&problem, 4096).unwrap().duration;
    let vi: Vec<f64> = [513, 1025]
        .iter()
        .map(|&n| start_cost(&problem, n, Method::ValueIteration, 0.5).unwrap() / plan - 1.0)
        .collect();
    let march = start_cost(&problem, 1025, Method::March, 1.0).unwrap() / plan - 1.0;
    println!("plan {plan:.6} s; value iteration at 513², 1025² {vi:?}, march at 1025² {march:+.2e}, relative");
    assert!(vi.iter().all(|e| (0.0..0.02).contains(e)), "{vi:?}");
    assert!(vi[1] < 0.015, "{vi:?}");
    assert!((-1e-6..0.005).contains(&march), "{march}");
}

/// Rows without a `d·ṡ` term, varying along s, some with a small `a` (steep edges).
fn random_linear_rows(rng: &mut impl rand::Rng, cap: f64) -> RowProblem {
    let stages: Vec<f64> = (0..=8).map(|i| i as f64 / 8.0).collect();
    let table: Vec<Vec<[f64; 4]>> = stages
        .iter()
        .map(|_| {
            let mut rows: Vec<[f64; 4]> = (0..6)
                .map(|k| {
                    let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                    [
                        sign * rng.random_range(0.02..2.0),
                        rng.random_range(-1.0..1.0),
                        0.0,
                        -rng.random_range(0.5..3.0),
                    ]
                })
                .collect();
            rows.push([0.0, 1.0, 0.0, -cap * cap]);
            rows
        })
        .collect();
    let rows = |s: f64| table[(s * 8.0).round() as usize].clone();
    RowProblem::new(
        arrays(&stages, rows, [0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0]),
        "arrays",
    )
    .unwrap()
}

/// The maximum velocity curve (found in closed form where no row has a `d·ṡ` term) against a
/// search of the cone test itself: a scan of ṡ² down from the axis' top, then bisection.
#[test]
fn the_maximum_velocity_curve_is_where_the_cone_test_ends() {
    use rand::Rng;
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let mut compared = 0;
    for _ in 0..20 {
        let cap = rng.random_range(0.3..1.5);
        let problem = random_linear_rows(&mut rng, cap);
        let top = 4.0;
        for _ in 0..50 {
            let s: f64 = rng.random_range(0.0..1.0);
            let inside = |x: f64| problem.bounds(s, x.sqrt()).is_some();
            let found = problem.limit_x(s);
            let scan = (0..=4000)
                .rev()
                .map(|k| top * k as f64 / 4000.0)
                .find(|&x| inside(x));
            let Some(x0) = scan else {
                assert!(
                    found.is_none(),
                    "s = {s}: no state in the scan, found {found:?}"
                );
                continue;
            };
            let (mut lo, mut hi) = (x0, (x0 + top / 4000.0).min(top));
            if inside(hi) {
                lo = hi;
            }
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if inside(mid) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let found = found.expect("the scan found a state");
            assert!(
                (found - lo).abs() <= 1e-9 * (1.0 + lo),
                "s = {s}: limit_x {found}, search {lo}"
            );
            compared += 1;
        }
    }
    assert!(compared > 500, "{compared}");
}

/// A plan along edges that bend and turn between its steps (rows with a small `a`) holds the
/// rows between its samples as the check reads them (ṡ² and s̈ by cubics in s), and the
/// duration does not move with the samples added.
#[test]
fn the_plan_holds_steep_edges_between_its_samples() {
    use phasedp::model::rows::plan::{constraint_check, time_optimal, Arc};
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let mut planned = 0;
    for _ in 0..10 {
        // A cap every other problem: profiles that ride the maximum velocity curve too.
        let cap = if planned % 2 == 0 { 10.0 } else { 0.8 };
        let problem = random_linear_rows(&mut rng, cap);
        let Ok(plan) = time_optimal(&problem, 1024) else {
            continue;
        };
        planned += 1;
        let fine = time_optimal(&problem, 16384).unwrap();
        let on_limit = plan.samples.iter().any(|p| p.arc == Arc::Limit);
        let check = constraint_check(&problem, &plan, 10);
        // The reading the plan carries is the check's own, to the bit.
        assert_eq!(plan.check.to_bits(), check.to_bits());
        println!(
            "duration {} (16384 steps: {}), check {check:.2e}, on the curve: {on_limit}, {} samples",
            plan.duration,
            fine.duration,
            plan.samples.len()
        );
        assert!((plan.duration / fine.duration - 1.0).abs() < 1e-8);
        // Refined to 1e-9 within a budget of samples (these rows are steeper than a robot's).
        assert!(
            check <= 1e-8,
            "check {check:.3e} (on the curve: {on_limit})"
        );
    }
    assert!(planned >= 5, "{planned}");
}

/// A plan of a given duration on the capped double integrator (`|s̈| <= 1`, `ṡ <= 0.5`, rest to
/// rest over 1): accelerate to a cruise speed v, cruise, brake, so `T = v + 1/v`; v is the
/// root below 1 of that. Below the optimum (2.5 s) there is none.
#[test]
fn a_plan_of_a_given_duration_cruises_at_its_closed_form_speed() {
    use phasedp::model::rows::plan::with_duration;
    let stages = [0.0, 0.5, 1.0];
    let problem = RowProblem::new(
        arrays(
            &stages,
            capped_integrator(1.0, 0.5),
            [0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 0.6],
        ),
        "arrays",
    )
    .unwrap();
    for duration in [2.6, 3.0, 4.5, 10.0] {
        let (profile, cap) = with_duration(&problem, 1024, duration).unwrap();
        let v = 0.5 * (duration - (duration * duration - 4.0f64).sqrt());
        println!(
            "T {duration}: cap {cap} (closed form {v}), duration {}",
            profile.duration
        );
        assert!(
            (profile.duration / duration - 1.0).abs() < 1e-9,
            "{}",
            profile.duration
        );
        assert!((cap / v - 1.0).abs() < 1e-7, "cap {cap}, closed form {v}");
        let top = profile.samples.iter().map(|p| p.sdot).fold(0.0, f64::max);
        assert!(
            top <= v * (1.0 + 1e-7),
            "top speed {top} above the cruise {v}"
        );
    }
    let refused = with_duration(&problem, 1024, 2.4).unwrap_err();
    assert!(refused.contains("optimum"), "{refused}");
}

/// A brake arc that rides the maximum velocity curve back from the goal and leaves it between
/// two step points, where its slope `2L` meets the curve's: `ṡ² <= 2 − s`, `s̈ <= 3`,
/// `s̈ >= ṡ² − 1.85`, from rest to `(1, ṡ <= 1)`. Backward from the goal's corner on the curve
/// (`2L = 2(x − 1.85) < −1`, the curve's slope) the arc rides it down to `x = 1.35`, `s = 0.65`,
/// and leaves it there. Held stages that rode on past that point put the arc from there a few
/// 1e-6 off in ṡ at the next step point (path 80 of `toppra_compare.py --success`: a jump of
/// 4e-6 in ṡ that no sample could hold, check 3e-6); the profile switches from braking to the
/// curve at 0.65 and holds every row.
#[test]
fn a_brake_arc_leaves_the_curve_where_its_slope_meets_the_curves() {
    use phasedp::model::rows::plan::{constraint_check, time_optimal, Arc};
    let stages: Vec<f64> = (0..=10).map(|k| k as f64 / 10.0).collect();
    let problem = RowProblem::new(
        arrays(
            &stages,
            |s| {
                vec![
                    [1.0, 0.0, 0.0, -3.0],
                    [-1.0, 1.0, 0.0, -1.85],
                    [0.0, 1.0, 0.0, -(2.0 - s)],
                ]
            },
            [0.0, 0.0],
            [1.0, 0.0, 1.0],
            [0.0, 1.5],
        ),
        "arrays",
    )
    .unwrap();
    for steps in [10, 30, 70] {
        let profile = time_optimal(&problem, steps).unwrap();
        let check = constraint_check(&problem, &profile, 10);
        assert_eq!(profile.check.to_bits(), check.to_bits());
        let onto = profile
            .switches
            .iter()
            .find(|w| w.from == Arc::Brake && w.to == Arc::Limit)
            .expect("the brake arc reaches the curve");
        println!(
            "{steps} steps: switches {:?}, check {check:.3e}",
            profile
                .switches
                .iter()
                .map(|w| (w.s, w.from, w.to))
                .collect::<Vec<_>>()
        );
        assert!((onto.s - 0.65).abs() < 1e-4, "{steps} steps: at {}", onto.s);
        assert!((onto.sdot - 1.35f64.sqrt()).abs() < 1e-4, "{}", onto.sdot);
        assert!(check <= 1e-7, "{steps} steps: check {check:e}");
    }
}

/// The block as a problem of rows (`Scenario::to_problem`: its cone after β is eliminated, a row
/// per pair of the polygon's constraints): at random states the rows' cone is the f64 model's to
/// second order in the stage spacing (the same states feasible, away from the edge), and the
/// rows' grid-free plan (the envelopes in s) is the block's own time-optimal plan (RK4 in time
/// along its two curves), on the canonical block and generated ones with margins.
#[test]
fn the_block_as_rows_has_its_cone_and_its_optimum() {
    use phasedp::model::tipping::scenario::Scenario;
    use phasedp::model::TippingModel;
    use rand::Rng;
    let mut rng = common::rng();
    let mut scenarios = vec![Scenario::default()];
    while scenarios.len() < 4 {
        let mut s = common::random_scenario(&mut rng).with_recommended_margins();
        s.margin.speed = 0.0;
        s.margin.normal_force *= rng.random_range(0.0..4.0);
        scenarios.push(s);
    }
    for s in &scenarios {
        let model = TippingModel::new(s);
        let problem = s.to_problem(4001).unwrap();
        let (mut worst, mut worst_row, mut mismatched, mut compared) = (0.0f64, 0.0f64, 0, 0);
        for _ in 0..20_000 {
            let theta = rng.random_range(s.start.state[0]..s.grid.theta[1]);
            let v = rng.random_range(s.grid.theta_dot[0]..s.grid.theta_dot[1]);
            match (model.bounds(theta, v), problem.bounds(theta, v)) {
                (Some(b), Some((lower, upper))) => {
                    let scale = 1.0 + b.upper.abs().max(b.lower.abs());
                    worst = worst.max((b.lower - lower).abs().max((b.upper - upper).abs()) / scale);
                    // The model's edges as the rows read them: a row value, not amplified by
                    // a row's small `a` as the bound it gives is.
                    worst_row = worst_row
                        .max(problem.worst_row(theta, v, b.upper))
                        .max(problem.worst_row(theta, v, b.lower));
                    compared += 1;
                }
                (None, None) => {}
                _ => mismatched += 1,
            }
        }
        println!("{} rows: {compared} states, worst {worst:.2e} relative, the model's edges {worst_row:.2e} as rows, {mismatched} disagree on feasibility", problem.rows);
        // Second order in the spacing away from the cone's edge; next to it, where two rows meet
        // at a shallow angle, interpolating them moves the corner further (canonical at 4001
        // stages: 9e-5 of the bound's size at worst, 3.4e-3 at 1001, 1.1e-3 at 2001), and where
        // the binding row's `a` is small the bound moves by the row's error over `a` (on 100
        // generated blocks with margins, 20000 states each: up to 1.7e-3). As a row value the
        // model's edges are at most 9.4e-5 there, most below 1e-6.
        assert!(compared > 1000 && worst < 1e-2, "{s:?}");
        assert!(worst_row < 1e-3, "{s:?}");
        assert!(mismatched <= 20, "{mismatched} states of {s:?}");
        let Ok(block) = phasedp::model::tipping::plan::time_optimal(&model, s) else {
            continue;
        };
        // A problem's plan keeps ṡ within its axis (`sdot_range`, here the grid's θ̇ axis); the
        // block's grid-free plan knows no grid. Where the block's plan is faster than the axis
        // (a generated block at 21.5 rad/s against 20: the rows' plan 6.1e-4 slower, capped),
        // the problem gets an axis above it.
        let top = block.points.iter().map(|p| p.theta_dot).fold(0.0, f64::max);
        let problem = if top >= s.grid.theta_dot[1] {
            let mut wide = s.clone();
            wide.grid.theta_dot[1] = 1.5 * top;
            wide.to_problem(4001).unwrap()
        } else {
            problem
        };
        let rows = phasedp::model::rows::plan::time_optimal(&problem, 4096).unwrap();
        let rel = rows.duration / block.duration() - 1.0;
        println!(
            "rows plan {:.9} s, block plan {:.9} s ({rel:+.1e}, {:?}, error {:.1e} s)",
            rows.duration,
            block.duration(),
            block.integration,
            block.integration_error_s
        );
        // Measured 2e-9 … 2.4e-8, the block's plan by its curves in time or (where the maximum
        // velocity curve takes part) by its envelopes over θ.
        assert!(rel.abs() < 1e-6, "{s:?}");
    }
    // A speed margin is no row: refused with a sentence.
    let mut s = Scenario::default();
    s.margin.speed = 0.5;
    let e = s.to_problem(4001).unwrap_err().to_string();
    assert!(e.contains("margin.speed"), "{e}");
}

/// Each sample's `ds̈/ds` is the slope of its arc's `s̈` in closed form: with the push
/// `s̈ <= 1 + |s − 1/2| − ṡ²/2 − ṡ/5` (a kink at the stage point 1/2) and the brake `s̈ >= −2`,
/// rest to rest over 1, the accelerate arc's `s̈ = U(s, ṡ)` has `dU/ds = ±1 − U − U/(5ṡ)`
/// (`dṡ²/ds = 2U`): −1 before the stage point and +1 after it, where the sample is doubled
/// (one of each), and −∞ at the start from rest; the brake arc's is 0.
#[test]
fn each_sample_carries_the_slope_of_its_arcs_acceleration() {
    use phasedp::model::rows::plan::{time_optimal, Arc};
    let stages = [0.0, 0.5, 1.0];
    let rows = |s: f64| {
        vec![
            [1.0, 0.5, 0.2, -(1.0 + (s - 0.5f64).abs())],
            [-1.0, 0.0, 0.0, -2.0],
        ]
    };
    let problem = RowProblem::new(
        arrays(&stages, rows, [0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 3.0]),
        "arrays",
    )
    .unwrap();
    let plan = time_optimal(&problem, 256).unwrap();
    let first = plan.samples[0];
    assert!(
        first.sddot_slope == f64::NEG_INFINITY,
        "{}",
        first.sddot_slope
    );
    let mut at_kink = Vec::new();
    let mut compared = 0;
    for (k, p) in plan.samples.iter().enumerate().skip(1) {
        match p.arc {
            Arc::Accelerate => {
                let side = if p.s < 0.5 {
                    -1.0
                } else if p.s > 0.5 {
                    1.0
                } else {
                    at_kink.push(p.sddot_slope);
                    // The first of the pair reads the interval before the point.
                    if plan.samples[k - 1].s < 0.5 {
                        -1.0
                    } else {
                        1.0
                    }
                };
                let u = p.sddot;
                let expected = side - u - u / (5.0 * p.sdot);
                assert!(
                    (p.sddot_slope - expected).abs() <= 1e-9 * (1.0 + expected.abs()),
                    "s = {}: {} against {expected}",
                    p.s,
                    p.sddot_slope
                );
                compared += 1;
            }
            Arc::Brake => assert_eq!(p.sddot_slope, 0.0, "s = {}", p.s),
            Arc::Limit => {}
        }
    }
    assert!(compared > 50, "{compared}");
    assert_eq!(at_kink.len(), 2, "{at_kink:?}");
}

/// The envelope from the start across a change of binding row inside a step, where the rows do
/// not depend on ṡ (`s̈ <= 1 + 2s` and `s̈ <= 2.5 − s`, crossing at s = 1/2, inside the step from
/// 1/3 to 2/3 of a 3-step plan): a single RK4 step there is Simpson's rule on a kinked `U` (ṡ²
/// at 2/3 off by 0.028, and an embedded error estimate reads 0 where `U` does not depend on
/// `ṡ`), so the step must be split; `R(s)² = 2 ∫ U ds` in closed form at the step points.
#[test]
fn an_envelope_steps_across_a_change_of_row_inside_a_step() {
    let stages = [0.0, 1.0];
    let rows = |s: f64| {
        vec![
            [1.0, 0.0, 0.0, -(1.0 + 2.0 * s)],
            [1.0, 0.0, 0.0, -(2.5 - s)],
            [-1.0, 0.0, 0.0, -3.0],
        ]
    };
    let problem = RowProblem::new(
        arrays(&stages, rows, [0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 5.0]),
        "arrays",
    )
    .unwrap();
    let plan = time_optimal(&problem, 3).unwrap();
    // 2 ∫ U ds from 0 to s.
    let exact = |s: f64| {
        let first = |s: f64| s + s * s;
        let second = |s: f64| 2.5 * s - 0.5 * s * s;
        2.0 * if s <= 0.5 {
            first(s)
        } else {
            first(0.5) + second(s) - second(0.5)
        }
    };
    let mut compared = 0;
    for (p, reach) in plan.samples.iter().zip(&plan.envelopes[0]) {
        if reach.is_finite() && p.s > 0.0 {
            let x = reach * reach;
            assert!(
                (x - exact(p.s)).abs() <= 1e-10 * (1.0 + x),
                "s = {}: R² {x}, closed form {}",
                p.s,
                exact(p.s)
            );
            compared += 1;
        }
    }
    assert!(compared >= 3, "{compared}");
}

/// A zero-inertia point: the row `(s − 1/2)·s̈ + ṡ² − 1/4 <= 0` with `|s̈| <= 1`, rest to rest
/// over 1. Its `a` vanishes at s = 1/2, where it is the speed limit ṡ <= 1/2; on either side any
/// state above ṡ = 1/2 must push away from it ever harder as s nears 1/2 (`s̈ >= (ṡ² − 1/4) /
/// (1/2 − s)` before, `s̈ <= (1/4 − ṡ²) / (s − 1/2)` after), so the row acts as the cap ṡ <= 1/2
/// over the whole path: the capped double integrator's T = 1/v + v = 2.5 s, with switches at
/// 1/8 (onto the cap), 1/2 (the zero-inertia point, through the maximum velocity curve's dip)
/// and 7/8 (onto the brake). The DP at 513² is above it and within 0.5%.
#[test]
fn a_zero_inertia_point_caps_the_plan_at_its_closed_form() {
    let rows = |s: f64| {
        vec![
            [1.0, 0.0, 0.0, -1.0],
            [-1.0, 0.0, 0.0, -1.0],
            [s - 0.5, 1.0, 0.0, -0.25],
        ]
    };
    let problem = RowProblem::new(
        arrays(&[0.0, 1.0], rows, [0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.5]),
        "arrays",
    )
    .unwrap();
    let exact = capped_rest_to_rest(1.0, 1.0, 0.5);
    let plan = time_optimal(&problem, 4096).unwrap();
    let switches: Vec<f64> = plan.switches.iter().map(|w| w.s).collect();
    println!(
        "duration {} (closed form {exact}), check {:e}, switches {switches:?}",
        plan.duration, plan.check
    );
    assert!(
        (plan.duration / exact - 1.0).abs() < 1e-8,
        "{}",
        plan.duration
    );
    assert!(plan.check <= 1e-9, "{:e}", plan.check);
    for at in [0.125, 0.5, 0.875] {
        assert!(
            switches.iter().any(|&s| (s - at).abs() < 1e-6),
            "no switch at {at}: {switches:?}"
        );
    }
    let v = march_start_cost(&problem, 513);
    println!("513²: V(start) {v}");
    assert!(v >= exact * (1.0 - 1e-6) && v <= exact * 1.005, "{v}");
}
