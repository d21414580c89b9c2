// Stage `march_column`: the fast solver's Bellman backup of one half-column (θ as the stage
// variable; see src/solver/cpu/march.rs for the method), for `step.columns` consecutive columns.
// One invocation: one node of the half-column at a time (row step.row_start + r), the best of
// the K controls, each a stage to the next column (or a reversal back to the mirror node), valued
// by interpolation between the landing column's nodes and rim points.
// One workgroup: WG_SIZE consecutive nodes, or (a run of several columns, one workgroup per
// instance) all the half's rows WG_SIZE at a time, with a barrier after every column: the next
// column's stages land on this one's nodes, so columns go one after another, and the rows of a
// column in parallel. Invocation 0 first computes the column's rim (its exact reachable edge,
// crease and value at θ̇ = 0; the edge and crease by bisection in the first pass only, as they
// depend on the cone alone) into workgroup memory for all of them, and workgroup 0 also
// stores it. (Computed by all invocations together, the rim is bit-identical but 2.5× slower on
// llvmpipe, whose barriers cost more than the serial rim; no hardware GPU has measured it yet.)
// The residual is reduced in workgroup memory, one atomic per workgroup.
// Values are column-major: node (i, j) is value[i * nd + j].
// Batched: a dispatch backs up the same half-column of every instance in `instances` (one per
// workgroup_id.z: the points of a sweep, time-to-go and time-to-come), each with its own cone,
// goal and fields, concatenated in the buffers. Twin: src/solver/cpu/march.rs (MarchInputs, one
// instance), same names; its bindings are this stage's for one instance.

// MarchStep (the dispatch's columns, half and band): in common.wgsl, shared with march_init.

// Keep in sync with src/solver/cpu/march.rs: Rim. θ̇ in rad/s, values in s; +inf unreachable, NaN absent.
struct Rim {
    edge_pos: f32,
    edge_pos_value: f32,
    crease: f32,
    crease_value: f32,
    edge_neg: f32,
    edge_neg_value: f32,
    zero_value: f32,
    geometry: u32, // bit 1 << half: that half's edge and crease known (they depend on the cone alone)
}

@group(0) @binding(0) var<uniform> grid: GridParams;
@group(0) @binding(1) var<storage, read> step: MarchStep;
@group(0) @binding(2) var<storage, read> cones: array<ConeParams>;
@group(0) @binding(3) var<storage, read> dps: array<DpParams>;
@group(0) @binding(4) var<storage, read> instances: array<u32>;
@group(0) @binding(5) var<storage, read> radial: array<vec2<f32>>;
@group(0) @binding(6) var<storage, read> rows: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read> lower: array<f32>;
@group(0) @binding(8) var<storage, read> upper: array<f32>;
@group(0) @binding(9) var<storage, read_write> value: array<f32>;
@group(0) @binding(10) var<storage, read_write> policy: array<u32>;
@group(0) @binding(11) var<storage, read_write> rim: array<Rim>;
@group(0) @binding(12) var<storage, read_write> residual: array<atomic<u32>>;

// The instance this workgroup marches (instances[workgroup_id.z]): its cone and goal, and where
// its fields start in the concatenated buffers (field_base: nodes, rim_base: columns). A field
// too large for one binding is split into bands of columns, each with the column beside it on
// either side (kept current by the host); the buffers bound hold columns step.band_column to
// step.band_column + step.band_columns − 1 of every instance.
var<private> cone: ConeParams;
var<private> dp: DpParams;
var<private> field_base: u32;
var<private> rim_base: u32;

override WG_SIZE: u32 = 64u;

const HALF_POSITIVE: u32 = 0u;
const HALF_NEGATIVE: u32 = 1u;
// Added to the residual when the loops ended before the last column (a driver's limit on loop
// iterations per invocation). Keep in sync with src/solver/gpu/march.rs: CUT_SHORT.
const CUT_SHORT: u32 = 0xffffffffu;

var<workgroup> rim_local: Rim;
var<workgroup> residual_local: atomic<u32>;

struct Best {
    cost: f32,
    k: u32,
}

fn unreached() -> Rim {
    return Rim(0.0, inf_f32(), nan_f32(), inf_f32(), 0.0, inf_f32(), inf_f32(), 0u);
}

fn theta_of(i: u32) -> f32 {
    return grid_coord(grid.theta_min, grid.theta_step, i);
}

fn theta_dot_of(j: u32) -> f32 {
    return grid_coord(grid.theta_dot_min, grid.theta_dot_step, j);
}

// Node (i, j) of this instance's fields.
fn field_index(i: u32, j: u32) -> u32 {
    return field_base + column_index(grid.nd, i - step.band_column, j);
}

fn node_value(i: u32, j: u32) -> f32 {
    return value[field_index(i, j)];
}

// v, or the rim's edge it lies within 8 ulp of (outside the edge).
fn snap_to_edges(r: Rim, v: f32) -> f32 {
    let ulps = 8.0 * 1.1920929e-7 * abs(v);
    if (v > r.edge_pos && v <= r.edge_pos + ulps) {
        return r.edge_pos;
    }
    if (v < r.edge_neg && v >= r.edge_neg - ulps) {
        return r.edge_neg;
    }
    return v;
}

fn sample_column(c: i32, r: Rim, v_in: f32) -> f32 {
    if (c < 0 || c >= i32(grid.nt)) {
        return inf_f32();
    }
    // The edge-landing control lands on an edge up to the rounding of its square root.
    let v = snap_to_edges(r, v_in);
    if (v > r.edge_pos || v < r.edge_neg) {
        return inf_f32();
    }
    let inv_step = 1.0 / grid.theta_dot_step;
    let x = (v - grid.theta_dot_min) * inv_step;
    if (!(x >= 0.0 && x <= f32(grid.nd - 1u))) {
        return inf_f32();
    }
    var j = min(u32(x), grid.nd - 2u);
    // Rounding of x may put v a hair outside its cell; the cell must hold v.
    if (j > 0u && v < theta_dot_of(j)) {
        j -= 1u;
    } else if (j + 2u < grid.nd && v > theta_dot_of(j + 1u)) {
        j += 1u;
    }
    let cu = u32(c);
    var va = theta_dot_of(j);
    var vb = theta_dot_of(j + 1u);
    // A node across θ̇ = 0 from v is never read (the rim's value at rest stands for it below): a
    // reversal samples the other half of the column being written, whose node next to rest lies
    // in the half this dispatch writes.
    let positive = v >= 0.0;
    var value_a = nan_f32();
    if (!(positive && va < 0.0)) {
        value_a = node_value(cu, j);
    }
    var value_b = nan_f32();
    if (!(!positive && vb >= 0.0)) {
        value_b = node_value(cu, j + 1u);
    }
    let node_a = va;
    let node_b = vb;
    if (positive) {
        if (va < 0.0) {
            va = 0.0;
            value_a = r.zero_value;
        }
        if (vb > r.edge_pos) {
            vb = r.edge_pos;
            value_b = r.edge_pos_value;
        }
        if (r.crease > va && r.crease < vb) {
            if (v < r.crease) {
                vb = r.crease;
                value_b = r.crease_value;
            } else {
                va = r.crease;
                value_a = r.crease_value;
            }
        }
    } else {
        // At or above θ̇ = 0 the rim's value, never the node there: a reversal lands here from
        // the positive half of the column being written (another invocation's node, not read).
        if (vb >= 0.0) {
            vb = 0.0;
            value_b = r.zero_value;
        }
        if (va < r.edge_neg) {
            va = r.edge_neg;
            value_a = r.edge_neg_value;
        }
    }
    if (value_a == inf_f32() || value_b == inf_f32()) {
        return inf_f32();
    }
    var weight: f32;
    if (va == node_a && vb == node_b) {
        weight = (v - va) * inv_step;
    } else if (vb - va > 0.0) {
        weight = (v - va) / (vb - va);
    } else {
        return max(value_a, value_b);
    }
    return value_a + (value_b - value_a) * weight;
}

// The rims of columns i − 1, i, i + 1 (`here`: this column's fresh rim): the CPU twin's
// [Rim; 3], as a struct, because a dynamically indexed private array is kept in memory (llvmpipe
// gathers and scatters it lane by lane).
struct Rims {
    prev: Rim,
    here: Rim,
    next: Rim,
}

// The rim of the column a stage lands on, dcol ∈ {−1, 0, 1} away.
fn landing_rim(rims: Rims, dcol: i32) -> Rim {
    if (dcol > 0) {
        return rims.next;
    }
    if (dcol < 0) {
        return rims.prev;
    }
    return rims.here;
}

// Cost of control u_in from (θ_i, v0) in a stage cone whose braking bound rises to brake.
fn stage_cost(i: u32, rims: Rims, v0: f32, u_in: f32, brake: f32) -> f32 {
    let theta = theta_of(i);
    let followed = follow_stage(v0, u_in, brake, grid.theta_step);
    let u = followed.u;
    let land = followed.land;
    if (dp.goal_point == 1u) {
        let t = point_entry(dp, theta, v0, u, grid.theta_step);
        if (t >= 0.0) {
            return t;
        }
    } else if (theta + grid.theta_step >= dp.goal_theta) {
        let t = goal_entry(dp, theta, v0, u, land.time);
        if (t >= 0.0) {
            return t;
        }
    }
    if (land.time == inf_f32()) {
        return inf_f32();
    }
    // A reversal at the first or last column leaves the grid before it returns.
    if (land.dcol == 0 && ((v0 > 0.0 && i == grid.nt - 1u) || (v0 < 0.0 && i == 0u))) {
        return inf_f32();
    }
    let c = i32(i) + land.dcol;
    return land.time + sample_column(c, landing_rim(rims, land.dcol), land.v1);
}

fn neighbour_rims(i: u32, rim_i: Rim) -> Rims {
    var prev = unreached();
    var next = unreached();
    if (i > 0u) {
        prev = rim[rim_base + i - 1u];
    }
    if (i + 1u < grid.nt) {
        next = rim[rim_base + i + 1u];
    }
    return Rims(prev, rim_i, next);
}

// (L, U) at column c and velocity v by linear interpolation between the column's nodes; NaN
// where v is off the grid or next to an infeasible node.
fn bounds_between(c: u32, v: f32) -> vec2<f32> {
    let x = (v - grid.theta_dot_min) * (1.0 / grid.theta_dot_step);
    if (!(x >= 0.0 && x <= f32(grid.nd - 1u))) {
        return vec2<f32>(nan_f32(), nan_f32());
    }
    let j = min(u32(x), grid.nd - 2u);
    let w = x - f32(j);
    let k = field_index(c, j);
    return vec2<f32>(lower[k] + (lower[k + 1u] - lower[k]) * w, upper[k] + (upper[k + 1u] - upper[k]) * w);
}

// [lower, upper] narrowed to end_lower and end_upper (halfway, with follow) where they are
// numbers and leave a control.
fn narrow_cone(lower_in: f32, upper_in: f32, end_lower: f32, end_upper: f32, follow: bool) -> vec2<f32> {
    var lo = lower_in;
    var hi = upper_in;
    if (end_lower > lo) {
        lo = end_lower;
        if (follow) {
            lo = 0.5 * (lower_in + end_lower);
        }
    }
    if (end_upper < hi) {
        hi = end_upper;
        if (follow) {
            hi = 0.5 * (upper_in + end_upper);
        }
    }
    if (lo <= hi) {
        return vec2<f32>(lo, hi);
    }
    return vec2<f32>(lower_in, upper_in);
}

// The bounds at the end of the stage of control u from (θ_i, v0): where it lands on the next
// column, or, for a motion that reverses, at its turning point (at rest, v0² / 2|u| towards the
// next column: the bounds at rest interpolated between the two columns); NaN off the grid or
// next to an infeasible node.
fn stage_end_bounds(i: u32, v0: f32, u: f32) -> vec2<f32> {
    let dtheta = grid.theta_step;
    // Where march_stage lands (without its stage time).
    let forward = v0 > 0.0 || (v0 == 0.0 && u > 0.0);
    if (!forward && !(v0 < 0.0 || u < 0.0)) {
        return vec2<f32>(nan_f32(), nan_f32());
    }
    var disc = v0 * v0 - 2.0 * u * dtheta;
    var c = i32(i) - 1;
    if (forward) {
        disc = v0 * v0 + 2.0 * u * dtheta;
        c = i32(i) + 1;
    }
    if (c < 0 || c >= i32(grid.nt)) {
        return vec2<f32>(nan_f32(), nan_f32());
    }
    if (disc >= 0.0) {
        var v1 = -sqrt(disc);
        if (forward) {
            v1 = sqrt(disc);
        }
        return bounds_between(u32(c), v1);
    }
    let turn = min(v0 * v0 / (2.0 * abs(u) * dtheta), 1.0);
    let here = bounds_between(i, 0.0);
    let there = bounds_between(u32(c), 0.0);
    return here + (there - here) * turn;
}

// Whether a stage from theta over dtheta may enter the goal. Twin: src/solver/cpu/march.rs.
fn may_enter_goal(theta: f32, dtheta: f32) -> bool {
    if (dp.goal_point == 1u) {
        let to_goal = abs(dp.goal_theta - theta);
        return to_goal > 0.5 * dtheta && to_goal < 1.5 * dtheta;
    }
    return theta + dtheta >= dp.goal_theta;
}

// The cone a stage from (θ_i, v0) spreads its controls over (x, y) and the braking bound at its
// end that its lowest controls follow (z, NaN where none does): [lower, upper] narrowed towards
// L where lower lands and U where upper lands on the next column, halfway where the stage moves
// and cannot enter the goal (see the twin, src/solver/cpu/march.rs: stage_cone).
fn stage_cone(i: u32, v0: f32, lower_in: f32, upper_in: f32) -> vec3<f32> {
    let end_lower = stage_end_bounds(i, v0, lower_in).x;
    let end_upper = stage_end_bounds(i, v0, upper_in).y;
    let follow = v0 != 0.0 && !may_enter_goal(theta_of(i), grid.theta_step);
    let c = narrow_cone(lower_in, upper_in, end_lower, end_upper, follow);
    let brake = stage_brake(follow, v0, vec2<f32>(lower_in, upper_in), c, vec2<f32>(end_lower, end_upper));
    var behind = nan_f32();
    if (!is_nan(brake)) {
        var u = upper_in;
        if (v0 > 0.0) {
            u = lower_in;
        }
        behind = behind_bound(i, v0, u);
    }
    return stage_sag(v0, vec2<f32>(lower_in, upper_in), c, brake, behind);
}

// The braking bound u at the column behind the stage where a stage braking by u would have
// started to arrive at (θ_i, v0); NaN where none is. Twin: src/solver/cpu/march.rs, behind_bound.
fn behind_bound(i: u32, v0: f32, u: f32) -> f32 {
    let dtheta = grid.theta_step;
    var b = i32(i) + 1;
    var disc = v0 * v0 + 2.0 * u * dtheta;
    if (v0 > 0.0) {
        b = i32(i) - 1;
        disc = v0 * v0 - 2.0 * u * dtheta;
    }
    if (b < 0 || b >= i32(grid.nt) || !(disc >= 0.0)) {
        return nan_f32();
    }
    let root = sqrt(disc);
    if (v0 > 0.0) {
        return bounds_between(u32(b), root).x;
    }
    return bounds_between(u32(b), -root).y;
}

// The followed bound moved by an eighth of its second difference along the braking curve (its
// chord's sag at the middle where it is concave), within the cone: (lower, upper, brake). Twin:
// src/solver/cpu/march.rs, stage_sag.
fn stage_sag(v0: f32, start: vec2<f32>, narrowed: vec2<f32>, brake: f32, behind: f32) -> vec3<f32> {
    if (is_nan(brake) || is_nan(behind)) {
        return vec3<f32>(narrowed.x, narrowed.y, brake);
    }
    let room = narrowed.y - narrowed.x;
    if (v0 > 0.0) {
        let sag = min(max(-0.125 * (brake - 2.0 * start.x + behind), 0.0), room);
        return vec3<f32>(narrowed.x + sag, narrowed.y, brake + sag);
    }
    let sag = min(max(0.125 * (brake - 2.0 * start.y + behind), 0.0), room);
    return vec3<f32>(narrowed.x, narrowed.y - sag, brake - sag);
}

// The braking bound at the stage's end that the lowest controls of a halfway-narrowed cone
// follow (L moving right, U moving left), or NaN. Twin: src/solver/cpu/march.rs, stage_brake.
fn stage_brake(follow: bool, v0: f32, start: vec2<f32>, narrowed: vec2<f32>, end: vec2<f32>) -> f32 {
    if (follow && v0 > 0.0 && narrowed.x != start.x) {
        return end.x;
    }
    if (follow && v0 < 0.0 && narrowed.y != start.y) {
        return end.y;
    }
    return nan_f32();
}

fn backup(i: u32, rims: Rims, v0: f32, lo_in: f32, up_in: f32) -> Best {
    let narrowed = stage_cone(i, v0, lo_in, up_in);
    let lo = narrowed.x;
    let up = narrowed.y;
    let brake = narrowed.z;
    var best = Best(inf_f32(), NO_CONTROL);
    for (var k = 0u; k < dp.controls; k++) {
        let u = control(lo, up, k, dp.controls);
        let cost = stage_cost(i, rims, v0, u, brake);
        if (cost < best.cost) {
            best = Best(cost, k);
        }
    }
    // One more: the control that lands exactly on the next column's reachable edge.
    let u = edge_control(rims, v0, lo, up, grid.theta_step);
    if (!is_nan(u)) {
        let cost = stage_cost(i, rims, v0, u, brake);
        if (cost < best.cost) {
            best = Best(cost, dp.controls);
        }
    }
    // And the braking bound followed into the goal.
    let f = goal_follow(i, v0, lo_in);
    if (f.time >= 0.0 && goal_follow_enters(f) && f.time < best.cost) {
        best = Best(f.time, dp.controls + 1u);
    }
    return best;
}

// The control within [lo, up] that takes (θ_i, v0) exactly to the next column's reachable edge
// in the direction of motion; at rest, the push onto the next column's positive edge where it
// lies in the cone, else the pull onto the previous column's negative edge; NaN where none lies
// in the cone. Twin: src/solver/cpu/march.rs, edge_control.
fn edge_control(rims: Rims, v0: f32, lo: f32, up: f32, dtheta: f32) -> f32 {
    if (v0 > 0.0) {
        let e = rims.next.edge_pos;
        return in_cone((e * e - v0 * v0) / (2.0 * dtheta), lo, up);
    }
    if (v0 < 0.0) {
        let e = rims.prev.edge_neg;
        return in_cone((v0 * v0 - e * e) / (2.0 * dtheta), lo, up);
    }
    let right = rims.next.edge_pos;
    let left = rims.prev.edge_neg;
    var push = nan_f32();
    if (right > 0.0) {
        push = in_cone(right * right / (2.0 * dtheta), lo, up);
    }
    if (!is_nan(push) || left >= 0.0) {
        return push;
    }
    return in_cone(-(left * left) / (2.0 * dtheta), lo, up);
}

// u where it lies within [lo, up], else NaN.
fn in_cone(u: f32, lo: f32, up: f32) -> f32 {
    if (u >= lo && u <= up) {
        return u;
    }
    return nan_f32();
}

fn point_value(i: u32, r: Rim, v: f32) -> f32 {
    let theta = theta_of(i);
    if (in_goal(dp, theta, v)) {
        return 0.0;
    }
    let b = column_cone(cone, rim_base + i, v);
    if (b.feasible == 0u) {
        return inf_f32();
    }
    return backup(i, neighbour_rims(i, r), v, b.lower, b.upper).cost;
}

// Backs up node j of column i (in the half `step.half`), returns how much its value changed
// (value_change's bits, 0 when unchanged). Twin: the loop body of src/solver/cpu/march.rs, march_column.
fn march_node(i: u32, j: u32, rim_i: Rim) -> u32 {
    let theta = theta_of(i);
    let v0 = theta_dot_of(j);
    let k = field_index(i, j);
    let lo = lower[k];
    var result = Best(inf_f32(), NO_CONTROL);
    // Beyond the column's own exact edge every control overshoots the reachable set.
    let beyond_edge = v0 > rim_i.edge_pos || v0 < rim_i.edge_neg;
    if (in_goal(dp, theta, v0)) {
        result = Best(0.0, NO_CONTROL);
    } else if (!is_nan(lo) && !beyond_edge) {
        result = backup(i, neighbour_rims(i, rim_i), v0, lo, upper[k]);
    }
    let old = value[k];
    value[k] = result.cost;
    policy[k] = result.k;
    if (old != result.cost) {
        return bitcast<u32>(value_change(old, result.cost));
    }
    return 0u;
}

// One dispatch: step.columns consecutive columns of one half, in the half's direction of march.
// With one column, the half's rows are spread over the dispatch's workgroups, one row an
// invocation; with several, the host dispatches one workgroup per instance, whose invocations
// walk the rows WG_SIZE at a time and meet at a barrier after every column (the next column's
// stages land on this one's nodes).
@compute @workgroup_size(WG_SIZE)
fn march_column(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
) {
    let instance = instances[wid.z];
    cone = cones[instance];
    dp = dps[instance];
    field_base = instance * step.band_columns * grid.nd;
    rim_base = instance * grid.nt;
    if (lid == 0u) {
        atomicStore(&residual_local, 0u);
    }
    let stride = WG_SIZE * groups.x;
    var marched = 0u;
    for (var c = 0u; c < step.columns; c++) {
        var i = step.column + c;
        if (step.half == HALF_POSITIVE) {
            i = step.column - c;
        }
        if (lid == 0u) {
            rim_local = column_rim(i, step.half);
        }
        workgroupBarrier();
        let rim_i = rim_local;
        if (gid.x == 0u) {
            if (step.half == HALF_POSITIVE) {
                rim[rim_base + i].edge_pos = rim_i.edge_pos;
                rim[rim_base + i].edge_pos_value = rim_i.edge_pos_value;
                rim[rim_base + i].crease = rim_i.crease;
                rim[rim_base + i].crease_value = rim_i.crease_value;
            } else {
                rim[rim_base + i].edge_neg = rim_i.edge_neg;
                rim[rim_base + i].edge_neg_value = rim_i.edge_neg_value;
            }
            rim[rim_base + i].zero_value = rim_i.zero_value;
            rim[rim_base + i].geometry = rim_i.geometry;
        }
        for (var r = gid.x; r < step.rows; r += stride) {
            let change = march_node(i, step.row_start + r, rim_i);
            if (change != 0u) {
                atomicMax(&residual_local, change);
            }
        }
        // This column's nodes and rim, written, before the next column reads them (and before
        // invocation 0 overwrites rim_local).
        storageBarrier();
        workgroupBarrier();
        marched += 1u;
    }
    // The workgroup's largest change, then one atomic on the pass's residual.
    if (lid == 0u) {
        var change = atomicLoad(&residual_local);
        if (marched != step.columns) {
            change = CUT_SHORT;
        }
        if (change != 0u) {
            atomicMax(&residual[instance], change);
        }
    }
}
