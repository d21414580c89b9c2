//! A GPU forced small through `PHASEDP_GPU_MAX_BINDING`. Where a field does not fit one binding
//! the solvers run in bands of columns and give the CPU's values and controls to the bit (a
//! march in both shapes, reach's two marches, value iteration); where not even three columns fit,
//! `--backend gpu` refuses the grid with exit 2 naming the limit, and a GPU chosen by `auto`
//! hands the job to the CPU with a notice, with the CPU's numbers. One test in this file: it
//! sets the process's environment.

use phasedp::jobs;
use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::progress::{Progress, Silent};
use phasedp::solver::backend::Backend;
use phasedp::solver::dp::{Method, Problem, SolveOptions};
use phasedp::solver::gpu::context::MarchShape;
use phasedp::solver::grid::Grid;
use std::sync::Mutex;

mod common;

#[derive(Default)]
struct Notices(Mutex<Vec<String>>);

impl Progress for Notices {
    fn notice(&self, line: &str) {
        self.0.lock().unwrap().push(line.to_string());
    }
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn a_field_over_the_binding_limit_is_marched_in_bands_or_refused() {
    let Some(probe) = common::gpu() else {
        return;
    };
    drop(probe);
    marched_in_bands();
    refused_or_handed_to_the_cpu();
}

/// 65 × 65 × 4 bytes = 16,900 bytes a field against a binding of 8,192: bands of 31 columns
/// held (29 owned, one beside them on either side), three bands.
fn marched_in_bands() {
    // One that tips from rest, so that its backward set spans the bands.
    let mut rng = common::rng();
    let mut s = common::random_tippable_fitted(&mut rng);
    s.grid.size = [65, 65];
    let model = TippingModel::new(&s);
    let grid = Grid::new(&s);
    let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
    let problem = Problem::tipping(&s, &model, &field).unwrap();
    let mirrored = problem
        .time_to_come(s.start.state)
        .expect("a scenario that tips from rest starts feasible");
    let options = SolveOptions {
        method: Method::March,
        ..Default::default()
    };
    let cpu = Backend::Cpu.solve(&problem, &options, |_, _| {}).unwrap();
    let cpu_come = Backend::Cpu.solve(&mirrored, &options, |_, _| {}).unwrap();
    let vi = SolveOptions {
        method: Method::ValueIteration,
        max_passes: 400,
        ..Default::default()
    };
    // Value iteration on the canonical scenario (a random one's conservative set can be small).
    let canonical = {
        let mut s = Scenario::default();
        s.grid.size = [65, 65];
        let model = TippingModel::new(&s);
        let field = Backend::Cpu.cone_field(&model, &Grid::new(&s)).unwrap();
        Problem::tipping(&s, &model, &field).unwrap()
    };
    let cpu_vi = Backend::Cpu.solve(&canonical, &vi, |_, _| {}).unwrap();
    // The GPU's sweeps go 8 to a submission: its count is compared with the GPU's whole field.
    let whole_vi = Backend::Gpu(Box::new(common::gpu().unwrap()))
        .solve(&canonical, &vi, |_, _| {})
        .unwrap();

    std::env::set_var("PHASEDP_GPU_MAX_BINDING", "8192");
    for shape in [MarchShape::OneColumn, MarchShape::SeveralColumns] {
        let mut gpu = common::gpu().unwrap();
        gpu.march_shape = shape;
        let gpu = Backend::Gpu(Box::new(gpu));
        let banded = gpu.solve(&problem, &options, |_, _| {}).unwrap();
        assert_eq!(banded.passes, cpu.passes, "{shape:?}");
        assert_eq!(bits(&banded.value), bits(&cpu.value), "{shape:?}");
        assert_eq!(banded.policy, cpu.policy, "{shape:?}");
        assert!(banded.value.iter().filter(|v| v.is_finite()).count() > 65 * 4);
        let both = gpu
            .solve_many(&[&problem, &mirrored], &options, &Silent)
            .unwrap();
        assert_eq!(bits(&both[0].value), bits(&cpu.value), "{shape:?}");
        assert_eq!(bits(&both[1].value), bits(&cpu_come.value), "{shape:?}");
        assert_eq!(both[1].policy, cpu_come.policy, "{shape:?}");
        let summary = jobs::solve::solve(&s, &options, &gpu, &Silent)
            .unwrap()
            .summary();
        assert_eq!(
            summary["gpu"]["bands"].as_u64(),
            Some(3),
            "{}",
            summary["gpu"]
        );
    }
    // Value iteration's default step at 65² (the least step, 2.454e-2 s) reaches 25 columns
    // either way, so its bands hold 50 columns beside the ones they own: 54 columns (14,040
    // bytes) a band, 4 of them owned.
    std::env::set_var("PHASEDP_GPU_MAX_BINDING", "14100");
    let gpu = Backend::Gpu(Box::new(common::gpu().unwrap()));
    let banded = gpu.solve(&canonical, &vi, |_, _| {}).unwrap();
    println!(
        "value iteration: {} finite values",
        banded.value.iter().filter(|v| v.is_finite()).count()
    );
    assert_eq!(banded.passes, whole_vi.passes);
    assert_eq!(bits(&banded.value), bits(&whole_vi.value));
    assert_eq!(bits(&banded.value), bits(&cpu_vi.value));
    assert_eq!(banded.policy, cpu_vi.policy);
    assert!(banded.value.iter().filter(|v| v.is_finite()).count() > 65 * 4);
    // Below 51 columns it is refused with the reason.
    std::env::set_var("PHASEDP_GPU_MAX_BINDING", "8192");
    let refused = gpu
        .solve(&canonical, &vi, |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(
        refused.contains("8192") && refused.contains("columns"),
        "{refused}"
    );
    std::env::remove_var("PHASEDP_GPU_MAX_BINDING");
}

/// A binding of 512 bytes holds one 65-node row of the cone (260 bytes) but not three columns
/// of the march (780 bytes).
fn refused_or_handed_to_the_cpu() {
    let mut s = Scenario::default();
    s.grid.size = [65, 65];
    let limit = "512";

    // The binary: refused with exit 2, the limit named, nothing written.
    let dir = tempfile::tempdir().unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_phasedp"))
        .current_dir(dir.path())
        .env("PHASEDP_GPU_MAX_BINDING", limit)
        .args(["solve", "--grid", "65x65", "--backend", "gpu", "--quiet"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(limit) && stderr.contains("65x65"),
        "{stderr}"
    );
    assert!(!dir.path().join("out").exists());

    // In the library, with the variable set: the cone splits into bands (rows fit), the march
    // cannot, and an `auto` GPU falls back.
    std::env::set_var("PHASEDP_GPU_MAX_BINDING", limit);
    let mut gpu = common::gpu().unwrap();
    gpu.fallback_to_cpu = true;
    let backend = Backend::Gpu(Box::new(gpu));
    let notices = Notices::default();
    let on_gpu = jobs::solve::solve(&s, &SolveOptions::default(), &backend, &notices).unwrap();
    std::env::remove_var("PHASEDP_GPU_MAX_BINDING");
    let on_cpu = jobs::solve::solve(
        &s,
        &SolveOptions::default(),
        &Backend::Cpu,
        &Notices::default(),
    )
    .unwrap();
    assert_eq!(on_gpu.backend.kind, "cpu");
    let said = notices.0.lock().unwrap().clone();
    assert_eq!(said.len(), 1, "{said:?}");
    assert!(said[0].contains("running on the CPU instead"), "{said:?}");
    assert_eq!(bits(&on_gpu.value()), bits(&on_cpu.value()));
}
