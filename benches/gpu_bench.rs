//! The device benchmark behind `scripts/gpu-bench`: on the first wgpu adapter found (a hardware
//! GPU preferred) and on this machine's CPU, it first checks CPU ≡ GPU (the march's values,
//! reachable masks and controls, time-to-come, value iteration), then times the cone field, the
//! march (solve, and reach: time-to-go and time-to-come as one batch) and value iteration at
//! each size, and a sweep, writing `gpu-bench.json` and `gpu-bench.md` into `--out DIR`.
//!
//! `cargo bench --bench gpu_bench -- [--quick] [--out DIR]` (what `scripts/gpu-bench` runs): the
//! full mode checks at 513² and 1025², times at 1024²,
//! 4096², 8192², 16384² (value iteration at 1024² and 4096² on the GPU, 1024² on the CPU: its
//! sweeps grow with the grid) and sweeps 64 points at 512²; `--quick` checks at 129² and 257²,
//! times at 128² and 256² and sweeps 8 points at 128² (CI runs it on llvmpipe). Exit status 1
//! when a check fails, 2 on bad arguments or when no adapter is found.

use phasedp::jobs;
use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::progress::Silent;
use phasedp::solver::backend::{Backend, BackendChoice};
use phasedp::solver::dp::{Method, Problem, Solution, SolveOptions};
use phasedp::solver::grid::Grid;
use phasedp::solver::reach::Reach;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::Instant;

struct Mode {
    name: &'static str,
    checks: &'static [usize],
    sizes: &'static [usize],
    vi_gpu: &'static [usize],
    vi_cpu: &'static [usize],
    sweep: (usize, usize),
}

const FULL: Mode = Mode {
    name: "full",
    checks: &[513, 1025],
    sizes: &[1024, 4096, 8192, 16384],
    vi_gpu: &[1024, 4096],
    vi_cpu: &[1024],
    sweep: (64, 512),
};

const QUICK: Mode = Mode {
    name: "quick",
    checks: &[129, 257],
    sizes: &[128, 256],
    vi_gpu: &[128],
    vi_cpu: &[128],
    sweep: (8, 128),
};

fn scenario(n: usize) -> Scenario {
    let mut s = Scenario::default();
    s.grid.size = [n, n];
    s
}

fn problem(backend: &Backend, s: &Scenario) -> (Problem, f64) {
    let model = TippingModel::new(s);
    let grid = Grid::new(s);
    let t = Instant::now();
    let field = backend.cone_field(&model, &grid).expect("cone field");
    let cone_s = t.elapsed().as_secs_f64();
    (
        Problem::tipping(s, &model, &field).expect("problem"),
        cone_s,
    )
}

fn options(method: Method) -> SolveOptions {
    SolveOptions {
        method,
        max_passes: if method == Method::March { 50 } else { 100_000 },
        ..Default::default()
    }
}

/// A node whose value is finite on one side only must lie within a cell of the reachable set's
/// boundary; finite values agree within 1e-4 s + 1e-4 relative; where they agree to the bit so
/// do the controls. Returns the failures (empty when equal) and the largest difference.
fn compare(problem: &Problem, cpu: &Solution, gpu: &Solution) -> (Vec<String>, f64) {
    let (nt, nd) = (problem.grid.nt(), problem.grid.nd());
    let finite = |s: &Solution, i: usize, j: usize| s.value[i * nd + j].is_finite();
    let mut failures = Vec::new();
    let mut worst = 0.0f64;
    for i in 0..nt {
        for j in 0..nd {
            let k = i * nd + j;
            let (a, b) = (cpu.value[k], gpu.value[k]);
            if a.is_finite() != b.is_finite() {
                let near = (i.saturating_sub(1)..(i + 2).min(nt)).any(|ii| {
                    (j.saturating_sub(1)..(j + 2).min(nd))
                        .any(|jj| finite(cpu, ii, jj) != finite(cpu, i, j))
                });
                if !near {
                    failures.push(format!("node ({i}, {j}): CPU {a}, GPU {b}"));
                }
            } else if a.is_finite() {
                worst = worst.max((a - b).abs() as f64);
                if (a - b).abs() > 1e-4 + 1e-4 * a.abs() {
                    failures.push(format!("node ({i}, {j}): CPU {a}, GPU {b}"));
                }
                if a.to_bits() == b.to_bits() && cpu.policy[k] != gpu.policy[k] {
                    failures.push(format!("node ({i}, {j}): controls differ"));
                }
            }
        }
    }
    failures.truncate(5);
    (failures, worst)
}

fn check(gpu: &Backend, n: usize) -> Value {
    let s = scenario(n);
    let (p, _) = problem(&Backend::Cpu, &s);
    let mut result = json!({"size": n});
    let mut all = Vec::new();
    for method in [Method::March, Method::ValueIteration] {
        let o = options(method);
        let cpu = Backend::Cpu.solve(&p, &o, |_, _| {}).expect("CPU solve");
        let on_gpu = gpu.solve(&p, &o, |_, _| {}).expect("GPU solve");
        let (failures, worst) = compare(&p, &cpu, &on_gpu);
        let name = if method == Method::March {
            "march"
        } else {
            "value_iteration"
        };
        result[name] = json!({"max_abs_diff_s": worst, "failures": failures});
        all.extend(failures);
    }
    let o = options(Method::March);
    let cpu = Reach::solve_with(&Backend::Cpu, &p, s.start.state, &o, &Silent).expect("reach");
    let on_gpu = Reach::solve_with(gpu, &p, s.start.state, &o, &Silent).expect("reach");
    let (failures, worst) = compare(&p, &cpu.come, &on_gpu.come);
    result["time_to_come"] = json!({"max_abs_diff_s": worst, "failures": failures});
    all.extend(failures);
    result["equal"] = json!(all.is_empty());
    result
}

fn seconds(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
}

/// Cone, march, reach (and value iteration where asked) at size `n` on `backend`.
fn time_size(backend: &Backend, n: usize, vi: bool) -> Value {
    let s = scenario(n);
    phasedp::solver::gpu::work::begin();
    let (p, cone_s) = problem(backend, &s);
    let o = options(Method::March);
    let mut solution = None;
    let march_s = seconds(|| solution = Some(backend.solve(&p, &o, |_, _| {}).expect("march")));
    let solution = solution.expect("solved");
    let reach_s = seconds(|| {
        Reach::solve_with(backend, &p, s.start.state, &o, &Silent).expect("reach");
    });
    let mut out = json!({
        "cone_s": cone_s,
        "march_s": march_s,
        "march_passes": solution.passes,
        "march_converged": solution.converged,
        "reach_s": reach_s,
    });
    if vi {
        let o = options(Method::ValueIteration);
        let mut sweeps = 0;
        out["value_iteration_s"] = json!(seconds(|| {
            sweeps = backend
                .solve(&p, &o, |_, _| {})
                .expect("value iteration")
                .passes;
        }));
        out["value_iteration_sweeps"] = json!(sweeps);
    }
    out
}

fn sweep(backend: &Backend, points: usize, n: usize) -> (jobs::sweep::SweepResult, f64) {
    let options = jobs::sweep::SweepOptions {
        vary: vec![phasedp::jobs::sweep::table::Vary::parse(&format!(
            "contact.friction=1.3:2.5:{points}"
        ))
        .expect("vary")],
        shard: None,
        solve: SolveOptions::default(),
    };
    let t = Instant::now();
    let result = jobs::sweep::sweep(&scenario(n), &options, backend, &Silent).expect("sweep");
    (result, t.elapsed().as_secs_f64())
}

fn main() {
    let mut mode = &FULL;
    let mut out = PathBuf::from("out/gpu-bench");
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--quick" => mode = &QUICK,
            // What `cargo bench` passes to a bench without a harness.
            "--bench" => {}
            "--out" => match args.next() {
                Some(dir) => out = PathBuf::from(dir),
                None => {
                    eprintln!("gpu-bench: --out needs a directory");
                    std::process::exit(2);
                }
            },
            other => {
                eprintln!("gpu-bench: unknown argument `{other}`; allowed: --quick, --out DIR");
                std::process::exit(2);
            }
        }
    }
    let gpu = match Backend::open(BackendChoice::Gpu) {
        Ok(gpu) => gpu,
        Err(e) => {
            eprintln!("gpu-bench: {e}");
            std::process::exit(2);
        }
    };
    let info = gpu.info();
    eprintln!(
        "gpu-bench ({}): {} ({}), {} CPU threads",
        mode.name,
        info.adapter.as_deref().unwrap_or("?"),
        info.device_type.as_deref().unwrap_or("?"),
        info.threads
    );

    let checks: Vec<Value> = mode
        .checks
        .iter()
        .map(|&n| {
            let c = check(&gpu, n);
            eprintln!("  CPU ≡ GPU at {n}²: {}", c["equal"]);
            c
        })
        .collect();
    let equal = checks.iter().all(|c| c["equal"] == true);

    let mut rows = Vec::new();
    for &n in mode.sizes {
        let on_gpu = time_size(&gpu, n, mode.vi_gpu.contains(&n));
        let work = phasedp::solver::gpu::work::current();
        let on_cpu = time_size(&Backend::Cpu, n, mode.vi_cpu.contains(&n));
        eprintln!(
            "  {n}²: march GPU {:.3} s, CPU {:.3} s",
            on_gpu["march_s"], on_cpu["march_s"]
        );
        rows.push(json!({"size": n, "gpu": on_gpu, "cpu": on_cpu, "gpu_work": work}));
    }

    let (points, n) = mode.sweep;
    phasedp::solver::gpu::work::begin();
    let (gpu_sweep, gpu_sweep_s) = sweep(&gpu, points, n);
    let sweep_work = phasedp::solver::gpu::work::current();
    let (cpu_sweep, cpu_sweep_s) = sweep(&Backend::Cpu, points, n);
    let same_table = gpu_sweep
        .points
        .iter()
        .zip(&cpu_sweep.points)
        .all(|(g, c)| match (g.start_cost_s, c.start_cost_s) {
            (Some(a), Some(b)) => (a - b).abs() <= 1e-4 + 1e-4 * b.abs(),
            (None, None) => true,
            _ => false,
        });
    eprintln!("  sweep of {points} points at {n}²: GPU {gpu_sweep_s:.3} s, CPU {cpu_sweep_s:.3} s, tables equal: {same_table}");

    let report = json!({
        "mode": mode.name,
        "gpu": info.adapter,
        "device_type": info.device_type,
        "api": info.api,
        "cpu_threads": info.threads,
        "checks": checks,
        "timings": rows,
        "sweep": {
            "points": points,
            "size": n,
            "gpu_s": gpu_sweep_s,
            "cpu_s": cpu_sweep_s,
            "tables_equal": same_table,
            "gpu_work": sweep_work,
        },
    });
    let mut table = format!(
        "# gpu-bench ({}): {} ({}), CPU: {} threads\n\nCPU ≡ GPU: {}\n\n| size | cone GPU | cone CPU | march GPU | march CPU | reach GPU | reach CPU | value iteration GPU | value iteration CPU | GPU dispatches |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        mode.name,
        info.adapter.as_deref().unwrap_or("?"),
        info.device_type.as_deref().unwrap_or("?"),
        info.threads,
        if equal { "yes" } else { "NO" }
    );
    let cell = |v: &Value| v.as_f64().map_or("not run".into(), |s| format!("{s:.3} s"));
    for r in &rows {
        table += &format!(
            "| {}² | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r["size"],
            cell(&r["gpu"]["cone_s"]),
            cell(&r["cpu"]["cone_s"]),
            cell(&r["gpu"]["march_s"]),
            cell(&r["cpu"]["march_s"]),
            cell(&r["gpu"]["reach_s"]),
            cell(&r["cpu"]["reach_s"]),
            cell(&r["gpu"]["value_iteration_s"]),
            cell(&r["cpu"]["value_iteration_s"]),
            r["gpu_work"]["dispatches"],
        );
    }
    table += &format!(
        "\nSweep of {points} points at {n}²: GPU {gpu_sweep_s:.3} s ({} dispatches), CPU {cpu_sweep_s:.3} s; tables equal: {same_table}\n",
        sweep_work.dispatches
    );
    let written = std::fs::create_dir_all(&out)
        .and_then(|_| {
            std::fs::write(
                out.join("gpu-bench.json"),
                serde_json::to_string_pretty(&report).unwrap_or_default(),
            )
        })
        .and_then(|_| std::fs::write(out.join("gpu-bench.md"), &table));
    if let Err(e) = written {
        eprintln!("gpu-bench: cannot write into {}: {e}", out.display());
        std::process::exit(2);
    }
    print!("{table}");
    if !equal || !same_table {
        eprintln!("gpu-bench: CPU and GPU differ (see gpu-bench.json)");
        std::process::exit(1);
    }
}
