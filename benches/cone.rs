//! Cone-field evaluation, CPU twin beside the GPU stage, in nodes per second.
//!
//! `cargo bench --bench cone` (set PHASEDP_BENCH_SIZES=1024,4096 to choose sizes).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::solver::backend::Backend;
use phasedp::solver::gpu::context::{AdapterChoice, GpuContext};
use phasedp::solver::grid::Grid;
use std::time::Duration;

fn sizes() -> Vec<usize> {
    std::env::var("PHASEDP_BENCH_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![1024, 4096, 8192])
}

fn cone_field(c: &mut Criterion) {
    let mut backends = vec![("cpu".to_string(), Backend::Cpu)];
    match GpuContext::new(AdapterChoice::Any) {
        Ok(Some(gpu)) => backends.push((
            format!("gpu ({})", gpu.info.name),
            Backend::Gpu(Box::new(gpu)),
        )),
        _ => eprintln!("no wgpu adapter: GPU benchmarks skipped"),
    }
    let mut group = c.benchmark_group("cone_field");
    group.sample_size(10).warm_up_time(Duration::from_secs(1));
    for n in sizes() {
        let mut scenario = Scenario::default();
        scenario.grid.size = [n, n];
        let model = TippingModel::new(&scenario);
        let grid = Grid::new(&scenario);
        group.throughput(Throughput::Elements(grid.len() as u64));
        group.measurement_time(Duration::from_secs(if n > 4096 { 20 } else { 5 }));
        for (name, backend) in &backends {
            group.bench_with_input(
                BenchmarkId::new(name, format!("{n}x{n}")),
                &grid,
                |b, grid| b.iter(|| backend.cone_field(&model, grid).unwrap()),
            );
        }
    }
    group.finish();
}

criterion_group!(benches, cone_field);
criterion_main!(benches);
