//! The time-optimal profile of a problem of rows, grid-free: the greatest velocity reachable
//! from the start and the greatest from which the goal can still be reached, each integrated
//! along `s` in `x = ṡ²`, and the profile their pointwise minimum.
//!
//! Why the minimum is the optimum: a profile `ṡ(s)` is feasible where `ṡ ṡ' = s̈` stays in the
//! cone; the pointwise maximum of two feasible profiles is feasible (it follows one or the
//! other, and at a crossing both are allowed), and a faster profile takes less time
//! (`T = ∫ ds / ṡ`). So the optimum is the greatest feasible profile: the least of `R(s)`, the
//! greatest `ṡ` reachable from the start (pushing at `U`, held down at the maximum velocity
//! curve where the cone closes), and `C(s)`, the greatest from which the goal can be reached
//! (braking at `L` backwards from the goal, held down at the same curve). Both are integrated
//! by RK4 with step doubling (a step is halved until its two estimates agree), so tangent,
//! discontinuous, singular and zero-inertia points of the maximum velocity curve need no
//! special case: the profile touches or follows the curve where `R` or `C` is held there, and
//! every place where the profile changes which of them it follows is a switch point.

use super::table::RowTable;
use super::RowProblem;
use rayon::prelude::*;

mod check;
mod curve;
mod duration;
mod integrate;
mod times;
use check::refine_arcs;
pub use check::{constraint_check, CHECK_POINTS};
pub use curve::limit_curve;
pub use duration::with_duration;
use times::set_times;
pub use times::step_time;

/// The default number of equal steps from the start to the goal (stage points are added).
pub const DEFAULT_STEPS: usize = 1 << 12;
/// The most steps a plan may take.
pub const MAX_STEPS: usize = 1 << 22;

/// Halvings of a step at most (a step of `h / 2^MAX_DEPTH`).
const MAX_DEPTH: u32 = 14;
/// Step doubling's tolerance on `x = ṡ²`, relative to `1 + x`.
const STEP_TOLERANCE: f64 = 1e-12;

/// One sample of the profile.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProfileSample {
    /// Time from the start, s.
    pub t: f64,
    /// Path coordinate.
    pub s: f64,
    /// Path velocity.
    pub sdot: f64,
    /// Path acceleration at this sample (the cone's edge the profile follows).
    pub sddot: f64,
    /// `ds̈/ds` at this sample along the arc it follows (the path jerk `s⃛` is `ṡ` times it), one-sided:
    /// the samples where it jumps (a stage point, where the rows' slopes change) are doubled,
    /// the first with the slope before, the second with the slope after. 0 on the maximum
    /// velocity curve (`s̈` held between its samples there); infinite at rest where a `d·ṡ`
    /// row sets the edge (`ṡ ≈ √s` there).
    pub sddot_slope: f64,
    /// What the profile follows from here: [`Arc::Accelerate`], [`Arc::Brake`] or
    /// [`Arc::Limit`] (the maximum velocity curve).
    pub arc: Arc,
}

/// Which envelope the profile follows on a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Arc {
    /// `s̈ = U`: the greatest velocity reachable from the start.
    Accelerate,
    /// `s̈ = L`: the greatest velocity from which the goal is reached.
    Brake,
    /// On the maximum velocity curve, where the cone closes.
    Limit,
}

/// A switch point: where the profile changes arc.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Switch {
    /// Path coordinate.
    pub s: f64,
    /// Path velocity.
    pub sdot: f64,
    /// The arc before.
    pub from: Arc,
    /// The arc after.
    pub to: Arc,
}

/// The time-optimal profile.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    /// Samples from the start to the goal.
    pub samples: Vec<ProfileSample>,
    /// The duration, s.
    pub duration: f64,
    /// The switch points, in order.
    pub switches: Vec<Switch>,
    /// `R` and `C` at the samples' `s` (`ṡ`; NaN where no state is controllable, and at the
    /// samples added between the steps).
    pub envelopes: [Vec<f64>; 2],
    /// The [`constraint_check`] of the samples at [`CHECK_POINTS`] a window, on the rows the
    /// profile was planned on, as the refinement last read them (the same value, to the bit, as
    /// reading them again).
    pub check: f64,
}

impl RowTable<'_> {
    /// `[L, U]` at `(s, x = ṡ²)`.
    fn bounds_x(&self, s: f64, x: f64) -> Option<(f64, f64)> {
        self.bounds(s, x.max(0.0).sqrt())
    }

    /// `s̈` of the profile on `arc` at `(s, x)`: the cone's edge (on the maximum velocity curve
    /// a placeholder, replaced by [`limit_slopes`]).
    fn sddot_on(&self, arc: Arc, s: f64, x: f64) -> f64 {
        let bounds = self.bounds_x(s, x);
        match (arc, bounds) {
            (Arc::Accelerate, Some((_, upper))) => upper,
            (Arc::Brake, Some((lower, _))) => lower,
            // On the curve: the slope of the curve, set from the samples beside it.
            _ => bounds.map_or(0.0, |(l, u)| 0.0f64.clamp(l, u)),
        }
    }

    /// `ds̈/ds` of the profile on `arc` at `(s, x)`, on the stage interval before `s` where
    /// `before` (else after): the binding row's [`RowTable::edge_slope`]; 0 on the maximum
    /// velocity curve and where no row binds.
    pub(super) fn slope_on(&self, arc: Arc, s: f64, x: f64, before: bool) -> f64 {
        if arc == Arc::Limit {
            return 0.0;
        }
        match self.binding_row(s, x, arc) {
            Some(k) => self.edge_slope(k, self.interval_of(s, before), s, x.max(0.0).sqrt()),
            None => 0.0,
        }
    }

    /// The row that sets `edge` (`U` for [`Arc::Accelerate`], `L` for [`Arc::Brake`]) at
    /// `(s, x)`, if any.
    fn binding_row(&self, s: f64, x: f64, edge: Arc) -> Option<usize> {
        self.edge_row(s, x.max(0.0).sqrt(), edge == Arc::Accelerate)
    }

    /// `x` held within `[0, limit]` at `s`, with the cone there.
    fn held_with(&self, s: f64, x: f64) -> Option<(f64, (f64, f64))> {
        let x = x.max(0.0);
        if let Some(bounds) = self.bounds_x(s, x) {
            return Some((x, bounds));
        }
        let limit = self.limit_below(s, x)?;
        Some((limit, self.bounds_x(s, limit)?))
    }

    /// `x` held within `[0, limit]` at `s`.
    fn held(&self, s: f64, x: f64) -> Option<f64> {
        self.held_with(s, x).map(|(x, _)| x)
    }

    /// `dx/ds = 2 s̈` on the envelope `edge` (`U` forward, `L` backward), the state held.
    fn slope(&self, s: f64, x: f64, edge: Arc) -> Option<f64> {
        let (_, (lower, upper)) = self.held_with(s, x)?;
        Some(
            2.0 * if edge == Arc::Accelerate {
                upper
            } else {
                lower
            },
        )
    }

    /// `dx/ds` on `edge` at a state inside the cone, None outside it.
    fn free_slope(&self, s: f64, x: f64, edge: Arc) -> Option<f64> {
        let (lower, upper) = self.bounds_x(s, x)?;
        Some(
            2.0 * if edge == Arc::Accelerate {
                upper
            } else {
                lower
            },
        )
    }
}

/// Why no profile was found, in words (the plan falls back to the DP's rollout).
pub type NoProfile = String;

/// The time-optimal profile from the start to the goal over `steps` equal steps (with every
/// stage point between them added).
pub fn time_optimal(problem: &RowProblem, steps: usize) -> Result<Profile, NoProfile> {
    let table = RowTable::new(problem);
    let problem = &table;
    let [s0, v0] = problem.start;
    let [s_goal, lo, hi] = problem.goal;
    if v0 < 0.0 || hi < 0.0 {
        return Err(format!(
            "the grid-free plan moves forward only, and the start's ṡ0 = {v0} or the goal's ṡ_hi = {hi} is negative"
        ));
    }
    let points = step_points(problem, s0, s_goal, steps);
    let reversed: Vec<f64> = points.iter().rev().copied().collect();
    let (reach, mut control) = rayon::join(
        || problem.envelope(&points, v0 * v0, Arc::Accelerate),
        || problem.envelope(&reversed, hi * hi, Arc::Brake),
    );
    control.reverse();
    let n = points.len();
    // The start must be controllable and the goal's least speed reachable.
    let controllable = control[0] >= v0 * v0 * (1.0 - 1e-12);
    if !controllable {
        return Err(format!(
            "the goal cannot be reached from the start (s, ṡ) = ({s0}, {v0}): braking at L backwards from the goal {} below it",
            if control[0].is_nan() {
                "leaves no controllable state".to_string()
            } else {
                format!("arrives at ṡ = {:.6} at s0", control[0].sqrt())
            }
        ));
    }
    let arrives = reach[n - 1] >= lo * lo * (1.0 - 1e-12);
    if !arrives {
        return Err(format!(
            "the start cannot reach the goal's least speed ṡ_lo = {lo} at s = {s_goal}: pushing at U it arrives at ṡ = {:.6}",
            reach[n - 1].max(0.0).sqrt()
        ));
    }
    let x: Vec<f64> = (0..n).map(|q| reach[q].min(control[q])).collect();
    if let Some(q) = (1..n - 1).find(|&q| x[q].is_nan() || x[q] <= 0.0) {
        return Err(format!(
            "the profile comes to rest at s = {} before the goal (ṡ = 0 there: the cone does not let it move on)",
            points[q]
        ));
    }
    let mut samples: Vec<ProfileSample> = Vec::with_capacity(n);
    let mut switches = Vec::new();
    let mut t = 0.0;
    let mut push = |samples: &mut Vec<ProfileSample>, s: f64, x: f64, arc: Arc| {
        let sdot = x.max(0.0).sqrt();
        if let Some(last) = samples.last() {
            if s > last.s {
                t += 2.0 * (s - last.s) / (last.sdot + sdot);
            }
        }
        samples.push(ProfileSample {
            t,
            s,
            sdot,
            sddot: problem.sddot_on(arc, s, x),
            sddot_slope: problem.slope_on(arc, s, x, false),
            arc,
        });
    };
    // The arc at each step point, and the switch inside each step where it changes (found on
    // every core: each is a bisection of its own).
    let arcs: Vec<Arc> = (0..n)
        .into_par_iter()
        .map(|q| problem.arc_at(points[q], x[q], reach[q], control[q]))
        .collect();
    let found: Vec<Option<(f64, f64)>> = (1..n)
        .into_par_iter()
        .map(|q| {
            (arcs[q] != arcs[q - 1])
                .then(|| {
                    let (a, b) = ((points[q - 1], reach[q - 1]), (points[q], control[q]));
                    problem.switch_in_step(a, b, arcs[q - 1], arcs[q])
                })
                .flatten()
        })
        .collect();
    for q in 0..n {
        let arc = arcs[q];
        if let Some((hi, x_switch)) = q.checked_sub(1).and_then(|k| found[k]) {
            // A sample on either side of the switch, so that s̈ is never interpolated across it.
            let before = arcs[q - 1];
            push(&mut samples, hi, x_switch, before);
            push(&mut samples, hi, x_switch, arc);
            switches.push(Switch {
                s: hi,
                sdot: x_switch.sqrt(),
                from: before,
                to: arc,
            });
        }
        push(&mut samples, points[q], x[q], arc);
    }
    split_at_row_changes(problem, &mut samples);
    limit_slopes(problem, &mut samples);
    split_slopes_at_stage_points(problem, &mut samples);
    let check = refine_arcs(problem, &mut samples);
    set_times(&mut samples);
    let envelopes = {
        // R and C at the samples: the step points' values (NaN at the samples added between).
        let at_points = |values: &[f64]| -> Vec<f64> {
            samples
                .iter()
                .map(|p| {
                    let q = points.partition_point(|&s| s < p.s).min(n - 1);
                    if points[q] == p.s {
                        values[q].max(0.0).sqrt()
                    } else {
                        f64::NAN
                    }
                })
                .collect()
        };
        [at_points(&reach), at_points(&control)]
    };
    Ok(Profile {
        duration: samples.last().map_or(0.0, |p| p.t),
        samples,
        switches,
        envelopes,
        check,
    })
}

impl RowTable<'_> {
    /// The arc a profile sample at `(s, x = ṡ²)` is on, given the envelopes there: on the
    /// limit curve where a state a little faster is outside the cone, else on the lower one.
    fn arc_at(&self, s: f64, x: f64, reach: f64, control: f64) -> Arc {
        if self.bounds_x(s, x + 1e-9 * (1.0 + x)).is_none() {
            Arc::Limit
        } else if reach <= control {
            Arc::Accelerate
        } else {
            Arc::Brake
        }
    }

    /// The switch from arc `before` inside the step from `(s_a, reach at s_a)` to
    /// `(s_b, control at s_b)`, by bisection on the arc the envelopes give there: `(s, ṡ²)`.
    /// Each envelope is carried along as the bracket narrows (`R` from the last point found
    /// before the switch, `C` from the last one after it), so each probe is a step across half
    /// the bracket, split where it leaves the curve to the same width of the whole step as the
    /// first probe's ([`RowTable::step`]'s depth grows as the probes shrink).
    fn switch_in_step(
        &self,
        (s_a, reach_a): (f64, f64),
        (s_b, control_b): (f64, f64),
        before: Arc,
        after: Arc,
    ) -> Option<(f64, f64)> {
        // Between the two envelopes' arcs the side is which envelope is the lesser, read
        // directly: `arc_at` reads a state within 1e-9 of the curve as on it, and where the
        // brake envelope touches the curve at a tangent point it comes within that band about
        // 1e-5 in s before the point (it nears the curve as the square of the distance), which put
        // a brake-to-accelerate switch that much early and the accelerate arc from it above
        // the curve (a jump of 1e-7 in ṡ² where it met the envelope again).
        let between = matches!(
            (before, after),
            (Arc::Brake, Arc::Accelerate) | (Arc::Accelerate, Arc::Brake)
        );
        let side = |s: f64, r: f64, c: f64| {
            if between {
                if r <= c {
                    Arc::Accelerate
                } else {
                    Arc::Brake
                }
            } else {
                self.arc_at(s, r.min(c), r, c)
            }
        };
        let width = s_b - s_a;
        // An envelope's step from its anchor to `s`, split to the first probe's resolution.
        let probe = |(from, x): (f64, f64), s: f64, edge: Arc| {
            let h = s - from;
            if h == 0.0 {
                return Some(x);
            }
            let depth = (width / h.abs())
                .log2()
                .floor()
                .clamp(0.0, MAX_DEPTH as f64) as u32;
            self.step(from, x, h, edge, depth)
        };
        let (mut reach, mut control) = ((s_a, reach_a), (s_b, control_b));
        let (mut lo, mut hi) = (s_a, s_b);
        for _ in 0..48 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break; // as close as f64 can tell
            }
            let r = probe(reach, mid, Arc::Accelerate);
            let c = probe(control, mid, Arc::Brake);
            match (r, c) {
                (Some(r), Some(c)) if side(mid, r, c) == before => {
                    lo = mid;
                    reach = (mid, r);
                }
                (_, c) => {
                    hi = mid;
                    if let Some(c) = c {
                        control = (mid, c);
                    }
                }
            }
        }
        // The state at the switch by whole steps from the step's ends, each split to its own
        // full resolution (a probe's coarser split puts ṡ a few 1e-9 off where an envelope
        // leaves the curve near the switch, a jump no sample can hold).
        let r = self.step(s_a, reach_a, hi - s_a, Arc::Accelerate, 0)?;
        let c = self.step(s_b, control_b, hi - s_b, Arc::Brake, 0)?;
        Some((hi, r.min(c)))
    }
}

/// `steps` equal steps from `s0` to `s_goal` with the stage points between them added.
fn step_points(problem: &RowProblem, s0: f64, s_goal: f64, steps: usize) -> Vec<f64> {
    let steps = steps.max(1);
    let h = (s_goal - s0) / steps as f64;
    let mut points: Vec<f64> = (0..=steps).map(|k| s0 + k as f64 * h).collect();
    points[steps] = s_goal;
    points.extend(problem.s.iter().copied().filter(|&s| s > s0 && s < s_goal));
    points.sort_by(f64::total_cmp);
    points.dedup_by(|a, b| (*a - *b).abs() <= 1e-12 * (1.0 + b.abs()));
    points
}

/// `s̈` of the samples on the maximum velocity curve: the chord's slope `Δx / 2Δs` to the
/// sample on either side, kept inside the cone, so that each step on the curve holds one
/// acceleration; where the two chords differ (a kink of the curve at a stage point) the sample
/// is doubled, one with each.
fn limit_slopes(problem: &RowTable, samples: &mut Vec<ProfileSample>) {
    let n = samples.len();
    let x = |p: &ProfileSample| p.sdot * p.sdot;
    let chord = |p: &ProfileSample, q: &ProfileSample| (x(q) - x(p)) / (2.0 * (q.s - p.s));
    let mut out = Vec::with_capacity(n);
    for q in 0..n {
        let p = samples[q];
        if p.arc != Arc::Limit {
            out.push(p);
            continue;
        }
        let before = (0..q).rev().find(|&a| samples[a].s < p.s);
        let after = (q + 1..n).find(|&b| samples[b].s > p.s);
        let inside = |slope: f64| {
            problem
                .bounds(p.s, p.sdot)
                .map_or(slope, |(l, u)| slope.clamp(l, u))
        };
        let left = before.map(|a| inside(chord(&samples[a], &p)));
        let right = after.map(|b| inside(chord(&p, &samples[b])));
        match (left, right) {
            (Some(l), Some(r)) if (l - r).abs() > 1e-9 * (1.0 + l.abs() + r.abs()) => {
                out.push(ProfileSample { sddot: l, ..p });
                out.push(ProfileSample { sddot: r, ..p });
            }
            (l, r) => out.push(ProfileSample {
                sddot: r.or(l).unwrap_or(p.sddot),
                ..p
            }),
        }
    }
    *samples = out;
}

/// Each sample at a stage point on an envelope's arc doubled where its `ds̈/ds` before the point
/// differs from the one after (the rows' slopes change there): the first copy with the slope
/// before, so that each window reads the slopes of its own stage interval.
fn split_slopes_at_stage_points(problem: &RowTable, samples: &mut Vec<ProfileSample>) {
    let stages = &problem.s;
    let mut out = Vec::with_capacity(samples.len() + stages.len());
    for (q, p) in samples.iter().enumerate() {
        let at_point = stages.binary_search_by(|x| x.total_cmp(&p.s)).is_ok();
        let follows_window = q > 0 && samples[q - 1].s < p.s;
        if at_point && follows_window && p.arc != Arc::Limit {
            let before = problem.slope_on(p.arc, p.s, p.sdot * p.sdot, true);
            if before != p.sddot_slope {
                out.push(ProfileSample {
                    sddot_slope: before,
                    ..*p
                });
            }
        }
        out.push(*p);
    }
    *samples = out;
}

/// Samples added where the row that sets the profile's acceleration changes inside a step (by
/// bisection along the arc's envelope), so that between two samples `s̈` follows one row: the
/// plan's samples, interpolated, keep to the cone (a row with a small `a` changes `U` or `L`
/// steeply, and interpolating across its change would not). Each window on its own, on every
/// core.
fn split_at_row_changes(problem: &RowTable, samples: &mut Vec<ProfileSample>) {
    let inside: Vec<Vec<ProfileSample>> = samples
        .par_windows(2)
        .map(|pair| row_change_between(problem, &pair[0], &pair[1]))
        .collect();
    let mut out = Vec::with_capacity(samples.len() + inside.iter().map(Vec::len).sum::<usize>());
    for (p, added) in samples.iter().zip(&inside) {
        out.push(*p);
        out.extend_from_slice(added);
    }
    out.extend(samples.last().copied());
    *samples = out;
}

/// The samples on either side of where the binding row changes between `p` and `r` (on one
/// arc, `U` or `L`), or none where it does not.
fn row_change_between(
    problem: &RowTable,
    p: &ProfileSample,
    r: &ProfileSample,
) -> Vec<ProfileSample> {
    let mut out = Vec::new();
    let same_arc = p.arc == r.arc && matches!(r.arc, Arc::Accelerate | Arc::Brake);
    if !(same_arc && r.s > p.s) {
        return out;
    }
    let x = |v: f64| v * v;
    let row = |s: f64, xs: f64| problem.binding_row(s, xs, r.arc);
    let row_p = row(p.s, x(p.sdot));
    if row_p == row(r.s, x(r.sdot)) {
        return out;
    }
    // The state at s on the arc: forward from p on U, backward from r on L.
    let at = |s: f64| match r.arc {
        Arc::Accelerate => problem.step(p.s, x(p.sdot), s - p.s, r.arc, 0),
        _ => problem.step(r.s, x(r.sdot), s - r.s, r.arc, 0),
    };
    // A probe: a step from the bracket's end on the arc's side (carried along as the bracket
    // narrows: forward from its low end on U, backward from its high end on L), split to the
    // resolution of the whole window's ([`RowTable::step`]'s depth grows as the probes shrink).
    let forward = r.arc == Arc::Accelerate;
    let width = r.s - p.s;
    let mut anchor = if forward {
        (p.s, x(p.sdot))
    } else {
        (r.s, x(r.sdot))
    };
    let probe = |(from, x_from): (f64, f64), s: f64| {
        let h = s - from;
        let depth = (width / h.abs())
            .log2()
            .floor()
            .clamp(0.0, MAX_DEPTH as f64) as u32;
        problem.step(from, x_from, h, r.arc, depth)
    };
    let (mut lo, mut hi) = (p.s, r.s);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        match probe(anchor, mid) {
            Some(xm) if row(mid, xm) == row_p => {
                lo = mid;
                if forward {
                    anchor = (mid, xm);
                }
            }
            found => {
                hi = mid;
                if let (false, Some(xm)) = (forward, found) {
                    anchor = (mid, xm);
                }
            }
        }
    }
    for s in [lo, hi] {
        if s > p.s && s < r.s {
            if let Some(xs) = at(s) {
                out.push(ProfileSample {
                    t: 0.0,
                    s,
                    sdot: xs.sqrt(),
                    sddot: problem.sddot_on(r.arc, s, xs),
                    sddot_slope: problem.slope_on(r.arc, s, xs, false),
                    arc: r.arc,
                });
            }
        }
    }
    out
}
