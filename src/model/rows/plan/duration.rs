//! A profile of a given duration: the time-optimal one under a speed cap.

use super::{time_optimal, NoProfile, Profile, RowProblem};
use crate::model::rows::MAX_ROWS;

/// A profile of `duration` seconds (at least the optimum's): the time-optimal profile of the
/// problem with one more row, the speed cap `ṡ <= v`, the cap found so that the profile takes
/// `duration` (Illinois regula falsi on the duration, which falls as the cap rises, to 1e-10
/// relative). Returns the profile and the cap; the profile keeps every row of `problem`.
pub fn with_duration(
    problem: &RowProblem,
    steps: usize,
    duration: f64,
) -> Result<(Profile, f64), NoProfile> {
    let optimum = time_optimal(problem, steps)?;
    if duration < optimum.duration * (1.0 - 1e-12) {
        return Err(format!(
            "no plan is faster than the optimum T* = {:.9} s",
            optimum.duration
        ));
    }
    let top = optimum.samples.iter().map(|p| p.sdot).fold(0.0, f64::max);
    if duration <= optimum.duration * (1.0 + 1e-10) || top <= 0.0 {
        return Ok((optimum, top));
    }
    // The least cap a profile can keep: the start's and the goal's least speeds.
    let floor = problem.start[1].max(problem.goal[1]).max(0.0);
    let capped = |v: f64| -> Result<Profile, NoProfile> {
        let with_cap = problem.with_row([0.0, 1.0, 0.0, -v * v]).ok_or_else(|| {
            format!(
                "a plan of a given duration adds one row (a speed cap) and the problem has the most rows allowed, {}",
                MAX_ROWS
            )
        })?;
        time_optimal(&with_cap, steps)
    };
    let too_slow = |v: f64| {
        format!(
        "a plan of {duration} s would cruise below ṡ = {v}, the start's or the goal's own speed: the longest plan this problem has is {:.9} s",
        capped(v).map_or(f64::NAN, |p| p.duration)
    )
    };
    // The bracket: `hi` fast enough (the optimum's top), `lo` halved until too slow.
    let (mut hi, mut t_hi) = (top, optimum.duration);
    let mut lo = 0.5 * (floor + top);
    let mut t_lo = loop {
        let t = capped(lo)?.duration;
        if t >= duration {
            break t;
        }
        (hi, t_hi) = (lo, t);
        if lo - floor <= 1e-12 * top {
            return Err(too_slow(floor));
        }
        lo = floor + 0.5 * (lo - floor);
    };
    let mut side = 0;
    for _ in 0..100 {
        let v = (lo + (hi - lo) * (t_lo - duration) / (t_lo - t_hi)).clamp(lo, hi);
        let profile = capped(v)?;
        let t = profile.duration;
        if (t - duration).abs() <= 1e-10 * duration || hi - lo <= 1e-15 * top {
            return Ok((profile, v));
        }
        if t > duration {
            (lo, t_lo) = (v, t);
            if side == -1 {
                t_hi = duration + 0.5 * (t_hi - duration);
            }
            side = -1;
        } else {
            (hi, t_hi) = (v, t);
            if side == 1 {
                t_lo = duration + 0.5 * (t_lo - duration);
            }
            side = 1;
        }
    }
    let v = 0.5 * (lo + hi);
    Ok((capped(v)?, v))
}
