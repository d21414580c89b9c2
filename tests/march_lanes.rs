//! The CPU march's fast backup (eight nodes of a half-column at a time, `cpu::lanes`) against
//! its scalar form, the shader's: at every node of converged solutions, time-to-go and
//! time-to-come, on the canonical and random scenarios, the value and the chosen control are
//! identical, bit for bit (the fast form does the same f32 operations in the same order), for a
//! node alone (in every lane) and in batches of eight different nodes, in the form this CPU
//! takes (AVX2 on x86-64 where it has it) and in the portable form.

use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::solver::backend::Backend;
use phasedp::solver::cpu::common::cone_clip;
use phasedp::solver::cpu::lanes::LANES;
use phasedp::solver::dp::{Problem, SolutionState, SolveOptions};
use phasedp::solver::grid::Grid;

mod common;

fn compare(problem: &Problem) -> usize {
    let solution = Backend::Cpu
        .solve(problem, &SolveOptions::default(), |_, _| {})
        .unwrap();
    let inputs = problem.march_inputs();
    let g = &problem.grid_params;
    let state = SolutionState {
        value: &solution.value,
        rims: &solution.rims,
        nd: g.nd as usize,
    };
    let mut fast = 0;
    for i in 0..g.nt {
        let rims = inputs.neighbour_rims(&state, i, &solution.rims[i as usize]);
        let rim = solution.rims[i as usize];
        // The nodes and the rim's points (the edges sit between nodes).
        let speeds =
            (0..g.nd)
                .map(|j| inputs.theta_dot(j))
                .chain([rim.edge_pos, rim.edge_neg, rim.crease]);
        // The states the fast form takes, by direction of motion, for the batches.
        let mut moving: [Vec<(f32, f32, f32)>; 2] = [vec![], vec![]];
        for v0 in speeds.filter(|v| v.is_finite()) {
            let b = cone_clip(
                problem.march_inputs().cone,
                glam::Vec2::from(problem.radial[i as usize]),
                v0,
            );
            if b.feasible == 0 {
                continue;
            }
            if inputs.lanes_apply(i, v0) {
                // The node alone, in every lane.
                let lanes = |x: f32| [x; LANES];
                let (a, k) = inputs.backup_lanes(
                    &state,
                    i,
                    &rims,
                    &lanes(v0),
                    &lanes(b.lower),
                    &lanes(b.upper),
                );
                let s = inputs.backup(&state, i, &rims, v0, b.lower, b.upper);
                assert_eq!(
                    (a[0].to_bits(), k[0]),
                    (s.0.to_bits(), s.1),
                    "column {i}, θ̇ {v0}: fast {:?}, scalar {s:?}",
                    (a[0], k[0])
                );
                fast += 1;
                moving[(v0 < 0.0) as usize].push((v0, b.lower, b.upper));
            }
        }
        // Eight different nodes a batch (the last one's unused lanes repeat its first node).
        for nodes in moving.iter().flat_map(|m| m.chunks(LANES)) {
            let lane = |l: usize| nodes[if l < nodes.len() { l } else { 0 }];
            let v0: [f32; LANES] = std::array::from_fn(|l| lane(l).0);
            let lower: [f32; LANES] = std::array::from_fn(|l| lane(l).1);
            let upper: [f32; LANES] = std::array::from_fn(|l| lane(l).2);
            // The form this CPU takes (AVX2 where it has it), and the portable form.
            let forms = [
                inputs.backup_lanes(&state, i, &rims, &v0, &lower, &upper),
                inputs.backup_lanes_portable(&state, i, &rims, &v0, &lower, &upper),
            ];
            for (form, (value, control)) in forms.iter().enumerate() {
                for (l, &(v, lo, up)) in nodes.iter().enumerate() {
                    let s = inputs.backup(&state, i, &rims, v, lo, up);
                    assert_eq!(
                        (value[l].to_bits(), control[l]),
                        (s.0.to_bits(), s.1),
                        "column {i}, θ̇ {v} in lane {l} (form {form}): fast {:?}, scalar {s:?}",
                        (value[l], control[l])
                    );
                }
            }
        }
    }
    fast
}

#[test]
fn fast_backup_equals_the_scalar_backup_bit_for_bit() {
    let mut rng = common::rng();
    let mut scenarios = vec![Scenario::default()];
    scenarios.extend((0..3).map(|_| common::random_scenario(&mut rng)));
    // A block whose optimum slows to 0.1 rad/s on its way into the goal: stages that follow a
    // rising brake nearly to rest (the exact integral of `rising_stage_time`).
    scenarios.push(common::slow_dip());
    for (n, mut s) in scenarios.into_iter().enumerate() {
        s.grid.size = [193, 161];
        // K below, at and above a batch of 8, and the least.
        s.dp.controls = [10, 7, 13, 2, 10][n];
        let model = TippingModel::new(&s);
        let grid = Grid::new(&s);
        let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
        let go = Problem::tipping(&s, &model, &field).unwrap();
        let come = go.time_to_come(s.start.state).unwrap();
        let (a, b) = (compare(&go), compare(&come));
        println!("fast form at {a} and {b} states");
        assert!(a > 10_000 && b > 10_000, "{a} {b}");
    }
}

/// The result does not depend on how the rows are dealt to the workers: one, two and three
/// workers give the same values and policies, bit for bit (every node's backup reads only other
/// columns, the other half and rims fixed for the column).
#[test]
fn the_march_is_the_same_on_any_number_of_workers() {
    let mut s = Scenario::default();
    s.grid.size = [385, 321];
    let model = TippingModel::new(&s);
    let grid = Grid::new(&s);
    let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
    let problem = Problem::tipping(&s, &model, &field).unwrap();
    let solve = |threads| {
        let options = SolveOptions {
            threads: Some(threads),
            ..Default::default()
        };
        Backend::Cpu.solve(&problem, &options, |_, _| {}).unwrap()
    };
    let one = solve(1);
    for threads in [2, 3] {
        let many = solve(threads);
        assert_eq!(one.passes, many.passes);
        assert!(one
            .value
            .iter()
            .zip(&many.value)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert_eq!(one.policy, many.policy, "{threads} workers");
    }
}
