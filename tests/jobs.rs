//! The library's entry points called directly, without the CLI, against the files the CLI writes
//! for the same inputs: the arrays bit for bit, summary.json equal apart from the timings.

use phasedp::jobs;
use phasedp::model::tipping::scenario::Scenario;
use phasedp::progress::{CancelFlag, Progress, Silent};
use phasedp::solver::backend::Backend;
use phasedp::solver::dp::{Method, SolveOptions};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

mod common;
use common::{run_ok, summary_json as summary};

fn read_npy<T: npyz::Deserialize>(path: &Path) -> (Vec<u64>, Vec<T>) {
    let bytes = std::fs::read(path).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec().unwrap())
}

/// A summary without its timings (which differ run to run), as its JSON text reads back (an f32
/// is written with its own shortest digits).
fn untimed(v: serde_json::Value) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_str(&v.to_string()).unwrap();
    v.as_object_mut().unwrap().remove("timings_s");
    v
}

/// Bits of f32 values, so NaN and inf compare as the file holds them.
fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn scenario(n: usize) -> Scenario {
    let mut s = Scenario::default();
    s.grid.size = [n, n + 8];
    s
}

#[test]
fn cone_solve_and_reach_equal_the_cli_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let grid = ["--grid", "65x73", "--backend", "cpu", "--quiet"];
    let cli = |cmd: &str, out: &str| {
        let mut args = vec![cmd];
        args.extend_from_slice(&grid);
        args.extend_from_slice(&["--out", out]);
        run_ok(d, &args);
    };
    let s = scenario(65);

    cli("cone", "cone");
    let c = jobs::cone::cone(&s, &Backend::Cpu, &Silent).unwrap();
    let (shape, lower) = read_npy::<f32>(&d.join("cone/lower.npy"));
    assert_eq!(shape, [73, 65]);
    assert_eq!(bits(&lower), bits(&c.field.lower));
    assert_eq!(
        read_npy::<u8>(&d.join("cone/feasible.npy")).1,
        c.field.feasible
    );
    assert_eq!(untimed(summary(&d.join("cone"))), untimed(c.summary()));

    cli("solve", "solve");
    let r = jobs::solve::solve(&s, &SolveOptions::default(), &Backend::Cpu, &Silent).unwrap();
    assert_eq!(
        bits(&read_npy::<f32>(&d.join("solve/cost_to_go.npy")).1),
        bits(&r.value())
    );
    assert_eq!(
        bits(&read_npy::<f32>(&d.join("solve/policy.npy")).1),
        bits(&r.policy())
    );
    assert_eq!(untimed(summary(&d.join("solve"))), untimed(r.summary()));
    // save() writes the same files the CLI does.
    let saved = r.save(&d.join("lib-solve")).unwrap();
    assert_eq!(saved.files.len(), 6);
    let (shape, palm) = read_npy::<f32>(&d.join("solve/policy_palm.npy"));
    assert_eq!(shape, [r.grid().nd() as u64, r.grid().nt() as u64, 2]);
    assert_eq!(bits(&palm), bits(&r.policy_palm()));
    for f in [
        "cost_to_go.npy",
        "policy.npy",
        "policy_palm.npy",
        "trajectory.csv",
    ] {
        assert_eq!(
            std::fs::read(d.join("solve").join(f)).unwrap(),
            std::fs::read(d.join("lib-solve").join(f)).unwrap(),
            "{f}"
        );
    }

    cli("reach", "reach");
    let budget = jobs::reach::Budget::default();
    let r =
        jobs::reach::reach(&s, &SolveOptions::default(), budget, &Backend::Cpu, &Silent).unwrap();
    assert_eq!(
        bits(&read_npy::<f32>(&d.join("reach/time_to_come.npy")).1),
        bits(&r.time_to_come())
    );
    assert_eq!(
        bits(&read_npy::<f32>(&d.join("reach/time_to_go.npy")).1),
        bits(&r.time_to_go())
    );
    assert_eq!(read_npy::<u8>(&d.join("reach/funnel.npy")).1, r.funnel());
    assert_eq!(untimed(summary(&d.join("reach"))), untimed(r.summary()));
}

#[test]
fn sweep_and_plan_equal_the_cli_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_ok(
        d,
        &[
            "sweep",
            "--vary",
            "contact.friction=1.3:1.7:3",
            "--grid",
            "33x33",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            "sweep",
        ],
    );
    let mut s = Scenario::default();
    s.grid.size = [33, 33];
    let options = jobs::sweep::SweepOptions {
        vary: vec![phasedp::jobs::sweep::table::Vary::parse("contact.friction=1.3:1.7:3").unwrap()],
        shard: None,
        solve: SolveOptions::default(),
    };
    let w = jobs::sweep::sweep(&s, &options, &Backend::Cpu, &Silent).unwrap();
    let text = std::fs::read_to_string(d.join("sweep/sweep.csv")).unwrap();
    let (keys, points) = phasedp::jobs::sweep::table::read_csv(&text, "sweep.csv").unwrap();
    assert_eq!(keys, ["contact.friction"]);
    assert_eq!(points.len(), w.points.len());
    for (a, b) in points.iter().zip(&w.points) {
        assert_eq!(
            (a.index, &a.values, a.start_cost_s),
            (b.index, &b.values, b.start_cost_s)
        );
        assert_eq!(a.forward_area, b.forward_area);
    }
    assert_eq!(untimed(summary(&d.join("sweep"))), untimed(w.summary()));

    run_ok(d, &["plan", "--backend", "cpu", "--quiet", "--out", "plan"]);
    let p = jobs::plan::plan(
        &Scenario::default(),
        &jobs::plan::PlanOptions::default(),
        &Backend::Cpu,
        &Silent,
    )
    .unwrap();
    assert!(p.passed());
    let file = summary(&d.join("plan"));
    assert_eq!(file["duration_s"], serde_json::json!(p.plan.duration()));
    assert_eq!(untimed(file), untimed(p.summary()));

    run_ok(
        d,
        &[
            "animate",
            "--backend",
            "cpu",
            "--quiet",
            "--fps",
            "5",
            "--out",
            "gif",
        ],
    );
    let options = jobs::animate::AnimateOptions {
        fps: 5,
        ..Default::default()
    };
    let a = jobs::animate::animate(&Scenario::default(), &options, &Backend::Cpu, &Silent).unwrap();
    let (saved, gif) = a.save(&d.join("lib-gif")).unwrap();
    assert_eq!(saved.files.len(), 2);
    assert_eq!(
        std::fs::read(d.join("gif/plan.gif")).unwrap(),
        gif.bytes,
        "the same GIF"
    );
    assert_eq!(
        untimed(summary(&d.join("gif"))),
        untimed(summary(&d.join("lib-gif")))
    );
}

/// Counts updates and cancels after `after` of them.
struct CancelAfter {
    seen: AtomicU64,
    after: u64,
}

impl Progress for CancelAfter {
    fn update(&self, _: &str, _: u64, _: u64, _: &str) {
        self.seen.fetch_add(1, Ordering::SeqCst);
    }
    fn cancelled(&self) -> bool {
        self.seen.load(Ordering::SeqCst) >= self.after
    }
}

#[test]
fn a_cancelled_solve_stops_at_the_next_pass() {
    let s = scenario(65);
    let progress = CancelAfter {
        seen: AtomicU64::new(0),
        after: 1,
    };
    let options = SolveOptions::for_method(Method::ValueIteration);
    let e = jobs::solve::solve(&s, &options, &Backend::Cpu, &progress).unwrap_err();
    assert!(matches!(e, phasedp::Error::Cancelled), "{e}");
    assert_eq!(
        progress.seen.load(Ordering::SeqCst),
        1,
        "one pass, then stop"
    );
    // A flag set before the call stops it before any pass.
    let flag = CancelFlag::new();
    flag.cancel();
    let e = jobs::reach::reach(&s, &options, Default::default(), &Backend::Cpu, &flag);
    assert!(matches!(e, Err(phasedp::Error::Cancelled)));
}

#[test]
fn a_library_caller_who_leaves_dt_at_zero_gets_the_default_step() {
    // The problem's dt left at 0 and no dt in the options: value iteration uses default_dt
    // (before, it "converged" in two sweeps with every node unreachable).
    use phasedp::model::TippingModel;
    use phasedp::solver::dp::Problem;
    let s = scenario(65);
    let model = TippingModel::new(&s);
    let grid = phasedp::solver::grid::Grid::new(&s);
    let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
    let problem = Problem::tipping(&s, &model, &field).unwrap();
    assert_eq!(problem.dp.dt, 0.0);
    let options = SolveOptions::for_method(Method::ValueIteration);
    let sol = Backend::Cpu.solve(&problem, &options, |_, _| {}).unwrap();
    assert!(sol.converged && sol.passes > 2, "{} passes", sol.passes);
    let v = phasedp::solver::rollout::choice(&problem, &sol, 0.0, 0.0)
        .unwrap()
        .cost as f64;
    let exact = phasedp::model::tipping::bang_bang::optimum(&s)
        .unwrap()
        .time;
    assert!(
        v > exact && v < 1.2 * exact,
        "V(start) {v} against T* {exact}"
    );
}
