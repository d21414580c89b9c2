//! Planning and the physics check: the time-optimal plan, a plan of fixed duration, one family
//! member built and replayed through the rigid-body check.
//!
//! `cargo bench --bench plan`

use criterion::{criterion_group, criterion_main, Criterion};
use phasedp::model::tipping::family::{self, Schedule};
use phasedp::model::tipping::physics::{self, Body};
use phasedp::model::tipping::plan;
use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use std::time::Duration;

fn planning(c: &mut Criterion) {
    let s = Scenario::default();
    let model = TippingModel::new(&s);
    let body = Body::new(&s);
    let mut group = c.benchmark_group("plan");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5));
    group.bench_function("time_optimal", |b| {
        b.iter(|| plan::time_optimal(&model, &s).unwrap())
    });
    group.bench_function("duration_2.5s", |b| {
        b.iter(|| plan::with_duration(&model, &s, 2.5).unwrap())
    });
    let optimal = plan::time_optimal(&model, &s).unwrap();
    group.bench_function("member_and_check_time_optimal", |b| {
        b.iter(|| {
            let m = family::member(&model, &optimal, &Schedule::Sweep { cycles: 1.0 }, "m");
            physics::check_member(&model, &body, &m)
        })
    });
    group.finish();
}

criterion_group!(benches, planning);
criterion_main!(benches);
