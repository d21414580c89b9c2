//! The GPU march on a grid whose halves span several workgroups, against its CPU twin (values
//! and policies), and the work a GPU job reports in summary.json's `"gpu"`, against what the
//! layout of its buffers says it must be.

use phasedp::jobs;
use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::progress::Silent;
use phasedp::solver::backend::Backend;
use phasedp::solver::dp::{Method, Problem, SolveOptions};
use phasedp::solver::gpu::context::MarchShape;
use phasedp::solver::gpu::march;
use phasedp::solver::grid::Grid;

mod common;

/// Halves of at least 3 workgroups of rows, marched a column a dispatch (the rim each
/// workgroup computes for itself, and the residual each reduces, must not depend on which
/// workgroup a node is in) and several columns a dispatch (one workgroup walking the rows
/// `WG_SIZE` at a time, a barrier between columns). Where the values agree to the bit, so must
/// the controls (the same f32 operations pick the same control); elsewhere (a GPU that fuses a
/// multiply-add) within 1e-4 s + 1e-4 relative.
#[test]
fn march_with_several_workgroups_per_half_matches_the_cpu_values_and_policies() {
    for shape in [MarchShape::OneColumn, MarchShape::SeveralColumns] {
        let Some(mut gpu) = common::gpu() else { return };
        gpu.march_shape = shape;
        println!("{shape:?}, workgroups of {}", gpu.wg_size);
        let rows = 3 * gpu.wg_size as usize + 1;
        let gpu = Backend::Gpu(Box::new(gpu));
        let mut rng = common::rng();
        // One that tips from rest: its backward set spans the grid.
        let random = common::random_tippable_fitted(&mut rng);
        for mut s in [Scenario::default(), random] {
            s.grid.size = [41, 2 * rows + 1];
            march_matches_the_cpu(&gpu, &s);
        }
    }
}

/// A grid with a node at θ̇ = 0 where a slow node's brake reverses within its column and lands
/// in the cell just below θ̇ = 0, in the pass in which the node at rest first becomes reachable.
/// The landing once read that node itself, which the same dispatch (or CPU worker) is writing:
/// the CPU, rows in order, saw the new value, the GPU the old +inf, so the GPU took a pass more
/// (4 against 3). The rim's value at rest is the one read now. (A random scenario's seed found it.)
#[test]
fn a_reversal_into_the_cell_below_rest_reads_the_rim_not_the_node_being_written() {
    for shape in [MarchShape::OneColumn, MarchShape::SeveralColumns] {
        let Some(mut gpu) = common::gpu() else { return };
        gpu.march_shape = shape;
        let mut s = Scenario::default();
        s.block.length = 0.0745705256354346;
        s.block.width = 0.09293770013584558;
        s.contact.friction = 1.0996903268691214;
        s.palm.max_accel = [7.256781491845128, 7.369658612441813];
        s.world.gravity = 10.910962317752444;
        s.grid.size = [41, 195];
        march_matches_the_cpu(&Backend::Gpu(Box::new(gpu)), &s);
    }
}

fn march_matches_the_cpu(gpu: &Backend, s: &Scenario) {
    let model = TippingModel::new(s);
    let grid = Grid::new(s);
    let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
    let problem = Problem::tipping(s, &model, &field).unwrap();
    let options = SolveOptions {
        method: Method::March,
        ..Default::default()
    };
    let cpu = Backend::Cpu.solve(&problem, &options, |_, _| {}).unwrap();
    let on_gpu = gpu.solve(&problem, &options, |_, _| {}).unwrap();
    assert!(cpu.converged && on_gpu.converged);
    assert_eq!(cpu.passes, on_gpu.passes, "passes, CPU against GPU");
    let (mut same, mut finite) = (0, 0);
    for (n, (a, b)) in cpu.value.iter().zip(&on_gpu.value).enumerate() {
        assert_eq!(a.is_finite(), b.is_finite(), "node {n}: {a} vs {b}");
        finite += a.is_finite() as usize;
        if a.to_bits() == b.to_bits() {
            same += 1;
            assert_eq!(cpu.policy[n], on_gpu.policy[n], "node {n}: control");
        } else {
            assert!(
                (a - b).abs() <= 1e-4 + 1e-4 * a.abs(),
                "node {n}: {a} vs {b}"
            );
        }
    }
    assert!(finite > 41 * 10, "only {finite} reachable nodes");
    for (a, b) in cpu.rims.iter().zip(&on_gpu.rims) {
        assert!(
            a.edge_pos == b.edge_pos && a.edge_neg == b.edge_neg,
            "{a:?} vs {b:?}"
        );
    }
    println!(
        "{} of {} values identical to the bit, {} passes",
        same,
        cpu.value.len(),
        cpu.passes
    );
}

/// A run longer than llvmpipe's loop limit allows (all 1025 columns of 1025 × 41 in one
/// dispatch; 600 pass, 800 are cut short) must not give wrong values: where the driver ends the
/// loops early the march fails with a sentence naming the way out; where it does not (a
/// hardware GPU) the values are the CPU's.
#[test]
fn a_run_cut_short_by_the_driver_is_an_error_not_wrong_values() {
    let Some(mut gpu) = common::gpu() else { return };
    gpu.march_shape = MarchShape::SeveralColumns;
    gpu.march_run_columns = Some(1025);
    let software = format!("{:?}", gpu.info.device_type) == "Cpu";
    let gpu = Backend::Gpu(Box::new(gpu));
    let mut s = Scenario::default();
    s.grid.size = [1025, 41];
    let model = TippingModel::new(&s);
    let grid = Grid::new(&s);
    let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
    let problem = Problem::tipping(&s, &model, &field).unwrap();
    let options = SolveOptions::default();
    let cpu = Backend::Cpu.solve(&problem, &options, |_, _| {}).unwrap();
    match gpu.solve(&problem, &options, |_, _| {}) {
        Err(e) => {
            let said = e.to_string();
            println!("refused: {said}");
            assert!(software, "{said}");
            assert!(
                said.contains("ended the march's loops early")
                    && said.contains("PHASEDP_GPU_MARCH=one-column"),
                "{said}"
            );
        }
        Ok(on_gpu) => {
            println!("no limit met: the CPU's values");
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&on_gpu.value), bits(&cpu.value));
        }
    }
}

/// summary.json's `"gpu"` of a GPU solve: one cone dispatch (the field fits one band), one
/// `march_init` dispatch (the march's fields built on the device: nothing per node uploaded)
/// and, per pass, one dispatch per column and half, or one per run of columns and half; read back: the cone's three fields, then value, policy, the rims (32
/// bytes a column) and the 4-byte residual of every pass. A CPU run has no `"gpu"`.
#[test]
fn a_gpu_job_reports_its_dispatches_passes_and_bytes() {
    let mut s = Scenario::default();
    s.grid.size = [97, 81];
    let (nt, n) = (97u64, 97u64 * 81);
    for shape in [MarchShape::OneColumn, MarchShape::SeveralColumns] {
        let Some(mut gpu) = common::gpu() else { return };
        gpu.march_shape = shape;
        let run = march::columns_per_dispatch(s.dp.controls as u32, 41, gpu.wg_size) as u64;
        assert!(run > 1 && run < nt, "{run} columns a dispatch");
        let per_pass = match shape {
            MarchShape::OneColumn => 2 * nt,
            _ => 2 * nt.div_ceil(run),
        };
        let gpu = Backend::Gpu(Box::new(gpu));
        let summary = jobs::solve::solve(&s, &SolveOptions::default(), &gpu, &Silent)
            .unwrap()
            .summary();
        reports_its_work(&summary, nt, n, per_pass);
    }
    let on_cpu = jobs::solve::solve(&s, &SolveOptions::default(), &Backend::Cpu, &Silent)
        .unwrap()
        .summary();
    assert!(on_cpu.get("gpu").is_none());
}

fn reports_its_work(summary: &serde_json::Value, nt: u64, n: u64, per_pass: u64) {
    let work = &summary["gpu"];
    let passes = summary["solve"]["passes"].as_u64().unwrap();
    assert_eq!(work["passes"].as_u64(), Some(passes), "{work}");
    assert_eq!(work["bands"].as_u64(), Some(1), "{work}");
    assert_eq!(
        work["dispatches"].as_u64(),
        Some(2 + passes * per_pass),
        "{work}"
    );
    assert_eq!(
        work["bytes_read_back"].as_u64(),
        Some(3 * 4 * n + 4 * n + 4 * n + 32 * nt + 4 * passes),
        "{work}"
    );
    // Parameters, the radial tables and the step table (a few per column) only: less than one
    // field's 4 bytes a node, where uploading the march's fields took 16.
    assert!(work["bytes_uploaded"].as_u64().unwrap() < 4 * n, "{work}");
}

fn sweep_of(backend: &Backend, vary: &str) -> (jobs::sweep::SweepResult, serde_json::Value) {
    let mut s = Scenario::default();
    s.grid.size = [129, 129];
    let options = jobs::sweep::SweepOptions {
        vary: vec![phasedp::jobs::sweep::table::Vary::parse(vary).unwrap()],
        shard: None,
        solve: SolveOptions::default(),
    };
    let result = jobs::sweep::sweep(&s, &options, backend, &Silent).unwrap();
    let summary = result.summary();
    (result, summary)
}

/// A sweep on the GPU marches its points as one batch: the table is the CPU's (every column but
/// the wall time; values within 1e-4 s + 1e-4 relative where a GPU fuses multiply-adds), and
/// 8 points cost one cone dispatch each plus about the march dispatches of one point, where one
/// after another they would cost 8 times as many. μ from 0.9 to 2.5: the first points cannot
/// tip from rest (μ ≤ l/w = 1.25), the others can.
#[test]
fn a_gpu_sweep_is_one_batch_with_the_cpus_table() {
    let Some(gpu) = common::gpu() else { return };
    let gpu = Backend::Gpu(Box::new(gpu));
    let (on_gpu, gpu_summary) = sweep_of(&gpu, "contact.friction=0.9:2.5:8");
    let (on_cpu, _) = sweep_of(&Backend::Cpu, "contact.friction=0.9:2.5:8");
    assert_eq!(on_gpu.points.len(), 8);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-4 + 1e-4 * a.abs();
    for (g, c) in on_gpu.points.iter().zip(&on_cpu.points) {
        assert_eq!((g.index, &g.values), (c.index, &c.values));
        assert_eq!(g.feasible_from_rest, c.feasible_from_rest, "{g:?} vs {c:?}");
        assert_eq!(g.start_cost_s.is_some(), c.start_cost_s.is_some());
        if let (Some(a), Some(b)) = (g.start_cost_s, c.start_cost_s) {
            assert!(close(a, b), "{g:?} vs {c:?}");
        }
        assert_eq!(g.bang_bang_s, c.bang_bang_s);
        for (a, b) in [
            (g.backward_fraction, c.backward_fraction),
            (g.forward_fraction, c.forward_fraction),
        ] {
            assert!((a - b).abs() <= 1e-3, "{g:?} vs {c:?}");
        }
    }
    assert!(on_gpu.points.iter().any(|p| p.feasible_from_rest));
    assert!(on_gpu.points.iter().any(|p| !p.feasible_from_rest));

    let (_, one) = sweep_of(&gpu, "contact.friction=1.5:1.5:1");
    let dispatches = |s: &serde_json::Value| s["gpu"]["dispatches"].as_u64().unwrap();
    let (d8, d1) = (dispatches(&gpu_summary), dispatches(&one));
    println!("dispatches: 8 points {d8}, 1 point {d1}");
    assert!(d8 < 2 * d1, "8 points took {d8} dispatches, 1 point {d1}");
}

/// Time-to-go and time-to-come marched as one batch are, to the bit, the two marched alone: the
/// instances of a batch do not touch each other.
#[test]
fn a_batched_reach_is_its_two_marches_alone() {
    let Some(gpu) = common::gpu() else { return };
    let gpu = Backend::Gpu(Box::new(gpu));
    let mut s = common::random_scenario(&mut common::rng());
    s.grid.size = [97, 161];
    let model = TippingModel::new(&s);
    let grid = Grid::new(&s);
    let field = gpu.cone_field(&model, &grid).unwrap();
    let problem = Problem::tipping(&s, &model, &field).unwrap();
    let mirrored = problem
        .time_to_come(s.start.state)
        .expect("the start of a random scenario is feasible");
    let options = SolveOptions::default();
    let both = gpu
        .solve_many(&[&problem, &mirrored], &options, &Silent)
        .unwrap();
    for (batched, alone) in both.iter().zip([&problem, &mirrored]) {
        let alone = gpu.solve(alone, &options, |_, _| {}).unwrap();
        assert_eq!(batched.passes, alone.passes);
        assert!(batched
            .value
            .iter()
            .zip(&alone.value)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert_eq!(batched.policy, alone.policy);
    }
}

/// A scenario (found by tests/gpu_limits.rs's random draw, seed 3516566160385055392) in which
/// time-to-come's leftward stages near the start brake to nearly rest: they are valued with the
/// node at θ̇ = 0 of the landing column, which belongs to the other half. The CPU march's
/// later-pass shortcut missed that half's changes and kept 4 stale values (up to 6% high); the
/// GPU recomputes every node. Now they agree to the bit, time-to-go and time-to-come.
#[test]
fn time_to_come_near_rest_is_the_same_on_both_backends() {
    let Some(gpu) = common::gpu() else { return };
    let gpu = Backend::Gpu(Box::new(gpu));
    let mut s = Scenario::default();
    s.block.length = 0.12136238495476523;
    s.block.width = 0.10192759231922174;
    s.contact.friction = 1.519675838630725;
    s.palm.max_accel = [3.0965135569632696, 9.597281076680268];
    s.world.gravity = 11.031505507838546;
    s.grid.size = [65, 65];
    let model = TippingModel::new(&s);
    let grid = Grid::new(&s);
    let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
    let problem = Problem::tipping(&s, &model, &field).unwrap();
    let mirrored = problem.time_to_come(s.start.state).unwrap();
    let options = SolveOptions::default();
    for p in [&problem, &mirrored] {
        let cpu = Backend::Cpu.solve(p, &options, |_, _| {}).unwrap();
        let on_gpu = gpu.solve(p, &options, |_, _| {}).unwrap();
        let differ = cpu
            .value
            .iter()
            .zip(&on_gpu.value)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(differ, 0, "{differ} nodes differ");
        assert_eq!(cpu.policy, on_gpu.policy);
    }
}
