//! Twin of `shaders/common.wgsl`: the structs shared with WGSL and the formulas every stage uses
//! (grid coordinate and index, the contact map, the cone clip), in f32.

use bytemuck::{Pod, Zeroable};
use glam::Vec2;

/// The model's constants of the cone clip.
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
    /// [`MODEL_TIPPING`], [`MODEL_DOUBLE_INTEGRATOR`] (`|u| <= accel_x` everywhere, for tests
    /// of the solvers against closed forms) or [`MODEL_ROWS`] (a problem's constraint rows).
    pub model: u32,
    /// 1: the time-reversed, θ-mirrored problem of time-to-come: the bounds at column `i` are
    /// `[−U, −L]` of the original problem (whose column `NT − 1 − i` the radial table holds).
    pub mirror: u32,
    /// [`MODEL_ROWS`]: the rows per column of the row table (0 for the other models).
    pub row_count: u32,
    /// [`MODEL_TIPPING`]: the least normal force per unit mass a state must allow, m/s² (the
    /// margin `fy / m >= min_normal`; 0: none, the friction cone's own `fy >= 0`).
    pub min_normal: f32,
    /// [`MODEL_TIPPING`]: the speed margin, rad/s ([`keep_speed_margin`]; 0: none).
    pub speed_margin: f32,
    /// Padding to 16-byte multiples.
    pub pad: u32,
}
const _: () = assert!(std::mem::size_of::<ConeParams>() == 48);

/// [`ConeParams::model`]: the block-tipping problem.
pub const MODEL_TIPPING: u32 = 0;
/// [`ConeParams::model`]: the double integrator `θ̈ = u`, `|u| <= accel_x`.
pub const MODEL_DOUBLE_INTEGRATOR: u32 = 1;
/// [`ConeParams::model`]: rows `a·θ̈ + b·θ̇² + d·θ̇ + c <= 0`, [`ConeParams::row_count`] of
/// them per column, `[a, b, d, c]` each, in the row table ([`rows_clip`]).
pub const MODEL_ROWS: u32 = 2;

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

/// The range of θ̈ over the feasible vertices visited so far (`lower > upper`: none yet).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClipRange {
    /// The least θ̈.
    pub lower: f32,
    /// The greatest θ̈.
    pub upper: f32,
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

/// `range` widened to θ̈ = −k ν·s at point `s`.
fn include_vertex(range: ClipRange, accel_gain: f32, normal: Vec2, s: Vec2) -> ClipRange {
    let theta_ddot = -accel_gain * normal.dot(s);
    ClipRange {
        lower: range.lower.min(theta_ddot),
        upper: range.upper.max(theta_ddot),
    }
}

/// The half-planes that cut the shifted palm box, `h · s >= offset` each: the two sides of the
/// pulled-back friction cone (through the origin) and the least normal force (`h` zero, so that
/// every point passes, where [`ConeParams::min_normal`] is 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cuts {
    /// `|fx| <= μ fy`, one side: `fx <= μ fy`.
    pub h1: Vec2,
    /// The other side: `−fx <= μ fy`.
    pub h2: Vec2,
    /// `fy >= min_normal`: `M ŷ`, or zero without a normal-force margin.
    pub h3: Vec2,
    /// `min_normal`, m/s².
    pub offset: f32,
}

impl Cuts {
    /// Whether `s` lies in all three half-planes, with the sides `d1 = h1 · s`, `d2 = h2 · s`,
    /// `d3 = h3 · s` given.
    fn holds(&self, d1: f32, d2: f32, d3: f32) -> bool {
        d1 >= 0.0 && d2 >= 0.0 && d3 >= self.offset
    }
}

/// `range` widened by the feasible vertices on the box edge from corner `a` to corner `b`
/// (corner `a` itself, and where any cut's line crosses the edge): a point counts where it lies
/// in every cut (a point on one cut's line is tested against the others only).
pub fn clip_edge(
    range: ClipRange,
    accel_gain: f32,
    normal: Vec2,
    cuts: &Cuts,
    a: Vec2,
    b: Vec2,
) -> ClipRange {
    let mut out = range;
    let (h1, h2, h3, c) = (cuts.h1, cuts.h2, cuts.h3, cuts.offset);
    let (d1a, d1b) = (h1.dot(a), h1.dot(b));
    let (d2a, d2b) = (h2.dot(a), h2.dot(b));
    let (d3a, d3b) = (h3.dot(a), h3.dot(b));
    if cuts.holds(d1a, d2a, d3a) {
        out = include_vertex(out, accel_gain, normal, a);
    }
    if (d1a >= 0.0) != (d1b >= 0.0) {
        let s = a + (b - a) * (d1a / (d1a - d1b));
        if h2.dot(s) >= 0.0 && h3.dot(s) >= c {
            out = include_vertex(out, accel_gain, normal, s);
        }
    }
    if (d2a >= 0.0) != (d2b >= 0.0) {
        let s = a + (b - a) * (d2a / (d2a - d2b));
        if h1.dot(s) >= 0.0 && h3.dot(s) >= c {
            out = include_vertex(out, accel_gain, normal, s);
        }
    }
    if (d3a >= c) != (d3b >= c) {
        let s = a + (b - a) * ((d3a - c) / (d3a - d3b));
        if h1.dot(s) >= 0.0 && h2.dot(s) >= 0.0 {
            out = include_vertex(out, accel_gain, normal, s);
        }
    }
    out
}

/// The point of `s`-space whose contact force per unit mass is `f`: `M⁻¹ f = f + 3 (ν·f) ν`
/// (`M` has eigenvalues 1 along r̂ and ¼ along ν).
pub fn inverse_contact_map(normal: Vec2, f: Vec2) -> Vec2 {
    f + (3.0 * normal.dot(f)) * normal
}

/// Whether `s` lies in the box with corners `lo` and `hi`.
fn in_box(lo: Vec2, hi: Vec2, s: Vec2) -> bool {
    lo.x <= s.x && s.x <= hi.x && lo.y <= s.y && s.y <= hi.y
}

/// `range` narrowed by one row `a·θ̈ + b·θ̇² + d·θ̇ + c <= 0` at velocity `theta_dot`: `a > 0`
/// bounds θ̈ from above, `a < 0` from below, and a row with `a = 0` that fails empties the range
/// (`lower = +inf`).
pub fn include_row(range: ClipRange, row: [f32; 4], theta_dot: f32) -> ClipRange {
    let [a, b, d, c] = row;
    let rest = (b * theta_dot + d) * theta_dot + c;
    let mut out = range;
    if a > 0.0 {
        out.upper = out.upper.min(-rest / a);
    } else if a < 0.0 {
        out.lower = out.lower.max(-rest / a);
    } else if rest > 0.0 {
        out.lower = f32::INFINITY;
    }
    out
}

/// `[L, U]` of [`MODEL_ROWS`] at velocity `theta_dot` from one column's rows: the interval
/// every row allows, infeasible where it is empty or unbounded on either side (a state where no
/// row bounds θ̈ has no time-optimal control), mirrored as [`cone_clip`] for time-to-come.
pub fn rows_clip(cone: &ConeParams, rows: &[[f32; 4]], theta_dot: f32) -> ConeBounds {
    let mut range = ClipRange {
        lower: f32::NEG_INFINITY,
        upper: f32::INFINITY,
    };
    for &row in rows {
        range = include_row(range, row, theta_dot);
    }
    finish_range(cone, range)
}

/// The bounds of a range of θ̈: infeasible (NaN) unless `lower <= upper`, both finite; `[−U, −L]`
/// in time-to-come's mirrored problem.
fn finish_range(cone: &ConeParams, range: ClipRange) -> ConeBounds {
    let (lower, upper) = (range.lower, range.upper);
    // `lower > upper` or a NaN bound, as the shader's `!(lower <= upper)`.
    let ordered = lower <= upper;
    if !ordered || lower == f32::NEG_INFINITY || upper == f32::INFINITY {
        return ConeBounds {
            lower: f32::NAN,
            upper: f32::NAN,
            feasible: 0,
        };
    }
    if cone.mirror == 1 {
        return ConeBounds {
            lower: -upper,
            upper: -lower,
            feasible: 1,
        };
    }
    ConeBounds {
        lower,
        upper,
        feasible: 1,
    }
}

/// `[L, U]` at column `column` (of the radial and row tables, instance by instance) and velocity
/// `theta_dot`, by the model's clip: [`rows_clip`] over the column's rows for [`MODEL_ROWS`],
/// else [`cone_clip`] of the column's radial direction.
pub fn column_cone(
    cone: &ConeParams,
    radial: &[[f32; 2]],
    rows: &[[f32; 4]],
    column: usize,
    theta_dot: f32,
) -> ConeBounds {
    if cone.model == MODEL_ROWS {
        let m = cone.row_count as usize;
        return rows_clip(cone, &rows[column * m..(column + 1) * m], theta_dot);
    }
    cone_clip(cone, Vec2::from(radial[column]), theta_dot)
}

/// `[L, U]` at a state: the shifted palm box clipped by the pulled-back friction cone and, with
/// a margin, the least normal force.
///
/// `radial` is `(cos(θ+β), sin(θ+β))` of the node's column (computed once per column in f64).
/// The feasible set is the box cut by the half-planes of [`Cuts`]; θ̈ is linear in the point, so
/// its extremes lie at the set's vertices: the corners inside every cut, the crossings of each
/// cut's line with the box's edges inside the others, and where two cuts' lines meet inside the
/// box and the third: the friction cone's apex (the origin) without a normal-force margin, else
/// the two points where the floor `fy = min_normal` meets the cone's sides, `f = (±μ fmin,
/// fmin)`. They are visited edge by edge ([`clip_edge`]), with no polygon built: no array indexed
/// at run time, which a GPU (and llvmpipe most of all) keeps in memory. With a speed margin the
/// range is narrowed by [`keep_speed_margin`].
pub fn cone_clip(cone: &ConeParams, radial: Vec2, theta_dot: f32) -> ConeBounds {
    if cone.model == MODEL_DOUBLE_INTEGRATOR {
        return ConeBounds {
            lower: -cone.accel_x,
            upper: cone.accel_x,
            feasible: 1,
        };
    }
    let range = clip_box(cone, radial, theta_dot);
    finish_range(cone, keep_speed_margin(cone, radial, theta_dot, range))
}

/// `range` (at `theta_dot`) narrowed by the speed margin `δ`: `L` at least the `L` of a block
/// `δ` faster (`θ̇ ± δ`, away from rest; an empty range there, `lower = +inf`, empties this one).
/// The f64 model's [`crate::model::TippingModel::bounds`].
pub fn keep_speed_margin(
    cone: &ConeParams,
    radial: Vec2,
    theta_dot: f32,
    range: ClipRange,
) -> ClipRange {
    if cone.speed_margin == 0.0 || theta_dot == 0.0 {
        return range;
    }
    let away = if theta_dot > 0.0 {
        cone.speed_margin
    } else {
        -cone.speed_margin
    };
    let faster = clip_box(cone, radial, theta_dot + away);
    ClipRange {
        lower: range.lower.max(faster.lower),
        upper: range.upper,
    }
}

/// The range of θ̈ over the box cut by [`Cuts`] at `theta_dot` ([`cone_clip`]'s steps):
/// `lower = +inf`, `upper = −inf` where the set is empty.
fn clip_box(cone: &ConeParams, radial: Vec2, theta_dot: f32) -> ClipRange {
    let normal = Vec2::new(-radial.y, radial.x);
    let centre = Vec2::new(0.0, cone.gravity) - (theta_dot * theta_dot * cone.half_diag) * radial;
    let accel = Vec2::new(cone.accel_x, cone.accel_y);
    let has_floor = cone.min_normal > 0.0;
    let cuts = Cuts {
        h1: contact_map(normal, Vec2::new(-1.0, cone.friction)),
        h2: contact_map(normal, Vec2::new(1.0, cone.friction)),
        h3: if has_floor {
            contact_map(normal, Vec2::new(0.0, 1.0))
        } else {
            Vec2::ZERO
        },
        offset: cone.min_normal,
    };
    let c0 = centre + Vec2::new(-accel.x, -accel.y);
    let c1 = centre + Vec2::new(accel.x, -accel.y);
    let c2 = centre + Vec2::new(accel.x, accel.y);
    let c3 = centre + Vec2::new(-accel.x, accel.y);
    let k = cone.accel_gain;
    let mut range = ClipRange {
        lower: f32::INFINITY,
        upper: f32::NEG_INFINITY,
    };
    range = clip_edge(range, k, normal, &cuts, c0, c1);
    range = clip_edge(range, k, normal, &cuts, c1, c2);
    range = clip_edge(range, k, normal, &cuts, c2, c3);
    range = clip_edge(range, k, normal, &cuts, c3, c0);
    if has_floor {
        let f = cone.min_normal;
        for side in [-1.0, 1.0] {
            let apex = inverse_contact_map(normal, Vec2::new(side * cone.friction * f, f));
            if in_box(c0, c2, apex) {
                range = include_vertex(range, k, normal, apex);
            }
        }
    } else if in_box(c0, c2, Vec2::ZERO) {
        range = include_vertex(range, k, normal, Vec2::ZERO);
    }
    range
}

/// The goal set and DP settings every Bellman stage reads.
/// Keep in sync with shaders/common.wgsl: DpParams.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct DpParams {
    /// Goal: θ >= goal_theta, rad.
    pub goal_theta: f32,
    /// Goal: θ̇ >= goal_theta_dot_lo, rad/s.
    pub goal_theta_dot_lo: f32,
    /// Goal: θ̇ <= goal_theta_dot_hi, rad/s.
    pub goal_theta_dot_hi: f32,
    /// Value iteration's time step, s (unused by the march).
    pub dt: f32,
    /// Number of discrete controls K >= 2.
    pub controls: u32,
    /// 1: the goal is the single state `(goal_theta, goal_theta_dot_lo)` (`goal_theta_dot_hi`
    /// equal to it), entered exactly by [`point_entry`]: the start of time-to-come's mirrored
    /// problem. 0: the set `θ >= goal_theta`, `θ̇` within `[lo, hi]`, entered by [`goal_entry`].
    pub goal_point: u32,
    /// Value iteration on the GPU, a field split into bands of columns: the first column the
    /// bound buffers hold. 0 on the CPU, which holds the field whole (and the march keeps its
    /// bands in its step).
    pub band_column: u32,
    /// The same: the first column the dispatch sweeps (0 on the CPU).
    pub band_first: u32,
}
const _: () = assert!(std::mem::size_of::<DpParams>() == 32);

impl DpParams {
    /// The goal's θ̇ range `[lo, hi]`, rad/s.
    pub fn goal_theta_dot(&self) -> [f64; 2] {
        [self.goal_theta_dot_lo as f64, self.goal_theta_dot_hi as f64]
    }
}

/// Where a stage under constant θ̈ ends: `dcol` columns over (−1, 0 for a reversal, +1), at
/// velocity `v1` (rad/s), after `time` seconds (+inf when it never gets there).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Landing {
    /// Column offset of the landing point.
    pub dcol: i32,
    /// θ̇ at the landing point, rad/s.
    pub v1: f32,
    /// Duration of the stage, s.
    pub time: f32,
}

/// Control `k` of `controls` spread evenly over `[lower, upper]`, rad/s². Written so that the
/// ends are exactly `lower` and `upper` (the exact edges are computed with them).
pub fn control(lower: f32, upper: f32, k: u32, controls: u32) -> f32 {
    let spacing = 1.0 / (controls - 1) as f32; // the same for every k: hoisted out of loops
    let t = if k + 1 == controls {
        1.0
    } else {
        k as f32 * spacing
    };
    lower * (1.0 - t) + upper * t
}

/// The stage time: covering `dtheta` (rad) while the speed goes linearly in time from `speed0`
/// to `speed1` (rad/s) takes `2 dθ / (speed0 + speed1)` seconds.
pub fn stage_time(dtheta: f32, speed0: f32, speed1: f32) -> f32 {
    2.0 * dtheta / (speed0 + speed1)
}

/// Whether the two tangents of a push following a rising bound ([`rising_stage_time`]) meet
/// above rest, so that they bound its time: `v_m² = speed0² + (push − rise) dθ > 0`.
pub fn tangents_hold(dtheta: f32, speed0: f32, push: f32, rise: f32) -> bool {
    speed0 * speed0 + (push - rise) * dtheta > 0.0
}

/// The stage time of a push that follows a rising bound: covering `dtheta` (rad) from `speed0`
/// to `speed1` (rad/s) under a push (rad/s², along the motion) that rises linearly in θ from
/// `push − rise` to `push + rise`, the two ends of the bound it follows (its mean `push` gives
/// the landing `speed1² = speed0² + 2 push dθ`, exactly as a constant push would).
///
/// `v²` is then convex in θ and lies above its two tangents, which cross at the middle of the
/// stage at `v_m² = speed0² + (push − rise) dθ`: covering each half at the tangent's speed
/// bounds the time from above, `dθ/(speed0 + v_m) + dθ/(v_m + speed1)`, by about
/// `rise dθ / 4 v_m²` of it (the tangents lie `rise dθ / 2` below `v²` at the middle), where
/// `v_m² > 0` ([`tangents_hold`]). Near a stop the bound is loose; the exact time there (a
/// logarithm) was measured to change V(start) by under 0.08% of T* at 257² and 513² on the
/// slowest dips, and the shader's logarithm does not give the CPU's bits.
pub fn rising_stage_time(dtheta: f32, speed0: f32, speed1: f32, push: f32, rise: f32) -> f32 {
    let m = (speed0 * speed0 + (push - rise) * dtheta).sqrt();
    dtheta / (speed0 + m) + dtheta / (m + speed1)
}

/// A march stage from `(θ, v0)` whose control `u` may follow the braking bound, which rises
/// along the stage to `brake` at its end (NaN where it does not: see
/// `MarchInputs::stage_cone`): the constant control the stage holds and where it lands.
///
/// A control below the end's brake (in the direction of motion) follows the bound: it lands as
/// its mean `u` does and takes [`rising_stage_time`]. One that would reverse inside the stage,
/// or whose tangents meet at or below rest ([`tangents_hold`]), holds the end's brake instead,
/// constant (the turning point's bound is the end's).
pub fn follow_stage(v0: f32, u: f32, brake: f32, dtheta: f32) -> (f32, Landing) {
    let rise = if v0 > 0.0 { brake - u } else { u - brake };
    let mut land = march_stage(v0, u, dtheta);
    // No brake followed (NaN) or a control at or above it: the constant stage.
    if rise.is_nan() || rise <= 0.0 {
        return (u, land);
    }
    let push = if v0 > 0.0 { u } else { -u };
    if land.dcol == 0 || !tangents_hold(dtheta, v0.abs(), push, rise) {
        return (brake, march_stage(v0, brake, dtheta));
    }
    land.time = rising_stage_time(dtheta, v0.abs(), land.v1.abs(), push, rise);
    (u, land)
}

/// One march stage from `(θ, v0)` under constant `u` (rad/s²) to the next column `dtheta` (rad)
/// away in the direction of motion, or, when the motion reverses first, back to `(θ, −v0)`.
pub fn march_stage(v0: f32, u: f32, dtheta: f32) -> Landing {
    if v0 > 0.0 || (v0 == 0.0 && u > 0.0) {
        let disc = v0 * v0 + 2.0 * u * dtheta;
        if disc >= 0.0 {
            let v1 = disc.sqrt();
            return Landing {
                dcol: 1,
                v1,
                time: stage_time(dtheta, v0, v1),
            };
        }
        return Landing {
            dcol: 0,
            v1: -v0,
            time: 2.0 * v0 / -u,
        };
    }
    if v0 < 0.0 || (v0 == 0.0 && u < 0.0) {
        let disc = v0 * v0 - 2.0 * u * dtheta;
        if disc >= 0.0 {
            let v1 = -disc.sqrt();
            return Landing {
                dcol: -1,
                v1,
                time: stage_time(dtheta, -v0, -v1),
            };
        }
        return Landing {
            dcol: 0,
            v1: -v0,
            time: 2.0 * -v0 / u,
        };
    }
    Landing {
        dcol: 0,
        v1: 0.0,
        time: f32::INFINITY,
    }
}

/// The solvers' fields are column-major: node `(i, j)` is element `i · ND + j`, so a column is
/// contiguous. Keep in sync with shaders/common.wgsl: column_index.
pub fn column_index(nd: u32, i: u32, j: u32) -> usize {
    i as usize * nd as usize + j as usize
}

/// `policy` of a node with no control (goal, infeasible or unreachable).
/// Keep in sync with shaders/common.wgsl: NO_CONTROL.
pub const NO_CONTROL: u32 = u32::MAX;

/// Nodes per batch of the CPU's eight-wide forms (the march's backup, the cone field's row):
/// one AVX2 register of `f32`.
pub const LANES: usize = 8;

/// How much a backup changed a value, s: `|old − new|`, +inf where exactly one side is
/// unreachable. Keep in sync with shaders/common.wgsl: value_change.
pub fn value_change(old_value: f32, new_value: f32) -> f32 {
    if old_value == new_value {
        0.0
    } else if old_value.is_finite() && new_value.is_finite() {
        (old_value - new_value).abs()
    } else {
        f32::INFINITY
    }
}

/// The values a solve starts from, column-major: 0 on goal nodes, +inf elsewhere.
pub fn goal_values(grid: &GridParams, dp: &DpParams) -> Vec<f32> {
    let mut value = vec![f32::INFINITY; grid.nt as usize * grid.nd as usize];
    for i in 0..grid.nt {
        let theta = grid_coord(grid.theta_min, grid.theta_step, i);
        if theta < dp.goal_theta {
            continue; // only the columns at or right of θg hold goal nodes
        }
        for j in 0..grid.nd {
            let theta_dot = grid_coord(grid.theta_dot_min, grid.theta_dot_step, j);
            if in_goal(dp, theta, theta_dot) {
                value[column_index(grid.nd, i, j)] = 0.0;
            }
        }
    }
    value
}

/// The first row with θ̇ >= 0 (ND where there is none): where the march's two halves meet.
pub fn first_positive(grid: &GridParams) -> u32 {
    (0..grid.nd)
        .find(|&j| grid_coord(grid.theta_dot_min, grid.theta_dot_step, j) >= 0.0)
        .unwrap_or(grid.nd)
}

/// Whether a state is in the goal set (is the goal point, for a point goal).
pub fn in_goal(dp: &DpParams, theta: f32, theta_dot: f32) -> bool {
    if dp.goal_point == 1 {
        return theta == dp.goal_theta && theta_dot == dp.goal_theta_dot_lo;
    }
    theta >= dp.goal_theta && theta_dot >= dp.goal_theta_dot_lo && theta_dot <= dp.goal_theta_dot_hi
}

/// For a point goal `(θg, s)`: the time the stage from `(θ0, v0)` under constant `u` takes to
/// end exactly at the goal point (within rounding of `θ̇²`), or −1 if it does not. The goal must
/// be the next column in the direction of motion, reached without reversing; like every march
/// stage the stage covers `dtheta` (rad): `s² = v0² ± 2 u dθ`, after `2 dθ / |v0 + s|` seconds.
pub fn point_entry(dp: &DpParams, theta0: f32, v0: f32, u: f32, dtheta: f32) -> f32 {
    let s = dp.goal_theta_dot_lo;
    let to_goal = dp.goal_theta - theta0;
    let adjacent = to_goal.abs() > 0.5 * dtheta && to_goal.abs() < 1.5 * dtheta;
    let step = if to_goal > 0.0 { dtheta } else { -dtheta };
    // θ̇ keeps the sign of the displacement all the way (it is monotone in time).
    if !adjacent || v0 * step < 0.0 || s * step < 0.0 || v0 + s == 0.0 {
        return -1.0;
    }
    let reach = 2.0 * u * step;
    let tol = 1e-5 * (v0 * v0 + reach.abs() + s * s);
    if (v0 * v0 + reach - s * s).abs() > tol {
        return -1.0;
    }
    stage_time(step, v0, s)
}

/// The first time in `[0, t_end]` at which the motion `θ(t) = θ0 + v0 t + ½ u t²`,
/// `θ̇(t) = v0 + u t` is in the goal set, or −1 if it never is.
///
/// The set of such times is a union of intervals whose ends are among: 0, the times θ̇ crosses
/// the goal's θ̇ bounds, and the times θ crosses the goal's θ; the earliest candidate that lies in
/// the goal (within rounding) is the entry.
pub fn goal_entry(dp: &DpParams, theta0: f32, v0: f32, u: f32, t_end: f32) -> f32 {
    let mut candidates = [-1.0f32; 5];
    candidates[0] = 0.0;
    if u != 0.0 {
        candidates[1] = (dp.goal_theta_dot_lo - v0) / u;
        candidates[2] = (dp.goal_theta_dot_hi - v0) / u;
        // A motion that just touches θ = θg (a double root) must not be lost to rounding.
        let disc = v0 * v0 - 2.0 * u * (theta0 - dp.goal_theta);
        let disc_tol = 1e-5 * (v0 * v0 + (2.0 * u * (theta0 - dp.goal_theta)).abs());
        if disc >= -disc_tol {
            let root = disc.max(0.0).sqrt();
            candidates[3] = (-v0 - root) / u;
            candidates[4] = (-v0 + root) / u;
        }
    } else if v0 != 0.0 {
        candidates[3] = (dp.goal_theta - theta0) / v0;
    }
    let theta_tol = 1e-5 * (1.0 + dp.goal_theta.abs());
    let mut best = -1.0f32;
    for t in candidates {
        if t >= 0.0 && t <= t_end && (best < 0.0 || t < best) {
            let theta = theta0 + v0 * t + 0.5 * u * t * t;
            let theta_dot = v0 + u * t;
            let dot_tol = 1e-5 * (1.0 + theta_dot.abs());
            if theta >= dp.goal_theta - theta_tol
                && theta_dot >= dp.goal_theta_dot_lo - dot_tol
                && theta_dot <= dp.goal_theta_dot_hi + dot_tol
            {
                best = t;
            }
        }
    }
    best
}
