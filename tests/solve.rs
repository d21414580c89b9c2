//! The Bellman solvers against the exact optimum, closed forms, each other, the rollout, and
//! across backends.

use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::solver::backend::Backend;
use phasedp::solver::dp::{default_dt, Method, Problem, Solution, SolveOptions};
use phasedp::solver::grid::{Axis, Grid};
use phasedp::solver::rollout;

mod common;
use rand::Rng;

/// The canonical T* of the solver issue, computed there independently.
const T_STAR: f64 = 0.241947;

fn solve(backend: &Backend, scenario: &Scenario, method: Method) -> (Problem, Solution) {
    let model = TippingModel::new(scenario);
    let grid = Grid::new(scenario);
    let field = backend.cone_field(&model, &grid).unwrap();
    let mut problem = Problem::tipping(scenario, &model, &field).unwrap();
    problem.dp.dt = default_dt(&grid, Some(scenario.goal.theta_dot));
    let max_passes = if method == Method::March { 50 } else { 100_000 };
    let options = SolveOptions {
        method,
        max_passes,
        ..Default::default()
    };
    let solution = backend.solve(&problem, &options, |_, _| {}).unwrap();
    assert!(
        solution.converged,
        "{method:?} did not converge: residual {}",
        solution.residual
    );
    (problem, solution)
}

fn start_cost(problem: &Problem, solution: &Solution, s: &Scenario) -> f64 {
    let [a, b] = s.start.state;
    rollout::choice(problem, solution, a as f32, b as f32)
        .unwrap()
        .cost as f64
}

fn sized(n: usize) -> Scenario {
    let mut s = Scenario::default();
    s.grid.size = [n, n];
    s
}

#[test]
fn bang_bang_reference_reproduces_the_issue_value() {
    let (t, theta, theta_dot) = common::bang_bang_optimum(&Scenario::default()).unwrap();
    println!("T* = {t:.7} s, switch at ({theta:.5}, {theta_dot:.4})");
    assert!((t - T_STAR).abs() < 2e-6, "T* = {t}");
    assert!((theta - 0.83758).abs() < 1e-4 && (theta_dot - 14.2894).abs() < 1e-3);
    // The optimum's plan of OPTIMUM_STEPS against the time-optimal plan of five times as many
    // steps (error-checked at ten times): within 2e-7 relative on random scenarios.
    let mut rng = common::rng();
    let mut checked = 0;
    while checked < 8 {
        let s = common::random_scenario(&mut rng);
        let model = phasedp::model::TippingModel::new(&s);
        let (Some(fast), Ok(fine)) = (
            phasedp::model::tipping::bang_bang::optimum(&s),
            phasedp::model::tipping::plan::time_optimal(&model, &s),
        ) else {
            continue;
        };
        let error = (fast.time / fine.duration() - 1.0).abs();
        assert!(error <= 2e-7, "{s:?}: {} vs {}", fast.time, fine.duration());
        checked += 1;
    }
}

/// The march's error is first order in the grid spacing: measured +0.49%, +0.26%, +0.14%,
/// +0.072% at 129², 257², 513², 1025² (+0.019% at 4097²). Each doubling must cut it to at most
/// 0.6 of what it was, it must stay above −0.05% (interpolation can undershoot a little, never by
/// more than the crease's own error), and at 257² it must be under 0.4%.
#[test]
fn march_converges_to_the_exact_optimum() {
    let mut errors = Vec::new();
    for n in [129, 257, 513] {
        let s = sized(n);
        let (p, sol) = solve(&Backend::Cpu, &s, Method::March);
        let v = start_cost(&p, &sol, &s);
        let err = v / T_STAR - 1.0;
        println!(
            "{n}²: V(start) = {v:.6} s, error {:+.4}%, {} passes",
            err * 100.0,
            sol.passes
        );
        assert!(err > -5e-4, "{n}²: {err}");
        errors.push(err);
    }
    assert!(errors[1] < 0.004, "{errors:?}");
    assert!(
        errors[1] <= 0.6 * errors[0] && errors[2] <= 0.6 * errors[1],
        "{errors:?}"
    );
}

/// Random feasible scenarios: the march against each one's own exact bang-bang optimum. The
/// error falls at first order overall, but with a constant and a regularity that depend on the
/// scenario (l/w = 2.7, a2/g = 0.83: +2.6%, +1.4%, +0.72%, +0.37% at 257², 513², 1025², 2049²;
/// l/w = 0.86, a2/g = 0.87, a1 = 1.9 m/s²: +0.59%, +0.52%, +0.10%, +0.06%), so we compare two
/// grids four times apart: below 1.5% at 1025², and at most 0.75 of the error at 257².
#[test]
fn march_converges_to_bang_bang_on_random_scenarios() {
    let mut rng = common::rng();
    let mut checked = 0;
    while checked < 2 {
        // Plans that dip below the goal's speed have the next test.
        let mut s = common::random_scenario_without_dip(&mut rng);
        s.grid.theta_dot = [-30.0, 30.0];
        let Some((t_star, _, switch_speed)) = common::bang_bang_optimum(&s) else {
            continue;
        };
        if switch_speed > 28.0 {
            continue;
        }
        let mut errors = Vec::new();
        for n in [257, 1025] {
            s.grid.size = [n, n];
            let (p, sol) = solve(&Backend::Cpu, &s, Method::March);
            errors.push(start_cost(&p, &sol, &s) / t_star - 1.0);
        }
        println!(
            "scenario l {:.4} w {:.4} μ {:.3} a {:?} g {:.3}: T* {t_star:.5}, errors {errors:?}",
            s.block.length, s.block.width, s.contact.friction, s.palm.max_accel, s.world.gravity
        );
        assert!(errors[1].abs() < 0.015, "{errors:?}");
        assert!(
            errors[1].abs() <= 0.75 * errors[0].abs() + 1e-4,
            "{errors:?}"
        );
        checked += 1;
    }
}

/// Where the exact plan slows below the goal's speed on its way in (through a minimum of its L
/// curve, [`common::dip_speed`]), a stage that held the end's brake throughout paid about a cell
/// of θ̇ over the slow stretch (a wide block, seed 5240208583310947279, θ̇min 0.44 rad/s: +2.8% at
/// 513², +0.65% at 2049²); following the rising brake (`follow_stage`), +0.14% and +0.03%. Never
/// below T*, first order (at 2049² at most half the error at 513²), within 0.5% at 513² on that
/// scenario and within 3% on random dipping ones.
#[test]
fn march_converges_through_a_dip_from_above() {
    let mut wide = Scenario::default();
    wide.block.length = 0.11140710217132785;
    wide.block.width = 0.137653568034928;
    wide.contact.friction = 1.0469032750706389;
    wide.world.gravity = 6.407164018492509;
    wide.palm.max_accel = [11.072853203118813, 1.526729504157315];
    let mut cases = vec![wide];
    let mut rng = common::rng();
    for _ in 0..2000 {
        if cases.len() == 3 {
            break;
        }
        let s = common::random_scenario(&mut rng);
        // A dip much slower than a few cells the coarse grid may not pass at all.
        if common::dip_speed(&s).is_some_and(|v| v > 0.25) {
            cases.push(s);
        }
    }
    assert_eq!(cases.len(), 3, "too few random scenarios dip");
    for (case, mut s) in cases.into_iter().enumerate() {
        let least = common::dip_speed(&s).expect("a dip");
        let (t_star, _, _) = common::bang_bang_optimum(&s).unwrap();
        let mut errors = Vec::new();
        for n in [513, 2049] {
            s.grid.size = [n, n];
            let (p, sol) = solve(&Backend::Cpu, &s, Method::March);
            let [a, b] = s.start.state;
            let v = rollout::choice(&p, &sol, a as f32, b as f32)
                .map_or(f64::INFINITY, |c| c.cost as f64);
            errors.push(v / t_star - 1.0);
        }
        println!(
            "l {:.4} w {:.4} μ {:.3} a {:?} g {:.3}: T* {t_star:.5}, θ̇min {least:.3}, errors {errors:?}",
            s.block.length, s.block.width, s.contact.friction, s.palm.max_accel, s.world.gravity
        );
        assert!(errors.iter().all(|&e| e > -1e-5), "{errors:?}");
        // A slow crawl throughout (T* 1.59 s, a1 0.89 m/s²: +1.87% at 513²) pays more than a dip.
        assert!(errors[0] < 0.03, "{errors:?}");
        assert!(errors[1] <= 0.5 * errors[0] + 1e-4, "{errors:?}");
        if case == 0 {
            assert!(errors[0] < 0.005, "wide block at 513²: {errors:?}");
        }
    }
}

/// Value iteration's error falls with refinement too (+2.8%, +1.6% at 257², 513²), and the two
/// methods approach each other.
#[test]
fn value_iteration_converges_and_agrees_with_the_march() {
    let mut gaps = Vec::new();
    for n in [129, 257] {
        let s = sized(n);
        let (pv, vi) = solve(&Backend::Cpu, &s, Method::ValueIteration);
        let (pm, march) = solve(&Backend::Cpu, &s, Method::March);
        let (v_vi, v_m) = (start_cost(&pv, &vi, &s), start_cost(&pm, &march, &s));
        println!(
            "{n}²: value iteration {v_vi:.5} ({} sweeps), march {v_m:.5}",
            vi.passes
        );
        assert!(v_vi > T_STAR * 0.999 && v_vi < T_STAR * 1.06);
        gaps.push((v_vi - v_m).abs() / T_STAR);
    }
    assert!(gaps[1] < gaps[0] && gaps[1] < 0.035, "{gaps:?}");
}

#[test]
fn rollout_duration_matches_the_start_value() {
    for method in [Method::March, Method::ValueIteration] {
        let s = sized(257);
        let (p, sol) = solve(&Backend::Cpu, &s, method);
        let v = start_cost(&p, &sol, &s);
        let r = rollout::rollout_solution(&p, &sol, s.start.state);
        println!("{method:?}: V {v:.6}, rollout {:.6}", r.duration());
        assert!(r.reached_goal);
        assert!(
            (r.duration() / v - 1.0).abs() < 0.005,
            "{method:?}: {} vs {v}",
            r.duration()
        );
        let last = r.samples.last().unwrap();
        assert!(
            last.theta >= s.goal.theta_min - 1e-5 && last.theta_dot <= s.goal.theta_dot[1] + 1e-4
        );
    }
}

/// The double integrator θ̈ = u, |u| <= 1 through the same solver code: goal {x >= 0,
/// 0 <= v <= 0.2} on x in [−1, 0.1], v in [−2, 2]. Max error over reachable nodes away from the
/// reachable set's edge (all 8 neighbours reachable in the closed form) must shrink with the
/// grid. Measured (march): 0.017, 0.0090, 0.0047 s at 65², 129², 257² (first order, under 2 θ̇
/// cells of time); value iteration: 0.071, 0.030, 0.024 s.
#[test]
fn double_integrator_matches_the_closed_form() {
    let bounds = [-1.0, 0.1, -2.0, 2.0];
    let (mut errors, mut vi_errors) = (Vec::new(), Vec::new());
    for n in [65, 129, 257] {
        let grid = Grid {
            theta: Axis {
                min: bounds[0],
                max: bounds[1],
                n,
            },
            theta_dot: Axis {
                min: bounds[2],
                max: bounds[3],
                n,
            },
        };
        for method in [Method::March, Method::ValueIteration] {
            let mut problem = Problem::double_integrator(grid, 1.0, 0.0, [0.0, 0.2], 10);
            problem.dp.dt = default_dt(&grid, Some(problem.dp.goal_theta_dot()));
            let max_passes = if method == Method::March { 50 } else { 100_000 };
            let sol = Backend::Cpu
                .solve(
                    &problem,
                    &SolveOptions {
                        method,
                        max_passes,
                        ..Default::default()
                    },
                    |_, _| {},
                )
                .unwrap();
            let exact = |i: usize, j: usize| {
                common::double_integrator_time(
                    grid.theta.coord(i),
                    grid.theta_dot.coord(j),
                    0.0,
                    0.2,
                    bounds,
                )
            };
            let mut worst = 0.0f64;
            let (mut interior_nodes, mut reached) = (0usize, 0usize);
            let mut worst_at = (0.0, 0.0, 0.0, 0.0);
            for i in 1..n - 1 {
                for j in 1..n - 1 {
                    // States whose full-+1 motion just touches the goal's left edge at θ̇ = 0
                    // (x − v²/2 = xg): across that curve the value has a square-root cusp
                    // (T − |v| = sqrt(2 δ) for an overshoot δ), which no linear interpolation
                    // resolves; we leave out the three cells either side of it.
                    let (x, v) = (grid.theta.coord(i), grid.theta_dot.coord(j));
                    let cusp = v < 0.0
                        && (x - v * v / 2.0).abs()
                            < 3.0 * (grid.theta.step() + v.abs() * grid.theta_dot.step());
                    let interior = !cusp
                        && (0..3).all(|a| (0..3).all(|b| exact(i + a - 1, j + b - 1).is_finite()));
                    if interior {
                        let v = sol.value[i * n + j] as f64;
                        interior_nodes += 1;
                        // Value iteration's conservative interpolation erodes the reachable set
                        // near its edge; the march's exact edge does not.
                        if method == Method::March {
                            assert!(
                                v.is_finite(),
                                "{n}²: node ({i}, {j}) unreachable, exact {}",
                                exact(i, j)
                            );
                        }
                        if v.is_finite() {
                            reached += 1;
                            if (v - exact(i, j)).abs() > worst {
                                worst_at =
                                    (grid.theta.coord(i), grid.theta_dot.coord(j), v, exact(i, j));
                            }
                            worst = worst.max((v - exact(i, j)).abs());
                        }
                    }
                }
            }
            let cell = grid.theta_dot.step();
            let fraction = reached as f64 / interior_nodes as f64;
            println!("{method:?} {n}²: max error {worst:.4} s (θ̇ cell {cell:.4}), {:.1}% of interior nodes reached; worst at (x, v, DP, exact) = {worst_at:?}", 100.0 * fraction);
            assert!(fraction > 0.9, "{method:?} {n}²: only {fraction} reached");
            if method == Method::March {
                assert!(worst < 2.0 * cell, "{n}²: {worst}");
                errors.push(worst);
            } else {
                assert!(worst < 0.15, "{n}²: {worst}");
                vi_errors.push(worst);
            }
        }
    }
    assert!(errors[2] < errors[1] && errors[1] < errors[0], "{errors:?}");
    assert!(
        vi_errors[2] < vi_errors[1] && vi_errors[1] < vi_errors[0],
        "{vi_errors:?}"
    );
}

/// CPU twin against the WGSL stage, for each method: reachable masks identical away from the
/// reachable set's boundary, values within 1e-4 s + 1e-4 relative (both run the same f32
/// operations; a GPU that fuses multiply-adds may pick a different one of two near-equal
/// controls, which moves a value by about the rounding of a stage).
#[test]
fn gpu_matches_cpu_for_both_methods() {
    let Some(gpu) = common::gpu() else { return };
    let gpu = Backend::Gpu(Box::new(gpu));
    let mut rng = common::rng();
    let mut scenarios = vec![sized(65)];
    let mut r = common::random_scenario(&mut rng);
    r.grid.size = [49, 65];
    scenarios.push(r);
    for s in &scenarios {
        for method in [Method::March, Method::ValueIteration] {
            let (p, cpu) = solve(&Backend::Cpu, s, method);
            let (_, gpu_sol) = solve(&gpu, s, method);
            let (nt, nd) = (p.grid.nt(), p.grid.nd());
            let reach = |sol: &Solution| -> Vec<u8> {
                (0..nt * nd)
                    .map(|k| sol.value[(k % nt) * nd + k / nt].is_finite() as u8)
                    .collect()
            };
            let (rc, rg) = (reach(&cpu), reach(&gpu_sol));
            let mut worst = 0.0f32;
            for i in 0..nt {
                for j in 0..nd {
                    let k = i * nd + j;
                    let (a, b) = (cpu.value[k], gpu_sol.value[k]);
                    if a.is_finite() != b.is_finite() {
                        assert!(
                            common::near_boundary(&rc, nt, nd, i, j),
                            "{method:?}: mask differs at ({i}, {j})"
                        );
                    } else if a.is_finite() {
                        worst = worst.max((a - b).abs());
                        assert!(
                            (a - b).abs() <= 1e-4 + 1e-4 * a.abs(),
                            "{method:?} ({i}, {j}): {a} vs {b}"
                        );
                    }
                }
            }
            assert!(rc.contains(&1) && rg.contains(&1));
            println!("{method:?}: CPU vs GPU worst {worst:.2e} s");
        }
    }
}

/// The march's error must not hinge on where the reachable set's edge falls between nodes:
/// shifting the θ̇ grid by fractions of a cell (and using an even node count, so no node sits on
/// θ̇ = 0) moves V(start) by far less than the error itself. (A rounding bug that put a landing
/// point a hair outside its cell once lost the edge at 4096² only: +0.89% there, +0.019% at 4097².)
#[test]
fn march_error_does_not_depend_on_where_the_edge_falls() {
    let mut errors = Vec::new();
    for k in 0..6 {
        let mut s = sized(if k % 2 == 0 { 513 } else { 512 });
        let cell = 40.0 / 512.0;
        let shift = cell * k as f64 / 6.0;
        s.grid.theta_dot = [-20.0 + shift, 20.0 + shift];
        let (p, sol) = solve(&Backend::Cpu, &s, Method::March);
        errors.push(start_cost(&p, &sol, &s) / T_STAR - 1.0);
    }
    println!("errors at six edge positions: {errors:?}");
    let (lo, hi) = errors
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &e| {
            (a.min(e), b.max(e))
        });
    // Measured 0.2018–0.2026% (every stage's control in the cone at both ends).
    assert!(lo > 0.0 && hi < 0.003, "{errors:?}");
    assert!(
        hi - lo < 0.3 * hi,
        "spread {:.4}% of an error of {:.4}%",
        (hi - lo) * 100.0,
        hi * 100.0
    );
}

/// The reachable set must not depend on the node count's parity or size: its area (as a fraction
/// of the feasible area) at 256², 257², 512² and 513² agrees to within 1.5%. (Rounding in the
/// braking control once made the leftward edge's value +inf at even sizes only, and the
/// conservative interpolation next to it then eroded the reachable set by a cell per column: at
/// 1024² it ended at θ̇ = −9 rad/s instead of −15.)
#[test]
fn reachable_set_does_not_depend_on_the_grid() {
    let mut fractions = Vec::new();
    for n in [256, 257, 512, 513] {
        let s = sized(n);
        let model = TippingModel::new(&s);
        let grid = Grid::new(&s);
        let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
        let (_, sol) = solve(&Backend::Cpu, &s, Method::March);
        let feasible = field.feasible.iter().filter(|&&f| f == 1).count() as f64;
        let reached = sol.value.iter().filter(|v| v.is_finite()).count() as f64;
        let negative_edge = sol.rims[grid.theta.nearest(0.8)].edge_neg;
        println!(
            "{n}²: reachable fraction {:.4}, leftward edge at θ = 0.8: {negative_edge:.3} rad/s",
            reached / feasible
        );
        assert!(sol
            .rims
            .iter()
            .all(|r| r.edge_neg == 0.0 || r.edge_neg_value.is_finite()));
        fractions.push(reached / feasible);
    }
    let (lo, hi) = fractions
        .iter()
        .fold((1.0f64, 0.0f64), |(a, b), &f| (a.min(f), b.max(f)));
    assert!(hi / lo - 1.0 < 0.015, "{fractions:?}");
}

/// One rule for value iteration's dt: on every grid and goal the default is a step the options
/// accept, a step below the least is refused, and the refusal's "the default is" is true.
#[test]
fn the_default_dt_obeys_the_least_dt_and_the_message_says_so() {
    use phasedp::solver::dp::least_dt;
    let mut rng = common::rng();
    for n in [33, 65, 129, 257, 513, 1025] {
        for _ in 0..8 {
            let mut s = Scenario::default();
            s.grid.size = [n, n];
            let lo: f64 = rng.random_range(0.0..3.0);
            s.goal.theta_dot = [lo, lo + rng.random_range(0.0..5.0)];
            let grid = Grid::new(&s);
            let goal = s.goal.theta_dot;
            let dt = default_dt(&grid, Some(goal));
            let least = least_dt(&grid, goal);
            assert!(
                dt as f64 >= least,
                "{n}²: default {dt} below the least {least}"
            );
            let mut options = SolveOptions::for_method(Method::ValueIteration);
            options.dt = Some(dt);
            options.validate(&grid, Some(goal)).unwrap();
            options.dt = Some((0.99 * least) as f32);
            let e = options.validate(&grid, Some(goal)).unwrap_err().to_string();
            let said: f64 = e
                .split("the default is ")
                .nth(1)
                .and_then(|r| r.split(' ').next())
                .and_then(|x| x.parse().ok())
                .unwrap_or_else(|| panic!("no default in: {e}"));
            // Printed to 4 digits.
            assert!(said >= least * (1.0 - 1e-3), "{e}");
        }
    }
}

/// Issue 25's accuracy through slow passages: on random blocks whose optimum dips on its way
/// into the goal ([`common::dip_speed`], however slow), the block that slows to 0.1 rad/s
/// ([`common::slow_dip`]) and the one that slows to 0.046 rad/s, under one θ̇ cell of 513²
/// ([`common::sub_cell_dip`]), V(start) is never below T*, first order or better (the error at
/// 1025² at most 0.7 of that at 513²) and within 3% of T* at 513² and 1% at 1025²; the two
/// named blocks within the issue's 2% and 0.5%, and of the random ones all but three of ten.
/// Measured (`PHASEDP_SEED=1 PHASEDP_DIPS=30`, `--nocapture`): the sub-cell dip +0.82% and
/// +0.19% (the followed bound moved by its sag: without it +0.025% and +0.0065%, but below T*
/// on coarser grids); the others +0.08…+1.09% at 513², +0.03…+0.57% at 1025², the worst a crawl
/// (a1 0.57 m/s², T* 1.34 s, never faster than 1 rad/s), not a dip.
#[test]
fn slow_passages_are_solved_to_the_issue_tolerance() {
    let mut rng = common::rng();
    let count: usize = std::env::var("PHASEDP_DIPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    const FIXED: usize = 2;
    let mut cases = vec![common::slow_dip(), common::sub_cell_dip()];
    while cases.len() < count {
        let s = common::random_scenario(&mut rng);
        if common::dip_speed(&s).is_some() {
            cases.push(s);
        }
    }
    let mut outside = 0;
    for (k, mut s) in cases.iter().cloned().enumerate() {
        let dip = common::dip_speed(&s).unwrap_or(f64::NAN);
        let (t_star, _, _) = common::bang_bang_optimum(&s).unwrap();
        let mut errors = [0.0; 2];
        for (e, n) in errors.iter_mut().zip([513, 1025]) {
            s.grid.size = [n, n];
            let (p, sol) = solve(&Backend::Cpu, &s, Method::March);
            let [a, b] = s.start.state;
            let v = rollout::choice(&p, &sol, a as f32, b as f32)
                .map_or(f64::INFINITY, |c| c.cost as f64);
            *e = v / t_star - 1.0;
        }
        let [coarse, fine] = errors;
        println!(
            "{:?}: T* {t_star:.5}, θ̇min {dip:.3}: {:+.4}% at 513², {:+.4}% at 1025²",
            (
                &s.block,
                s.contact.friction,
                s.palm.max_accel,
                s.world.gravity
            ),
            100.0 * coarse,
            100.0 * fine
        );
        assert!(
            coarse > -1e-5 && fine > -1e-5,
            "{s:?}: below T*: {errors:?}"
        );
        assert!(coarse < 0.03 && fine < 0.01, "{s:?}: {errors:?}");
        // First order or better: about half (0.26 on the sub-cell dip).
        assert!(fine <= 0.7 * coarse + 1e-4, "{s:?}: {errors:?}");
        let within = coarse < 0.02 && fine < 0.005;
        assert!(within || k >= FIXED, "{s:?}: {errors:?}");
        outside += usize::from(!within);
    }
    assert!(
        outside * 10 <= 3 * (cases.len() - FIXED),
        "{outside} of {}",
        cases.len() - FIXED
    );
}
