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

/// The samples [`refine_arcs`] may end with: this many, or eight times what it was given.
const REFINE_BUDGET: usize = 1 << 16;

/// Samples added inside the windows of the profile (the same arc at both ends) until the plan
/// as the samples give it (ṡ² by the cubic through their values and slopes, s̈ linear, as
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
        split: Option<(usize, ProfileSample, usize)>,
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
        let Some(mid) = sample_between(problem, &p, &q) else {
            continue;
        };
        if let Some((added, most)) = shared {
            if added.fetch_add(1, std::sync::atomic::Ordering::Relaxed) >= most {
                return None;
            }
        }
        let left = add(&mut windows, &mut heap, p, mid, depth + 1);
        let right = add(&mut windows, &mut heap, mid, q, depth + 1);
        windows[k].split = Some((left, mid, right));
        count += 1;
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
        match window.split {
            Some((left, mid, right)) => {
                emit(windows, left, out, worst, read, stop);
                out.push(mid);
                emit(windows, right, out, worst, read, stop);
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

/// The state halfway along the window from `p` to `q`, on its arc, with that arc's `s̈`: on `U`
/// a step forward from `p`, on `L` a step backward from `q` (RK4, vouched for by the cubic through
/// the window's ends or by step doubling: [`RowTable::step_into`]); on the maximum velocity curve its
/// closed form, with the curve's slope. None where the state is lost (outside the cone at
/// rest).
fn sample_between(
    problem: &RowTable,
    p: &ProfileSample,
    q: &ProfileSample,
) -> Option<ProfileSample> {
    let s = p.s + (q.s - p.s) / 2.0;
    let (x_p, x_q) = (p.sdot * p.sdot, q.sdot * q.sdot);
    // The cubic of the check through the window's ends, at its middle.
    let guess = 0.5 * (x_p + x_q) + 0.25 * (q.s - p.s) * (p.sddot - q.sddot);
    let x = match p.arc {
        Arc::Accelerate => problem.step_into(p.s, x_p, s - p.s, guess, p.arc)?,
        Arc::Brake => problem.step_into(q.s, x_q, s - q.s, guess, p.arc)?,
        Arc::Limit => problem.limit_x(s)?,
    };
    let (x, (lower, upper)) = problem.held_with(s, x)?;
    let sddot = match p.arc {
        Arc::Accelerate => upper,
        Arc::Brake => lower,
        // On the curve: its slope, the chord between the window's ends, kept inside the cone
        // (on a speed limit the cone is wide there).
        Arc::Limit => ((x_q - x_p) / (2.0 * (q.s - p.s))).clamp(lower, upper),
    };
    Some(ProfileSample {
        t: 0.0,
        s,
        sdot: x.sqrt(),
        sddot,
        arc: p.arc,
    })
}
