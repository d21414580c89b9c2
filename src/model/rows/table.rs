//! The rows laid out for the grid-free planner's inner loops: per stage point, the `a`, `b`,
//! `d` and `c` of every row side by side, padded to a multiple of [`LANES`] with rows that bound
//! nothing, so that the cone at a state is a loop over lanes the compiler can vectorise. The
//! values at `s` are the stage points' `t_i + (t_{i+1} − t_i)·w`, as [`RowProblem::each_row_at`]
//! computes them, so the table's cone and row values are the problem's to the bit.

use super::RowProblem;

/// Rows evaluated side by side.
pub(crate) const LANES: usize = 4;

/// A padding row: `0·s̈ + 0·ṡ² + 0·ṡ − 1 <= 0` holds everywhere and bounds no `s̈`; its relative
/// value is −1, the least any row can have, so it never sets the worst row either.
const PAD: [f64; 4] = [0.0, 0.0, 0.0, -1.0];

/// A problem's rows by stage point, lanes padded ([`RowTable::new`]).
#[derive(Debug)]
pub(crate) struct RowTable<'p> {
    problem: &'p RowProblem,
    /// Rows rounded up to a multiple of [`LANES`].
    width: usize,
    /// Per stage point `i`: `a` of every row, then `b`, `d`, `c`, each `width` long.
    coefficients: Vec<f64>,
    /// Whether the CPU has AVX (the rows four at a time in intrinsics).
    #[cfg(target_arch = "x86_64")]
    avx: bool,
    /// `1 / spacing` where the stage points are equally spaced (to 1e-9 of a spacing).
    equal_spacing: Option<f64>,
    /// This table's number among all tables made, the key of its [`RowTable::remember`]ed values.
    id: u64,
}

/// The `x` interval of one `s`, remembered: `(table id, s as bits, interval)`.
type Remembered = (u64, u64, Option<Option<(f64, f64)>>);

/// Values remembered per thread ([`RowTable::remember`]), the most recent eight.
const REMEMBERED: usize = 8;

thread_local! {
    static MEMORY: std::cell::RefCell<([Remembered; REMEMBERED], usize)> =
        const { std::cell::RefCell::new(([(u64::MAX, 0, None); REMEMBERED], 0)) };
}

/// Tables made so far (each gets the next number).
static TABLES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

impl std::ops::Deref for RowTable<'_> {
    type Target = RowProblem;
    fn deref(&self) -> &RowProblem {
        self.problem
    }
}

/// The rows at one `s`: the two stage points around it and the weight between them.
#[derive(Clone, Copy)]
struct At<'t> {
    left: &'t [f64],
    right: &'t [f64],
    w: f64,
    width: usize,
}

impl<'t> At<'t> {
    /// Coefficient `field` (0 `a`, 1 `b`, 2 `d`, 3 `c`) of row `k`.
    #[inline(always)]
    fn get(&self, field: usize, k: usize) -> f64 {
        let j = field * self.width + k;
        self.left[j] + (self.right[j] - self.left[j]) * self.w
    }

    /// Rows `LANES·group ..` as `[a, b, d, c]`, a lane per row.
    #[inline(always)]
    fn group(&self, group: usize) -> [[f64; LANES]; 4] {
        let mut out = [[0.0; LANES]; 4];
        for (field, values) in out.iter_mut().enumerate() {
            let j = field * self.width + group * LANES;
            let left: [f64; LANES] = self.left[j..j + LANES].try_into().unwrap();
            let right: [f64; LANES] = self.right[j..j + LANES].try_into().unwrap();
            for k in 0..LANES {
                values[k] = left[k] + (right[k] - left[k]) * self.w;
            }
        }
        out
    }
}

impl<'p> RowTable<'p> {
    /// The table of `problem` (as much memory as its rows, once).
    pub(crate) fn new(problem: &'p RowProblem) -> RowTable<'p> {
        let m = problem.rows;
        let width = m.div_ceil(LANES) * LANES;
        let mut coefficients = Vec::with_capacity(problem.stages() * 4 * width);
        for i in 0..problem.stages() {
            for (field, table) in [&problem.a, &problem.b, &problem.d, &problem.c]
                .into_iter()
                .enumerate()
            {
                coefficients.extend_from_slice(&table[i * m..(i + 1) * m]);
                coefficients.extend(std::iter::repeat_n(PAD[field], width - m));
            }
        }
        let stages = &problem.s;
        let spacing = (stages[stages.len() - 1] - stages[0]) / (stages.len() - 1) as f64;
        let equal = stages
            .iter()
            .enumerate()
            .all(|(i, &x)| (x - (stages[0] + i as f64 * spacing)).abs() <= 1e-9 * spacing);
        RowTable {
            problem,
            width,
            coefficients,
            equal_spacing: equal.then_some(1.0 / spacing),
            #[cfg(target_arch = "x86_64")]
            avx: std::arch::is_x86_feature_detected!("avx"),
            id: TABLES.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
        }
    }

    /// `compute()`, the feasible `x` interval at `s`, or the value it gave at the same `s` in
    /// one of this thread's last [`REMEMBERED`] calls (an RK4 step asks at its start, middle
    /// and end, several times each, and the next step starts where it ended).
    pub(crate) fn remember(
        &self,
        s: f64,
        compute: impl FnOnce() -> Option<Option<(f64, f64)>>,
    ) -> Option<Option<(f64, f64)>> {
        let key = s.to_bits();
        let found = MEMORY.with(|memory| {
            let memory = memory.borrow();
            memory
                .0
                .iter()
                .find(|&&(id, bits, _)| id == self.id && bits == key)
                .map(|&(_, _, value)| value)
        });
        if let Some(value) = found {
            return value;
        }
        let value = compute();
        MEMORY.with(|memory| {
            let (slots, next) = &mut *memory.borrow_mut();
            slots[*next] = (self.id, key, value);
            *next = (*next + 1) % REMEMBERED;
        });
        value
    }

    /// The rows at `s` (clamped to the stage points): [`RowProblem::each_row_at`]'s interval
    /// and weight.
    #[inline(always)]
    fn at(&self, s: f64) -> At<'_> {
        let stages = &self.problem.s;
        let n = stages.len();
        let i = self.points_up_to(s).clamp(1, n - 1) - 1;
        let w = ((s - stages[i]) / (stages[i + 1] - stages[i])).clamp(0.0, 1.0);
        let block = 4 * self.width;
        At {
            left: &self.coefficients[i * block..(i + 1) * block],
            right: &self.coefficients[(i + 1) * block..(i + 2) * block],
            w,
            width: self.width,
        }
    }

    /// How many stage points are at or below `s` (`partition_point`): on equally spaced stage
    /// points from a guess and a walk to the exact count, else by bisection.
    #[inline(always)]
    fn points_up_to(&self, s: f64) -> usize {
        let stages = &self.problem.s;
        let n = stages.len();
        let Some(per_unit) = self.equal_spacing else {
            return stages.partition_point(|&x| x <= s);
        };
        let guess = (s - stages[0]) * per_unit;
        if guess.is_nan() || guess < 0.0 {
            return stages.partition_point(|&x| x <= s);
        }
        let mut count = (guess as usize).saturating_add(1).min(n);
        while count < n && stages[count] <= s {
            count += 1;
        }
        while count > 0 && stages[count - 1] > s {
            count -= 1;
        }
        count
    }

    /// The stage interval `i` (from stage point `i` to `i + 1`) that holds `s`; at a stage
    /// point the one before it where `before`, else the one after.
    pub(crate) fn interval_of(&self, s: f64, before: bool) -> usize {
        let n = self.problem.s.len();
        let count = self.points_up_to(s);
        let at_point = count > 0 && self.problem.s[count - 1] == s;
        let count = if before && at_point { count - 1 } else { count };
        count.clamp(1, n - 1) - 1
    }

    /// `ds̈/ds` at `(s, ṡ)` along the arc that follows the edge of row `k` (`s̈` its bound,
    /// `a s̈ + b ṡ² + d ṡ + c = 0` along it), the row's coefficients on stage interval `i`: `d/ds`
    /// of the row is `a' s̈ + b' ṡ² + d' ṡ + c' + a s̈' + (2 b + d / ṡ) s̈ = 0` (`dṡ²/ds = 2 s̈`,
    /// each coefficient linear in `s` on the interval); infinite at rest where `d s̈ ≠ 0`.
    pub(crate) fn edge_slope(&self, k: usize, i: usize, s: f64, sdot: f64) -> f64 {
        let stages = &self.problem.s;
        let span = stages[i + 1] - stages[i];
        let w = (s - stages[i]) / span;
        let block = 4 * self.width;
        let (left, right) = (
            &self.coefficients[i * block..(i + 1) * block],
            &self.coefficients[(i + 1) * block..(i + 2) * block],
        );
        let [(a, da), (b, db), (d, dd), (c, dc)] = [0, 1, 2, 3].map(|field| {
            let j = field * self.width + k;
            let rise = right[j] - left[j];
            (left[j] + rise * w, rise / span)
        });
        let sddot = -((b * sdot + d) * sdot + c) / a;
        let along = da * sddot + (db * sdot + dd) * sdot + dc;
        let damping = match d * sddot {
            0.0 => 0.0,
            v if sdot > 0.0 => v / sdot,
            v => v.signum() * f64::INFINITY,
        };
        -(along + 2.0 * b * sddot + damping) / a
    }

    /// Calls `f` with each row `[a, b, d, c]` at `s`, as [`RowProblem::each_row_at`] does;
    /// stops where `f` returns false.
    pub(crate) fn each_row_at(&self, s: f64, mut f: impl FnMut([f64; 4]) -> bool) {
        let at = self.at(s);
        for k in 0..self.problem.rows {
            if !f([at.get(0, k), at.get(1, k), at.get(2, k), at.get(3, k)]) {
                return;
            }
        }
    }

    /// [`RowProblem::bounds`]: `[L, U]` of `s̈` at `(s, ṡ)`, None where it is empty or
    /// unbounded; the same values, the rows [`LANES`] at a time.
    pub(crate) fn bounds(&self, s: f64, sdot: f64) -> Option<(f64, f64)> {
        let at = self.at(s);
        #[cfg(target_arch = "x86_64")]
        let (lower, upper, empty) = if self.avx {
            // SAFETY: the CPU has AVX (checked in `new`).
            unsafe { avx::bounds(&at, sdot) }
        } else {
            bounds_lanes(&at, sdot)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let (lower, upper, empty) = bounds_lanes(&at, sdot);
        (!empty && lower <= upper && lower.is_finite() && upper.is_finite())
            .then_some((lower, upper))
    }

    /// The row that sets `U` (`upper`) or `L` at `(s, ṡ)`, the first of those that give the same
    /// bound, None where no row bounds that side: [`edge_row_lanes`].
    pub(crate) fn edge_row(&self, s: f64, sdot: f64, upper: bool) -> Option<usize> {
        edge_row_lanes(&self.at(s), sdot, upper)
    }

    /// [`RowProblem::worst_row`]: the largest relative row value at `(s, ṡ, s̈)`; the same
    /// value, the rows [`LANES`] at a time.
    pub(crate) fn worst_row(&self, s: f64, sdot: f64, sddot: f64) -> f64 {
        let at = self.at(s);
        #[cfg(target_arch = "x86_64")]
        if self.avx {
            // SAFETY: the CPU has AVX (checked in `new`).
            return unsafe { avx::worst_row(&at, sdot, sddot) };
        }
        worst_row_lanes(&at, sdot, sddot)
    }
}

/// The cone's `(L, U, empty)` from the rows at `at`, [`LANES`] rows at a time.
fn bounds_lanes(at: &At, sdot: f64) -> (f64, f64, bool) {
    let mut upper = [f64::INFINITY; LANES];
    let mut lower = [f64::NEG_INFINITY; LANES];
    let mut empty = [false; LANES];
    for group in 0..at.width / LANES {
        let [a, b, d, c] = at.group(group);
        for lane in 0..LANES {
            let a = a[lane];
            let rest = (b[lane] * sdot + d[lane]) * sdot + c[lane];
            let bound = -rest / a;
            upper[lane] = if a > 0.0 && bound < upper[lane] {
                bound
            } else {
                upper[lane]
            };
            lower[lane] = if a < 0.0 && bound > lower[lane] {
                bound
            } else {
                lower[lane]
            };
            empty[lane] |= a == 0.0 && rest > 0.0;
        }
    }
    (
        lower.into_iter().fold(f64::NEG_INFINITY, f64::max),
        upper.into_iter().fold(f64::INFINITY, f64::min),
        empty.into_iter().any(|e| e),
    )
}

/// The row that sets `U` (`upper`: the least bound of the rows with `a > 0`) or `L` (the greatest
/// of those with `a < 0`) at `at`, the first such row where several give the same bound, as a
/// scan of the rows in order finds it; [`LANES`] rows at a time.
fn edge_row_lanes(at: &At, sdot: f64, upper: bool) -> Option<usize> {
    // Per lane the best `±bound` so far and its row (a strict improvement keeps the first).
    let mut best = [f64::INFINITY; LANES];
    let mut row = [usize::MAX; LANES];
    for group in 0..at.width / LANES {
        let [a, b, d, c] = at.group(group);
        for lane in 0..LANES {
            let a = a[lane];
            let bound = -((b[lane] * sdot + d[lane]) * sdot + c[lane]) / a;
            let (wanted, value) = if upper {
                (a > 0.0, bound)
            } else {
                (a < 0.0, -bound)
            };
            if wanted && value < best[lane] {
                (best[lane], row[lane]) = (value, group * LANES + lane);
            }
        }
    }
    let mut found: Option<(f64, usize)> = None;
    for lane in 0..LANES {
        if row[lane] == usize::MAX {
            continue;
        }
        found = match found {
            Some((v, k)) if v < best[lane] || (v == best[lane] && k < row[lane]) => Some((v, k)),
            _ => Some((best[lane], row[lane])),
        };
    }
    found.map(|(_, k)| k)
}

/// The largest relative row value at `at`, [`LANES`] rows at a time.
fn worst_row_lanes(at: &At, sdot: f64, sddot: f64) -> f64 {
    let mut worst = [f64::NEG_INFINITY; LANES];
    for group in 0..at.width / LANES {
        let [a, b, d, c] = at.group(group);
        for lane in 0..LANES {
            let (a, b, d, c) = (a[lane], b[lane], d[lane], c[lane]);
            let value = a * sddot + (b * sdot + d) * sdot + c;
            let scale = (a * sddot).abs() + (b * sdot * sdot).abs() + (d * sdot).abs() + c.abs();
            let relative = if scale > 0.0 { value / scale } else { 0.0 };
            worst[lane] = if relative > worst[lane] {
                relative
            } else {
                worst[lane]
            };
        }
    }
    worst.into_iter().fold(f64::NEG_INFINITY, f64::max)
}

/// [`bounds_lanes`] and [`worst_row_lanes`] in AVX intrinsics: the same operations in the same
/// order, a select (`blendv`) for every branch.
#[cfg(target_arch = "x86_64")]
mod avx {
    use super::{At, LANES};
    use std::arch::x86_64::*;

    /// Field `field` (< 4) of rows `LANES·group ..` (group < width / LANES) at `at`:
    /// `left + (right − left)·w`. The caller has checked [`fits`].
    #[inline(always)]
    fn load(at: &At, field: usize, group: usize, w: __m256d) -> __m256d {
        let j = field * at.width + group * LANES;
        debug_assert!(fits(at) && field < 4 && group < at.width / LANES);
        // SAFETY: j + LANES <= 3·width + width, and both slices hold 4·width f64 (`fits`).
        unsafe {
            let l = _mm256_loadu_pd(at.left.as_ptr().add(j));
            let r = _mm256_loadu_pd(at.right.as_ptr().add(j));
            _mm256_add_pd(l, _mm256_mul_pd(_mm256_sub_pd(r, l), w))
        }
    }

    /// `[a, b, d, c]` of rows `LANES·group ..` at `at` (see [`load`]). Written out, not by a
    /// closure: a closure does not take its caller's `target_feature`, and the intrinsics would
    /// then be calls (8× slower).
    #[inline(always)]
    fn fields(at: &At, group: usize, w: __m256d) -> [__m256d; 4] {
        [
            load(at, 0, group, w),
            load(at, 1, group, w),
            load(at, 2, group, w),
            load(at, 3, group, w),
        ]
    }

    /// Whether both stage points at `at` hold the four fields of `width` rows.
    fn fits(at: &At) -> bool {
        at.left.len() >= 4 * at.width && at.right.len() >= 4 * at.width
    }

    fn lanes(v: __m256d) -> [f64; LANES] {
        let mut out = [0.0; LANES];
        // SAFETY: `out` holds LANES = 4 f64.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), v) };
        out
    }

    /// See [`super::bounds_lanes`].
    #[target_feature(enable = "avx")]
    pub(super) fn bounds(at: &At, sdot: f64) -> (f64, f64, bool) {
        assert!(fits(at));
        let (w, v) = (_mm256_set1_pd(at.w), _mm256_set1_pd(sdot));
        let zero = _mm256_setzero_pd();
        let sign = _mm256_set1_pd(-0.0);
        let mut upper = _mm256_set1_pd(f64::INFINITY);
        let mut lower = _mm256_set1_pd(f64::NEG_INFINITY);
        let mut empty = zero;
        for group in 0..at.width / LANES {
            let [a, b, d, c] = fields(at, group, w);
            let rest = _mm256_add_pd(_mm256_mul_pd(_mm256_add_pd(_mm256_mul_pd(b, v), d), v), c);
            let bound = _mm256_div_pd(_mm256_xor_pd(rest, sign), a);
            let up = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_GT_OQ>(a, zero),
                _mm256_cmp_pd::<_CMP_LT_OQ>(bound, upper),
            );
            upper = _mm256_blendv_pd(upper, bound, up);
            let low = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_LT_OQ>(a, zero),
                _mm256_cmp_pd::<_CMP_GT_OQ>(bound, lower),
            );
            lower = _mm256_blendv_pd(lower, bound, low);
            let fails = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_EQ_OQ>(a, zero),
                _mm256_cmp_pd::<_CMP_GT_OQ>(rest, zero),
            );
            empty = _mm256_or_pd(empty, fails);
        }
        (
            lanes(lower).into_iter().fold(f64::NEG_INFINITY, f64::max),
            lanes(upper).into_iter().fold(f64::INFINITY, f64::min),
            _mm256_movemask_pd(empty) != 0,
        )
    }

    /// See [`super::worst_row_lanes`].
    #[target_feature(enable = "avx")]
    pub(super) fn worst_row(at: &At, sdot: f64, sddot: f64) -> f64 {
        assert!(fits(at));
        let (w, v, u) = (
            _mm256_set1_pd(at.w),
            _mm256_set1_pd(sdot),
            _mm256_set1_pd(sddot),
        );
        let zero = _mm256_setzero_pd();
        let sign = _mm256_set1_pd(-0.0);
        let abs = |x: __m256d| _mm256_andnot_pd(sign, x);
        let mut worst = _mm256_set1_pd(f64::NEG_INFINITY);
        for group in 0..at.width / LANES {
            let [a, b, d, c] = fields(at, group, w);
            let au = _mm256_mul_pd(a, u);
            let bv = _mm256_mul_pd(b, v);
            let value = _mm256_add_pd(_mm256_add_pd(au, _mm256_mul_pd(_mm256_add_pd(bv, d), v)), c);
            let scale = _mm256_add_pd(
                _mm256_add_pd(
                    _mm256_add_pd(abs(au), abs(_mm256_mul_pd(bv, v))),
                    abs(_mm256_mul_pd(d, v)),
                ),
                abs(c),
            );
            let positive = _mm256_cmp_pd::<_CMP_GT_OQ>(scale, zero);
            let relative = _mm256_and_pd(positive, _mm256_div_pd(value, scale));
            let better = _mm256_cmp_pd::<_CMP_GT_OQ>(relative, worst);
            worst = _mm256_blendv_pd(worst, relative, better);
        }
        lanes(worst).into_iter().fold(f64::NEG_INFINITY, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::rows::{Array, Arrays};
    use rand::{Rng, SeedableRng};

    /// A problem of `m` random rows at 7 stage points, some rows with `a = 0` and some with a
    /// `d·ṡ` term, started at rest where the cone holds.
    fn random_problem(rng: &mut rand::rngs::StdRng, m: usize) -> Option<RowProblem> {
        let n = 7;
        // Equally spaced stage points (found by a guess) or not (by bisection).
        let jitter = if rng.random_bool(0.5) { 0.3 } else { 0.0 };
        let s: Vec<f64> = (0..n)
            .map(|i| {
                let inner = i > 0 && i < n - 1;
                (i as f64
                    + if inner {
                        rng.random_range(-jitter..=jitter)
                    } else {
                        0.0
                    })
                    / (n - 1) as f64
            })
            .collect();
        let mut field = |zero_some: bool| {
            let data = (0..n * m)
                .map(|k| {
                    if zero_some && k % m % 3 == 2 {
                        0.0
                    } else {
                        rng.random_range(-2.0..2.0)
                    }
                })
                .collect();
            Array {
                shape: vec![n, m],
                data,
            }
        };
        let (a, b, d) = (field(true), field(false), field(true));
        let c = Array {
            shape: vec![n, m],
            data: (0..n * m).map(|_| rng.random_range(-3.0..-0.5)).collect(),
        };
        RowProblem::new(
            Arrays {
                s: Array::vector(s),
                a,
                b,
                c,
                d: Some(d),
                start: Array::vector(vec![0.0, 0.0]),
                goal: Array::vector(vec![1.0, 0.0, 0.0]),
                sdot_range: Array::vector(vec![0.0, 2.0]),
                grid: None,
            },
            "random",
        )
        .ok()
    }

    /// The table's cone and worst row are the problem's to the bit, by every kernel this CPU
    /// has, at random states (inside and outside the cone, at the stage points and between).
    #[test]
    fn the_table_gives_the_problems_cone_and_rows_to_the_bit() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut compared = 0;
        for m in [1, 3, 4, 5, 8, 13] {
            for _ in 0..20 {
                let Some(problem) = random_problem(&mut rng, m) else {
                    continue;
                };
                let table = RowTable::new(&problem);
                for k in 0..200 {
                    let s = if k % 10 == 0 {
                        problem.s[k % problem.stages()]
                    } else {
                        rng.random_range(-0.1..1.1)
                    };
                    let (sdot, sddot) = (rng.random_range(0.0..2.0), rng.random_range(-3.0..3.0));
                    let at = table.at(s);
                    let expected = problem.bounds(s, sdot);
                    let worst = problem.worst_row(s, sdot, sddot);
                    let kernel = |(lower, upper, empty): (f64, f64, bool)| {
                        (!empty && lower <= upper && lower.is_finite() && upper.is_finite())
                            .then_some((lower, upper))
                    };
                    assert_eq!(kernel(bounds_lanes(&at, sdot)), expected);
                    assert_eq!(table.bounds(s, sdot), expected);
                    assert_eq!(worst_row_lanes(&at, sdot, sddot).to_bits(), worst.to_bits());
                    // The binding rows, against a scan of the problem's rows in order.
                    for upper in [true, false] {
                        let mut scan: (f64, Option<usize>) = (f64::INFINITY, None);
                        for (k, [a, b, d, c]) in problem.rows_at(s).into_iter().enumerate() {
                            let bound = -((b * sdot + d) * sdot + c) / a;
                            let value = if upper { bound } else { -bound };
                            if (if upper { a > 0.0 } else { a < 0.0 }) && value < scan.0 {
                                scan = (value, Some(k));
                            }
                        }
                        assert_eq!(table.edge_row(s, sdot, upper), scan.1);
                    }
                    assert_eq!(table.worst_row(s, sdot, sddot).to_bits(), worst.to_bits());
                    #[cfg(target_arch = "x86_64")]
                    if std::arch::is_x86_feature_detected!("avx") {
                        // SAFETY: the CPU has AVX (checked just above).
                        assert_eq!(kernel(unsafe { avx::bounds(&at, sdot) }), expected);
                        let avx = unsafe { avx::worst_row(&at, sdot, sddot) };
                        assert_eq!(avx.to_bits(), worst.to_bits());
                    }
                    compared += 1;
                }
            }
        }
        assert!(compared > 10_000, "{compared}");
    }
}
