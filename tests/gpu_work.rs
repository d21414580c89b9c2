//! The GPU march on a grid whose halves span several workgroups, against its CPU twin (values
//! and policies), and the work a GPU job reports in summary.json's `"gpu"`, against what the
//! layout of its buffers says it must be.

use phasedp::backend::Backend;
use phasedp::dp::{Method, Problem, SolveOptions};
use phasedp::gpu::context::WG_SIZE;
use phasedp::grid::Grid;
use phasedp::jobs;
use phasedp::model::TippingModel;
use phasedp::progress::Silent;
use phasedp::scenario::Scenario;

mod common;

/// Halves of at least 3 workgroups of rows: the rim each workgroup computes for itself, and the
/// residual each reduces, must not depend on which workgroup a node is in. Where the values agree
/// to the bit, so must the controls (the same f32 operations pick the same control); elsewhere
/// (a GPU that fuses a multiply-add) within 1e-4 s + 1e-4 relative.
#[test]
fn march_with_several_workgroups_per_half_matches_the_cpu_values_and_policies() {
    let Some(gpu) = common::gpu() else { return };
    let gpu = Backend::Gpu(Box::new(gpu));
    let rows = 3 * WG_SIZE as usize + 1;
    let mut rng = common::rng();
    for k in 0..2 {
        let mut s = if k == 0 {
            Scenario::default()
        } else {
            common::random_scenario(&mut rng)
        };
        s.grid.size = [41, 2 * rows + 1];
        let model = TippingModel::new(&s);
        let grid = Grid::new(&s);
        let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
        let problem = Problem::tipping(&s, &model, &field).unwrap();
        let options = SolveOptions {
            method: Method::March,
            ..Default::default()
        };
        let cpu = Backend::Cpu.solve(&problem, &options, |_, _| {}).unwrap();
        let on_gpu = gpu.solve(&problem, &options, |_, _| {}).unwrap();
        assert!(cpu.converged && on_gpu.converged);
        assert_eq!(cpu.passes, on_gpu.passes);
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
        assert!(finite > 1000, "only {finite} reachable nodes");
        for (a, b) in cpu.rims.iter().zip(&on_gpu.rims) {
            assert!(
                a.edge_pos == b.edge_pos && a.edge_neg == b.edge_neg,
                "{a:?} vs {b:?}"
            );
        }
        println!(
            "{} of {} values identical to the bit",
            same,
            cpu.value.len()
        );
    }
}

/// summary.json's `"gpu"` of a GPU solve: one cone dispatch (the field fits one band) and one
/// dispatch per column and half per pass; read back: the cone's three fields, then value,
/// policy, the rims (32 bytes a column) and the 4-byte residual of every pass. A CPU run has no
/// `"gpu"`.
#[test]
fn a_gpu_job_reports_its_dispatches_passes_and_bytes() {
    let Some(gpu) = common::gpu() else { return };
    let gpu = Backend::Gpu(Box::new(gpu));
    let mut s = Scenario::default();
    s.grid.size = [97, 81];
    let (nt, n) = (97u64, 97u64 * 81);
    let summary = jobs::solve::solve(&s, &SolveOptions::default(), &gpu, &Silent)
        .unwrap()
        .summary();
    let work = &summary["gpu"];
    let passes = summary["solve"]["passes"].as_u64().unwrap();
    assert_eq!(work["passes"].as_u64(), Some(passes), "{work}");
    assert_eq!(work["bands"].as_u64(), Some(1), "{work}");
    assert_eq!(
        work["dispatches"].as_u64(),
        Some(1 + passes * 2 * nt),
        "{work}"
    );
    assert_eq!(
        work["bytes_read_back"].as_u64(),
        Some(3 * 4 * n + 4 * n + 4 * n + 32 * nt + 4 * passes),
        "{work}"
    );
    // At least the two cone bounds the march reads, and the value and policy it starts from.
    assert!(
        work["bytes_uploaded"].as_u64().unwrap() >= 4 * 4 * n,
        "{work}"
    );

    let on_cpu = jobs::solve::solve(&s, &SolveOptions::default(), &Backend::Cpu, &Silent)
        .unwrap()
        .summary();
    assert!(on_cpu.get("gpu").is_none());
}
