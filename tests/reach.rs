//! Reachability: time-to-come against time-to-go and the exact optimum, the double integrator's
//! closed form, CPU against GPU, and the command line.

use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::solver::backend::Backend;
use phasedp::solver::dp::{Problem, SolveOptions};
use phasedp::solver::grid::{Axis, Grid};
use phasedp::solver::reach::Reach;
use phasedp::solver::rollout;

use rand::Rng;

mod common;

/// Both fields of `s` on `backend`, with the feasibility flags.
fn reach_on(backend: &Backend, s: &Scenario) -> (Problem, Reach, Vec<u8>) {
    let model = TippingModel::new(s);
    let grid = Grid::new(s);
    let field = backend.cone_field(&model, &grid).unwrap();
    let feasible = field.feasible.clone();
    let problem = Problem::tipping(s, &model, &field).unwrap();
    let r = Reach::solve(
        backend,
        &problem,
        s.start.state,
        &SolveOptions::default(),
        |_, _| {},
    )
    .unwrap();
    (problem, r, feasible)
}

fn reach_of(s: &Scenario) -> (Problem, Reach) {
    let (problem, r, _) = reach_on(&Backend::Cpu, s);
    (problem, r)
}

fn reach(backend: &Backend, n: usize) -> (Problem, Reach, Vec<u8>) {
    let mut s = Scenario::default();
    s.grid.size = [n, n];
    reach_on(backend, &s)
}

/// Time-to-come + time-to-go is least on the optimal trajectory, where it is T*. Both fields
/// are computed from above (every stage's control is in the cone at both its ends, and the
/// start is the point it is), so the least sum over the nodes lies above T* by the grid's error
/// and never below it. Measured: canonical +0.30%, +0.16%, +0.085% at 257², 513², 1025² (first
/// order); 30 random scenarios at 1025² at most +0.25%; at 513² random ones up to +0.30% in the
/// runs seen. Asserted at 513², on the canonical scenario and random ones: never below T* (but
/// for f32 rounding, −0.01%) nor above V(start); and on four where V(start) is within 0.6% of T*
/// (the canonical one and three random), at most +0.5%; on the canonical scenario the least
/// time-to-come over the goal at most +1% (measured +0.48%).
#[test]
fn least_total_time_is_the_exact_optimum_from_above() {
    let mut rng = common::rng();
    let mut typical = 0;
    for draw in 0..24 {
        let mut s = if draw == 0 {
            Scenario::default()
        } else {
            common::random_scenario(&mut rng)
        };
        // Long crawls (T* of seconds) are the grid's hard cases; they have their own test.
        let Some(t_star) = phasedp::model::tipping::bang_bang::optimum(&s).map(|b| b.time) else {
            continue;
        };
        if t_star >= 1.0 {
            continue;
        }
        s.grid.size = [513, 513];
        let (p, r) = reach_of(&s);
        let nd = p.grid.nd();
        let least = (0..r.time_to_go.len())
            .map(|k| r.time_to_come[k] as f64 + r.time_to_go[k] as f64)
            .fold(f64::INFINITY, f64::min);
        let goal = (0..p.grid.nt())
            .flat_map(|i| (0..nd).map(move |j| (i, j)))
            .filter(|&(i, j)| {
                let (t, v) = (p.grid.theta.coord(i), p.grid.theta_dot.coord(j));
                t >= s.goal.theta_min && (s.goal.theta_dot[0]..=s.goal.theta_dot[1]).contains(&v)
            })
            .map(|(i, j)| r.time_to_come[i * nd + j] as f64)
            .fold(f64::INFINITY, f64::min);
        let v_start =
            phasedp::model::tipping::problem::start_cost(&p, &r.go, &s).unwrap_or(f64::INFINITY);
        let (e_least, e_goal, e_start) = (
            least / t_star - 1.0,
            goal / t_star - 1.0,
            v_start / t_star - 1.0,
        );
        println!(
            "T* {t_star:.5}: V(start) {:+.4}%, least C + V {:+.4}%, least C over the goal {:+.4}%",
            e_start * 100.0,
            e_least * 100.0,
            e_goal * 100.0
        );
        // Never below T*, and never above the start's own sum (C(start) = 0, the start a node).
        assert!(
            e_least >= -1e-4 && least <= v_start + 1e-6,
            "{s:?}: least C + V off T* by {e_least}, V(start) by {e_start}"
        );
        // Where the grid's V(start) is within 0.6% of T* (some wide blocks are not, at 513²:
        // up to +9% measured), the least sum is within 0.5%. On the canonical scenario the least
        // time-to-come over the goal too (on some wide blocks the forward set's thin edge meets
        // the goal between its nodes at 513², and no goal node is reached).
        if e_start > 0.006 {
            continue;
        }
        typical += 1;
        assert!(e_least < 0.005, "{s:?}: least C + V off T* by {e_least}");
        if draw == 0 {
            assert!(
                (-1e-4..0.01).contains(&e_goal),
                "least C over the goal off T* by {e_goal}"
            );
        }
        if typical == 4 {
            return;
        }
    }
    panic!("only {typical} scenarios of 24 draws had V(start) within 0.6% of T*");
}

/// The start is a point, not a cell: on the first column to its right, time-to-come is at least
/// the time to cover Δθ from rest under the largest U anywhere (√(2Δθ / Umax)) and at most the
/// exact one-stage time `2Δθ / (v + s)` wherever that stage's constant control is inside the cone
/// at both ends. The start's cell of old gave the nodes near the start a time of 0.
#[test]
fn time_to_come_leaves_the_start_point_exactly() {
    let mut s = Scenario::default();
    s.grid.size = [257, 257];
    let (p, r) = reach_of(&s);
    let nd = p.grid.nd();
    let dtheta = p.grid.theta.step();
    let u_max = p
        .upper
        .iter()
        .filter(|u| u.is_finite())
        .fold(0.0f32, |a, &b| a.max(b)) as f64;
    let floor = (2.0 * dtheta / u_max).sqrt();
    let (mut checked, mut direct) = (0, 0);
    for j in 0..nd {
        let v = p.grid.theta_dot.coord(j);
        let c = r.time_to_come[nd + j] as f64;
        if v <= 0.0 || !c.is_finite() {
            continue;
        }
        checked += 1;
        assert!(c >= floor * (1.0 - 1e-5), "C(θ1, {v}) = {c} below {floor}");
        // The one-stage control from the start (rest) and the cone at both of its ends.
        let u = v * v / (2.0 * dtheta);
        let at_start = p.bounds_at(p.grid.theta.min as f32, 0.0);
        let at_node = (p.lower[nd + j] as f64, p.upper[nd + j] as f64);
        let inside = |lo: f64, hi: f64| u > lo + 1e-3 * hi.abs() && u < hi - 1e-3 * hi.abs();
        if inside(at_start.lower as f64, at_start.upper as f64) && inside(at_node.0, at_node.1) {
            direct += 1;
            let t = 2.0 * dtheta / v;
            assert!(
                c <= t * (1.0 + 1e-5),
                "C(θ1, {v}) = {c} above the direct {t}"
            );
        }
    }
    println!("{checked} nodes of the first column checked, {direct} against the direct stage");
    assert!(checked >= 3 && direct >= 3, "{checked} {direct}");
}

/// Wide blocks (w > l) brake into the goal where braking weakens (L rises towards the goal).
/// A stage that held the start's L all the way braked harder than the block can, and V(start)
/// came out up to 1.2% below the exact optimum at 257² (13 of 300 random scenarios below it,
/// one by 24%); the feedback controller then ran off the reachable set's edge and stopped short
/// of the goal. Now every stage's control is in the cone at both ends: V(start) is at or above
/// T*, and the rollout reaches the goal in V(start).
#[test]
fn wide_blocks_are_never_solved_below_the_exact_optimum() {
    let mut rng = common::rng();
    let mut checked = 0;
    for _ in 0..80 {
        let mut s = common::random_scenario(&mut rng);
        s.block.width = s.block.length * rng.random_range(1.1..1.4);
        let ratio = s.block.length / s.block.width;
        s.contact.friction = ratio * rng.random_range(1.02..1.5);
        s.palm.max_accel[0] =
            ratio * (s.world.gravity - s.palm.max_accel[1]) * rng.random_range(1.1..3.0);
        s.grid.size = [257, 257];
        let Some(bb) = phasedp::model::tipping::bang_bang::optimum(&s) else {
            continue;
        };
        let model = TippingModel::new(&s);
        let grid = Grid::new(&s);
        let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
        let p = Problem::tipping(&s, &model, &field).unwrap();
        let go = Backend::Cpu
            .solve(&p, &SolveOptions::default(), |_, _| {})
            .unwrap();
        let Some(v) = phasedp::model::tipping::problem::start_cost(&p, &go, &s) else {
            continue;
        };
        checked += 1;
        assert!(
            v >= bb.time * (1.0 - 1e-4),
            "{s:?}: V(start) {v} below T* {}",
            bb.time
        );
        let path = rollout::rollout_solution(&p, &go, s.start.state);
        assert!(
            path.reached_goal,
            "{s:?}: the rollout stopped at {:?}",
            path.samples.last()
        );
        // The rollout's states lie between nodes: its time differs from V(start) by the grid's
        // interpolation error, and as a trajectory of the block it cannot beat T*. Seed 120
        // drew one 3.06% above V(start) at 257² (+0.82% at 513²; the same in dd18086, before
        // the slow passages' stages), so 4%.
        let d = path.duration();
        assert!(
            d >= bb.time * (1.0 - 1e-3) && d <= v * 1.04,
            "{s:?}: rollout {d} s, V(start) {v} s, T* {} s",
            bb.time
        );
    }
    println!("{checked} wide-block scenarios checked");
    assert!(
        checked >= 10,
        "only {checked} scenarios had an optimum and a grid value"
    );
}

/// The double integrator, |u| <= 1 from the start (−1, 0): time-to-come to (x, v) has the closed
/// form of the mirrored problem (time-to-go into the start corner); compared at nodes whose 8
/// neighbours are reachable in the closed form, the error must shrink with the grid.
#[test]
fn double_integrator_time_to_come_matches_the_closed_form() {
    let bounds = [-1.0, 0.1, -2.0, 2.0];
    let mut errors = Vec::new();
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
        let problem = Problem::double_integrator(grid, 1.0, 0.0, [0.0, 0.2], 10);
        let r = Reach::solve(
            &Backend::Cpu,
            &problem,
            [-1.0, 0.0],
            &SolveOptions::default(),
            |_, _| {},
        )
        .unwrap();
        // Mirrored (time reversed, x reflected: x̂ = xmin + xmax − x), the start (xmin, 0) is the
        // goal point (xmax, 0): the closed form with the goal {x >= xmax, 0 <= v <= 0}.
        let (dx, dv) = (grid.theta.step(), grid.theta_dot.step());
        let xg = bounds[1];
        let exact = |i: usize, j: usize| {
            let (x, v) = (grid.theta.coord(i), grid.theta_dot.coord(j));
            common::double_integrator_time(bounds[0] + bounds[1] - x, v, xg, 0.0, bounds)
        };
        let mut worst = 0.0f64;
        for i in 1..n - 1 {
            for j in 1..n - 1 {
                let (x, v) = (grid.theta.coord(i), grid.theta_dot.coord(j));
                let xh = bounds[0] + bounds[1] - x;
                let cusp = v < 0.0 && (xh - v * v / 2.0 - xg).abs() < 3.0 * (dx + v.abs() * dv);
                if v > 0.0
                    && !cusp
                    && (0..3).all(|a| (0..3).all(|b| exact(i + a - 1, j + b - 1).is_finite()))
                {
                    let c = r.time_to_come[i * n + j] as f64;
                    assert!(c.is_finite(), "{n}²: ({x}, {v}) not reached");
                    worst = worst.max((c - exact(i, j)).abs());
                }
            }
        }
        println!("{n}²: time-to-come max error {worst:.4} s");
        errors.push(worst);
    }
    // Measured 0.0091, 0.0075, 0.0052 s (with the start's cell of old: 0.080, 0.067, 0.051 s).
    assert!(
        errors[2] < errors[1] && errors[1] < errors[0] && errors[2] < 0.01,
        "{errors:?}"
    );
}

#[test]
fn reach_gpu_matches_cpu() {
    let Some(gpu) = common::gpu() else { return };
    let gpu = Backend::Gpu(Box::new(gpu));
    let (_, cpu_r, _) = reach(&Backend::Cpu, 65);
    let (_, gpu_r, _) = reach(&gpu, 65);
    for (a, b) in cpu_r.time_to_come.iter().zip(&gpu_r.time_to_come) {
        assert!(
            a.is_finite() == b.is_finite()
                && (!a.is_finite() || (a - b).abs() <= 1e-4 + 1e-4 * a.abs()),
            "{a} vs {b}"
        );
    }
}

/// Near a goal approached with a weak brake the window between "reverses" and "overshoots the next
/// column's edge" can be narrower than the spacing of the K spread controls. Time-to-come at
/// μ = 1.3 is such a case (its mirrored brake is −U ≈ −20 rad/s² against an accelerator of
/// 234 rad/s²): without the march's edge-landing control its forward set collapsed to 0.003% of
/// the feasible area at 1024²; the backward set of the same scenario is about 75%.
#[test]
fn time_to_come_survives_a_weak_brake_on_a_fine_grid() {
    let mut s = Scenario::default();
    s.contact.friction = 1.3;
    s.grid.size = [1024, 1024];
    let model = TippingModel::new(&s);
    let grid = Grid::new(&s);
    let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
    let problem = Problem::tipping(&s, &model, &field).unwrap();
    let r = Reach::solve(
        &Backend::Cpu,
        &problem,
        s.start.state,
        &SolveOptions::default(),
        |_, _| {},
    )
    .unwrap();
    let areas = r.areas(&field.feasible, 1.0);
    println!(
        "forward {:.4}, backward {:.4}",
        areas.forward_reachable.fraction_of_feasible, areas.backward_reachable.fraction_of_feasible
    );
    assert!(
        areas.forward_reachable.fraction_of_feasible > 0.5,
        "{areas:?}"
    );
    assert!(areas.funnel.nodes > 0);
}
