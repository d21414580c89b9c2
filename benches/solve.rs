//! The cost-to-go solve phase (cone field excluded), canonical scenario, converged.
//!
//! `cargo bench --bench solve` (PHASEDP_BENCH_GPU=1 adds the GPU march at 256² and 1024² and
//! value iteration at 256², through whatever adapter is found: llvmpipe here).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::solver::backend::Backend;
use phasedp::solver::dp::{default_dt, Method, Problem, SolveOptions};
use phasedp::solver::gpu::context::{AdapterChoice, GpuContext};
use phasedp::solver::grid::Grid;
use std::time::Duration;

fn problem(n: usize) -> Problem {
    let mut scenario = Scenario::default();
    scenario.grid.size = [n, n];
    let model = TippingModel::new(&scenario);
    let grid = Grid::new(&scenario);
    let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
    let mut p = Problem::tipping(&scenario, &model, &field).unwrap();
    p.dp.dt = default_dt(&grid, Some(scenario.goal.theta_dot));
    p
}

fn run(
    c: &mut Criterion,
    group: &str,
    backend: &Backend,
    name: &str,
    method: Method,
    sizes: &[usize],
) {
    let mut g = c.benchmark_group(group);
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(5));
    let max_passes = if method == Method::March { 50 } else { 100_000 };
    let options = SolveOptions {
        method,
        max_passes,
        ..Default::default()
    };
    for &n in sizes {
        let p = problem(n);
        g.bench_with_input(BenchmarkId::new(name, format!("{n}x{n}")), &p, |b, p| {
            b.iter(|| backend.solve(p, &options, |_, _| {}).unwrap())
        });
    }
    g.finish();
}

fn solve(c: &mut Criterion) {
    run(
        c,
        "march",
        &Backend::Cpu,
        "cpu",
        Method::March,
        &[256, 1024, 4096],
    );
    run(
        c,
        "value_iteration",
        &Backend::Cpu,
        "cpu",
        Method::ValueIteration,
        &[256, 1024],
    );
    if std::env::var("PHASEDP_BENCH_GPU").is_ok() {
        if let Ok(Some(gpu)) = GpuContext::new(AdapterChoice::Any) {
            let name = format!("gpu ({})", gpu.info.name);
            let gpu = Backend::Gpu(Box::new(gpu));
            run(c, "march", &gpu, &name, Method::March, &[256, 1024]);
            run(
                c,
                "value_iteration",
                &gpu,
                &name,
                Method::ValueIteration,
                &[256],
            );
        }
    }
}

criterion_group!(benches, solve);
criterion_main!(benches);
