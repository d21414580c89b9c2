// Stage `cone_field`: the feasible tangent cone [L, U] of θ̈ at every node of a band of rows.
// One invocation: one node (column i = global x, band row = global y); writes its L, U (NaN where
// infeasible) and feasibility flag. One workgroup: WG_SIZE consecutive nodes of one row.
// Twin: src/solver/cpu/cone.rs (cone_field), same bindings in the same order.

@group(0) @binding(0) var<uniform> cone: ConeParams;
@group(0) @binding(1) var<uniform> grid: GridParams;
@group(0) @binding(2) var<storage, read> radial: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read> rows: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> lower: array<f32>;
@group(0) @binding(5) var<storage, read_write> upper: array<f32>;
@group(0) @binding(6) var<storage, read_write> feasible: array<u32>;

override WG_SIZE: u32 = 64u;

@compute @workgroup_size(WG_SIZE)
fn cone_field(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let band_row = gid.y;
    if (i >= grid.nt || band_row >= grid.rows) {
        return;
    }
    let theta_dot = grid_coord(grid.theta_dot_min, grid.theta_dot_step, grid.row_offset + band_row);
    let bounds = column_cone(cone, i, theta_dot);
    let k = node_index(grid.nt, i, band_row);
    lower[k] = bounds.lower;
    upper[k] = bounds.upper;
    feasible[k] = bounds.feasible;
}
