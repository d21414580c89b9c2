//! Reachability: time-to-come against time-to-go and the exact optimum, the double integrator's
//! closed form, CPU against GPU, and the command line.

use phasedp::backend::Backend;
use phasedp::dp::{Problem, SolveOptions};
use phasedp::grid::{Axis, Grid};
use phasedp::model::TippingModel;
use phasedp::reach::Reach;
use phasedp::rollout;
use phasedp::scenario::Scenario;

mod common;

const T_STAR: f64 = 0.241947;

fn reach(backend: &Backend, n: usize) -> (Problem, Reach, Vec<u8>) {
    let mut s = Scenario::default();
    s.grid.size = [n, n];
    let model = TippingModel::new(&s);
    let grid = Grid::new(&s);
    let field = backend.cone_field(&model, &grid).unwrap();
    let feasible = field.feasible.clone();
    let problem = Problem::tipping(&s, &model, &field).unwrap();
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

/// Forward and backward agree: at the nodes nearest the optimal trajectory, time-to-come +
/// time-to-go equals T* within the grid's error; no node has a sum below T* by more than it; and
/// the least time-to-come over the goal approaches T*. The start set is the start's cell (a cell
/// of head start), so sums come out below T* by about a cell's worth: measured along the path
/// 2.0%, 1.1%, 0.55% at 257², 513², 1025²; least sum −2.1%, −1.1%, −0.55%; least time-to-come
/// over the goal −1.6%, −0.70%, −0.43%. We assert twice the measured errors at 257² and 513².
#[test]
fn time_to_come_and_time_to_go_are_consistent() {
    let mut errors = Vec::new();
    for (n, tolerance) in [(257, 0.04), (513, 0.022)] {
        let (p, r, _) = reach(&Backend::Cpu, n);
        let nd = p.grid.nd();
        let s = Scenario::default();
        let path = rollout::rollout_solution(&p, &r.go, s.start.state);
        let (mut worst, mut finite, mut total) = (0.0f64, 0, 0);
        for sample in path.samples.iter().step_by(4) {
            let (i, j) = p.grid.nearest([sample.theta, sample.theta_dot]);
            let sum = r.time_to_come[i * nd + j] as f64 + r.time_to_go[i * nd + j] as f64;
            total += 1;
            if sum.is_finite() {
                finite += 1;
                worst = worst.max((sum / T_STAR - 1.0).abs());
            }
        }
        // The path rides the reachable set's edge: some nearest nodes lie just outside it.
        assert!(
            finite * 4 >= total * 3,
            "{n}²: only {finite} of {total} path nodes reachable both ways"
        );
        assert!(
            worst < tolerance,
            "{n}²: C + V off T* by {worst} along the path"
        );
        let least = (0..r.time_to_go.len())
            .map(|k| r.time_to_come[k] as f64 + r.time_to_go[k] as f64)
            .fold(f64::INFINITY, f64::min);
        assert!(
            least > T_STAR * (1.0 - tolerance),
            "{n}²: a node has C + V = {least}"
        );
        let goal = (0..p.grid.nt())
            .flat_map(|i| (0..nd).map(move |j| (i, j)))
            .filter(|&(i, j)| {
                let (t, v) = (p.grid.theta.coord(i), p.grid.theta_dot.coord(j));
                t >= s.goal.theta_min && (s.goal.theta_dot[0]..=s.goal.theta_dot[1]).contains(&v)
            })
            .map(|(i, j)| r.time_to_come[i * nd + j] as f64)
            .fold(f64::INFINITY, f64::min);
        println!("{n}²: along the path {worst:.4}, least sum {least:.5}, least C over the goal {goal:.5}");
        errors.push((goal / T_STAR - 1.0).abs());
    }
    assert!(errors[1] < errors[0] && errors[1] < 0.015, "{errors:?}");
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
        // Mirrored (time reversed, x reflected: x̂ = xmin + xmax − x), the start set {x <= xmin + Δx,
        // |v| <= Δv} is the goal {x̂ >= xmax − Δx, |v| <= Δv}; the closed form below is for the
        // band 0 <= v <= Δv (the start set's upper half), so the two differ by less than the
        // time to cross one cell of v. Measured: 0.080, 0.067, 0.051 s at 65², 129², 257².
        let (dx, dv) = (grid.theta.step(), grid.theta_dot.step());
        let xg = bounds[1] - dx;
        let exact = |i: usize, j: usize| {
            let (x, v) = (grid.theta.coord(i), grid.theta_dot.coord(j));
            common::double_integrator_time(bounds[0] + bounds[1] - x, v, xg, dv, bounds)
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
    assert!(errors[2] < errors[1] && errors[1] < errors[0], "{errors:?}");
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
