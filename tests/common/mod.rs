//! Helpers shared by the integration tests.
#![allow(dead_code)]

use phasedp::model::rows::{Array, Arrays, RowProblem};
use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use phasedp::solver::gpu::context::{AdapterChoice, GpuContext};
use rand::Rng;

/// A GPU context on any adapter (llvmpipe counts). Without an adapter: a panic when
/// `PHASEDP_REQUIRE_GPU=1` (CI), else `None` with a printed notice so the test skips.
pub fn gpu() -> Option<GpuContext> {
    let required = std::env::var("PHASEDP_REQUIRE_GPU").is_ok_and(|v| v == "1");
    match GpuContext::new(AdapterChoice::Any).expect("GPU context") {
        Some(gpu) => {
            println!(
                "GPU adapter: {} ({:?})",
                gpu.info.name, gpu.info.device_type
            );
            Some(gpu)
        }
        None if required => panic!("PHASEDP_REQUIRE_GPU=1 but no wgpu adapter was found"),
        None => {
            println!("notice: no wgpu adapter found; GPU test skipped (set PHASEDP_REQUIRE_GPU=1 to fail instead)");
            None
        }
    }
}

/// A random scenario that can tip from rest: μ > l/w and a1 > (l/w)(g − a2), a2 < g.
pub fn random_scenario(rng: &mut impl Rng) -> Scenario {
    let mut s = Scenario::default();
    s.block.length = rng.random_range(0.05..0.2);
    s.block.width = rng.random_range(0.04..0.15);
    let ratio = s.block.length / s.block.width;
    s.contact.friction = ratio * rng.random_range(1.05..2.0);
    s.world.gravity = rng.random_range(5.0..15.0);
    s.palm.max_accel[1] = rng.random_range(0.2..0.9) * s.world.gravity;
    s.palm.max_accel[0] =
        ratio * (s.world.gravity - s.palm.max_accel[1]) * rng.random_range(1.1..3.0);
    s
}

/// A seeded RNG whose seed is printed (rerun a failure with `PHASEDP_SEED=<seed>`).
pub fn rng() -> rand::rngs::StdRng {
    use rand::SeedableRng;
    let seed = std::env::var("PHASEDP_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| rand::rng().random());
    println!("seed {seed} (rerun with PHASEDP_SEED={seed})");
    rand::rngs::StdRng::seed_from_u64(seed)
}

/// True where node `(i, j)` or one of its 8 neighbours has a different flag: within one grid
/// cell of the feasibility boundary.
pub fn near_boundary(flags: &[u8], nt: usize, nd: usize, i: usize, j: usize) -> bool {
    let f = flags[j * nt + i];
    for dj in -1i64..=1 {
        for di in -1i64..=1 {
            let (ii, jj) = (i as i64 + di, j as i64 + dj);
            if ii >= 0
                && jj >= 0
                && (ii as usize) < nt
                && (jj as usize) < nd
                && flags[jj as usize * nt + ii as usize] != f
            {
                return true;
            }
        }
    }
    false
}

/// The scale `ε k S κ` (rad/s²) of f32 rounding error in the cone bounds at a state, where
/// ε = 2⁻²⁴, k = 3/(4d), S = |c0| + |a| bounds the size of every vertex of the polygon (m/s²),
/// and κ = max over both friction lines of |h| / min(|h_x|, |h_y|) is 1 / sin of the angle at which
/// a friction line cuts an axis-aligned box edge: a vertex on a line that grazes an edge slides
/// along it by κ times the line's error, so the value itself is κ-conditioned.
pub fn f32_error_scale(model: &TippingModel, theta: f64, theta_dot: f64) -> f64 {
    let frame = model.frame(theta);
    let kappa = model
        .friction_normals(&frame)
        .iter()
        .map(|h| h.length() / h.x.abs().min(h.y.abs()).max(1e-300))
        .fold(1.0, f64::max);
    let size = theta_dot * theta_dot * model.half_diag + model.gravity + model.max_accel.length();
    f32::EPSILON as f64 / 2.0 * model.accel_gain() * size * kappa
}

/// The exact bang-bang optimum (the library's; checked against the T* in tests/solve.rs).
pub fn bang_bang_optimum(s: &Scenario) -> Option<(f64, f64, f64)> {
    phasedp::model::tipping::bang_bang::optimum(s).map(|b| (b.time, b.switch[0], b.switch[1]))
}

/// A random scenario that tips from rest whose backward set a coarse grid (tens of nodes an
/// axis) resolves: its θ̇ range fitted to its exact plan (±2× the speed at the switch; on the
/// default ±20 rad/s a slow block's whole set can lie within a cell or two), and no dip on the
/// way in ([`dip_speed`]: the funnel through the dip is thinner than such a grid's cell, so only
/// a few nodes near the goal are reachable).
pub fn random_tippable_fitted(rng: &mut impl Rng) -> Scenario {
    loop {
        let mut s = random_scenario(rng);
        if let Some((_, _, speed)) = bang_bang_optimum(&s) {
            if dip_speed(&s).is_none() {
                s.grid.theta_dot = [-2.0 * speed, 2.0 * speed];
                return s;
            }
        }
    }
}

/// The least θ̇ of the exact plan past its switch, where that is below the goal's top speed
/// (by more than 1%): the plan slows through a minimum of its L curve on the way in (wide blocks,
/// where L rises above 0 near the goal). A grid resolves that minimum only to a cell: its value
/// pays about Δθ̇ / θ̇min of the time spent there (6% at 513² on a block with θ̇min = 0.44 rad/s,
/// falling to 0.7% at 2049²), far more than the few tenths of a percent elsewhere, so the
/// fixed-tolerance checks leave such scenarios to `march_converges_through_a_dip_from_above`.
pub fn dip_speed(s: &Scenario) -> Option<f64> {
    let model = TippingModel::new(s);
    let plan = phasedp::model::tipping::plan::time_optimal(&model, s).ok()?;
    let switch_t = plan
        .switch
        .and_then(|[theta, _]| plan.points.iter().find(|p| p.theta >= theta))
        .map_or(0.0, |p| p.t);
    let least = plan
        .points
        .iter()
        .filter(|p| p.t >= switch_t)
        .map(|p| p.theta_dot)
        .fold(f64::INFINITY, f64::min);
    (least < 0.99 * s.goal.theta_dot[1]).then_some(least)
}

/// A block whose time-optimal plan with margins slows to about 0.1 rad/s at θ ≈ 1.43 on its way
/// into the goal (T* 1.2171 s): the CI failure of seed 6934187602316193195, V(start) +inf at
/// 513² and +8% at 1025² before the march followed the rising brake.
pub fn slow_dip() -> Scenario {
    let mut s = Scenario::default();
    s.block.length = 0.10361231599905381;
    s.block.width = 0.12775930509449113;
    s.contact.friction = 0.9980542188299562;
    s.palm.max_accel = [2.3893168360972847, 8.674225344726148];
    s.world.gravity = 10.280579803681565;
    s.margin.friction = 0.07;
    s.margin.normal_force = 0.10280579803681567;
    s.margin.palm_accel = 0.01;
    s
}

/// A block whose optimum slows to 0.046 rad/s at θ ≈ 1.455 (where `L` rises through 0), slower
/// than one θ̇ cell of 513² (0.078 rad/s): T* 1.13334 s. CI's draw of seed 5847236241138752970:
/// unreachable for the march at 257² to 769² and +0.66% at 1025² before the edge-landing control
/// from rest and the braking bound followed into the goal.
pub fn sub_cell_dip() -> Scenario {
    let mut s = Scenario::default();
    s.block.length = 0.08522193264181697;
    s.block.width = 0.1310130241920796;
    s.contact.friction = 1.2045435156944304;
    s.palm.max_accel = [3.679239094901183, 5.5117432251047385];
    s.world.gravity = 7.7587742862274816;
    s
}

/// A block whose time-optimal plan rides the normal-force floor along the maximum velocity
/// curve and then brakes at up to −294 rad/s² (a generated one: l 0.168, w 0.048, μ 5.60,
/// a (34.7, 5.69), g 9.08): with the recommended margins but no speed margin, the tracked block
/// lags that corner, arrives above the braking curve, and no run stood up (0 of 7 tracked, 2 of 7
/// under the policy at 513²).
pub fn hard_brake() -> Scenario {
    let mut s = Scenario::default();
    s.block.length = 0.168;
    s.block.width = 0.048;
    s.contact.friction = 5.60;
    s.palm.max_accel = [34.7, 5.69];
    s.world.gravity = 9.08;
    s
}

/// A block whose forward curve (full U from rest) runs into the maximum velocity curve before it
/// meets the backward one (a generated one: l 0.082, w 0.083, μ 1.82, a (24.3, 3.09),
/// g 11.42): its optimum follows the curve from θ ≈ 0.57 to 1.0 rad, and the one-switch plan
/// does not exist.
pub fn rides_the_limit() -> Scenario {
    let mut s = Scenario::default();
    s.block.length = 0.082;
    s.block.width = 0.083;
    s.contact.friction = 1.82;
    s.palm.max_accel = [24.3, 3.09];
    s.world.gravity = 11.42;
    s
}

/// A random scenario whose exact plan has no dip ([`dip_speed`]; scenarios with no one-switch
/// plan pass too).
pub fn random_scenario_without_dip(rng: &mut impl Rng) -> Scenario {
    loop {
        let s = random_scenario(rng);
        if dip_speed(&s).is_none() {
            return s;
        }
    }
}

/// The double integrator's minimum time from `(x, v)` to the goal `{x >= xg, 0 <= v <= g1}`
/// with `|u| <= 1`, staying inside `[xmin, xmax] × [vmin, vmax]`; +inf when it cannot.
/// Below the braking curve through the goal corner `(xg, g1)`: full +1 then full −1 into the
/// corner (or full +1 alone when that already arrives at `xg` slower than `g1`). Above it: brake
/// at once and enter through the top before `xmax`.
pub fn double_integrator_time(x: f64, v: f64, xg: f64, g1: f64, bounds: [f64; 4]) -> f64 {
    let [xmin, xmax, vmin, vmax] = bounds;
    if x >= xg && (0.0..=g1).contains(&v) {
        return 0.0;
    }
    if v > g1 && x >= xg - (v * v - g1 * g1) / 2.0 {
        let entry = x + (v * v - g1 * g1) / 2.0;
        return if entry <= xmax { v - g1 } else { f64::INFINITY };
    }
    if v < 0.0 && x - v * v / 2.0 >= xg {
        return -v; // stops inside the goal columns at θ̇ = 0
    }
    let vs2 = xg - x + (v * v + g1 * g1) / 2.0;
    let vs = vs2.sqrt();
    let leftmost = if v < 0.0 { x - v * v / 2.0 } else { x };
    if leftmost < xmin || vs > vmax || v < vmin {
        return f64::INFINITY;
    }
    if vs < g1 {
        // Full +1 reaches x = xg already slower than g1: it enters there, no switch.
        return (v * v + 2.0 * (xg - x)).sqrt() - v;
    }
    (vs - v) + (vs - g1)
}

/// Runs the built binary in `dir` with `args`.
pub fn phasedp(dir: &std::path::Path, args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_phasedp"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("run phasedp")
}

/// Runs the built binary in `dir` with `args` and fails the test, with its stderr, unless it
/// succeeds.
pub fn run_ok(dir: &std::path::Path, args: &[&str]) {
    let o = phasedp(dir, args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The summary.json in `dir`.
pub fn summary_json(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// Every file in `dir` with its bytes.
pub fn snapshot(dir: &std::path::Path) -> std::collections::BTreeMap<std::path::PathBuf, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            let bytes = std::fs::read(&p).unwrap();
            (p, bytes)
        })
        .collect()
}

/// Runs `base` followed by each case's arguments in `dir`: each must exit 2 with its key named on
/// stderr, and leave the output directory `out` as it was (or, given no `out`, create none).
pub fn assert_bad_inputs(
    dir: &std::path::Path,
    base: &[&str],
    cases: &[(&[&str], &str)],
    out: Option<&std::path::Path>,
) {
    let before = out.map(snapshot);
    for (args, key) in cases {
        let mut all = base.to_vec();
        all.extend_from_slice(args);
        let o = phasedp(dir, &all);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains(key),
            "{args:?}: message does not name {key}: {stderr}"
        );
        match (out, &before) {
            (Some(out), Some(before)) => {
                assert_eq!(
                    &snapshot(out),
                    before,
                    "{args:?} changed the earlier output"
                )
            }
            _ => assert!(!dir.join("out").exists(), "{args:?} wrote output"),
        }
    }
}

/// The arrays of a problem whose rows at every stage point are `rows(s)`.
pub fn rows_arrays(
    s: &[f64],
    rows: impl Fn(f64) -> Vec<[f64; 4]>,
    start: [f64; 2],
    goal: [f64; 3],
    sdot_range: [f64; 2],
) -> Arrays {
    let table: Vec<Vec<[f64; 4]>> = s.iter().map(|&x| rows(x)).collect();
    let m = table[0].len();
    let column = |q: usize| Array {
        shape: vec![s.len(), m],
        data: table.iter().flatten().map(|r| r[q]).collect(),
    };
    Arrays {
        s: Array::vector(s.to_vec()),
        a: column(0),
        b: column(1),
        d: Some(column(2)),
        c: column(3),
        start: Array::vector(start.to_vec()),
        goal: Array::vector(goal.to_vec()),
        sdot_range: Array::vector(sdot_range.to_vec()),
        grid: None,
    }
}

/// A random problem: 5 stage points, 6 rows with random coefficients, signs of `a` mixed so
/// that most states are bounded.
pub fn random_rows(rng: &mut impl Rng) -> RowProblem {
    let s: Vec<f64> = (0..5).map(|i| i as f64 * 0.25).collect();
    let coefficients: Vec<Vec<[f64; 4]>> = (0..5)
        .map(|_| {
            (0..6)
                .map(|k| {
                    let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                    [
                        sign * rng.random_range(0.2..2.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        -rng.random_range(0.5..3.0),
                    ]
                })
                .collect()
        })
        .collect();
    let rows = |x: f64| coefficients[(x / 0.25).round() as usize].clone();
    RowProblem::new(
        rows_arrays(&s, rows, [0.0, 0.0], [1.0, 0.0, 0.5], [-1.0, 1.0]),
        "arrays",
    )
    .unwrap()
}

/// Writes an `.npz` of raw arrays `(name, descr, shape, little-endian bytes)`, as numpy's
/// `np.savez` does: one stored `.npy` per array.
pub fn write_npz(path: &std::path::Path, arrays: &[(&str, &str, Vec<usize>, Vec<u8>)]) {
    use std::io::Write;
    let mut zip = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    let options =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    for (name, descr, shape, bytes) in arrays {
        zip.start_file(format!("{name}.npy"), options).unwrap();
        zip.write_all(&phasedp::output::npy::header_with_descr(descr, shape))
            .unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap();
}

pub fn f64s(values: &[f64]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// The capped double integrator's arrays (`|s̈| <= 1`, `ṡ <= 0.5`, rest to rest over 1), with
/// `edit` applied to them by name.
pub fn capped_arrays(
    edit: impl Fn(&str, &mut Vec<usize>, &mut Vec<f64>),
) -> Vec<(&'static str, &'static str, Vec<usize>, Vec<u8>)> {
    let mut arrays: Vec<(&str, Vec<usize>, Vec<f64>)> = vec![
        ("s", vec![2], vec![0.0, 1.0]),
        ("a", vec![2, 3], vec![1.0, -1.0, 0.0, 1.0, -1.0, 0.0]),
        ("b", vec![2, 3], vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0]),
        ("c", vec![2, 3], vec![-1.0, -1.0, -0.25, -1.0, -1.0, -0.25]),
        ("start", vec![2], vec![0.0, 0.0]),
        ("goal", vec![3], vec![1.0, 0.0, 0.0]),
        ("sdot_range", vec![2], vec![0.0, 0.6]),
    ];
    for (name, shape, data) in &mut arrays {
        edit(name, shape, data);
    }
    arrays
        .into_iter()
        .map(|(name, shape, data)| (name, "<f8", shape, f64s(&data)))
        .collect()
}
