//! Twin of `shaders/common.wgsl`: the structs shared with WGSL and the formulas every stage uses
//! (grid coordinate and index, the contact map, the cone clip), in f32.

use bytemuck::{Pod, Zeroable};
use glam::Vec2;

/// Scenario constants of the cone clip.
/// Keep in sync with shaders/common.wgsl: ConeParams.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ConeParams {
    /// μ.
    pub friction: f32,
    /// g, m/s².
    pub gravity: f32,
    /// a1, m/s².
    pub accel_x: f32,
    /// a2, m/s².
    pub accel_y: f32,
    /// d, m.
    pub half_diag: f32,
    /// 3 / (4d), 1/m.
    pub accel_gain: f32,
    /// Padding to 16 bytes.
    pub _pad0: f32,
    /// Padding to 16 bytes.
    pub _pad1: f32,
}
const _: () = assert!(std::mem::size_of::<ConeParams>() == 32);

/// The grid, or the band of rows of it that one dispatch covers.
/// Keep in sync with shaders/common.wgsl: GridParams.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GridParams {
    /// Nodes along θ.
    pub nt: u32,
    /// Nodes along θ̇ in the whole grid.
    pub nd: u32,
    /// First row of this band.
    pub row_offset: u32,
    /// Rows in this band.
    pub rows: u32,
    /// θmin, rad.
    pub theta_min: f32,
    /// Δθ, rad.
    pub theta_step: f32,
    /// θ̇min, rad/s.
    pub theta_dot_min: f32,
    /// Δθ̇, rad/s.
    pub theta_dot_step: f32,
}
const _: () = assert!(std::mem::size_of::<GridParams>() == 32);

/// θ̈ bounds at one node; `feasible == 0` marks an empty polygon (and NaN bounds).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConeBounds {
    /// L, rad/s².
    pub lower: f32,
    /// U, rad/s².
    pub upper: f32,
    /// 1 where rolling contact can be kept, else 0.
    pub feasible: u32,
}

/// A convex polygon of at most 8 vertices (a box clipped twice has at most 6).
#[derive(Clone, Copy, Debug)]
pub struct Polygon {
    /// Vertices `v[0..n]`, counter-clockwise.
    pub v: [Vec2; 8],
    /// Number of vertices.
    pub n: u32,
}

/// `min + index · step`: the coordinate of a node.
pub fn grid_coord(min: f32, step: f32, index: u32) -> f32 {
    min + index as f32 * step
}

/// Row-major element of node `(i, j)`.
pub fn node_index(nt: u32, i: u32, j: u32) -> usize {
    j as usize * nt as usize + i as usize
}

/// The contact map `M v = v − ¾ (ν·v) ν`.
pub fn contact_map(normal: Vec2, v: Vec2) -> Vec2 {
    v - (0.75 * normal.dot(v)) * normal
}

/// Sutherland–Hodgman: the part of `poly` where `h · s >= 0`.
pub fn clip_half_plane(poly: &Polygon, h: Vec2) -> Polygon {
    let mut out = Polygon {
        v: [Vec2::ZERO; 8],
        n: 0,
    };
    for k in 0..poly.n {
        let a = poly.v[k as usize];
        let b = poly.v[((k + 1) % poly.n) as usize];
        let da = h.dot(a);
        let db = h.dot(b);
        if da >= 0.0 {
            out.v[out.n as usize] = a;
            out.n += 1;
        }
        if (da >= 0.0) != (db >= 0.0) {
            out.v[out.n as usize] = a + (b - a) * (da / (da - db));
            out.n += 1;
        }
    }
    out
}

/// `[L, U]` at a state: the shifted palm box clipped by the pulled-back friction cone.
///
/// `radial` is `(cos(θ+β), sin(θ+β))` of the node's column (computed once per column in f64).
pub fn cone_clip(cone: &ConeParams, radial: Vec2, theta_dot: f32) -> ConeBounds {
    let normal = Vec2::new(-radial.y, radial.x);
    let centre = Vec2::new(0.0, cone.gravity) - (theta_dot * theta_dot * cone.half_diag) * radial;
    let accel = Vec2::new(cone.accel_x, cone.accel_y);
    let mut poly = Polygon {
        v: [Vec2::ZERO; 8],
        n: 4,
    };
    poly.v[0] = centre + Vec2::new(-accel.x, -accel.y);
    poly.v[1] = centre + Vec2::new(accel.x, -accel.y);
    poly.v[2] = centre + Vec2::new(accel.x, accel.y);
    poly.v[3] = centre + Vec2::new(-accel.x, accel.y);
    poly = clip_half_plane(&poly, contact_map(normal, Vec2::new(-1.0, cone.friction)));
    poly = clip_half_plane(&poly, contact_map(normal, Vec2::new(1.0, cone.friction)));
    if poly.n == 0 {
        return ConeBounds {
            lower: f32::NAN,
            upper: f32::NAN,
            feasible: 0,
        };
    }
    let mut lower = -cone.accel_gain * normal.dot(poly.v[0]);
    let mut upper = lower;
    for k in 1..poly.n {
        let theta_ddot = -cone.accel_gain * normal.dot(poly.v[k as usize]);
        lower = lower.min(theta_ddot);
        upper = upper.max(theta_ddot);
    }
    ConeBounds {
        lower,
        upper,
        feasible: 1,
    }
}
