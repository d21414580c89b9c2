// Shared by every stage (prepended to each stage's source): the structs shared with Rust and the
// formulas every stage uses (grid coordinate and index, the contact map, the cone clip), in f32.
// Twin: src/solver/cpu/common.rs, same names, same order of operations.

// Keep in sync with src/solver/cpu/common.rs: ConeParams.
struct ConeParams {
    friction: f32,      // μ
    gravity: f32,       // g, m/s²
    accel_x: f32,       // a1, m/s²
    accel_y: f32,       // a2, m/s²
    half_diag: f32,     // d, m
    accel_gain: f32,    // 3 / (4d), 1/m
    model: u32,         // MODEL_TIPPING, MODEL_DOUBLE_INTEGRATOR or MODEL_ROWS
    mirror: u32,        // 1: time-to-come's mirrored problem, bounds [−U, −L]
    row_count: u32,     // MODEL_ROWS: rows per column of the row table
    min_normal: f32,    // MODEL_TIPPING: least normal force per unit mass, m/s² (0: none)
    speed_margin: f32,  // MODEL_TIPPING: the speed margin, rad/s (keep_speed_margin; 0: none)
    pad: u32,
}

const MODEL_TIPPING: u32 = 0u;
const MODEL_DOUBLE_INTEGRATOR: u32 = 1u;
const MODEL_ROWS: u32 = 2u;

// Keep in sync with src/solver/cpu/common.rs: GridParams.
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

// Keep in sync with src/solver/cpu/common.rs: ClipRange.
struct ClipRange {
    lower: f32,
    upper: f32,
}

fn grid_coord(min: f32, step: f32, index: u32) -> f32 {
    return min + f32(index) * step;
}

fn node_index(nt: u32, i: u32, j: u32) -> u32 {
    return j * nt + i;
}

// The solvers' fields are column-major: node (i, j) is element i * nd + j, so a column is
// contiguous. Keep in sync with src/solver/cpu/common.rs: column_index.
fn column_index(nd: u32, i: u32, j: u32) -> u32 {
    return i * nd + j;
}

// `policy` of a node with no control (goal, infeasible or unreachable).
// Keep in sync with src/solver/cpu/common.rs: NO_CONTROL.
const NO_CONTROL: u32 = 0xffffffffu;

// How much a backup changed a value, s: |old − new|, +inf where exactly one side is unreachable.
// Keep in sync with src/solver/cpu/common.rs: value_change.
fn value_change(old_value: f32, new_value: f32) -> f32 {
    if (old_value == new_value) {
        return 0.0;
    }
    if (old_value != inf_f32() && new_value != inf_f32()) {
        return abs(old_value - new_value);
    }
    return inf_f32();
}

// M v = v − ¾ (ν·v) ν
fn contact_map(normal: vec2<f32>, v: vec2<f32>) -> vec2<f32> {
    return v - (0.75 * dot(normal, v)) * normal;
}

// range widened to θ̈ = −k ν·s at point s.
fn include_vertex(range: ClipRange, accel_gain: f32, normal: vec2<f32>, s: vec2<f32>) -> ClipRange {
    let theta_ddot = -accel_gain * dot(normal, s);
    return ClipRange(min(range.lower, theta_ddot), max(range.upper, theta_ddot));
}

// The half-planes that cut the shifted palm box, h · s >= offset each: the friction cone's two
// sides (through the origin) and the least normal force (h3 zero where min_normal is 0).
// Keep in sync with src/solver/cpu/common.rs: Cuts.
struct Cuts {
    h1: vec2<f32>,
    h2: vec2<f32>,
    h3: vec2<f32>,
    offset: f32,
}

fn cuts_hold(cuts: Cuts, d1: f32, d2: f32, d3: f32) -> bool {
    return d1 >= 0.0 && d2 >= 0.0 && d3 >= cuts.offset;
}

// range widened by the feasible vertices on the box edge from corner a to corner b (a itself,
// and where any cut's line crosses the edge, if inside the others).
fn clip_edge(range: ClipRange, accel_gain: f32, normal: vec2<f32>, cuts: Cuts, a: vec2<f32>, b: vec2<f32>) -> ClipRange {
    var out = range;
    let h1 = cuts.h1;
    let h2 = cuts.h2;
    let h3 = cuts.h3;
    let c = cuts.offset;
    let d1a = dot(h1, a);
    let d1b = dot(h1, b);
    let d2a = dot(h2, a);
    let d2b = dot(h2, b);
    let d3a = dot(h3, a);
    let d3b = dot(h3, b);
    if (cuts_hold(cuts, d1a, d2a, d3a)) {
        out = include_vertex(out, accel_gain, normal, a);
    }
    if ((d1a >= 0.0) != (d1b >= 0.0)) {
        let s = a + (b - a) * (d1a / (d1a - d1b));
        if (dot(h2, s) >= 0.0 && dot(h3, s) >= c) {
            out = include_vertex(out, accel_gain, normal, s);
        }
    }
    if ((d2a >= 0.0) != (d2b >= 0.0)) {
        let s = a + (b - a) * (d2a / (d2a - d2b));
        if (dot(h1, s) >= 0.0 && dot(h3, s) >= c) {
            out = include_vertex(out, accel_gain, normal, s);
        }
    }
    if ((d3a >= c) != (d3b >= c)) {
        let s = a + (b - a) * ((d3a - c) / (d3a - d3b));
        if (dot(h1, s) >= 0.0 && dot(h2, s) >= 0.0) {
            out = include_vertex(out, accel_gain, normal, s);
        }
    }
    return out;
}

// M⁻¹ f = f + 3 (ν·f) ν: the point of s-space whose contact force per unit mass is f.
fn inverse_contact_map(normal: vec2<f32>, f: vec2<f32>) -> vec2<f32> {
    return f + (3.0 * dot(normal, f)) * normal;
}

fn in_box(lo: vec2<f32>, hi: vec2<f32>, s: vec2<f32>) -> bool {
    return lo.x <= s.x && s.x <= hi.x && lo.y <= s.y && s.y <= hi.y;
}

// By the bits: a compiler may fold `x != x` to false.
fn is_nan(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7fffffffu) > 0x7f800000u;
}

fn nan_f32() -> f32 {
    return bitcast<f32>(0x7fc00000u);
}

// [L, U] at a state: the shifted palm box clipped by the pulled-back friction cone and, with a
// margin, the least normal force. radial is (cos(θ+β), sin(θ+β)) of the node's column (computed
// once per column in f64). The extremes of θ̈ over the box cut by the half-planes of Cuts, at its
// vertices, visited edge by edge with no polygon built, then the cuts' own meeting points: the
// cone's apex (the origin) without a floor, else f = (±μ fmin, fmin) (see the twin,
// src/solver/cpu/common.rs: cone_clip). With a speed margin, narrowed by keep_speed_margin.
fn cone_clip(cone: ConeParams, radial: vec2<f32>, theta_dot: f32) -> ConeBounds {
    if (cone.model == MODEL_DOUBLE_INTEGRATOR) {
        return ConeBounds(-cone.accel_x, cone.accel_x, 1u);
    }
    let range = clip_box(cone, radial, theta_dot);
    return finish_range(cone, keep_speed_margin(cone, radial, theta_dot, range));
}

// range (at theta_dot) narrowed by the speed margin δ: L at least the L of a block δ faster
// (θ̇ ± δ, away from rest; an empty range there, lower = +inf, empties this one).
fn keep_speed_margin(cone: ConeParams, radial: vec2<f32>, theta_dot: f32, range: ClipRange) -> ClipRange {
    if (cone.speed_margin == 0.0 || theta_dot == 0.0) {
        return range;
    }
    var away = -cone.speed_margin;
    if (theta_dot > 0.0) {
        away = cone.speed_margin;
    }
    let faster = clip_box(cone, radial, theta_dot + away);
    return ClipRange(max(range.lower, faster.lower), range.upper);
}

// The range of θ̈ over the box cut by Cuts at theta_dot (cone_clip's steps): lower = +inf,
// upper = −inf where the set is empty.
fn clip_box(cone: ConeParams, radial: vec2<f32>, theta_dot: f32) -> ClipRange {
    let normal = vec2<f32>(-radial.y, radial.x);
    let centre = vec2<f32>(0.0, cone.gravity) - (theta_dot * theta_dot * cone.half_diag) * radial;
    let accel = vec2<f32>(cone.accel_x, cone.accel_y);
    let has_floor = cone.min_normal > 0.0;
    var h3 = vec2<f32>(0.0, 0.0);
    if (has_floor) {
        h3 = contact_map(normal, vec2<f32>(0.0, 1.0));
    }
    let cuts = Cuts(
        contact_map(normal, vec2<f32>(-1.0, cone.friction)),
        contact_map(normal, vec2<f32>(1.0, cone.friction)),
        h3,
        cone.min_normal,
    );
    let c0 = centre + vec2<f32>(-accel.x, -accel.y);
    let c1 = centre + vec2<f32>(accel.x, -accel.y);
    let c2 = centre + vec2<f32>(accel.x, accel.y);
    let c3 = centre + vec2<f32>(-accel.x, accel.y);
    let k = cone.accel_gain;
    var range = ClipRange(inf_f32(), -inf_f32());
    range = clip_edge(range, k, normal, cuts, c0, c1);
    range = clip_edge(range, k, normal, cuts, c1, c2);
    range = clip_edge(range, k, normal, cuts, c2, c3);
    range = clip_edge(range, k, normal, cuts, c3, c0);
    if (has_floor) {
        let f = cone.min_normal;
        let low_apex = inverse_contact_map(normal, vec2<f32>(-1.0 * cone.friction * f, f));
        if (in_box(c0, c2, low_apex)) {
            range = include_vertex(range, k, normal, low_apex);
        }
        let high_apex = inverse_contact_map(normal, vec2<f32>(1.0 * cone.friction * f, f));
        if (in_box(c0, c2, high_apex)) {
            range = include_vertex(range, k, normal, high_apex);
        }
    } else if (in_box(c0, c2, vec2<f32>(0.0, 0.0))) {
        range = include_vertex(range, k, normal, vec2<f32>(0.0, 0.0));
    }
    return range;
}

// range narrowed by one row a·θ̈ + b·θ̇² + d·θ̇ + c <= 0 (row = (a, b, d, c)) at theta_dot: a > 0
// bounds θ̈ from above, a < 0 from below, a failing row with a = 0 empties the range.
fn include_row(range: ClipRange, row: vec4<f32>, theta_dot: f32) -> ClipRange {
    let a = row.x;
    let rest = (row.y * theta_dot + row.z) * theta_dot + row.w;
    var out = range;
    if (a > 0.0) {
        out.upper = min(out.upper, -rest / a);
    } else if (a < 0.0) {
        out.lower = max(out.lower, -rest / a);
    } else if (rest > 0.0) {
        out.lower = inf_f32();
    }
    return out;
}

// The bounds of a range of θ̈: infeasible unless lower <= upper, both finite; [−U, −L] mirrored.
fn finish_range(cone: ConeParams, range: ClipRange) -> ConeBounds {
    let lower = range.lower;
    let upper = range.upper;
    if (!(lower <= upper) || lower == -inf_f32() || upper == inf_f32()) {
        return ConeBounds(nan_f32(), nan_f32(), 0u);
    }
    if (cone.mirror == 1u) {
        return ConeBounds(-upper, -lower, 1u);
    }
    return ConeBounds(lower, upper, 1u);
}

// Keep in sync with src/solver/cpu/common.rs: DpParams.
struct DpParams {
    goal_theta: f32,        // goal: θ >= goal_theta, rad
    goal_theta_dot_lo: f32, // goal: θ̇ >= lo, rad/s
    goal_theta_dot_hi: f32, // goal: θ̇ <= hi, rad/s
    dt: f32,                // value iteration's time step, s
    controls: u32,          // K >= 2
    goal_point: u32,        // 1: the goal is the state (goal_theta, goal_theta_dot_lo), entered by point_entry
    band_column: u32,       // value iteration in bands: the first column the buffers hold (0 whole)
    band_first: u32,        // value iteration in bands: the first column the dispatch sweeps
}

struct Landing {
    dcol: i32,  // column offset of the landing point (−1, 0 for a reversal, +1)
    v1: f32,    // θ̇ there, rad/s
    time: f32,  // s; +inf when it never gets there
}

fn inf_f32() -> f32 {
    return bitcast<f32>(0x7f800000u);
}

// The ends are exactly lower and upper (the exact edges are computed with them).
fn control(lower: f32, upper: f32, k: u32, controls: u32) -> f32 {
    let spacing = 1.0 / f32(controls - 1u);
    var t = f32(k) * spacing;
    if (k + 1u == controls) {
        t = 1.0;
    }
    return lower * (1.0 - t) + upper * t;
}

// 2 dθ / (speed0 + speed1): the time to cover dθ while the speed changes linearly in time.
fn stage_time(dtheta: f32, speed0: f32, speed1: f32) -> f32 {
    return 2.0 * dtheta / (speed0 + speed1);
}

// Whether the two tangents of a push following a rising bound meet above rest (so that they
// bound its time). Twin: src/solver/cpu/common.rs, tangents_hold.
fn tangents_hold(dtheta: f32, speed0: f32, push: f32, rise: f32) -> bool {
    return speed0 * speed0 + (push - rise) * dtheta > 0.0;
}

// The stage time of a push (along the motion) that rises linearly in θ from push − rise to
// push + rise: its two tangents of v², crossing at the middle, bound it from above. Twin:
// src/solver/cpu/common.rs, rising_stage_time.
fn rising_stage_time(dtheta: f32, speed0: f32, speed1: f32, push: f32, rise: f32) -> f32 {
    let m = sqrt(speed0 * speed0 + (push - rise) * dtheta);
    return dtheta / (speed0 + m) + dtheta / (m + speed1);
}

// The constant control a stage holds and where it lands, for a control that may follow the
// braking bound rising to brake (NaN: none) at the stage's end. Twin:
// src/solver/cpu/common.rs, follow_stage.
struct Followed {
    u: f32,
    land: Landing,
}

fn follow_stage(v0: f32, u: f32, brake: f32, dtheta: f32) -> Followed {
    var rise = u - brake;
    if (v0 > 0.0) {
        rise = brake - u;
    }
    var land = march_stage(v0, u, dtheta);
    // Spelled out: a shader compiler may assume that no value is NaN.
    if (is_nan(brake) || !(rise > 0.0)) {
        return Followed(u, land);
    }
    var push = -u;
    if (v0 > 0.0) {
        push = u;
    }
    if (land.dcol == 0 || !tangents_hold(dtheta, abs(v0), push, rise)) {
        return Followed(brake, march_stage(v0, brake, dtheta));
    }
    land.time = rising_stage_time(dtheta, abs(v0), abs(land.v1), push, rise);
    return Followed(u, land);
}

// One march stage from (θ, v0) under constant u to the next column dtheta away in the direction
// of motion, or, when the motion reverses first, back to (θ, −v0).
fn march_stage(v0: f32, u: f32, dtheta: f32) -> Landing {
    if (v0 > 0.0 || (v0 == 0.0 && u > 0.0)) {
        let disc = v0 * v0 + 2.0 * u * dtheta;
        if (disc >= 0.0) {
            let v1 = sqrt(disc);
            return Landing(1, v1, stage_time(dtheta, v0, v1));
        }
        return Landing(0, -v0, 2.0 * v0 / -u);
    }
    if (v0 < 0.0 || (v0 == 0.0 && u < 0.0)) {
        let disc = v0 * v0 - 2.0 * u * dtheta;
        if (disc >= 0.0) {
            let v1 = -sqrt(disc);
            return Landing(-1, v1, stage_time(dtheta, -v0, -v1));
        }
        return Landing(0, -v0, 2.0 * -v0 / u);
    }
    return Landing(0, 0.0, inf_f32());
}

fn in_goal(dp: DpParams, theta: f32, theta_dot: f32) -> bool {
    if (dp.goal_point == 1u) {
        return theta == dp.goal_theta && theta_dot == dp.goal_theta_dot_lo;
    }
    return theta >= dp.goal_theta && theta_dot >= dp.goal_theta_dot_lo && theta_dot <= dp.goal_theta_dot_hi;
}

// For a point goal (θg, s): the time of the stage from (θ0, v0) under constant u that ends exactly
// at the goal point, the next column in the direction of motion (a stage of dtheta, like every
// march stage), without reversing; or −1.
fn point_entry(dp: DpParams, theta0: f32, v0: f32, u: f32, dtheta: f32) -> f32 {
    let s = dp.goal_theta_dot_lo;
    let to_goal = dp.goal_theta - theta0;
    let adjacent = abs(to_goal) > 0.5 * dtheta && abs(to_goal) < 1.5 * dtheta;
    var step = -dtheta;
    if (to_goal > 0.0) {
        step = dtheta;
    }
    if (!adjacent || v0 * step < 0.0 || s * step < 0.0 || v0 + s == 0.0) {
        return -1.0;
    }
    let reach = 2.0 * u * step;
    let tol = 1e-5 * (v0 * v0 + abs(reach) + s * s);
    if (abs(v0 * v0 + reach - s * s) > tol) {
        return -1.0;
    }
    return stage_time(step, v0, s);
}

// The first time in [0, t_end] at which θ(t) = θ0 + v0 t + ½ u t², θ̇(t) = v0 + u t is in the
// goal set, or −1: the earliest of the candidate times (0, θ̇ crossing a goal bound, θ crossing
// the goal's θ) that lies in the goal within rounding.
fn goal_entry(dp: DpParams, theta0: f32, v0: f32, u: f32, t_end: f32) -> f32 {
    var candidates = array<f32, 5>(0.0, -1.0, -1.0, -1.0, -1.0);
    if (u != 0.0) {
        candidates[1] = (dp.goal_theta_dot_lo - v0) / u;
        candidates[2] = (dp.goal_theta_dot_hi - v0) / u;
        // A motion that just touches θ = θg (a double root) must not be lost to rounding.
        let disc = v0 * v0 - 2.0 * u * (theta0 - dp.goal_theta);
        let disc_tol = 1e-5 * (v0 * v0 + abs(2.0 * u * (theta0 - dp.goal_theta)));
        if (disc >= -disc_tol) {
            let root = sqrt(max(disc, 0.0));
            candidates[3] = (-v0 - root) / u;
            candidates[4] = (-v0 + root) / u;
        }
    } else if (v0 != 0.0) {
        candidates[3] = (dp.goal_theta - theta0) / v0;
    }
    let theta_tol = 1e-5 * (1.0 + abs(dp.goal_theta));
    var best = -1.0;
    for (var k = 0u; k < 5u; k++) {
        let t = candidates[k];
        if (t >= 0.0 && t <= t_end && (best < 0.0 || t < best)) {
            let theta = theta0 + v0 * t + 0.5 * u * t * t;
            let theta_dot = v0 + u * t;
            let dot_tol = 1e-5 * (1.0 + abs(theta_dot));
            if (theta >= dp.goal_theta - theta_tol
                && theta_dot >= dp.goal_theta_dot_lo - dot_tol
                && theta_dot <= dp.goal_theta_dot_hi + dot_tol) {
                best = t;
            }
        }
    }
    return best;
}

// Keep in sync with src/solver/cpu/march.rs: MarchStep.
struct MarchStep {
    column: u32,    // the first column
    half: u32,      // HALF_POSITIVE (θ̇ >= 0, marched right to left) or HALF_NEGATIVE
    row_start: u32, // the half's first row
    rows: u32,      // the half's number of rows
    columns: u32,   // how many columns, `column` first, in the half's direction
    band_column: u32,  // the first column the field buffers bound hold (a band of the field)
    band_columns: u32, // how many columns they hold per instance
    _pad: u32,
}
