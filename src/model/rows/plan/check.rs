//! The constraint check of a profile, and the samples added until the profile holds the rows
//! between its samples as the check reads them.

use super::{Arc, Profile, ProfileSample, RowProblem, RowTable};

/// The constraint check of a profile: the largest row value, relative to the row's scale,
/// along the profile at `per_step` points in each step, ≤ 0 where every row holds. Between two
/// samples the state is read as cubic Hermites in `s`: ṡ² through the samples' values and slopes
/// `2 s̈`; s̈ through its values and slopes `ds̈/ds` ([`ProfileSample::sddot_slope`]), each slope
/// times the window kept between 0 and three times the rise of s̈ across it (Fritsch and
/// Carlson's monotone condition).
pub fn constraint_check(problem: &RowProblem, profile: &Profile, per_step: usize) -> f64 {
    let table = RowTable::new(problem);
    let problem = &table;
    use rayon::prelude::*;
    let mut worst = profile
        .samples
        .par_windows(2)
        .map(|pair| window_worst(problem, &pair[0], &pair[1], per_step, f64::INFINITY))
        .reduce(|| f64::NEG_INFINITY, f64::max);
    if let Some(last) = profile.samples.last() {
        worst = worst.max(problem.worst_row(last.s, last.sdot, last.sddot));
    }
    worst
}

/// The largest relative row value at `per_step` points of the window from `p` to `q` (from `p`
/// on, `q` excluded), the state there by [`window_state`]; the first one above `stop_above`
/// once one is.
fn window_worst(
    problem: &RowTable,
    p: &ProfileSample,
    q: &ProfileSample,
    per_step: usize,
    stop_above: f64,
) -> f64 {
    let mut worst = f64::NEG_INFINITY;
    for k in 0..per_step {
        worst = worst.max(window_point(problem, p, q, k as f64 / per_step as f64));
        if worst > stop_above {
            break;
        }
    }
    worst
}

/// The largest relative row value at the fraction `w` of the window from `p` to `q`, the state
/// there by [`window_state`].
fn window_point(problem: &RowTable, p: &ProfileSample, q: &ProfileSample, w: f64) -> f64 {
    let (s, x, sddot) = window_state(p, q, w);
    problem.worst_row(s, x.max(0.0).sqrt(), sddot)
}

/// `(s, ṡ², s̈)` at the fraction `w` of the window from `p` to `q` as the check reads it: ṡ² by
/// the cubic Hermite in `s` through the samples' values and slopes `2 s̈`; s̈ by the cubic
/// Hermite through its values and [`sddot_slopes`].
fn window_state(p: &ProfileSample, q: &ProfileSample, w: f64) -> (f64, f64, f64) {
    let h = q.s - p.s;
    let (m0, m1) = sddot_slopes(p, q);
    let [h00, h10, h01, h11] = cubic_hermite(w);
    let x = h00 * p.sdot * p.sdot
        + h10 * 2.0 * p.sddot * h
        + h01 * q.sdot * q.sdot
        + h11 * 2.0 * q.sddot * h;
    let sddot = h00 * p.sddot + h10 * m0 + h01 * q.sddot + h11 * m1;
    (p.s + w * h, x, sddot)
}

/// The cubic Hermite basis at `w`: the weights of the value and the slope at 0, then at 1.
pub(super) fn cubic_hermite(w: f64) -> [f64; 4] {
    let (w2, w3) = (w * w, w * w * w);
    [
        2.0 * w3 - 3.0 * w2 + 1.0,
        w3 - 2.0 * w2 + w,
        -2.0 * w3 + 3.0 * w2,
        w3 - w2,
    ]
}

/// The slopes of `s̈` over the window from `p` to `q` in its fraction `w` (`h ds̈/ds` at each
/// end), each kept between 0 and three times the chord's (the monotone cubic's condition,
/// Fritsch and Carlson 1980), so that where `s̈` bends steeply (a row whose `a` nears 0, or a
/// `d·ṡ` row at rest, where `ds̈/ds` is infinite) the cubic does not overshoot.
fn sddot_slopes(p: &ProfileSample, q: &ProfileSample) -> (f64, f64) {
    let h = q.s - p.s;
    if h <= 0.0 || h.is_nan() {
        return (0.0, 0.0);
    }
    let rise = q.sddot - p.sddot;
    let (lo, hi) = ((3.0 * rise).min(0.0), (3.0 * rise).max(0.0));
    // (A slope that is not a number reads as none: the chord's cubic from 0.)
    let slope = |sample: &ProfileSample| match sample.sddot_slope * h {
        m if m.is_nan() => 0.0,
        m => m.clamp(lo, hi),
    };
    (slope(p), slope(q))
}

/// `ṡ²` at the fraction `w` of the window from `p` to `q` by the quintic Hermite in `s` through
/// the samples' values, slopes `2 s̈` and curvatures `2 ds̈/ds` (the slopes of
/// [`sddot_slopes`]): what the plan's times are integrated over ([`super::times`]).
pub(super) fn window_x_for_time(p: &ProfileSample, q: &ProfileSample, w: f64) -> f64 {
    let h = q.s - p.s;
    let (m0, m1) = sddot_slopes(p, q);
    let (w2, w3) = (w * w, w * w * w);
    let (w4, w5) = (w3 * w, w3 * w2);
    (1.0 - 10.0 * w3 + 15.0 * w4 - 6.0 * w5) * p.sdot * p.sdot
        + (w - 6.0 * w3 + 8.0 * w4 - 3.0 * w5) * 2.0 * p.sddot * h
        + (0.5 * w2 - 1.5 * w3 + 1.5 * w4 - 0.5 * w5) * 2.0 * m0 * h
        + (0.5 * w3 - w4 + 0.5 * w5) * 2.0 * m1 * h
        + (-4.0 * w3 + 7.0 * w4 - 3.0 * w5) * 2.0 * q.sddot * h
        + (10.0 * w3 - 15.0 * w4 + 6.0 * w5) * q.sdot * q.sdot
}

/// Points per window at which [`constraint_check`] is read by the jobs, and the refinement
/// refines to.
pub const CHECK_POINTS: usize = 10;

/// Halvings of a window at most in [`refine_arcs`].
const REFINE_DEPTH: u32 = 24;

/// Halvings of a window near rest (`ṡ²` changing by more than a tenth across it): with a `d·ṡ`
/// row the cone changes as `√s` there (`ṡ ≈ √(2 U s)`), which no cubic `s̈` follows, so the
/// windows next to rest need far smaller steps (a damped arm's first windows held their rows to
/// 4.6e-7 at 24 halvings).
const REST_REFINE_DEPTH: u32 = 52;

/// The largest relative row value [`refine_arcs`] leaves between two samples.
const REFINE_TOLERANCE: f64 = 1e-9;

/// The samples [`refine_arcs`] may end with: this many, or eight times what it was given.
const REFINE_BUDGET: usize = 1 << 16;

/// Samples added inside the windows of the profile (the same arc at both ends) until the plan
/// as the samples give it (ṡ² and s̈ by [`window_state`], as
/// [`constraint_check`] reads it) holds every row there to [`REFINE_TOLERANCE`], the worst
/// window split first, within [`REFINE_BUDGET`] samples. Each added sample is a state on the
/// window's own arc (forward from the left sample on `U`, backward from the right one on `L`,
/// on the maximum velocity curve), so where the cone's edge bends or turns between samples (a
/// row with a small `a`) the samples follow it, and a robot interpolating them stays inside.
pub(super) fn refine_arcs(problem: &RowTable, samples: &mut Vec<ProfileSample>) -> f64 {
    use rayon::prelude::*;
    use std::sync::atomic::AtomicUsize;
    let budget = REFINE_BUDGET.max(8 * samples.len());
    // Where the budget does not run out, every window is split until it holds (or is as deep
    // as it may go) whatever the order, so each window is refined on its own, on every core;
    // where it runs out (a shared count of the samples added says so), the windows are refined
    // again together, the worst of all first.
    let added = AtomicUsize::new(0);
    let room = budget.saturating_sub(samples.len());
    let each: Option<Vec<(Vec<ProfileSample>, f64)>> = samples
        .par_windows(2)
        .map(|pair| refine_worst_first(problem, pair, usize::MAX, Some((&added, room))))
        .collect();
    let (refined, worst) = match each {
        Some(each) => {
            let mut out: Vec<ProfileSample> = Vec::with_capacity(samples.len() + room.min(1 << 20));
            let mut worst = f64::NEG_INFINITY;
            for (window, its_worst) in each {
                out.extend_from_slice(&window[..window.len() - 1]);
                worst = worst.max(its_worst);
            }
            out.extend(samples.last().copied());
            (out, worst)
        }
        None => refine_worst_first(problem, samples, budget, None)
            .expect("refinement without a shared count always ends"),
    };
    *samples = refined;
    match samples.last() {
        Some(last) => worst.max(problem.worst_row(last.s, last.sdot, last.sddot)),
        None => worst,
    }
}

/// The samples with samples added inside their windows, the worst window split first, until
/// every window holds the rows to [`REFINE_TOLERANCE`] or may not be split again, or there are
/// `budget` samples, and the largest relative row value of their windows (the
/// [`constraint_check`] of the windows at [`CHECK_POINTS`], the last sample excluded); None
/// where `shared` (a count of samples added, and how many may be) says that the samples added
/// by all callers exceed what may be. With `shared` the order does not matter (every window is
/// split until it holds), so a window is read only up to its first point over the tolerance.
fn refine_worst_first(
    problem: &RowTable,
    samples: &[ProfileSample],
    budget: usize,
    shared: Option<(&std::sync::atomic::AtomicUsize, usize)>,
) -> Option<(Vec<ProfileSample>, f64)> {
    use std::collections::BinaryHeap;
    /// A window, its reading (whole where it is at most `stop`) and, once split, its halves
    /// (indices into `windows`) and the sample between.
    struct Window {
        p: ProfileSample,
        q: ProfileSample,
        depth: u32,
        worst: f64,
        split: Option<(Vec<usize>, Vec<ProfileSample>)>,
    }
    let stop = if shared.is_some() {
        REFINE_TOLERANCE
    } else {
        f64::INFINITY
    };
    let read = |p: &ProfileSample, q: &ProfileSample, stop: f64| {
        window_worst(problem, p, q, CHECK_POINTS, stop)
    };
    let mut windows: Vec<Window> = Vec::with_capacity(samples.len());
    // Windows over the tolerance, worst first (the bits of a positive f64 order as it does).
    let mut heap = BinaryHeap::new();
    let add = |windows: &mut Vec<Window>, heap: &mut BinaryHeap<(u64, usize)>, p, q, depth| {
        let k = windows.len();
        let worst = read(&p, &q, stop);
        if refinable(&p, &q, depth) && worst > REFINE_TOLERANCE {
            heap.push((worst.to_bits(), k));
        }
        windows.push(Window {
            p,
            q,
            depth,
            worst,
            split: None,
        });
        k
    };
    let roots: Vec<usize> = samples
        .windows(2)
        .map(|pair| add(&mut windows, &mut heap, pair[0], pair[1], 0))
        .collect();
    let mut count = samples.len();
    while let Some((_, k)) = heap.pop() {
        if count >= budget {
            break;
        }
        let (p, q, depth) = (windows[k].p, windows[k].q, windows[k].depth);
        // Refined together, worst first (the budget may run out: the order matters), a window
        // is halved; refined on its own, it is cut into as many pieces as its readings ask for.
        let n = if shared.is_some() {
            pieces(problem, &p, &q).min(1 << max_depth(&p, &q).saturating_sub(depth).min(16))
        } else {
            2
        };
        let Some(inner) = samples_between(problem, &p, &q, n) else {
            continue;
        };
        if let Some((added, most)) = shared {
            let more = inner.len();
            if added.fetch_add(more, std::sync::atomic::Ordering::Relaxed) + more > most {
                return None;
            }
        }
        let below = depth + n.next_power_of_two().trailing_zeros();
        let ends: Vec<ProfileSample> = std::iter::once(p)
            .chain(inner.iter().copied())
            .chain(std::iter::once(q))
            .collect();
        let children = ends
            .windows(2)
            .map(|pair| add(&mut windows, &mut heap, pair[0], pair[1], below))
            .collect();
        count += inner.len();
        windows[k].split = Some((children, inner));
    }
    // The samples in order: each root window's left sample, then what splits it, in order;
    // and the largest reading of the windows left (read again whole where it stopped early).
    fn emit(
        windows: &[Window],
        k: usize,
        out: &mut Vec<ProfileSample>,
        worst: &mut f64,
        read: &dyn Fn(&ProfileSample, &ProfileSample, f64) -> f64,
        stop: f64,
    ) {
        let window = &windows[k];
        match &window.split {
            Some((children, inner)) => {
                for (j, &child) in children.iter().enumerate() {
                    if j > 0 {
                        out.push(inner[j - 1]);
                    }
                    emit(windows, child, out, worst, read, stop);
                }
            }
            None => {
                let whole = if window.worst > stop {
                    read(&window.p, &window.q, f64::INFINITY)
                } else {
                    window.worst
                };
                *worst = worst.max(whole);
            }
        }
    }
    let mut out = Vec::with_capacity(count);
    let mut worst = f64::NEG_INFINITY;
    for &k in &roots {
        out.push(windows[k].p);
        emit(&windows, k, &mut out, &mut worst, &read, stop);
    }
    out.extend(samples.last().copied());
    Some((out, worst))
}

/// Whether [`refine_arcs`] may split the window from `p` to `q` at `depth`.
fn refinable(p: &ProfileSample, q: &ProfileSample, depth: u32) -> bool {
    q.arc == p.arc && depth < max_depth(p, q) && q.s > p.s
}

/// The most halvings of the window from `p` to `q`: [`REST_REFINE_DEPTH`] near rest,
/// [`REFINE_DEPTH`] elsewhere.
fn max_depth(p: &ProfileSample, q: &ProfileSample) -> u32 {
    let (x_p, x_q) = (p.sdot * p.sdot, q.sdot * q.sdot);
    if x_p.min(x_q) < 0.9 * x_p.max(x_q) {
        REST_REFINE_DEPTH
    } else {
        REFINE_DEPTH
    }
}

/// Pieces to cut a window that fails the tolerance into: where its readings rise and fall as
/// the error of a cubic Hermite does (as `16 w²(1 − w)²` times the middle's, within a quarter of
/// it, at the check's points), as many as bring that error under 0.85 of the tolerance (it
/// falls with the fourth power of the length), at most [`MAX_PIECES`]; elsewhere (a bend of
/// `s̈` inside, an error that does not follow the model) two.
fn pieces(problem: &RowTable, p: &ProfileSample, q: &ProfileSample) -> usize {
    let reading: Vec<f64> = (0..CHECK_POINTS)
        .map(|k| window_point(problem, p, q, k as f64 / CHECK_POINTS as f64))
        .collect();
    let middle = reading[CHECK_POINTS / 2];
    let smooth = middle > REFINE_TOLERANCE
        && reading.iter().enumerate().all(|(k, &r)| {
            let w = k as f64 / CHECK_POINTS as f64;
            (r - 16.0 * (w * (1.0 - w)).powi(2) * middle).abs() <= 0.25 * middle
        });
    if !smooth {
        return 2;
    }
    let worst = reading.iter().copied().fold(middle, f64::max);
    ((worst / (0.85 * REFINE_TOLERANCE)).powf(0.25).ceil() as usize).clamp(2, MAX_PIECES)
}

/// Pieces a window is cut into at most at once by [`refine_arcs`].
const MAX_PIECES: usize = 256;

/// The states at `n − 1` equal steps inside the window from `p` to `q`, on its arc, with that
/// arc's `s̈`: on `U` forward from `p`, on `L` backward from `q`, each from the one before (RK4,
/// vouched for by the check's cubic through the window's ends or by step doubling:
/// [`RowTable::step_into`]); on the maximum velocity curve its closed form, with the curve's
/// slope. None where a state is lost (outside the cone at rest).
fn samples_between(
    problem: &RowTable,
    p: &ProfileSample,
    q: &ProfileSample,
    n: usize,
) -> Option<Vec<ProfileSample>> {
    let (x_p, x_q) = (p.sdot * p.sdot, q.sdot * q.sdot);
    let at = |k: usize| p.s + (q.s - p.s) * k as f64 / n as f64;
    // The cubic of the check through the window's ends, at its k-th point.
    let guess = |k: usize| window_state(p, q, k as f64 / n as f64).1;
    let mut xs = vec![f64::NAN; n + 1];
    (xs[0], xs[n]) = (x_p, x_q);
    match p.arc {
        Arc::Accelerate => {
            for k in 1..n {
                let h = at(k) - at(k - 1);
                xs[k] = problem.step_into(at(k - 1), xs[k - 1], h, guess(k), p.arc)?;
            }
        }
        Arc::Brake => {
            for k in (1..n).rev() {
                let (from, h) = if k + 1 == n {
                    (q.s, at(k) - q.s)
                } else {
                    (at(k + 1), at(k) - at(k + 1))
                };
                xs[k] = problem.step_into(from, xs[k + 1], h, guess(k), p.arc)?;
            }
        }
        Arc::Limit => {
            for (k, x) in xs.iter_mut().enumerate().take(n).skip(1) {
                *x = problem.limit_x(at(k))?;
            }
        }
    }
    (1..n)
        .map(|k| {
            let s = at(k);
            let (x, (lower, upper)) = problem.held_with(s, xs[k])?;
            let sddot = match p.arc {
                Arc::Accelerate => upper,
                Arc::Brake => lower,
                // On the curve: its slope, the chord between the window's ends, kept inside
                // the cone (on a speed limit the cone is wide there).
                Arc::Limit => ((x_q - x_p) / (2.0 * (q.s - p.s))).clamp(lower, upper),
            };
            Some(ProfileSample {
                t: 0.0,
                s,
                sdot: x.sqrt(),
                sddot,
                sddot_slope: problem.slope_on(p.arc, s, x, false),
                arc: p.arc,
            })
        })
        .collect()
}
