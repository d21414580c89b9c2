//! The CPU march on a busy machine: its workers go solo after slow barrier waits
//! (`runtime::march_with`), and the values must not depend on it. Against the march that never
//! goes solo, bit for bit: going solo at the first column, after a few slow waits, and with more
//! workers than cores while busy threads starve them.

mod common;

use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::solver::backend::Backend;
use phasedp::solver::cpu::runtime::{march_with, MarchOutput};
use phasedp::solver::dp::Problem;
use phasedp::solver::grid::Grid;
use std::sync::atomic::{AtomicBool, Ordering};

fn problem(s: &Scenario) -> Problem {
    let model = TippingModel::new(s);
    let grid = Grid::new(s);
    let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
    Problem::tipping(s, &model, &field).unwrap()
}

fn run(problem: &Problem, threads: usize, solo_after: usize) -> MarchOutput {
    march_with(
        &problem.march_inputs(),
        threads,
        50,
        1e-7,
        solo_after,
        &mut |_, _| true,
        &|| false,
    )
}

fn assert_same(a: &MarchOutput, b: &MarchOutput, what: &str) {
    assert_eq!(a.passes, b.passes, "{what}: passes");
    assert_eq!(
        a.residual.to_bits(),
        b.residual.to_bits(),
        "{what}: residual"
    );
    let differ = a
        .value
        .iter()
        .zip(&b.value)
        .filter(|(x, y)| x.to_bits() != y.to_bits())
        .count();
    assert_eq!(differ, 0, "{what}: {differ} values differ");
    assert_eq!(a.policy, b.policy, "{what}: policy");
}

#[test]
fn going_solo_and_starved_workers_give_the_same_values_bit_for_bit() {
    let mut rng = common::rng();
    let mut scenarios = vec![Scenario::default()];
    scenarios.push(common::random_scenario(&mut rng));
    for mut s in scenarios {
        s.grid.size = [257, 513];
        let p = problem(&s);
        let never = run(&p, 4, usize::MAX);
        assert_same(&never, &run(&p, 1, usize::MAX), "one worker");
        let solo = run(&p, 4, 0);
        assert!(solo.went_solo && !never.went_solo);
        assert_same(&never, &solo, "solo from the first column");
        assert_same(&never, &run(&p, 3, 2), "solo after two slow waits");
        // Busy threads on every core: the workers lose their cores mid-column.
        let stop = AtomicBool::new(false);
        std::thread::scope(|scope| {
            let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
            for _ in 0..cores + 1 {
                scope.spawn(|| {
                    while !stop.load(Ordering::Relaxed) {
                        std::hint::spin_loop();
                    }
                });
            }
            for threads in [2, 4] {
                let starved = run(
                    &p,
                    threads,
                    phasedp::solver::cpu::runtime::SOLO_AFTER_SLOW_WAITS,
                );
                println!("{threads} starved workers: went solo {}", starved.went_solo);
                assert_same(&never, &starved, &format!("{threads} starved workers"));
            }
            stop.store(true, Ordering::Relaxed);
        });
    }
}

/// A caller's stop is asked within a pass, every STOP_POLL_COLUMNS columns, and ends the march
/// at once, solo or not (Ctrl-C during a long first pass).
#[test]
fn a_stop_asked_within_the_first_pass_ends_it_there() {
    use phasedp::solver::cpu::runtime::STOP_POLL_COLUMNS;
    use std::sync::atomic::AtomicUsize;
    let mut s = Scenario::default();
    s.grid.size = [1025, 257];
    let p = problem(&s);
    for (threads, solo_after) in [(2, usize::MAX), (3, 0), (1, usize::MAX)] {
        let asked = AtomicUsize::new(0);
        let out = march_with(
            &p.march_inputs(),
            threads,
            50,
            1e-7,
            solo_after,
            &mut |_, _| panic!("no pass ends"),
            &|| asked.fetch_add(1, Ordering::SeqCst) + 1 >= 3,
        );
        assert!(out.stopped, "{threads} workers");
        assert_eq!(out.passes, 1);
        // Asked three times: at three columns STOP_POLL_COLUMNS apart, not at every column.
        assert_eq!(asked.load(Ordering::SeqCst), 3, "{threads} workers");
        const { assert!(1025 / STOP_POLL_COLUMNS > 3) };
    }
}
