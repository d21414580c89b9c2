//! [`super::stage_costs`] and [`super::sample_lanes`] written with AVX2 intrinsics: the same operations in the
//! same order, a select (`blendv`) for every branch, and the node values gathered
//! (`vgatherdps`), which the compiler does not emit for the portable form.

use super::{Choice, Ends, Landing, Lanes, MarchInputs, LANES, NO_CONTROL};
use std::arch::x86_64::*;

/// See [`super::choose`].
#[target_feature(enable = "avx2")]
pub(super) fn choose(choice: &Choice) -> (Lanes, [u32; LANES]) {
    let landing = choice.landing;
    let controls = choice.controls;
    // SAFETY (the loads and stores): each array holds LANES = 8 elements of 4 bytes.
    let load = |a: &Lanes| unsafe { _mm256_loadu_ps(a.as_ptr()) };
    let (speed, mirror, floor) = (load(choice.speed), load(choice.mirror), load(choice.floor));
    let (lower, upper, v0) = (load(choice.lower), load(choice.upper), load(choice.v0));
    let sign = _mm256_set1_ps(landing.sign);
    let spacing = 1.0 / (controls - 1) as f32;
    let mut best = _mm256_set1_ps(f32::INFINITY);
    let mut best_k = _mm256_set1_epi32(NO_CONTROL as i32);
    let better_of = |best: __m256, best_k: __m256i, cost: __m256, ok: __m256, k: u32| {
        let better = _mm256_and_ps(ok, _mm256_cmp_ps::<_CMP_LT_OQ>(cost, best));
        (
            _mm256_blendv_ps(best, cost, better),
            _mm256_castps_si256(_mm256_blendv_ps(
                _mm256_castsi256_ps(best_k),
                _mm256_castsi256_ps(_mm256_set1_epi32(k as i32)),
                better,
            )),
        )
    };
    let all = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
    for k in 0..controls {
        // control(lower, upper, k, K)
        let t = if k + 1 == controls {
            1.0
        } else {
            k as f32 * spacing
        };
        let u = _mm256_add_ps(
            _mm256_mul_ps(lower, _mm256_set1_ps(1.0 - t)),
            _mm256_mul_ps(upper, _mm256_set1_ps(t)),
        );
        // SAFETY: this function has AVX2.
        let cost = unsafe { stage_costs(landing, speed, mirror, floor, _mm256_mul_ps(sign, u)) };
        (best, best_k) = better_of(best, best_k, cost, all, k);
    }
    // edge_control
    let edge2 = _mm256_set1_ps(choice.edge * choice.edge);
    let v2 = _mm256_mul_ps(v0, v0);
    let span = _mm256_set1_ps(2.0 * landing.dtheta);
    let u = if choice.forward {
        _mm256_div_ps(_mm256_sub_ps(edge2, v2), span)
    } else {
        _mm256_div_ps(_mm256_sub_ps(v2, edge2), span)
    };
    let exists = _mm256_and_ps(
        _mm256_cmp_ps::<_CMP_GE_OQ>(u, lower),
        _mm256_cmp_ps::<_CMP_LE_OQ>(u, upper),
    );
    let push = _mm256_mul_ps(sign, _mm256_blendv_ps(lower, u, exists));
    // SAFETY: as above.
    let cost = unsafe { stage_costs(landing, speed, mirror, floor, push) };
    (best, best_k) = better_of(best, best_k, cost, exists, controls);
    let mut value = [0.0f32; LANES];
    let mut control = [0u32; LANES];
    // SAFETY: as above.
    unsafe {
        _mm256_storeu_ps(value.as_mut_ptr(), best);
        _mm256_storeu_si256(control.as_mut_ptr().cast(), best_k);
    }
    (value, control)
}

/// See [`super::stage_cone_lanes`]: the stage cone of every lane, with `at_rest` the bounds
/// at θ̇ = 0 on columns i and c.
#[target_feature(enable = "avx2")]
pub(super) fn stage_cone(
    inputs: &MarchInputs,
    ends: &Ends,
    at_rest: ((f32, f32), (f32, f32)),
    v0: &Lanes,
    lower: &Lanes,
    upper: &Lanes,
) -> (Lanes, Lanes, Lanes) {
    let (here, there) = at_rest;
    // SAFETY (the loads and stores): each array holds LANES = 8 f32.
    let load = |a: &Lanes| unsafe { _mm256_loadu_ps(a.as_ptr()) };
    let (v0, lower, upper) = (load(v0), load(lower), load(upper));
    // SAFETY: this function has AVX2; the fields hold nt · nd values and c < nt.
    let (end_lower, end_upper) = unsafe {
        (
            end_bound(ends, inputs.lower, (here.0, there.0), v0, lower),
            end_bound(ends, inputs.upper, (here.1, there.1), v0, upper),
        )
    };
    // narrow_cone, with follow
    let half = _mm256_set1_ps(0.5);
    let a = _mm256_blendv_ps(
        lower,
        _mm256_mul_ps(half, _mm256_add_ps(lower, end_lower)),
        _mm256_cmp_ps::<_CMP_GT_OQ>(end_lower, lower),
    );
    let b = _mm256_blendv_ps(
        upper,
        _mm256_mul_ps(half, _mm256_add_ps(upper, end_upper)),
        _mm256_cmp_ps::<_CMP_LT_OQ>(end_upper, upper),
    );
    let keep = _mm256_cmp_ps::<_CMP_LE_OQ>(a, b);
    let (lo_v, hi_v) = (
        _mm256_blendv_ps(lower, a, keep),
        _mm256_blendv_ps(upper, b, keep),
    );
    // stage_brake
    let brake = if ends.forward {
        let narrowed = _mm256_cmp_ps::<_CMP_NEQ_UQ>(lo_v, lower);
        _mm256_blendv_ps(_mm256_set1_ps(f32::NAN), end_lower, narrowed)
    } else {
        let narrowed = _mm256_cmp_ps::<_CMP_NEQ_UQ>(hi_v, upper);
        _mm256_blendv_ps(_mm256_set1_ps(f32::NAN), end_upper, narrowed)
    };
    let (mut lo, mut hi, mut brake_out) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
    // SAFETY: as above.
    unsafe {
        _mm256_storeu_ps(lo.as_mut_ptr(), lo_v);
        _mm256_storeu_ps(hi.as_mut_ptr(), hi_v);
        _mm256_storeu_ps(brake_out.as_mut_ptr(), brake);
    }
    (lo, hi, brake_out)
}

/// See [`super::Ends::bound`].
///
/// # Safety
/// `field` holds nt · nd values and `ends.c < nt`; and as [`stage_costs`].
#[inline(always)]
unsafe fn end_bound(
    ends: &Ends,
    field: &[f32],
    at_rest: (f32, f32),
    v0: __m256,
    u: __m256,
) -> __m256 {
    let axis = ends.axis;
    let splat = _mm256_set1_ps;
    let zero = _mm256_setzero_ps();
    let dtheta = splat(ends.dtheta);
    let two = splat(2.0);
    let v2 = _mm256_mul_ps(v0, v0);
    let reach = _mm256_mul_ps(_mm256_mul_ps(two, u), dtheta);
    let disc = if ends.forward {
        _mm256_add_ps(v2, reach)
    } else {
        _mm256_sub_ps(v2, reach)
    };
    let root = _mm256_sqrt_ps(disc);
    let v1 = if ends.forward {
        root
    } else {
        _mm256_xor_ps(root, splat(-0.0))
    };
    // bounds_between(c, v1)
    let x = _mm256_mul_ps(
        _mm256_sub_ps(v1, splat(axis.theta_dot_min)),
        splat(1.0 / axis.theta_dot_step),
    );
    let on_axis = _mm256_and_ps(
        _mm256_cmp_ps::<_CMP_GE_OQ>(x, zero),
        _mm256_cmp_ps::<_CMP_LE_OQ>(x, splat((axis.nd - 1) as f32)),
    );
    let clamped = _mm256_min_ps(_mm256_max_ps(x, zero), splat((axis.nd - 2) as f32));
    let j = _mm256_min_epu32(
        _mm256_cvttps_epi32(clamped),
        _mm256_set1_epi32((axis.nd - 2) as i32),
    );
    let w = _mm256_sub_ps(x, _mm256_cvtepi32_ps(j));
    let column = field.as_ptr().add(ends.c as usize * axis.nd as usize);
    let (a, b) = (
        _mm256_i32gather_ps::<4>(column, j),
        _mm256_i32gather_ps::<4>(column.add(1), j),
    );
    let between = select(
        on_axis,
        _mm256_add_ps(a, _mm256_mul_ps(_mm256_sub_ps(b, a), w)),
        splat(f32::NAN),
    );
    let magnitude = _mm256_andnot_ps(splat(-0.0), u);
    let turn = _mm256_min_ps(
        _mm256_div_ps(v2, _mm256_mul_ps(_mm256_mul_ps(two, magnitude), dtheta)),
        splat(1.0),
    );
    let (at_here, at_there) = (splat(at_rest.0), splat(at_rest.1));
    let rest = _mm256_add_ps(
        at_here,
        _mm256_mul_ps(_mm256_sub_ps(at_there, at_here), turn),
    );
    select(_mm256_cmp_ps::<_CMP_GE_OQ>(disc, zero), between, rest)
}

/// See [`super::stage_costs`]: the cost of every lane's push `push` (s u).
///
/// # Safety
/// Only inside a function with AVX2 enabled (into which it is inlined), on a CPU that has it.
#[inline(always)]
unsafe fn stage_costs(
    landing: &Landing,
    speed: __m256,
    mirror: __m256,
    floor: __m256,
    push_in: __m256,
) -> __m256 {
    let zero = _mm256_setzero_ps();
    let two = _mm256_set1_ps(2.0);
    let dtheta = _mm256_set1_ps(landing.dtheta);
    // follow_stage, in the direction of motion (see super::stage_costs).
    let speed2 = _mm256_mul_ps(speed, speed);
    let disc_of = |push| _mm256_add_ps(speed2, _mm256_mul_ps(_mm256_mul_ps(two, push), dtheta));
    let rise = _mm256_sub_ps(floor, push_in);
    let rising = _mm256_cmp_ps::<_CMP_GT_OQ>(rise, zero);
    let disc_in = disc_of(push_in);
    // tangents_hold, and the middle speed of rising_stage_time.
    let middle = _mm256_add_ps(speed2, _mm256_mul_ps(_mm256_sub_ps(push_in, rise), dtheta));
    let tangents = _mm256_cmp_ps::<_CMP_GT_OQ>(middle, zero);
    let held = _mm256_and_ps(
        rising,
        _mm256_or_ps(
            _mm256_cmp_ps::<_CMP_LT_OQ>(disc_in, zero),
            _mm256_xor_ps(tangents, _mm256_castsi256_ps(_mm256_set1_epi32(-1))),
        ),
    );
    let push = _mm256_blendv_ps(push_in, floor, held);
    let disc = _mm256_blendv_ps(disc_in, disc_of(push), held);
    let reverses = _mm256_cmp_ps::<_CMP_LT_OQ>(disc, zero);
    let forward = _mm256_cmp_ps::<_CMP_GE_OQ>(disc, zero);
    let root = _mm256_and_ps(_mm256_sqrt_ps(disc), forward);
    let v1 = _mm256_mul_ps(_mm256_set1_ps(landing.sign), root);
    let constant = _mm256_div_ps(
        _mm256_set1_ps(2.0 * landing.dtheta),
        _mm256_add_ps(speed, root),
    );
    // rising_stage_time where the push follows the brake.
    let follows = _mm256_andnot_ps(held, rising);
    let time = if _mm256_movemask_ps(follows) == 0 {
        constant
    } else {
        let m = _mm256_sqrt_ps(middle);
        let tangents = _mm256_add_ps(
            _mm256_div_ps(dtheta, _mm256_add_ps(speed, m)),
            _mm256_div_ps(dtheta, _mm256_add_ps(m, root)),
        );
        _mm256_blendv_ps(constant, tangents, follows)
    };
    let landed = match landing.column {
        // SAFETY: the column holds nd rows; sample gathers rows below nd.
        Some(column) => unsafe { sample(landing, column.as_ptr(), v1) },
        None => _mm256_set1_ps(f32::INFINITY),
    };
    let minus_push = _mm256_xor_ps(push, _mm256_set1_ps(-0.0));
    let back = _mm256_add_ps(_mm256_div_ps(_mm256_mul_ps(two, speed), minus_push), mirror);
    _mm256_blendv_ps(_mm256_add_ps(time, landed), back, reverses)
}

/// `if mask { b } else { a }`, lane by lane.
///
/// # Safety
/// As [`stage_costs`].
#[inline(always)]
unsafe fn select(mask: __m256, b: __m256, a: __m256) -> __m256 {
    _mm256_blendv_ps(a, b, mask)
}

/// See [`super::sample_lanes`]: the landing column's value at `v` in every lane.
///
/// # Safety
/// `column` points at the column's `nd` values; and as [`stage_costs`].
#[inline(always)]
unsafe fn sample(landing: &Landing, column: *const f32, v_in: __m256) -> __m256 {
    let rim = &landing.rim;
    let axis = &landing.axis;
    let nd = axis.nd;
    let inv_step = 1.0 / axis.theta_dot_step;
    let splat = _mm256_set1_ps;
    let (zero, inf) = (_mm256_setzero_ps(), splat(f32::INFINITY));
    let (edge_pos, edge_neg) = (splat(rim.edge_pos), splat(rim.edge_neg));
    let lt = |a, b| _mm256_cmp_ps::<_CMP_LT_OQ>(a, b);
    let le = |a, b| _mm256_cmp_ps::<_CMP_LE_OQ>(a, b);
    let gt = |a, b| _mm256_cmp_ps::<_CMP_GT_OQ>(a, b);
    let ge = |a, b| _mm256_cmp_ps::<_CMP_GE_OQ>(a, b);
    let eq = |a, b| _mm256_cmp_ps::<_CMP_EQ_OQ>(a, b);
    let and = |a, b| _mm256_and_ps(a, b);
    let or = |a, b| _mm256_or_ps(a, b);
    let not = |a| _mm256_xor_ps(a, _mm256_castsi256_ps(_mm256_set1_epi32(-1)));
    // snap_to_edges
    let ulps = _mm256_mul_ps(
        splat(8.0 * f32::EPSILON),
        _mm256_andnot_ps(splat(-0.0), v_in),
    );
    let to_pos = and(gt(v_in, edge_pos), le(v_in, _mm256_add_ps(edge_pos, ulps)));
    let to_neg = and(lt(v_in, edge_neg), ge(v_in, _mm256_sub_ps(edge_neg, ulps)));
    let v = select(to_pos, edge_pos, select(to_neg, edge_neg, v_in));
    let beyond = or(gt(v, edge_pos), lt(v, edge_neg));
    let x = _mm256_mul_ps(_mm256_sub_ps(v, splat(axis.theta_dot_min)), splat(inv_step));
    let off = not(and(ge(x, zero), le(x, splat((nd - 1) as f32))));
    // The cell that holds v: Axis::cell (max_ps gives its second operand, 0, for NaN).
    let last_cell = _mm256_set1_epi32((nd - 2) as i32);
    let clamped = _mm256_min_ps(_mm256_max_ps(x, zero), splat((nd - 2) as f32));
    let j0 = _mm256_min_epu32(_mm256_cvttps_epi32(clamped), last_cell);
    let one = _mm256_set1_epi32(1);
    let coord = |j: __m256i| {
        _mm256_add_ps(
            splat(axis.theta_dot_min),
            _mm256_mul_ps(_mm256_cvtepi32_ps(j), splat(axis.theta_dot_step)),
        )
    };
    let (a0, b0) = (coord(j0), coord(_mm256_add_epi32(j0, one)));
    let down = and(
        _mm256_castsi256_ps(_mm256_cmpgt_epi32(j0, _mm256_setzero_si256())),
        lt(v, a0),
    );
    let room = _mm256_castsi256_ps(_mm256_cmpgt_epi32(
        _mm256_set1_epi32(nd as i32),
        _mm256_add_epi32(j0, _mm256_set1_epi32(2)),
    ));
    let up = _mm256_andnot_ps(down, and(room, gt(v, b0)));
    let j = _mm256_add_epi32(
        j0,
        _mm256_sub_epi32(
            _mm256_and_si256(_mm256_castps_si256(up), one),
            _mm256_and_si256(_mm256_castps_si256(down), one),
        ),
    );
    let below = coord(_mm256_sub_epi32(j0, one));
    let above = coord(_mm256_add_epi32(j0, _mm256_set1_epi32(2)));
    let mut va = select(down, below, select(up, b0, a0));
    let mut vb = select(down, a0, select(up, above, b0));
    // SAFETY: 0 <= j <= nd − 2 (j0 <= nd − 2, and `up` needs j0 + 2 < nd), so rows j and
    // j + 1 lie in the column.
    let (mut value_a, mut value_b) = unsafe {
        (
            _mm256_i32gather_ps::<4>(column, j),
            _mm256_i32gather_ps::<4>(column.add(1), j),
        )
    };
    let (node_a, node_b) = (va, vb);
    let positive = ge(v, zero);
    let negative = not(positive);
    let zero_a = and(positive, lt(va, zero));
    va = select(zero_a, zero, va);
    value_a = select(zero_a, splat(rim.zero_value), value_a);
    let edge_b = and(positive, gt(vb, edge_pos));
    vb = select(edge_b, edge_pos, vb);
    value_b = select(edge_b, splat(rim.edge_pos_value), value_b);
    let crease = splat(rim.crease);
    let crease_value = splat(rim.crease_value);
    let in_cell = and(positive, and(gt(crease, va), lt(crease, vb)));
    let crease_b = and(in_cell, lt(v, crease));
    let crease_a = _mm256_andnot_ps(crease_b, in_cell);
    vb = select(crease_b, crease, vb);
    value_b = select(crease_b, crease_value, value_b);
    va = select(crease_a, crease, va);
    value_a = select(crease_a, crease_value, value_a);
    let zero_b = and(negative, ge(vb, zero));
    vb = select(zero_b, zero, vb);
    value_b = select(zero_b, splat(rim.zero_value), value_b);
    let edge_a = and(negative, lt(va, edge_neg));
    va = select(edge_a, edge_neg, va);
    value_a = select(edge_a, splat(rim.edge_neg_value), value_a);
    let unreachable = or(eq(value_a, inf), eq(value_b, inf));
    let on_nodes = and(eq(va, node_a), eq(vb, node_b));
    let width = _mm256_sub_ps(vb, va);
    let offset = _mm256_sub_ps(v, va);
    let weight = select(
        on_nodes,
        _mm256_mul_ps(offset, splat(inv_step)),
        _mm256_div_ps(offset, width),
    );
    let lerp = _mm256_add_ps(
        value_a,
        _mm256_mul_ps(_mm256_sub_ps(value_b, value_a), weight),
    );
    let value = select(
        or(on_nodes, gt(width, zero)),
        lerp,
        _mm256_max_ps(value_a, value_b),
    );
    select(or(beyond, or(off, unreachable)), inf, value)
}
