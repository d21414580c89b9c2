//! The WGSL stages against their CPU twins, through whatever wgpu adapter is found (llvmpipe in
//! CI, with PHASEDP_REQUIRE_GPU=1 so a missing adapter fails instead of skipping).
//!
//! Tolerance of the cone field: both backends run the same f32 operations on the same inputs (the
//! radial table is computed once on the host), so they differ only where the GPU contracts a
//! multiply-add into an FMA or divides with WGSL's 2.5 ulp: the same kind of error as f32 against
//! f64 (tests/cpu_twin.rs), bounded by C ε k S κ with C = 16. Flags must be identical except at
//! nodes within one grid cell of the feasibility boundary.

use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::solver::backend::Backend;
use phasedp::solver::cone::ConeField;
use phasedp::solver::grid::Grid;

mod common;

fn gpu_backend() -> Option<Backend> {
    common::gpu().map(|g| Backend::Gpu(Box::new(g)))
}

fn compare(cpu: &ConeField, gpu: &ConeField, model: &TippingModel) {
    let grid = &cpu.grid;
    let (mut worst, mut flipped) = (0.0f64, 0);
    for j in 0..grid.nd() {
        let theta_dot = grid.theta_dot.coord(j);
        for i in 0..grid.nt() {
            let k = grid.index(i, j);
            if cpu.feasible[k] != gpu.feasible[k] {
                flipped += 1;
                assert!(
                    common::near_boundary(&cpu.feasible, grid.nt(), grid.nd(), i, j),
                    "node ({i}, {j}): flags differ away from the boundary"
                );
                continue;
            }
            if cpu.feasible[k] == 0 {
                assert!(gpu.lower[k].is_nan() && gpu.upper[k].is_nan());
                continue;
            }
            let scale = common::f32_error_scale(model, grid.theta.coord(i), theta_dot);
            let err = ((cpu.lower[k] - gpu.lower[k])
                .abs()
                .max((cpu.upper[k] - gpu.upper[k]).abs())) as f64;
            worst = worst.max(err / scale);
            assert!(
                err <= 16.0 * scale,
                "node ({i}, {j}): CPU [{}, {}] GPU [{}, {}]",
                cpu.lower[k],
                cpu.upper[k],
                gpu.lower[k],
                gpu.upper[k]
            );
        }
    }
    println!("CPU vs GPU: worst {worst:.2} ε k S κ, {flipped} flags differ (at the boundary)");
}

fn run_both(gpu: &Backend, scenario: &Scenario) {
    let model = TippingModel::new(scenario);
    let grid = Grid::new(scenario);
    let cpu_field = Backend::Cpu.cone_field(&model, &grid).unwrap();
    let gpu_field = gpu.cone_field(&model, &grid).unwrap();
    compare(&cpu_field, &gpu_field, &model);
}

#[test]
fn cone_field_gpu_matches_cpu_canonical_and_random() {
    let Some(gpu) = gpu_backend() else { return };
    let mut scenario = Scenario::default();
    scenario.grid.size = [513, 257];
    run_both(&gpu, &scenario);
    let mut rng = common::rng();
    for k in 0..4 {
        let mut s = common::random_scenario(&mut rng);
        s.grid.size = [513, 257];
        s.grid.theta_dot = [-30.0, 30.0];
        if k == 3 {
            // The margins, the least normal force's cut among them.
            s = s.with_recommended_margins();
            s.margin.normal_force = 0.3 * s.block.mass * s.world.gravity;
        }
        run_both(&gpu, &s);
    }
}

#[test]
fn cone_field_in_bands_equals_one_dispatch() {
    let Some(Backend::Gpu(gpu)) = gpu_backend() else {
        return;
    };
    let mut scenario = Scenario::default();
    scenario.grid.size = [301, 97];
    let model = TippingModel::new(&scenario);
    let grid = Grid::new(&scenario);
    let run = |rows| {
        let n = grid.len();
        let (mut lo, mut up, mut fe) = (vec![0f32; n], vec![0f32; n], vec![0u32; n]);
        phasedp::solver::gpu::cone::cone_field_in_bands(
            &gpu, &model, &grid, rows, &mut lo, &mut up, &mut fe,
        )
        .unwrap();
        (lo, up, fe)
    };
    let whole = run(grid.nd());
    let banded = run(10); // 9 bands of 10 rows and one of 7
    assert_eq!(whole.2, banded.2);
    for k in 0..grid.len() {
        assert!(
            whole.0[k].to_bits() == banded.0[k].to_bits()
                && whole.1[k].to_bits() == banded.1[k].to_bits()
        );
    }
}

#[test]
fn bind_groups_are_made_by_name_from_the_stage_description() {
    let Some(Backend::Gpu(gpu)) = gpu_backend() else {
        return;
    };
    let stage = gpu.pipeline(&phasedp::solver::stages::CONE_FIELD);
    let buf = phasedp::solver::gpu::buffers::storage(&gpu, "x", &[0f32; 64]);
    let names = ["cone", "grid", "radial", "rows", "lower", "upper"];
    let missing: Vec<_> = names
        .iter()
        .map(|n| (*n, buf.as_entire_binding()))
        .collect();
    let e = phasedp::solver::gpu::buffers::bind_group(&gpu, stage, &missing).unwrap_err();
    assert!(e.to_string().contains("`feasible`"), "{e}");
    let mut extra = missing.clone();
    extra.push(("feasible", buf.as_entire_binding()));
    extra.push(("flags", buf.as_entire_binding()));
    let e = phasedp::solver::gpu::buffers::bind_group(&gpu, stage, &extra).unwrap_err();
    assert!(e.to_string().contains("`flags`"), "{e}");
}
