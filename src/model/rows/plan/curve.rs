//! The maximum velocity curve of a problem of rows: where the cone at `(s, x = ṡ²)` closes, in
//! closed form where the rows are linear in `x` (no `d·ṡ` term), else by search.

use super::super::table::RowTable;
use super::super::{RowProblem, MAX_ROWS};
use rayon::prelude::*;

impl RowTable<'_> {
    /// [`RowProblem::limit_x`].
    pub(crate) fn limit_x(&self, s: f64) -> Option<f64> {
        let top = self.sdot_range[1].max(0.0).powi(2);
        if self.bounds_x(s, top).is_some() {
            return Some(top);
        }
        self.bounds_x(s, 0.0)?;
        self.limit_below(s, top)
    }

    /// How far inside the cone `(s, x)` is: the least of `U − L` and every `a = 0` row's slack
    /// (negative outside; the maximum velocity curve is where it crosses zero), or None where
    /// a side of the cone is unbounded.
    fn margin(&self, s: f64, x: f64) -> Option<f64> {
        let sdot = x.max(0.0).sqrt();
        let (mut lower, mut upper, mut slack) = (f64::NEG_INFINITY, f64::INFINITY, f64::INFINITY);
        self.each_row_at(s, |[a, b, d, c]| {
            let rest = (b * sdot + d) * sdot + c;
            if a > 0.0 {
                upper = upper.min(-rest / a);
            } else if a < 0.0 {
                lower = lower.max(-rest / a);
            } else {
                slack = slack.min(-rest);
            }
            true
        });
        (lower.is_finite() && upper.is_finite()).then_some((upper - lower).min(slack))
    }

    /// The maximum velocity curve below an infeasible `x` at `s`: bracketed from `x` down
    /// (the state is most often just above it), then narrowed by regula falsi on
    /// [`RowTable::margin`] (the Illinois rule), bisection where the margin is undefined.
    pub(super) fn limit_below(&self, s: f64, x: f64) -> Option<f64> {
        if let Some(interval) = self.remember(s, || self.interval_x(s)) {
            let (lo, hi) = interval?;
            if x < lo {
                return None;
            }
            // The closed form's edge, nudged down by rounding's width until the cone test
            // (which divides where the closed form multiplies) agrees that it is inside.
            let mut edge = hi.min(x);
            for _ in 0..8 {
                if edge < lo {
                    break;
                }
                if self.bounds_x(s, edge).is_some() {
                    return Some(edge);
                }
                edge -= 4.0 * f64::EPSILON * (1.0 + edge.abs());
            }
        }
        self.limit_below_by_search(s, x)
    }

    /// The feasible `x = ṡ²` at `s` in closed form, where no row there has a `d·ṡ` term: then
    /// every row is linear in `x`, an `a = 0` row bounds `x` by itself and each pair of rows
    /// bounding `s̈` from below and above bounds it where they cross, so the feasible `x` is one
    /// interval. `Some(None)`: it is empty; None: a row has a `d·ṡ` term (not linear in `x`).
    fn interval_x(&self, s: f64) -> Option<Option<(f64, f64)>> {
        let mut linear = true;
        // `(b/a, c/a)` of the rows bounding s̈ from below and from above (at most MAX_ROWS).
        let (mut lower, mut upper) = ([(0.0, 0.0); MAX_ROWS], [(0.0, 0.0); MAX_ROWS]);
        let (mut n_lower, mut n_upper) = (0, 0);
        let (mut lo, mut hi) = (0.0f64, self.sdot_range[1].max(0.0).powi(2));
        let bound = |p: f64, q: f64, lo: &mut f64, hi: &mut f64| {
            // p·x + q <= 0.
            if p > 0.0 {
                *hi = hi.min(-q / p);
            } else if p < 0.0 {
                *lo = lo.max(-q / p);
            } else if q > 0.0 {
                *hi = f64::NEG_INFINITY;
            }
        };
        self.each_row_at(s, |[a, b, d, c]| {
            if d != 0.0 {
                linear = false;
                return false;
            }
            if a > 0.0 {
                upper[n_upper] = (b / a, c / a);
                n_upper += 1;
            } else if a < 0.0 {
                lower[n_lower] = (b / a, c / a);
                n_lower += 1;
            } else {
                bound(b, c, &mut lo, &mut hi);
            }
            true
        });
        if !linear {
            return None;
        }
        if n_lower == 0 || n_upper == 0 {
            return Some(None);
        }
        // s̈ >= -(b_i x + c_i)/a_i and s̈ <= -(b_j x + c_j)/a_j meet where
        // (b_j/a_j − b_i/a_i)·x + (c_j/a_j − c_i/a_i) <= 0.
        for &(bi, ci) in &lower[..n_lower] {
            for &(bj, cj) in &upper[..n_upper] {
                bound(bj - bi, cj - ci, &mut lo, &mut hi);
            }
        }
        Some((lo <= hi).then_some((lo, hi)))
    }

    /// [`RowProblem::limit_below`] by search, for rows with a `d·ṡ` term.
    fn limit_below_by_search(&self, s: f64, x: f64) -> Option<f64> {
        let mut hi = x;
        let mut gap = 1e-9 * (1.0 + x);
        let mut lo = loop {
            let below = hi - gap;
            if below <= 0.0 {
                self.bounds_x(s, 0.0)?;
                break 0.0;
            }
            if self.bounds_x(s, below).is_some() {
                break below;
            }
            hi = below;
            gap *= 16.0;
        };
        let (mut g_lo, mut g_hi) = (self.margin(s, lo), self.margin(s, hi));
        let mut side = 0i32;
        for _ in 0..60 {
            if hi - lo <= 1e-14 * (1.0 + hi) {
                break;
            }
            let mid = match (g_lo, g_hi) {
                (Some(a), Some(b)) if a > 0.0 && b < 0.0 => (lo + (hi - lo) * a / (a - b))
                    .clamp(lo + 0.01 * (hi - lo), hi - 0.01 * (hi - lo)),
                _ => 0.5 * (lo + hi),
            };
            if mid <= lo || mid >= hi {
                break;
            }
            // The margin's sign is the cone's test where it is defined.
            let g = self.margin(s, mid);
            let inside = match g {
                Some(g) => g >= 0.0,
                None => self.bounds_x(s, mid).is_some(),
            };
            if inside {
                lo = mid;
                g_lo = g;
                if side == 1 {
                    g_hi = g_hi.map(|g| g / 2.0);
                }
                side = 1;
            } else {
                hi = mid;
                g_hi = g;
                if side == -1 {
                    g_lo = g_lo.map(|g| g / 2.0);
                }
                side = -1;
            }
        }
        Some(lo)
    }
}

impl RowProblem {
    /// The maximum velocity curve in `x = ṡ²` at `s`: the greatest `x` up to the ṡ axis' top
    /// whose cone is not empty (None where rest itself is infeasible).
    pub fn limit_x(&self, s: f64) -> Option<f64> {
        RowTable::new(self).limit_x(s)
    }
}

/// The maximum velocity curve (`ṡ`, capped at the ṡ axis' top; 0 where rest is outside the
/// cone) at `count` equal steps over the problem's stage points, for figures: `(s, ṡ)`.
pub fn limit_curve(problem: &RowProblem, count: usize) -> Vec<(f64, f64)> {
    let (s0, s1) = (problem.s[0], problem.s[problem.stages() - 1]);
    let table = RowTable::new(problem);
    (0..=count)
        .into_par_iter()
        .map(|k| {
            let s = s0 + (s1 - s0) * k as f64 / count as f64;
            (s, table.limit_x(s).unwrap_or(0.0).sqrt())
        })
        .collect()
}
