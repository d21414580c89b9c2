//! Helpers shared by the integration tests.
#![allow(dead_code)]

use phasedp::gpu::context::{AdapterChoice, GpuContext};
use phasedp::model::TippingModel;
use phasedp::scenario::Scenario;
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

/// The exact continuous-time bang-bang optimum of a tipping scenario, independent of any grid:
/// full U from the start (RK4 in time, f64 reference model), full L backwards in time from the
/// goal corner `(θg, θ̇max_goal)`, switching where the two curves meet. Returns (T*, θ, θ̇ at
/// the switch), or None if a curve loses contact first or the full-L arc turns back to θ̇ <= 0
/// before the curves meet (the one-switch form does not apply).
pub fn bang_bang_optimum(s: &Scenario) -> Option<(f64, f64, f64)> {
    let model = TippingModel::new(s);
    let dt = 2e-6;
    let rk4 = |x: [f64; 2], sign: f64, upper: bool| -> Option<[f64; 2]> {
        let f = |x: [f64; 2]| -> Option<[f64; 2]> {
            let b = model.bounds(x[0], x[1])?;
            Some([sign * x[1], sign * if upper { b.upper } else { b.lower }])
        };
        let k1 = f(x)?;
        let k2 = f([x[0] + 0.5 * dt * k1[0], x[1] + 0.5 * dt * k1[1]])?;
        let k3 = f([x[0] + 0.5 * dt * k2[0], x[1] + 0.5 * dt * k2[1]])?;
        let k4 = f([x[0] + dt * k3[0], x[1] + dt * k3[1]])?;
        Some([
            x[0] + dt / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x[1] + dt / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        ])
    };
    // Backward from the goal corner: θ decreases, θ̇ increases (L < 0). Record θ̇(θ) and time.
    let mut back = vec![(s.goal.theta_min, s.goal.theta_dot[1], 0.0)];
    let mut x = [s.goal.theta_min, s.goal.theta_dot[1]];
    let mut t = 0.0;
    while x[0] > s.start.state[0] && t < 10.0 {
        match rk4(x, -1.0, false) {
            Some(y) => x = y,
            None => break,
        }
        if x[1] <= 0.0 {
            // The full-L arc into the corner turns back (L > 0 there: the palm cannot slow the
            // block down): no single-switch bang-bang reaches the corner from the left.
            return None;
        }
        t += dt;
        back.push((x[0], x[1], t));
    }
    back.reverse(); // increasing θ
    let curve_at = |theta: f64| -> Option<(f64, f64)> {
        let k = back.partition_point(|p| p.0 < theta);
        if k == 0 || k >= back.len() {
            return None;
        }
        let (a, b) = (back[k - 1], back[k]);
        let f = (theta - a.0) / (b.0 - a.0);
        Some((a.1 + f * (b.1 - a.1), a.2 + f * (b.2 - a.2)))
    };
    let mut x = s.start.state;
    let mut t = 0.0;
    let mut prev: Option<([f64; 2], f64)> = None;
    while t < 10.0 {
        if let Some((v_b, t_b)) = curve_at(x[0]) {
            if x[1] >= v_b {
                // Interpolate the crossing between the last two forward steps.
                if let Some((px, pt)) = prev {
                    if let Some((pv_b, pt_b)) = curve_at(px[0]) {
                        let (g0, g1) = (px[1] - pv_b, x[1] - v_b);
                        let f = g0 / (g0 - g1);
                        let theta = px[0] + f * (x[0] - px[0]);
                        let theta_dot = px[1] + f * (x[1] - px[1]);
                        return Some((
                            pt + f * (t - pt) + pt_b + f * (t_b - pt_b),
                            theta,
                            theta_dot,
                        ));
                    }
                }
                return Some((t + t_b, x[0], x[1]));
            }
        }
        prev = Some((x, t));
        x = rk4(x, 1.0, true)?;
        t += dt;
    }
    None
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
