//! The constraint check of a profile, and the samples added until the profile holds the rows
//! between its samples as the check reads them.

use super::{Arc, Profile, ProfileSample, RowProblem, RowTable};

/// The constraint check of a profile: the largest row value, relative to the row's scale,
/// along the profile at `per_step` points in each step (the velocity by the cubic through the
/// samples' `x` and slopes `2 s̈`, the acceleration linear between them). ≤ 0 where every row
/// holds.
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
/// on, `q` excluded): ṡ² by the cubic Hermite through the samples' values and slopes, s̈ linear;
/// the first one above `stop_above` once one is.
fn window_worst(
    problem: &RowTable,
    p: &ProfileSample,
    q: &ProfileSample,
    per_step: usize,
    stop_above: f64,
) -> f64 {
    let h = q.s - p.s;
    let (x0, x1) = (p.sdot * p.sdot, q.sdot * q.sdot);
    let (m0, m1) = (2.0 * p.sddot * h, 2.0 * q.sddot * h);
    let mut worst = f64::NEG_INFINITY;
    for k in 0..per_step {
        let w = k as f64 / per_step as f64;
        let (w2, w3) = (w * w, w * w * w);
        let x = (2.0 * w3 - 3.0 * w2 + 1.0) * x0
            + (w3 - 2.0 * w2 + w) * m0
            + (-2.0 * w3 + 3.0 * w2) * x1
            + (w3 - w2) * m1;
        let sddot = p.sddot + (q.sddot - p.sddot) * w;
        worst = worst.max(problem.worst_row(p.s + w * h, x.max(0.0).sqrt(), sddot));
        if worst > stop_above {
            break;
        }
    }
    worst
}

/// Points per window at which [`constraint_check`] is read by the jobs, and the refinement
/// refines to.
pub const CHECK_POINTS: usize = 10;

/// Halvings of a window at most in [`refine_arcs`].
const REFINE_DEPTH: u32 = 24;

/// Halvings of a window near rest (`ṡ²` changing by more than a tenth across it): with a `d·ṡ`
/// row the cone changes as `√s` there (`ṡ ≈ √(2 U s)`), which no linear `s̈` follows, so the
/// windows next to rest need far smaller steps (a damped arm's first windows held their rows to
/// 4.6e-7 at 24 halvings).
const REST_REFINE_DEPTH: u32 = 52;

/// The largest relative row value [`refine_arcs`] leaves between two samples.
const REFINE_TOLERANCE: f64 = 1e-9;

/// The most pieces [`refine_arcs`] cuts a window into in one round: where a window's error
/// comes from one point (a kink of `s̈`), the pieces away from it need no cut, so a window is cut
/// a few times over, only where it still fails.
const MOST_PIECES: usize = 8;

/// The samples [`refine_arcs`] may end with: this many, or eight times what it was given.
const REFINE_BUDGET: usize = 1 << 16;

/// Samples added inside the windows of the profile (the same arc at both ends) until the plan
/// as the samples give it (ṡ² by the cubic through their values and slopes, s̈ linear, as
/// [`constraint_check`] reads it) holds every row there to [`REFINE_TOLERANCE`], within
/// [`REFINE_BUDGET`] samples. Each added sample is a state on the window's own arc (forward from
/// the left sample on `U`, backward from the right one on `L`, on the maximum velocity curve),
/// so where the cone's edge bends or turns between samples (a row with a small `a`) the samples
/// follow it, and a robot interpolating them stays inside.
///
/// By rounds: every window over the tolerance, the worst first while the budget lasts, is cut
/// into as many equal pieces as its worst row value asks for (`s̈` read linearly between
/// samples is off by the square of the window's width, so `⌈1.25·√(worst / tolerance)⌉`
/// pieces, at most [`MOST_PIECES`]), and the pieces are read again; a piece that still fails (a kink of `s̈` inside it,
/// where the error falls only with the width) is cut in the next round. The windows are read
/// and cut on every core.
pub(super) fn refine_arcs(problem: &RowTable, samples: &mut Vec<ProfileSample>) {
    use rayon::prelude::*;
    /// A window, its halvings so far (the log2 of how much smaller than its root it is) and
    /// its worst relative row value (None: not read yet; -inf: not to be cut).
    #[derive(Clone, Copy)]
    struct Window {
        p: ProfileSample,
        q: ProfileSample,
        depth: u32,
        worst: Option<f64>,
    }
    let budget = REFINE_BUDGET.max(8 * samples.len());
    let mut windows: Vec<Window> = samples
        .windows(2)
        .map(|pair| Window {
            p: pair[0],
            q: pair[1],
            depth: 0,
            worst: None,
        })
        .collect();
    let mut count = samples.len();
    loop {
        windows.par_iter_mut().for_each(|w| {
            if w.worst.is_none() {
                w.worst = Some(if refinable(&w.p, &w.q, w.depth) {
                    window_worst(problem, &w.p, &w.q, CHECK_POINTS, f64::INFINITY)
                } else {
                    f64::NEG_INFINITY
                });
            }
        });
        // The pieces of each failing window, the worst first while the budget lasts.
        let mut failing: Vec<(f64, usize)> = windows
            .iter()
            .enumerate()
            .filter_map(|(k, w)| w.worst.filter(|&e| e > REFINE_TOLERANCE).map(|e| (e, k)))
            .collect();
        if failing.is_empty() || count >= budget {
            break;
        }
        failing.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut pieces = vec![1usize; windows.len()];
        for &(worst, k) in &failing {
            let room = budget - count;
            if room == 0 {
                break;
            }
            let most = 1usize
                << (max_depth(&windows[k].p, &windows[k].q) - windows[k].depth)
                    .min(MOST_PIECES.trailing_zeros());
            let wanted = (1.25 * (worst / REFINE_TOLERANCE).sqrt()).ceil() as usize;
            let n = wanted.clamp(2, most).min(room + 1);
            pieces[k] = n;
            count += n - 1;
        }
        // Cut: each window's inner samples along its arc (None: the arc is lost inside it,
        // and the window stays as it is).
        let cut: Vec<Option<Vec<ProfileSample>>> = windows
            .par_iter()
            .zip(pieces.par_iter())
            .map(|(w, &n)| {
                (n > 1)
                    .then(|| samples_between(problem, &w.p, &w.q, n))
                    .flatten()
            })
            .collect();
        let mut next = Vec::with_capacity(count);
        for (w, inner) in windows.iter().zip(cut) {
            match inner {
                Some(inner) => {
                    let depth = w.depth + (inner.len() + 1).next_power_of_two().trailing_zeros();
                    let mut p = w.p;
                    for &r in inner.iter().chain(std::iter::once(&w.q)) {
                        next.push(Window {
                            p,
                            q: r,
                            depth,
                            worst: None,
                        });
                        p = r;
                    }
                }
                None => next.push(Window {
                    worst: Some(f64::NEG_INFINITY),
                    ..*w
                }),
            }
        }
        count = next.len() + 1;
        windows = next;
    }
    let mut out = Vec::with_capacity(windows.len() + 1);
    out.extend(windows.iter().map(|w| w.p));
    out.extend(samples.last().copied());
    *samples = out;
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

/// The states at `n − 1` equal steps inside the window from `p` to `q`, on its arc, with that
/// arc's `s̈`: on `U` forward from `p`, on `L` backward from `q`, a step of the envelopes' own
/// (RK4 with step doubling) each; on the maximum velocity curve its closed form, with the
/// curve's slope. None where a state is lost (outside the cone at rest).
fn samples_between(
    problem: &RowTable,
    p: &ProfileSample,
    q: &ProfileSample,
    n: usize,
) -> Option<Vec<ProfileSample>> {
    let h = (q.s - p.s) / n as f64;
    let at = |k: usize| if k == n { q.s } else { p.s + k as f64 * h };
    let mut xs = vec![0.0; n + 1];
    let (first, last) = (p.sdot * p.sdot, q.sdot * q.sdot);
    match p.arc {
        Arc::Accelerate => {
            xs[0] = first;
            for k in 1..n {
                xs[k] = problem.step(at(k - 1), xs[k - 1], at(k) - at(k - 1), p.arc, 0)?;
            }
        }
        Arc::Brake => {
            xs[n] = last;
            for k in (1..n).rev() {
                xs[k] = problem.step(at(k + 1), xs[k + 1], at(k) - at(k + 1), p.arc, 0)?;
            }
        }
        Arc::Limit => {
            (xs[0], xs[n]) = (first, last);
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
                // On the curve: its slope, the chord between the samples on either side,
                // kept inside the cone (on a speed limit the cone is wide there).
                Arc::Limit => {
                    ((xs[k + 1] - xs[k - 1]) / (2.0 * (at(k + 1) - at(k - 1)))).clamp(lower, upper)
                }
            };
            Some(ProfileSample {
                t: 0.0,
                s,
                sdot: x.sqrt(),
                sddot,
                arc: p.arc,
            })
        })
        .collect()
}
