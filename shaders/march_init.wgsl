// Stage `march_init`: the march's inputs built on the device, so that nothing per node is
// uploaded: at every node of a band of columns of every instance, [L, U] by cone_clip (NaN where
// infeasible; mirrored by cone.mirror for time-to-come, whose radial table is reversed), the
// value the march starts from (0 in the goal, +inf elsewhere) and no control. Used where a
// problem's bounds are its cone's (Problem::bounds_from_cone).
// One invocation: one node (row j = global x, column step.band_column + global y, instance
// global z). Layout as the march reads it: instance by instance, the band's columns, column-major.
// Twin: src/solver/cpu/march.rs (march_init), same bindings in the same order.

@group(0) @binding(0) var<uniform> grid: GridParams;
@group(0) @binding(1) var<storage, read> step: MarchStep;
@group(0) @binding(2) var<storage, read> cones: array<ConeParams>;
@group(0) @binding(3) var<storage, read> dps: array<DpParams>;
@group(0) @binding(4) var<storage, read> radial: array<vec2<f32>>;
@group(0) @binding(5) var<storage, read> rows: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> lower: array<f32>;
@group(0) @binding(7) var<storage, read_write> upper: array<f32>;
@group(0) @binding(8) var<storage, read_write> value: array<f32>;
@group(0) @binding(9) var<storage, read_write> policy: array<u32>;

override WG_SIZE: u32 = 64u;

@compute @workgroup_size(WG_SIZE)
fn march_init(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x;
    let c = gid.y;
    let instance = gid.z;
    if (j >= grid.nd || c >= step.band_columns) {
        return;
    }
    let i = step.band_column + c;
    let theta = grid_coord(grid.theta_min, grid.theta_step, i);
    let theta_dot = grid_coord(grid.theta_dot_min, grid.theta_dot_step, j);
    let bounds = column_cone(cones[instance], instance * grid.nt + i, theta_dot);
    let k = instance * step.band_columns * grid.nd + column_index(grid.nd, c, j);
    lower[k] = bounds.lower;
    upper[k] = bounds.upper;
    var start = inf_f32();
    if (in_goal(dps[instance], theta, theta_dot)) {
        start = 0.0;
    }
    value[k] = start;
    policy[k] = NO_CONTROL;
}
