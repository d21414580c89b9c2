// Stage `vi_sweep`: one Jacobi sweep of the paper's fixed-time-step Bellman backup.
// One invocation: one node (row j = global x, column i = global y): the best of the K controls,
// each held for dp.dt with the exact constant-acceleration update, valued by conservative bilinear
// interpolation of value_in at the landing point (+inf outside the grid or next to an unreachable
// node); a step that enters the goal costs only the time to enter it. One workgroup: WG_SIZE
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

fn bilinear_sample(theta: f32, theta_dot: f32) -> f32 {
    let x = (theta - grid.theta_min) / grid.theta_step;
    let y = (theta_dot - grid.theta_dot_min) / grid.theta_dot_step;
    if (!(x >= 0.0 && x <= f32(grid.nt - 1u) && y >= 0.0 && y <= f32(grid.nd - 1u))) {
        return inf_f32();
    }
    let i = min(u32(x), grid.nt - 2u);
    let j = min(u32(y), grid.nd - 2u);
    let fx = x - f32(i);
    let fy = y - f32(j);
    let v00 = value_in[field_index(i, j)];
    let v01 = value_in[field_index(i, j + 1u)];
    let v10 = value_in[field_index(i + 1u, j)];
    let v11 = value_in[field_index(i + 1u, j + 1u)];
    if (v00 == inf_f32() || v01 == inf_f32() || v10 == inf_f32() || v11 == inf_f32()) {
        return inf_f32();
    }
    let left = v00 + (v01 - v00) * fy;
    let right = v10 + (v11 - v10) * fy;
    return left + (right - left) * fx;
}

fn vi_stage_cost(theta: f32, theta_dot: f32, u: f32) -> f32 {
    let dt = dp.dt;
    let t = goal_entry(dp, theta, theta_dot, u, dt);
    if (t >= 0.0) {
        return t;
    }
    let next_theta = theta + theta_dot * dt + 0.5 * u * dt * dt;
    let next_theta_dot = theta_dot + u * dt;
    return dt + bilinear_sample(next_theta, next_theta_dot);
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
