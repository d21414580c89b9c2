//! Sliding members: where a member rides the friction cone's edge, the plans that let the pivot
//! slide there on purpose, and slides of a given distance.

use super::*;

/// A stretch of a plan where the friction cone sets the limit: the contact force is on the cone's
/// edge, so the palm may slide under the pivot without changing θ̈.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrictionStretch {
    /// First and last knot.
    pub knots: (usize, usize),
    /// Start and end, s.
    pub t: (f64, f64),
    /// `+1` if friction pushes the block towards +x (`fx = +μ fy`), `−1` towards −x.
    pub side: f64,
}

/// Where the contact force of `member` is on the friction cone's edge (to 1e-6 of μ), as
/// maximal stretches of at least two knots.
pub fn friction_stretches(model: &TippingModel, member: &Member) -> Vec<FrictionStretch> {
    let side_at = |k: &Knot| -> f64 {
        // s = q̈ − θ̇² r + (0, g), and the contact force per mass is M s.
        let frame = model.frame(k.theta);
        let s = k.pivot_acc - (k.theta_dot * k.theta_dot * model.half_diag) * frame.radial
            + DVec2::new(0.0, model.gravity);
        let f = model.force_per_mass(&frame, s);
        if f.y > 0.0 && f.x.abs() >= model.friction * f.y * (1.0 - 1e-6) {
            f.x.signum()
        } else {
            0.0
        }
    };
    let sides: Vec<f64> = member.knots.iter().map(side_at).collect();
    let mut out = Vec::new();
    let mut k = 0;
    while k < sides.len() {
        if sides[k] == 0.0 {
            k += 1;
            continue;
        }
        let mut e = k;
        while e + 1 < sides.len() && sides[e + 1] == sides[k] {
            e += 1;
        }
        if e > k && member.knots[e].t > member.knots[k].t {
            out.push(FrictionStretch {
                knots: (k, e),
                t: (member.knots[k].t, member.knots[e].t),
                side: sides[k],
            });
        }
        k = e + 1;
    }
    out
}

/// The sliding schedule inside a stretch: the palm's acceleration relative to the pivot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Slide {
    /// The stretch it lies in.
    pub stretch: FrictionStretch,
    /// Sliding starts, reverses its acceleration, and stops (s).
    pub t: (f64, f64, f64),
    /// The pivot's acceleration relative to the palm in the first half, m/s² (signed along x).
    pub accel: f64,
    /// The peak relative speed, m/s (signed).
    pub peak_speed: f64,
    /// How far the pivot slides along the palm, m (signed).
    pub distance: f64,
}

/// The share of the palm's spare acceleration the slide uses.
pub const SLIDE_ROOM: f64 = 0.9;
/// Fraction of the stretch left at each end without sliding.
pub const SLIDE_MARGIN: f64 = 0.1;

/// The sliding member: in the longest friction stretch whose palm acceleration has room, the
/// pivot slides along the palm in the one direction friction allows (opposite to the friction
/// force on the block), with constant relative acceleration and then the deceleration that brings
/// the relative velocity back to zero before the stretch ends. The palm acceleration is kept
/// within its bound, using `SLIDE_ROOM` of the room there is. Of the stretches with room, the one
/// with the longest slide is taken. `None` if no stretch has room.
pub fn sliding_member(model: &TippingModel, base: &Member) -> Option<(Member, Slide)> {
    sliding_members(model, base).into_iter().next()
}

/// Every sliding member [`sliding_member`] could choose from, one per stretch with room, longest
/// slide first. (Sliding on the cone's edge can be unstable, e.g. with high friction, where the
/// normal force responds weakly to the normal acceleration: a caller may check them in turn.)
pub fn sliding_members(model: &TippingModel, base: &Member) -> Vec<(Member, Slide)> {
    let a1 = model.max_accel.x;
    let mut all: Vec<(Member, Slide)> = Vec::new();
    for stretch in friction_stretches(model, base) {
        let (k0, k1) = stretch.knots;
        let (t0, t1) = stretch.t;
        let len = t1 - t0;
        let (ts, te) = (t0 + SLIDE_MARGIN * len, t1 - SLIDE_MARGIN * len);
        let tm = 0.5 * (ts + te);
        // The pivot moves opposite to the friction force on the block.
        let dir = -stretch.side;
        // The palm's x acceleration is the pivot's minus the relative one.
        let knots = &base.knots[k0..=k1];
        let room_first = knots
            .iter()
            .filter(|k| k.t >= ts && k.t <= tm)
            .map(|k| a1 + dir * k.pivot_acc.x)
            .fold(f64::INFINITY, f64::min);
        let room_second = knots
            .iter()
            .filter(|k| k.t >= tm && k.t <= te)
            .map(|k| a1 - dir * k.pivot_acc.x)
            .fold(f64::INFINITY, f64::min);
        let room = room_first.min(room_second);
        if !(room.is_finite() && room > 1e-6 * a1) {
            continue;
        }
        let accel = SLIDE_ROOM * room;
        let Some((member, slide)) = slide_on(base, stretch, (ts, te), dir, accel) else {
            continue;
        };
        all.push((member, slide));
    }
    all.sort_by(|a, b| b.1.distance.abs().total_cmp(&a.1.distance.abs()));
    all
}

/// `base` with the pivot sliding along the palm in direction `dir` (±1 along x) between
/// `window.0` and `window.1`: relative acceleration `dir · accel` in the first half, then the
/// deceleration (scaled so that the relative velocity, integrated linearly between knots as the
/// palm is, returns to zero at the end). `None` if the window holds no knot to decelerate on.
fn slide_on(
    base: &Member,
    stretch: FrictionStretch,
    window: (f64, f64),
    dir: f64,
    accel: f64,
) -> Option<(Member, Slide)> {
    let (ts, te) = window;
    let tm = 0.5 * (ts + te);
    let profile = |t: f64, scale: f64| -> f64 {
        if t > ts && t <= tm {
            dir * accel
        } else if t > tm && t < te {
            -dir * accel * scale
        } else {
            0.0
        }
    };
    let integral = |scale: f64| -> f64 {
        base.knots
            .windows(2)
            .map(|w| 0.5 * (w[1].t - w[0].t) * (profile(w[0].t, scale) + profile(w[1].t, scale)))
            .sum()
    };
    let (i0, i1) = (integral(0.0), integral(1.0) - integral(0.0));
    if i1 == 0.0 {
        return None;
    }
    let scale = -i0 / i1;
    let mut member = base.clone();
    member.name = "sliding".into();
    let (mut rel, mut rel_vel) = (0.0, 0.0);
    let mut peak: f64 = 0.0;
    let mut prev: Option<(f64, f64)> = None;
    for k in member.knots.iter_mut() {
        let a = profile(k.t, scale);
        if let Some((t_prev, a_prev)) = prev {
            let d = k.t - t_prev;
            rel += d * rel_vel + d * d / 6.0 * (2.0 * a_prev + a);
            rel_vel += 0.5 * d * (a_prev + a);
        }
        prev = Some((k.t, a));
        peak = if rel_vel.abs() > peak.abs() {
            rel_vel
        } else {
            peak
        };
        k.slip_vel = rel_vel;
        k.palm = k.pivot - DVec2::new(rel, 0.0);
        k.palm_vel = k.pivot_vel - DVec2::new(rel_vel, 0.0);
        k.palm_acc = k.pivot_acc - DVec2::new(a, 0.0);
    }
    let slide = Slide {
        stretch,
        t: (ts, tm, te),
        accel: dir * accel,
        peak_speed: peak,
        distance: rel,
    };
    Some((member, slide))
}

/// The largest slide, m, any plan may ask for.
pub const MAX_SLIDE_DISTANCE: f64 = 10.0;

/// A slide of a given distance: the plan it rides on, the sliding member, the slide, and the
/// palm acceleration held in reserve for it.
#[derive(Clone, Debug)]
pub struct DistanceSlide {
    /// The plan, made for a palm with `a1 − reserve`.
    pub plan: Plan,
    /// The sliding member.
    pub member: Member,
    /// Where and how it slides.
    pub slide: Slide,
    /// The palm's x acceleration held back from the plan, m/s².
    pub reserve: f64,
}

/// Shares of a1 tried as the reserve for a slide, smallest first.
pub const RESERVES: [f64; 6] = [0.05, 0.1, 0.2, 0.3, 0.45, 0.6];

/// A plan whose pivot slides `distance` metres along the palm, with the paper's relative motion
/// (constant acceleration, then deceleration back to rest relative to the palm).
///
/// Sliding keeps θ(t) only where the contact force is on the friction cone's edge (kinetic
/// friction then gives the rolling plan's force), and along an extremal plan the palm's x
/// acceleration is then at its bound, or the edge is left within milliseconds: the time-optimal
/// plan is tried first (its stretches with room, as `--slide`, allow micrometres), then a plan
/// that accelerates along the edge itself ([`crate::model::tipping::plan::along_friction_edge`]) with the palm's x
/// acceleration `reserve` short of its bound, then brakes with full L. The member puts β on
/// friction's end of its interval over that stretch (blended in and out from the interval's
/// middle over its first and last [`SLIDE_MARGIN`]), and slides in the rest of it, in the
/// direction friction opposes. The smallest reserve of [`RESERVES`] that fits the slide and
/// whose sliding member (and a member that rolls) `accept` confirms (the physics check) is
/// taken; where none does, the sentence says how far a slide can go, or that none held.
///
/// Long for a reason: the search over palm reserves and the one slide it keeps, in the order they
/// are tried.
pub fn slide_by_distance(
    model: &TippingModel,
    scenario: &crate::model::tipping::scenario::Scenario,
    distance: f64,
    accept: impl Fn(&Member) -> bool,
) -> Result<DistanceSlide, String> {
    let a1 = model.max_accel.x;
    let mut longest: f64 = 0.0;
    let mut rejected = 0;
    let mut why = String::new();
    let mut optimal_longest: f64 = 0.0;
    // First the time-optimal plan itself, where its friction stretches leave room (the slides
    // of `--slide`, scaled to the distance): micrometres, but on the optimal plan.
    if let Ok(plan) = crate::model::tipping::plan::time_optimal(model, scenario) {
        let base = member(model, &plan, &Schedule::Constant(0.5), "sliding");
        for (_, s) in sliding_members(model, &base) {
            let per_unit = s.distance.abs() / s.accel.abs();
            let room = s.accel.abs() / SLIDE_ROOM;
            longest = longest.max(room * per_unit);
            optimal_longest = optimal_longest.max(room * per_unit);
            let accel = distance / per_unit;
            if accel > room {
                continue;
            }
            let window = (s.t.0, s.t.2);
            if let Some((mut m, slide)) =
                slide_on(&base, s.stretch, window, s.accel.signum(), accel)
            {
                m.name = format!("sliding {} m", crate::text::short(distance));
                if accept(&m) {
                    return Ok(DistanceSlide {
                        plan,
                        member: m,
                        slide,
                        reserve: 0.0,
                    });
                }
                rejected += 1;
            }
        }
    }
    for share in RESERVES {
        let reserve = share * a1;
        let plan = match crate::model::tipping::plan::along_friction_edge(model, scenario, reserve)
        {
            Ok(p) => p,
            Err(e) => {
                why = e.to_string();
                continue;
            }
        };
        // β at friction's end of the interval: the end with the larger f_x / (μ f_y).
        let ratio = |p: &PlanPoint, alpha: f64, beta: f64| {
            let frame = model.frame(p.theta);
            let f = model.force_per_mass(&frame, model.nullspace_point(&frame, alpha, beta));
            f.x / (model.friction * f.y)
        };
        let edge_beta = |p: &PlanPoint, lo: f64, hi: f64| {
            let alpha = p.theta_ddot / model.accel_gain();
            if ratio(p, alpha, lo) >= ratio(p, alpha, hi) {
                lo
            } else {
                hi
            }
        };
        let on_edge = member_with(model, &plan, "sliding", edge_beta);
        let Some(stretch) = friction_stretches(model, &on_edge)
            .into_iter()
            .filter(|s| s.side > 0.0)
            .max_by(|a, b| (a.t.1 - a.t.0).total_cmp(&(b.t.1 - b.t.0)))
        else {
            continue;
        };
        let (t0, t1) = stretch.t;
        let ramp = SLIDE_MARGIN * (t1 - t0);
        let base = member_with(model, &plan, "sliding", |p, lo, hi| {
            let w = ((p.t - t0).min(t1 - p.t) / ramp).clamp(0.0, 1.0);
            let middle = beta_at(lo, hi, 0.5);
            middle + w * (edge_beta(p, lo, hi) - middle)
        });
        let window = (t0 + 1.5 * ramp, t1 - 1.5 * ramp);
        let dir = -stretch.side;
        let Some((unit, unit_slide)) = slide_on(&base, stretch, window, dir, 1.0) else {
            continue;
        };
        let per_unit = unit_slide.distance.abs();
        // |pivot_x − A rel| <= a1 for the slide's A: A <= (a1 + sign(rel) pivot_x) / |rel|.
        let room = unit
            .knots
            .iter()
            .map(|k| (k.pivot_acc.x - k.palm_acc.x, k.pivot_acc.x))
            .filter(|(rel, _)| *rel != 0.0)
            .map(|(rel, pivot)| (a1 + rel.signum() * pivot) / rel.abs())
            .fold(f64::INFINITY, f64::min);
        longest = longest.max(room * per_unit);
        let accel = distance / per_unit;
        if per_unit > 0.0 && accel <= room {
            if let Some((mut m, slide)) = slide_on(&base, stretch, window, dir, accel) {
                m.name = format!("sliding {} m", crate::text::short(distance));
                if accept(&m) && accept(&member(model, &plan, &Schedule::Constant(0.5), "")) {
                    return Ok(DistanceSlide {
                        plan,
                        member: m,
                        slide,
                        reserve,
                    });
                }
                rejected += 1;
            }
        }
    }
    Err(if rejected > 0 {
        format!(
            "the slide fits {rejected} plan{} (the time-optimal one, or along the friction cone's edge with up to {:.0}% of a1 in reserve), and the physics check confirms none of them (in the simulation the sliding block leaves the plan; a lower μ keeps the force on the cone's edge where the palm has room); the time-optimal plan's friction stretches allow at most {optimal_longest:.3e} m",
            if rejected == 1 { "" } else { "s" },
            100.0 * RESERVES[RESERVES.len() - 1]
        )
    } else if longest > 0.0 {
        format!(
            "the longest slide a plan along the friction cone's edge allows here, with up to {:.0}% of a1 held in reserve, is {longest:.6} m",
            100.0 * RESERVES[RESERVES.len() - 1]
        )
    } else if why.is_empty() {
        "no plan keeps the contact force on the friction cone's edge long enough to slide".into()
    } else {
        format!("no plan along the friction cone's edge reaches the goal ({why})")
    })
}
