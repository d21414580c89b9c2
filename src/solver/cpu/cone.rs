//! Twin of `shaders/cone.wgsl`: stage `cone_field`, the same bindings in the same order.

use super::common::{column_cone, grid_coord, ConeParams, GridParams, LANES, MODEL_TIPPING};
use rayon::prelude::*;

/// `[L, U]` (NaN where infeasible) and the feasibility flag at every node of a band of rows.
///
/// Where the shader runs one invocation per node, this runs one row per rayon task: `lower`,
/// `upper` and `feasible` hold `grid.rows × grid.nt` nodes, row-major.
pub fn cone_field(
    cone: &ConeParams,
    grid: &GridParams,
    radial: &[[f32; 2]],
    rows: &[[f32; 4]],
    lower: &mut [f32],
    upper: &mut [f32],
    feasible: &mut [u32],
) {
    let nt = grid.nt as usize;
    lower
        .par_chunks_mut(nt)
        .zip(upper.par_chunks_mut(nt))
        .zip(feasible.par_chunks_mut(nt))
        .enumerate()
        .for_each(|(band_row, ((lower, upper), feasible))| {
            let theta_dot = grid_coord(
                grid.theta_dot_min,
                grid.theta_dot_step,
                grid.row_offset + band_row as u32,
            );
            cone_row(cone, radial, rows, theta_dot, lower, upper, feasible);
        });
}

/// One row of the field at velocity `theta_dot`: [`column_cone`] at every column, [`LANES`]
/// columns at a time ([`cone_clip_lane`], which the compiler vectorises; compiled a second
/// time for AVX2 and chosen at run time on x86-64), the rest one by one.
fn cone_row(
    cone: &ConeParams,
    radial: &[[f32; 2]],
    rows: &[[f32; 4]],
    theta_dot: f32,
    lower: &mut [f32],
    upper: &mut [f32],
    feasible: &mut [u32],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { cone_row_avx2(cone, radial, rows, theta_dot, lower, upper, feasible) };
        }
    }
    cone_row_portable(cone, radial, rows, theta_dot, lower, upper, feasible)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn cone_row_avx2(
    cone: &ConeParams,
    radial: &[[f32; 2]],
    rows: &[[f32; 4]],
    theta_dot: f32,
    lower: &mut [f32],
    upper: &mut [f32],
    feasible: &mut [u32],
) {
    cone_row_portable(cone, radial, rows, theta_dot, lower, upper, feasible)
}

#[inline(always)]
fn cone_row_portable(
    cone: &ConeParams,
    radial: &[[f32; 2]],
    rows: &[[f32; 4]],
    theta_dot: f32,
    lower: &mut [f32],
    upper: &mut [f32],
    feasible: &mut [u32],
) {
    let nt = radial.len();
    // The lanes leave the speed margin to the scalar clip (a second clip a node).
    let batched = if cone.model == MODEL_TIPPING && cone.speed_margin == 0.0 {
        nt - nt % LANES
    } else {
        0
    };
    for i0 in (0..batched).step_by(LANES) {
        let mut out = [(0.0f32, 0.0f32, 0u32); LANES];
        for (l, bounds) in out.iter_mut().enumerate() {
            *bounds = cone_clip_lane(cone, radial[i0 + l], theta_dot);
        }
        for (l, &(lo, up, ok)) in out.iter().enumerate() {
            (lower[i0 + l], upper[i0 + l], feasible[i0 + l]) = (lo, up, ok);
        }
    }
    for i in batched..nt {
        let bounds = column_cone(cone, radial, rows, i, theta_dot);
        lower[i] = bounds.lower;
        upper[i] = bounds.upper;
        feasible[i] = bounds.feasible;
    }
}

/// [`super::common::cone_clip`] of the tipping model, written without branches (every `if` a select, the
/// same f32 operations in the same order), so that a loop over lanes vectorises: `(L, U,
/// feasible)`, bit for bit `cone_clip`'s.
#[inline(always)]
fn cone_clip_lane(cone: &ConeParams, radial: [f32; 2], theta_dot: f32) -> (f32, f32, u32) {
    type V = (f32, f32);
    let dot = |a: V, b: V| a.0 * b.0 + a.1 * b.1;
    let [rx, ry] = radial;
    let normal = (-ry, rx);
    let speed = theta_dot * theta_dot * cone.half_diag;
    let centre = (0.0 - speed * rx, cone.gravity - speed * ry);
    // contact_map(normal, v) = v − ¾ (ν·v) ν
    let contact_map = |v: V| {
        let c = 0.75 * dot(normal, v);
        (v.0 - c * normal.0, v.1 - c * normal.1)
    };
    let h1 = contact_map((-1.0, cone.friction));
    let h2 = contact_map((1.0, cone.friction));
    let has_floor = cone.min_normal > 0.0;
    let h3 = if has_floor {
        contact_map((0.0, 1.0))
    } else {
        (0.0, 0.0)
    };
    let c = cone.min_normal;
    let (ax, ay) = (cone.accel_x, cone.accel_y);
    let corner = |dx: f32, dy: f32| (centre.0 + dx, centre.1 + dy);
    let (c0, c1, c2, c3) = (
        corner(-ax, -ay),
        corner(ax, -ay),
        corner(ax, ay),
        corner(-ax, ay),
    );
    let k = cone.accel_gain;
    // include_vertex where `take`.
    let include = |range: V, take: bool, s: V| {
        let theta_ddot = -k * dot(normal, s);
        (
            if take {
                range.0.min(theta_ddot)
            } else {
                range.0
            },
            if take {
                range.1.max(theta_ddot)
            } else {
                range.1
            },
        )
    };
    // clip_edge
    let edge = |range: V, a: V, b: V| {
        let (d1a, d1b) = (dot(h1, a), dot(h1, b));
        let (d2a, d2b) = (dot(h2, a), dot(h2, b));
        let (d3a, d3b) = (dot(h3, a), dot(h3, b));
        let range = include(range, d1a >= 0.0 && d2a >= 0.0 && d3a >= c, a);
        let towards = (b.0 - a.0, b.1 - a.1);
        let along = |t: f32| (a.0 + towards.0 * t, a.1 + towards.1 * t);
        let s1 = along(d1a / (d1a - d1b));
        let range = include(
            range,
            (d1a >= 0.0) != (d1b >= 0.0) && dot(h2, s1) >= 0.0 && dot(h3, s1) >= c,
            s1,
        );
        let s2 = along(d2a / (d2a - d2b));
        let range = include(
            range,
            (d2a >= 0.0) != (d2b >= 0.0) && dot(h1, s2) >= 0.0 && dot(h3, s2) >= c,
            s2,
        );
        let s3 = along((d3a - c) / (d3a - d3b));
        include(
            range,
            (d3a >= c) != (d3b >= c) && dot(h1, s3) >= 0.0 && dot(h2, s3) >= 0.0,
            s3,
        )
    };
    let in_box = |s: V| c0.0 <= s.0 && s.0 <= c2.0 && c0.1 <= s.1 && s.1 <= c2.1;
    // inverse_contact_map(normal, f) = f + 3 (ν·f) ν
    let apex = |side: f32| {
        let f = (side * cone.friction * c, c);
        let t = 3.0 * dot(normal, f);
        (f.0 + t * normal.0, f.1 + t * normal.1)
    };
    let mut range = (f32::INFINITY, f32::NEG_INFINITY);
    range = edge(range, c0, c1);
    range = edge(range, c1, c2);
    range = edge(range, c2, c3);
    range = edge(range, c3, c0);
    let (low_apex, high_apex) = (apex(-1.0), apex(1.0));
    range = include(range, has_floor && in_box(low_apex), low_apex);
    range = include(range, has_floor && in_box(high_apex), high_apex);
    let (lower, upper) = include(range, !has_floor && in_box((0.0, 0.0)), (0.0, 0.0));
    // finish_range
    let ordered = lower <= upper;
    let empty = !ordered || lower == f32::NEG_INFINITY || upper == f32::INFINITY;
    let mirror = cone.mirror == 1;
    let (lower, upper) = if mirror {
        (-upper, -lower)
    } else {
        (lower, upper)
    };
    if empty {
        (f32::NAN, f32::NAN, 0)
    } else {
        (lower, upper, 1)
    }
}
