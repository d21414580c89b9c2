// Shared by every stage (prepended to each stage's source): the structs shared with Rust and the
// formulas every stage uses (grid coordinate and index, the contact map, the cone clip), in f32.
// Twin: src/cpu/common.rs, same names, same order of operations.

// Keep in sync with src/cpu/common.rs: ConeParams.
struct ConeParams {
    friction: f32,      // μ
    gravity: f32,       // g, m/s²
    accel_x: f32,       // a1, m/s²
    accel_y: f32,       // a2, m/s²
    half_diag: f32,     // d, m
    accel_gain: f32,    // 3 / (4d), 1/m
    _pad0: f32,
    _pad1: f32,
}

// Keep in sync with src/cpu/common.rs: GridParams.
struct GridParams {
    nt: u32,            // nodes along θ
    nd: u32,            // nodes along θ̇ in the whole grid
    row_offset: u32,    // first row of this band
    rows: u32,          // rows in this band
    theta_min: f32,     // rad
    theta_step: f32,    // rad
    theta_dot_min: f32, // rad/s
    theta_dot_step: f32,// rad/s
}

struct ConeBounds {
    lower: f32,         // L, rad/s²
    upper: f32,         // U, rad/s²
    feasible: u32,      // 1 where rolling contact can be kept
}

struct Polygon {
    v: array<vec2<f32>, 8>,
    n: u32,
}

fn grid_coord(min: f32, step: f32, index: u32) -> f32 {
    return min + f32(index) * step;
}

fn node_index(nt: u32, i: u32, j: u32) -> u32 {
    return j * nt + i;
}

// M v = v − ¾ (ν·v) ν
fn contact_map(normal: vec2<f32>, v: vec2<f32>) -> vec2<f32> {
    return v - (0.75 * dot(normal, v)) * normal;
}

// Sutherland–Hodgman: the part of poly where h · s >= 0.
fn clip_half_plane(poly_in: Polygon, h: vec2<f32>) -> Polygon {
    var poly = poly_in;
    var out: Polygon;
    out.n = 0u;
    for (var k = 0u; k < poly.n; k++) {
        let a = poly.v[k];
        let b = poly.v[(k + 1u) % poly.n];
        let da = dot(h, a);
        let db = dot(h, b);
        if (da >= 0.0) {
            out.v[out.n] = a;
            out.n += 1u;
        }
        if ((da >= 0.0) != (db >= 0.0)) {
            out.v[out.n] = a + (b - a) * (da / (da - db));
            out.n += 1u;
        }
    }
    return out;
}

fn nan_f32() -> f32 {
    return bitcast<f32>(0x7fc00000u);
}

// [L, U] at a state: the shifted palm box clipped by the pulled-back friction cone.
// radial is (cos(θ+β), sin(θ+β)) of the node's column (computed once per column in f64).
fn cone_clip(cone: ConeParams, radial: vec2<f32>, theta_dot: f32) -> ConeBounds {
    let normal = vec2<f32>(-radial.y, radial.x);
    let centre = vec2<f32>(0.0, cone.gravity) - (theta_dot * theta_dot * cone.half_diag) * radial;
    let accel = vec2<f32>(cone.accel_x, cone.accel_y);
    var poly: Polygon;
    poly.n = 4u;
    poly.v[0] = centre + vec2<f32>(-accel.x, -accel.y);
    poly.v[1] = centre + vec2<f32>(accel.x, -accel.y);
    poly.v[2] = centre + vec2<f32>(accel.x, accel.y);
    poly.v[3] = centre + vec2<f32>(-accel.x, accel.y);
    poly = clip_half_plane(poly, contact_map(normal, vec2<f32>(-1.0, cone.friction)));
    poly = clip_half_plane(poly, contact_map(normal, vec2<f32>(1.0, cone.friction)));
    if (poly.n == 0u) {
        return ConeBounds(nan_f32(), nan_f32(), 0u);
    }
    var lower = -cone.accel_gain * dot(normal, poly.v[0]);
    var upper = lower;
    for (var k = 1u; k < poly.n; k++) {
        let theta_ddot = -cone.accel_gain * dot(normal, poly.v[k]);
        lower = min(lower, theta_ddot);
        upper = max(upper, theta_ddot);
    }
    return ConeBounds(lower, upper, 1u);
}
