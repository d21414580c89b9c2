//! Richardson extrapolation of a cost field from two nested grids.
//!
//! The march's error is first order in the cell size: V_h ≈ V + C h. A grid of `(N + 1)/2` nodes
//! per axis over the same ranges has cells twice as large and shares every other node of the fine
//! grid, so `2 V_h − V_2h` cancels the first-order term there. At the other fine nodes the
//! correction `V_h − V_2h` is interpolated bilinearly from the surrounding shared nodes.
//!
//! The rule for where the combination is trusted ([`trusted`]): every shared node the correction
//! is taken from has both values finite (so no cell straddling the reachable set's edge, where
//! one grid reaches a state the other does not), and its correction is at most
//! [`MAX_CORRECTION`] of the fine value plus a microsecond (near the crease of V and at the
//! goal's edge, where V has a kink or a jump the first-order model does not describe, the two
//! grids can differ by more; there the fine value stands). Everywhere else the fine grid's value
//! is kept. V(start) is combined only where a third grid confirms first order
//! ([`combine_value`]).

use crate::solver::grid::Grid;

/// The largest trusted correction, as a fraction of the fine value.
pub const MAX_CORRECTION: f64 = 0.05;

/// The grid with `(N + 1)/2` nodes along each axis over the same ranges, for odd `N`.
pub fn coarse_size(size: [usize; 2]) -> Option<[usize; 2]> {
    (size[0] % 2 == 1 && size[1] % 2 == 1 && size[0] >= 5 && size[1] >= 5)
        .then(|| [size[0].div_ceil(2), size[1].div_ceil(2)])
}

/// `2 V_h − V_2h` where trusted (at shared nodes; bilinear corrections elsewhere), else `V_h`;
/// both fields column-major. Returns the field and the number of nodes extrapolated.
pub fn combine(
    fine_grid: &Grid,
    fine: &[f32],
    coarse_grid: &Grid,
    coarse: &[f32],
) -> (Vec<f32>, usize) {
    let (nd, cnd) = (fine_grid.nd(), coarse_grid.nd());
    // The trusted correction at shared node (ci, cj), or None.
    let correction = |ci: usize, cj: usize| -> Option<f64> {
        let vh = fine[2 * ci * nd + 2 * cj] as f64;
        let v2h = coarse[ci * cnd + cj] as f64;
        let c = vh - v2h;
        trusted(vh, v2h).then_some(c)
    };
    let mut out = fine.to_vec();
    let mut combined = 0;
    for i in 0..fine_grid.nt() {
        let (ci, fi) = (i / 2, (i % 2) as f64 * 0.5);
        for j in 0..nd {
            let k = i * nd + j;
            if !fine[k].is_finite() {
                continue;
            }
            let (cj, fj) = (j / 2, (j % 2) as f64 * 0.5);
            // The shared corners with a nonzero weight.
            let mut sum = 0.0;
            let mut trusted = true;
            for (di, wi) in [(0, 1.0 - fi), (1, fi)] {
                for (dj, wj) in [(0, 1.0 - fj), (1, fj)] {
                    let w = wi * wj;
                    if w == 0.0 {
                        continue;
                    }
                    match correction(ci + di, cj + dj) {
                        Some(c) => sum += w * c,
                        None => trusted = false,
                    }
                }
            }
            if trusted {
                out[k] = (fine[k] as f64 + sum) as f32;
                combined += 1;
            }
        }
    }
    (out, combined)
}

/// `2 V_h − V_2h` of two values at the start, where both exist and the correction is trusted
/// (the rule of [`combine`]); else the fine value.
///
/// With the value on a third grid, of cells four times as large (`quarter`), the combination is
/// made only where the three show first order: the ratio of successive differences
/// `(V_4h − V_2h) / (V_2h − V_h)` within [`ORDER_RATIO`] (2 for an error that halves with the
/// cell), or both differences below a microsecond.
pub fn combine_value(
    fine: Option<f64>,
    coarse: Option<f64>,
    quarter: Option<Option<f64>>,
) -> Option<f64> {
    match (fine, coarse) {
        (Some(vh), Some(v2h)) if trusted(vh, v2h) && first_order(vh, v2h, quarter) => {
            Some(2.0 * vh - v2h)
        }
        (vh, _) => vh,
    }
}

/// The ratio of successive differences accepted as first order.
pub const ORDER_RATIO: [f64; 2] = [1.5, 3.0];

/// Whether three values show a first-order error (true without a third value).
fn first_order(vh: f64, v2h: f64, quarter: Option<Option<f64>>) -> bool {
    match quarter {
        None => true,
        Some(None) => false,
        Some(Some(v4h)) => {
            let (d1, d2) = (v2h - vh, v4h - v2h);
            (d1.abs() < 1e-6 && d2.abs() < 1e-6)
                || (d1 != 0.0 && (ORDER_RATIO[0]..=ORDER_RATIO[1]).contains(&(d2 / d1)))
        }
    }
}

/// Whether `2 V_h − V_2h` is trusted at a node: both finite and the correction at most
/// [`MAX_CORRECTION`] of the fine value plus 1 µs.
pub fn trusted(vh: f64, v2h: f64) -> bool {
    let c = vh - v2h;
    vh.is_finite() && v2h.is_finite() && c.abs() <= MAX_CORRECTION * vh.abs() + 1e-6
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A field with an exactly first-order error is recovered exactly at every node.
    #[test]
    fn a_first_order_error_cancels() {
        let grid = |[nt, nd]: [usize; 2]| Grid {
            theta: crate::solver::grid::Axis {
                min: 0.0,
                max: 1.5,
                n: nt,
            },
            theta_dot: crate::solver::grid::Axis {
                min: -20.0,
                max: 20.0,
                n: nd,
            },
        };
        let fine_grid = grid([9, 7]);
        let coarse_grid = grid(coarse_size([9, 7]).unwrap());
        let exact = |g: &Grid, i: usize, j: usize| {
            let (x, y) = (g.theta.coord(i), g.theta_dot.coord(j));
            1.0 + x * x + 0.1 * y
        };
        // V_h = V + C(θ, θ̇) h with C linear: the bilinear correction is then exact too.
        let field = |g: &Grid, h: f64| -> Vec<f32> {
            let mut v = Vec::new();
            for i in 0..g.nt() {
                for j in 0..g.nd() {
                    let c = 1.0 + 0.5 * g.theta.coord(i) + 0.02 * g.theta_dot.coord(j);
                    v.push((exact(g, i, j) + c * h) as f32);
                }
            }
            v
        };
        let h = 0.01;
        let (out, n) = combine(
            &fine_grid,
            &field(&fine_grid, h),
            &coarse_grid,
            &field(&coarse_grid, 2.0 * h),
        );
        assert_eq!(n, fine_grid.len());
        for i in 0..fine_grid.nt() {
            for j in 0..fine_grid.nd() {
                let e = out[i * fine_grid.nd() + j] as f64 - exact(&fine_grid, i, j);
                assert!(e.abs() < 1e-5, "({i}, {j}): {e}");
            }
        }
        assert_eq!(coarse_size([1024, 1025]), None);
    }
}
