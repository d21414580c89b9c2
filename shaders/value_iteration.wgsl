// Stage `vi_sweep`: one Jacobi sweep of the paper's fixed-time-step Bellman backup.
// One invocation: one node (row j = global x, column i = global y): the best of the K controls,
// each held for dp.dt with the exact constant-acceleration update, valued by bilinear interpolation
// of value_in at the landing point (+inf outside the grid; in a cell with an unreachable corner the
// reachable corners' weights renormalised, +inf where they sum to less than ½); a step that enters
// the goal within the grid costs only the time to enter it. One workgroup: WG_SIZE
// consecutive nodes of one column, its residual reduced in workgroup memory (one atomic per
// workgroup). Values are column-major: node (i, j) is value[i * nd + j].
// A field too large for one binding is swept in bands of columns: the buffers then hold
// columns dp.band_column on (the band's own, from dp.band_first, and as many beside them as one
// step can reach, kept current by the host), and a dispatch sweeps its band's own columns.
// Twin: src/solver/cpu/value_iteration.rs (vi_sweep), same bindings in the same order (it holds the
// field whole: band_column and band_first are 0).

@group(0) @binding(0) var<uniform> cone: ConeParams;
@group(0) @binding(1) var<uniform> grid: GridParams;
@group(0) @binding(2) var<uniform> dp: DpParams;
@group(0) @binding(3) var<storage, read> lower: array<f32>;
@group(0) @binding(4) var<storage, read> upper: array<f32>;
@group(0) @binding(5) var<storage, read> value_in: array<f32>;
@group(0) @binding(6) var<storage, read_write> value_out: array<f32>;
@group(0) @binding(7) var<storage, read_write> policy: array<u32>;
@group(0) @binding(8) var<storage, read_write> residual: array<atomic<u32>>;

override WG_SIZE: u32 = 64u;


// Node (i, j) in the bound buffers.
fn field_index(i: u32, j: u32) -> u32 {
    return column_index(grid.nd, i - dp.band_column, j);
}

// Value iteration's reading of the value at a landing point: bilinear interpolation where the
// cell's four corners are reachable, +inf outside the grid; in a cell across the edge of the
// reachable set, its reachable corners with their bilinear weights renormalised, +inf where those
// weights sum to less than ½.
fn edge_sample(theta: f32, theta_dot: f32) -> f32 {
    let x = (theta - grid.theta_min) / grid.theta_step;
    let y = (theta_dot - grid.theta_dot_min) / grid.theta_dot_step;
    if (!(x >= 0.0 && x <= f32(grid.nt - 1u) && y >= 0.0 && y <= f32(grid.nd - 1u))) {
        return inf_f32();
    }
    let i = min(u32(x), grid.nt - 2u);
    let j = min(u32(y), grid.nd - 2u);
    let fx = x - f32(i);
    let fy = y - f32(j);
    let v = array<f32, 4>(
        value_in[field_index(i, j)],
        value_in[field_index(i, j + 1u)],
        value_in[field_index(i + 1u, j)],
        value_in[field_index(i + 1u, j + 1u)],
    );
    if (v[0] != inf_f32() && v[1] != inf_f32() && v[2] != inf_f32() && v[3] != inf_f32()) {
        let left = v[0] + (v[1] - v[0]) * fy;
        let right = v[2] + (v[3] - v[2]) * fy;
        return left + (right - left) * fx;
    }
    let weights = array<f32, 4>((1.0 - fx) * (1.0 - fy), (1.0 - fx) * fy, fx * (1.0 - fy), fx * fy);
    var sum = 0.0;
    var weight = 0.0;
    for (var k = 0u; k < 4u; k++) {
        if (v[k] != inf_f32()) {
            sum += v[k] * weights[k];
            weight += weights[k];
        }
    }
    if (weight < 0.5) {
        return inf_f32();
    }
    return sum / weight;
}

// Whether θ0 + v0 t + ½ u t² stays at or below the grid's last column over [0, t].
fn stays_in_grid(theta0: f32, v0: f32, u: f32, t: f32) -> bool {
    let theta_max = grid_coord(grid.theta_min, grid.theta_step, grid.nt - 1u);
    var vertex = t;
    if (u < 0.0) {
        vertex = clamp(-v0 / u, 0.0, t);
    }
    let at_end = theta0 + v0 * t + 0.5 * u * t * t;
    let at_vertex = theta0 + v0 * vertex + 0.5 * u * vertex * vertex;
    let tol = 1e-5 * (1.0 + abs(theta_max));
    return max(at_end, at_vertex) <= theta_max + tol;
}

fn vi_stage_cost(theta: f32, theta_dot: f32, u: f32) -> f32 {
    let dt = dp.dt;
    let t = goal_entry(dp, theta, theta_dot, u, dt);
    if (t >= 0.0 && stays_in_grid(theta, theta_dot, u, t)) {
        return t;
    }
    let next_theta = theta + theta_dot * dt + 0.5 * u * dt * dt;
    let next_theta_dot = theta_dot + u * dt;
    return dt + edge_sample(next_theta, next_theta_dot);
}

// For a goal at one speed: the time of the constant θ̈ within [lower, upper] that ends exactly on
// (θg, s), moving forward, within one step or from the column next to the goal; −1 if none.
fn goal_arc(theta: f32, theta_dot: f32, lower: f32, upper: f32) -> f32 {
    let speed = dp.goal_theta_dot_lo;
    let to_goal = dp.goal_theta - theta;
    // At rest onto a goal at rest no arc moves (and WGSL leaves x / 0 indeterminate).
    let moving = theta_dot + speed > 0.0;
    if (dp.goal_theta_dot_hi != speed || to_goal <= 0.0 || theta_dot < 0.0 || speed < 0.0 || !moving) {
        return -1.0;
    }
    let time = 2.0 * to_goal / (theta_dot + speed);
    let u = (speed * speed - theta_dot * theta_dot) / (2.0 * to_goal);
    let next_column = to_goal < 1.5 * grid.theta_step;
    if ((time <= dp.dt || next_column) && u >= lower && u <= upper) {
        return time;
    }
    return -1.0;
}

var<workgroup> residual_local: atomic<u32>;

@compute @workgroup_size(WG_SIZE)
fn vi_sweep(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    if (lid == 0u) {
        atomicStore(&residual_local, 0u);
    }
    workgroupBarrier();
    let j = gid.x;
    let i = dp.band_first + gid.y;
    if (j < grid.nd && i < grid.nt) {
        let theta = grid_coord(grid.theta_min, grid.theta_step, i);
        let theta_dot = grid_coord(grid.theta_dot_min, grid.theta_dot_step, j);
        let k = field_index(i, j);
        var best = inf_f32();
        var best_k = NO_CONTROL;
        let lo = lower[k];
        if (in_goal(dp, theta, theta_dot)) {
            best = 0.0;
        } else if (!is_nan(lo)) {
            for (var c = 0u; c < dp.controls; c++) {
                let u = control(lo, upper[k], c, dp.controls);
                let cost = vi_stage_cost(theta, theta_dot, u);
                if (cost < best) {
                    best = cost;
                    best_k = c;
                }
            }
            let time = goal_arc(theta, theta_dot, lo, upper[k]);
            if (time >= 0.0 && time < best) {
                best = time;
                best_k = dp.controls;
            }
        }
        let old = value_in[k];
        if (old != best) {
            atomicMax(&residual_local, bitcast<u32>(value_change(old, best)));
        }
        value_out[k] = best;
        policy[k] = best_k;
    }
    // The workgroup's largest change, then one atomic on the sweep's residual.
    workgroupBarrier();
    if (lid == 0u) {
        let change = atomicLoad(&residual_local);
        if (change != 0u) {
            atomicMax(&residual[0], change);
        }
    }
}
