// Prepended (after common.wgsl) to the stages that evaluate the cone at a column: it reads their
// globals `radial` (array<vec2<f32>>) and `rows` (array<vec4<f32>>, the row table, instance by
// instance, column by column, cone.row_count rows each).
// Twin: src/solver/cpu/common.rs: rows_clip, column_cone.

fn rows_clip(cone: ConeParams, column: u32, theta_dot: f32) -> ConeBounds {
    var range = ClipRange(-inf_f32(), inf_f32());
    let base = column * cone.row_count;
    for (var k = 0u; k < cone.row_count; k = k + 1u) {
        range = include_row(range, rows[base + k], theta_dot);
    }
    return finish_range(cone, range);
}

fn column_cone(cone: ConeParams, column: u32, theta_dot: f32) -> ConeBounds {
    if (cone.model == MODEL_ROWS) {
        return rows_clip(cone, column, theta_dot);
    }
    return cone_clip(cone, radial[column], theta_dot);
}
