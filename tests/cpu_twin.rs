//! The f32 CPU twin of the cone clip against the f64 reference on a fine grid.
//!
//! Error bound. Every vertex of the polygon is a box corner `c0 ± a` or a box edge cut by a
//! friction line; θ̈ = −k ν·s with k = 3/(4d). The f32 path rounds its inputs (the radial unit
//! vector, θ̇ of the node) and each of its ~30 operations with relative error ε = 2⁻²⁴, on
//! quantities of size at most S = |c0| + |a| (m/s²). A vertex where a friction line cuts a box
//! edge at a shallow angle ψ slides along the edge by 1/sin ψ times the line's rounding error, so
//! |Δθ̈| ≲ C ε k S κ with κ = 1/sin ψ (see `common::f32_error_scale`) and C of order the operation count.
//! We assert C = 16; the measured worst case over the grids below is printed (1.3 to 2.8 in
//! eight runs).
//! except at nodes within one grid cell of the feasibility boundary, where the polygon has
//! nearly collapsed and the flag itself may flip.

use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::solver::backend::Backend;
use phasedp::solver::cone::{cone_params, grid_params, radial_table};
use phasedp::solver::cpu;
use phasedp::solver::grid::Grid;
use rand::Rng;

mod common;

const C: f64 = 16.0;

fn compare(scenario: &Scenario) -> f64 {
    let model = TippingModel::new(scenario);
    let grid = Grid::new(scenario);
    let n = grid.len();
    let (mut lower, mut upper, mut flags) = (vec![0.0f32; n], vec![0.0f32; n], vec![0u32; n]);
    cpu::cone::cone_field(
        &cone_params(&model),
        &grid_params(&grid, 0, grid.nd()),
        &radial_table(&model, &grid),
        &[],
        &mut lower,
        &mut upper,
        &mut flags,
    );
    let mut reference = vec![0u8; n];
    let mut exact = vec![None; n];
    for j in 0..grid.nd() {
        for i in 0..grid.nt() {
            let k = grid.index(i, j);
            exact[k] = model.bounds(grid.theta.coord(i), grid.theta_dot.coord(j));
            reference[k] = exact[k].is_some() as u8;
        }
    }
    let mut worst = 0.0f64;
    let mut flipped = 0;
    for j in 0..grid.nd() {
        let theta_dot = grid.theta_dot.coord(j);
        for i in 0..grid.nt() {
            let k = grid.index(i, j);
            let boundary = common::near_boundary(&reference, grid.nt(), grid.nd(), i, j);
            match exact[k] {
                Some(b) if flags[k] == 1 => {
                    let scale = common::f32_error_scale(&model, grid.theta.coord(i), theta_dot);
                    let err = (lower[k] as f64 - b.lower)
                        .abs()
                        .max((upper[k] as f64 - b.upper).abs());
                    if !boundary {
                        worst = worst.max(err / scale);
                        assert!(
                            err <= C * scale,
                            "node ({i}, {j}): f32 [{}, {}] vs f64 [{}, {}], error {err:.3e} > {:.3e}",
                            lower[k],
                            upper[k],
                            b.lower,
                            b.upper,
                            C * scale
                        );
                    }
                }
                None if flags[k] == 0 => assert!(lower[k].is_nan() && upper[k].is_nan()),
                _ => {
                    flipped += 1;
                    assert!(
                        boundary,
                        "node ({i}, {j}) flag differs away from the boundary"
                    );
                }
            }
        }
    }
    println!("worst error {worst:.2} ε k S κ; {flipped} flags differ, all at the boundary");
    worst
}

#[test]
fn twin_matches_reference_on_canonical_fine_grid() {
    let mut s = Scenario::default();
    s.grid.size = [1025, 1025];
    compare(&s);
}

#[test]
fn twin_matches_reference_on_random_scenarios() {
    let mut rng = common::rng();
    for k in 0..6 {
        let mut s = common::random_scenario(&mut rng);
        s.grid.size = [513, 513];
        s.grid.theta_dot = [-30.0, 30.0];
        if k % 2 == 1 {
            // The least normal force cuts the polygon too: up to 40% of the block's weight.
            s.margin.normal_force = rng.random_range(0.0..0.4) * s.block.mass * s.world.gravity;
            s.margin.friction = rng.random_range(0.0..0.1);
            // The speed margin: a second clip a node, at θ̇ ± δ.
            s.margin.speed = rng.random_range(0.0..1.0);
        }
        compare(&s);
    }
}

#[test]
fn twin_cone_clip_exact_on_a_tiny_case() {
    // At θ + β = π/2 and θ̇ = 0: ν = (−1, 0), the box is [−a1, a1] × [g − a2, g + a2], M maps
    // (x, y) to (x/4, y), the friction cone is |x| <= 4 μ y, and θ̈ = k x. With μ = 1, a = (2, 1),
    // g = 3: x in [−2, 2] (the cone |x| <= 8 holds on the whole box), so [L, U] = k [−2, 2].
    let params = phasedp::solver::cpu::common::ConeParams {
        friction: 1.0,
        gravity: 3.0,
        accel_x: 2.0,
        accel_y: 1.0,
        half_diag: 0.75,
        accel_gain: 1.0,
        model: 0,
        ..Default::default()
    };
    let b = cpu::common::cone_clip(&params, glam::Vec2::new(0.0, 1.0), 0.0);
    assert_eq!((b.lower, b.upper, b.feasible), (-2.0, 2.0, 1));
    // μ = 0.1: the cone is |x| <= 0.4 y, widest at the box's top y = 4: |x| <= 1.6.
    let b = cpu::common::cone_clip(
        &phasedp::solver::cpu::common::ConeParams {
            friction: 0.1,
            ..params
        },
        glam::Vec2::new(0.0, 1.0),
        0.0,
    );
    assert!(
        (b.lower + 1.6).abs() < 1e-6 && (b.upper - 1.6).abs() < 1e-6,
        "{b:?}"
    );
}

/// Stage `march_init`'s twin builds, from a problem's cone, goal and radial table alone, the
/// fields the march reads: exactly the problem's bounds (NaN where infeasible) and the goal's
/// start values, wherever the problem says its bounds are its cone's (`bounds_from_cone`): the
/// canonical scenario, a random one, their time-to-come mirrors, the double integrator, and a
/// random problem of rows with its mirror.
#[test]
fn march_init_rebuilds_every_problems_fields_from_its_cone() {
    use phasedp::solver::cpu::common::goal_values;
    use phasedp::solver::cpu::march::MarchStep;
    use phasedp::solver::cpu::march_init::march_init;
    use phasedp::solver::dp::Problem;
    let mut problems = Vec::new();
    for s in [
        Scenario::default(),
        common::random_scenario(&mut common::rng()),
    ] {
        let mut s = s;
        s.grid.size = [97, 81];
        let model = TippingModel::new(&s);
        let grid = Grid::new(&s);
        let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
        let problem = Problem::tipping(&s, &model, &field).unwrap();
        if let Ok(mirrored) = problem.time_to_come(s.start.state) {
            problems.push(mirrored);
        }
        problems.push(problem);
    }
    let s = Scenario::default();
    problems.push(Problem::double_integrator(
        Grid::new(&s),
        3.0,
        1.0,
        [0.0, 0.5],
        10,
    ));
    let rows = common::random_rows(&mut common::rng());
    let grid = rows.grid_of(Some([97, 81]));
    let field = Backend::Cpu.cone_field(&rows, &grid).unwrap();
    let (problem, _) = Problem::of_model(&rows, rows.dp_params(10), field).unwrap();
    problems.push(problem.time_to_come(rows.start).unwrap());
    problems.push(problem);
    assert!(problems.len() >= 6);
    let same = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()))
    };
    for p in &problems {
        assert!(p.bounds_from_cone);
        let g = p.grid_params;
        let n = p.grid.len();
        let step = MarchStep {
            band_column: 0,
            band_columns: g.nt,
            ..MarchStep::default()
        };
        let (mut lower, mut upper, mut value) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut policy = vec![0; n];
        march_init(
            &g,
            &step,
            &[p.cone],
            &[p.dp],
            &p.radial,
            &p.rows,
            &mut lower,
            &mut upper,
            &mut value,
            &mut policy,
        );
        assert!(same(&lower, &p.lower) && same(&upper, &p.upper));
        assert!(same(&value, &goal_values(&g, &p.dp)));
        assert!(lower.iter().any(|l| l.is_finite()) && value.contains(&0.0));
    }
}

/// The CPU cone field (eight columns at a time, without branches) is the scalar `cone_clip` at
/// every node, bit for bit: canonical and random scenarios (a low μ for infeasible regions), a
/// row length that is not a multiple of eight, and the mirrored cone of time-to-come.
#[test]
fn the_cone_field_is_cone_clip_at_every_node() {
    let mut rng = common::rng();
    let mut scenarios = vec![Scenario::default()];
    scenarios.extend((0..3).map(|_| common::random_scenario(&mut rng)));
    let mut slippery = common::random_scenario(&mut rng);
    slippery.contact.friction *= 0.4;
    scenarios.push(slippery);
    let mut floored = common::random_scenario(&mut rng).with_recommended_margins();
    floored.margin.normal_force = 0.3 * floored.block.mass * floored.world.gravity;
    scenarios.push(floored);
    let mut infeasible = 0;
    for mut s in scenarios {
        s.grid.size = [203, 157];
        let model = TippingModel::new(&s);
        let grid = Grid::new(&s);
        let radial = radial_table(&model, &grid);
        let g = grid_params(&grid, 0, grid.nd());
        for mirror in [0, 1] {
            let params = cpu::common::ConeParams {
                mirror,
                ..cone_params(&model)
            };
            let n = grid.len();
            let (mut lower, mut upper, mut feasible) = (vec![0.0; n], vec![0.0; n], vec![0; n]);
            cpu::cone::cone_field(
                &params,
                &g,
                &radial,
                &[],
                &mut lower,
                &mut upper,
                &mut feasible,
            );
            for j in 0..g.nd {
                let theta_dot = cpu::common::grid_coord(g.theta_dot_min, g.theta_dot_step, j);
                for i in 0..g.nt {
                    let b = cpu::common::cone_clip(
                        &params,
                        glam::Vec2::from(radial[i as usize]),
                        theta_dot,
                    );
                    let k = cpu::common::node_index(g.nt, i, j);
                    assert_eq!(
                        (lower[k].to_bits(), upper[k].to_bits(), feasible[k]),
                        (b.lower.to_bits(), b.upper.to_bits(), b.feasible),
                        "node ({i}, {j}), mirror {mirror}: {} {} against {b:?}",
                        lower[k],
                        upper[k]
                    );
                    infeasible += (b.feasible == 0) as usize;
                }
            }
        }
    }
    assert!(infeasible > 1000, "only {infeasible} infeasible nodes");
}
