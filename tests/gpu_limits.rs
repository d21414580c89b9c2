//! A GPU forced small through `PHASEDP_GPU_MAX_BINDING`: `--backend gpu` refuses the grid with
//! exit 2 naming the limit, and a GPU chosen by `auto` hands the job to the CPU with a notice,
//! with the CPU's numbers. One test in this file: it sets the process's environment.

use phasedp::backend::Backend;
use phasedp::dp::SolveOptions;
use phasedp::jobs;
use phasedp::progress::Progress;
use phasedp::scenario::Scenario;
use std::sync::Mutex;

mod common;

#[derive(Default)]
struct Notices(Mutex<Vec<String>>);

impl Progress for Notices {
    fn notice(&self, line: &str) {
        self.0.lock().unwrap().push(line.to_string());
    }
}

#[test]
fn a_grid_over_the_binding_limit_is_refused_or_falls_back_to_the_cpu() {
    let Some(mut gpu) = common::gpu() else {
        return;
    };
    let mut s = Scenario::default();
    s.grid.size = [65, 65];
    // 65 × 65 × 4 bytes = 16900 bytes per field; one row (260 bytes) fits, a field does not.
    let limit = "8192";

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
        stderr.contains("8192") && stderr.contains("65x65"),
        "{stderr}"
    );
    assert!(!dir.path().join("out").exists());

    // In the library, with the variable set: the cone splits into bands (rows fit), the march
    // refuses, and an `auto` GPU falls back.
    std::env::set_var("PHASEDP_GPU_MAX_BINDING", limit);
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
    let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<_>>();
    assert_eq!(bits(on_gpu.value()), bits(on_cpu.value()));
}
