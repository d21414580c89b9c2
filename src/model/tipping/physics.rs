//! An independent physics check of a palm motion: the block as a free rigid body `(x, y, φ)` with
//! one unilateral Coulomb contact between its lowest corner and the palm line, which may stick,
//! slip or separate. It knows nothing of the planner: no cone, no θ̈ bounds, no nullspace. It
//! takes the block's geometry, mass, friction and gravity, the palm's motion (knots of position,
//! velocity and an acceleration linear between them) and an initial body state.
//!
//! Contact law, at each evaluation: if the corner's speed along the palm exceeds [`SLIP_SPEED`]
//! it slides, with kinetic friction `fx = −μ fn sign(v)` and `fn` from keeping the corner on the
//! palm; otherwise the sticking force that makes the corner move with the palm is solved for,
//! and kept if `fn >= 0` and `|fx| <= μ fn` (to [`STICK_SLACK`]), else the corner starts to slide
//! the way the sticking force would have had to exceed the cone. A negative normal force means the
//! block separates (no force). Integration is RK4 over the palm's knots; the law decides the mode
//! at the start of each step and the step's later stages keep it (mode changes fall between steps).
//!
//! The block balanced on a vertex is an inverted pendulum, so an open-loop replay magnifies any
//! error like `e^{λt}` (λ ≈ 10 /s here). The check therefore replays in windows of
//! [`WINDOW_S`]: each window restarts from the plan's state and the drift inside it is bounded.

use crate::model::tipping::family::Member;
use crate::model::TippingModel;
use glam::DVec2;

/// Corner speed along the palm above which it slides, m/s.
pub const SLIP_SPEED: f64 = 1e-7;
/// Relative slack on `|fx| <= μ fn` for sticking (plans on the cone's edge stick at the limit).
pub const STICK_SLACK: f64 = 1e-3;
/// Length of a replay window, s.
pub const WINDOW_S: f64 = 0.02;
/// The largest |θ_sim − θ_plan| a passing member may show inside a window, rad.
pub const THETA_TOLERANCE: f64 = 1e-6;
/// A planned slip speed above this (m/s) expects the simulation to slide; zero expects sticking.
pub const PLANNED_SLIP_SPEED: f64 = 1e-5;
/// The check counts the corner as sliding when it moves along the palm faster than this, m/s.
/// (On the cone's edge the contact law may call a contact sliding that barely moves: kinetic
/// and sticking friction are then the same force, and the motion is what tells them apart.)
pub const SLIP_DETECT: f64 = 1e-6;

/// The rigid block.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    /// Half the length and half the width, m.
    pub half_size: DVec2,
    /// kg.
    pub mass: f64,
    /// Moment of inertia about the centre of mass, kg m².
    pub inertia: f64,
    /// Coulomb friction coefficient.
    pub friction: f64,
    /// m/s².
    pub gravity: f64,
}

impl Body {
    /// The body of a scenario.
    pub fn new(s: &crate::model::tipping::scenario::Scenario) -> Self {
        let (l, w, m) = (s.block.length, s.block.width, s.block.mass);
        Body {
            half_size: DVec2::new(0.5 * l, 0.5 * w),
            mass: m,
            inertia: m * (l * l + w * w) / 12.0,
            friction: s.contact.friction,
            gravity: s.world.gravity,
        }
    }

    /// The corners in the body frame, the first being the one the block tips about.
    pub fn corners(&self) -> [DVec2; 4] {
        let (a, b) = (self.half_size.x, self.half_size.y);
        [
            DVec2::new(-a, -b),
            DVec2::new(a, -b),
            DVec2::new(a, b),
            DVec2::new(-a, b),
        ]
    }
}

/// The block's state: centre of mass, angle, and their rates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    /// m.
    pub centre: DVec2,
    /// rad (counter-clockwise).
    pub angle: f64,
    /// m/s.
    pub velocity: DVec2,
    /// rad/s.
    pub spin: f64,
}

/// The palm at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PalmState {
    /// m (only the height matters to the contact).
    pub position: DVec2,
    /// m/s.
    pub velocity: DVec2,
    /// m/s².
    pub accel: DVec2,
}

/// The contact's mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// The corner moves with the palm.
    Stick,
    /// The corner slides along the palm.
    Slip,
    /// No contact force.
    Separated,
}

/// What the contact does at one evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactForce {
    /// Force on the block, N.
    pub force: DVec2,
    /// The mode.
    pub mode: Mode,
    /// `1 − |fx| / (μ fn)`: 1 with no tangential load, 0 on the cone's edge, < 0 outside.
    pub friction_margin: f64,
    /// The corner's speed along the palm relative to it, m/s.
    pub slip_speed: f64,
    /// From the centre of mass to the corner the force acts at (world frame), m.
    pub lever: DVec2,
    /// Which of [`Body::corners`] it acts at.
    pub corner: usize,
}

/// `v` turned a quarter turn counter-clockwise.
pub(crate) fn perp(v: DVec2) -> DVec2 {
    DVec2::new(-v.y, v.x)
}

/// `v` turned counter-clockwise by `angle` rad.
pub(crate) fn rotate(angle: f64, v: DVec2) -> DVec2 {
    let (s, c) = angle.sin_cos();
    DVec2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// The corner acceleration is `A f + b` for a force `f` at offset `rho` from the centre.
fn corner_response(body: &Body, state: &BodyState, rho: DVec2) -> (glam::DMat2, DVec2) {
    let q = perp(rho);
    // c̈ = f/m − g ŷ,  φ̈ = (ρ × f)/I = (q · f)/I,  corner: c̈ + φ̈ q − ω² ρ.
    let a = glam::DMat2::from_cols(
        DVec2::new(
            1.0 / body.mass + q.x * q.x / body.inertia,
            q.y * q.x / body.inertia,
        ),
        DVec2::new(
            q.x * q.y / body.inertia,
            1.0 / body.mass + q.y * q.y / body.inertia,
        ),
    );
    let b = DVec2::new(0.0, -body.gravity) - state.spin * state.spin * rho;
    (a, b)
}

/// The contact force at the corner at body offset `rho` (world frame).
fn contact_at(body: &Body, state: &BodyState, palm: &PalmState, corner: usize) -> ContactForce {
    let rho = rotate(state.angle, body.corners()[corner]);
    let (a, b) = corner_response(body, state, rho);
    let corner_vel = state.velocity + state.spin * perp(rho);
    let slip_speed = corner_vel.x - palm.velocity.x;
    let mu = body.friction;
    let sliding = |sign: f64| -> ContactForce {
        // f = fn (sign μ, 1); the corner's vertical acceleration equals the palm's.
        let dir = DVec2::new(sign * mu, 1.0);
        let gain = (a * dir).y;
        let normal = (palm.accel.y - b.y) / gain;
        if gain <= 0.0 || normal < 0.0 {
            separated(slip_speed)
        } else {
            ContactForce {
                force: normal * dir,
                mode: Mode::Slip,
                friction_margin: 0.0,
                slip_speed,
                lever: rho,
                corner,
            }
        }
    };
    if slip_speed.abs() > SLIP_SPEED {
        return sliding(-slip_speed.signum());
    }
    let f = a.inverse() * (palm.accel - b);
    if f.y < 0.0 {
        return separated(slip_speed);
    }
    if f.x.abs() <= mu * f.y * (1.0 + STICK_SLACK) {
        return ContactForce {
            force: f,
            mode: Mode::Stick,
            friction_margin: if f.y > 0.0 {
                1.0 - f.x.abs() / (mu * f.y)
            } else {
                0.0
            },
            slip_speed,
            lever: rho,
            corner,
        };
    }
    sliding(f.x.signum())
}

/// The force of contact `held` (same corner, same mode, same sliding direction) at another state:
/// inside one integration step the mode is held, and changes only between steps.
fn held_force(
    body: &Body,
    state: &BodyState,
    palm: &PalmState,
    held: &ContactForce,
) -> ContactForce {
    let rho = rotate(state.angle, body.corners()[held.corner]);
    let (a, b) = corner_response(body, state, rho);
    let force = match held.mode {
        Mode::Separated => DVec2::ZERO,
        Mode::Stick => a.inverse() * (palm.accel - b),
        Mode::Slip => {
            let dir = DVec2::new(held.force.x.signum() * body.friction, 1.0);
            ((palm.accel.y - b.y) / (a * dir).y) * dir
        }
    };
    ContactForce {
        force,
        lever: rho,
        ..*held
    }
}

fn separated(slip_speed: f64) -> ContactForce {
    ContactForce {
        force: DVec2::ZERO,
        mode: Mode::Separated,
        friction_margin: 0.0,
        slip_speed,
        lever: DVec2::ZERO,
        corner: 0,
    }
}

/// Corners within this of the lowest one also touch the palm, m.
const TOUCH: f64 = 1e-9;
/// A corner more than this above the palm is not in contact, m.
const GAP: f64 = 1e-7;

/// The contact force on the block: at its lowest corner (if it touches the palm), or at a tied
/// corner where the lowest one's force would push another tied corner through the palm.
pub fn contact(body: &Body, state: &BodyState, palm: &PalmState) -> ContactForce {
    let offsets = body.corners().map(|c| rotate(state.angle, c));
    let gaps = offsets.map(|rho| state.centre.y + rho.y - palm.position.y);
    let lowest = gaps.iter().cloned().fold(f64::INFINITY, f64::min);
    if lowest > GAP {
        return separated(0.0);
    }
    let touching: Vec<usize> = (0..4).filter(|&i| gaps[i] <= lowest + TOUCH).collect();
    let mut first = None;
    for &i in &touching {
        let c = contact_at(body, state, palm, i);
        // The other touching corners must not accelerate into the palm.
        let centre_acc = c.force / body.mass - DVec2::new(0.0, body.gravity);
        let spin_acc = offsets[i].perp_dot(c.force) / body.inertia;
        let ok = touching.iter().filter(|&&j| j != i).all(|&j| {
            let rho = offsets[j];
            let acc = centre_acc + spin_acc * perp(rho) - state.spin * state.spin * rho;
            acc.y - palm.accel.y >= -1e-6
        });
        if ok {
            return c;
        }
        first.get_or_insert(c);
    }
    first.unwrap_or(separated(0.0))
}

/// `d/dt` of the state under the contact force: decided by the contact law, or `held` over.
fn derivative(
    body: &Body,
    state: &BodyState,
    palm: &PalmState,
    held: Option<&ContactForce>,
) -> ([f64; 6], ContactForce) {
    let c = match held {
        None => contact(body, state, palm),
        Some(h) => held_force(body, state, palm, h),
    };
    let acc = c.force / body.mass - DVec2::new(0.0, body.gravity);
    let spin_acc = c.lever.perp_dot(c.force) / body.inertia;
    (
        [
            state.velocity.x,
            state.velocity.y,
            state.spin,
            acc.x,
            acc.y,
            spin_acc,
        ],
        c,
    )
}

fn advance(state: &BodyState, d: &[f64; 6], h: f64) -> BodyState {
    BodyState {
        centre: state.centre + h * DVec2::new(d[0], d[1]),
        angle: state.angle + h * d[2],
        velocity: state.velocity + h * DVec2::new(d[3], d[4]),
        spin: state.spin + h * d[5],
    }
}

/// The palm on the segment from knot `k` to `k + 1`, `tau` seconds after knot `k`.
fn palm_at(member: &Member, k: usize, tau: f64) -> PalmState {
    let (a, b) = (&member.knots[k], &member.knots[k + 1]);
    let d = b.t - a.t;
    let jerk = if d > 0.0 {
        (b.palm_acc - a.palm_acc) / d
    } else {
        DVec2::ZERO
    };
    PalmState {
        position: a.palm
            + tau * a.palm_vel
            + (0.5 * tau * tau) * a.palm_acc
            + (tau * tau * tau / 6.0) * jerk,
        velocity: a.palm_vel + tau * a.palm_acc + (0.5 * tau * tau) * jerk,
        accel: a.palm_acc + tau * jerk,
    }
}

/// Where a sliding corner's relative velocity passed through zero during the last step (kinetic
/// friction would now flip), the corner sticks if the cone allows it: a small impulse at the
/// corner removes the leftover relative velocity (a step's worth), as an inelastic stick does.
fn stick_after_reversal(
    body: &Body,
    state: &BodyState,
    palm: &PalmState,
    c: &ContactForce,
    prev: Option<&ContactForce>,
) -> Option<BodyState> {
    let p = prev?;
    let reversed = p.mode == Mode::Slip
        && c.mode == Mode::Slip
        && p.corner == c.corner
        && p.force.x.signum() != c.force.x.signum();
    if !reversed {
        return None;
    }
    let rho = rotate(state.angle, body.corners()[c.corner]);
    let (a, b) = corner_response(body, state, rho);
    let f = a.inverse() * (palm.accel - b);
    if f.y < 0.0 || f.x.abs() > body.friction * f.y * (1.0 + STICK_SLACK) {
        return None;
    }
    let relative = state.velocity + state.spin * perp(rho) - palm.velocity;
    let impulse = -(a.inverse() * relative);
    Some(BodyState {
        velocity: state.velocity + impulse / body.mass,
        spin: state.spin + rho.perp_dot(impulse) / body.inertia,
        ..*state
    })
}

/// One RK4 step over the segment from knot `k`: the contact law decides the mode at the step's
/// start (given the previous step's contact), and the later stages keep it.
fn step(
    body: &Body,
    member: &Member,
    k: usize,
    state: &BodyState,
    prev: Option<&ContactForce>,
) -> (BodyState, ContactForce) {
    let h = member.knots[k + 1].t - member.knots[k].t;
    step_with_palm(body, h, |tau| palm_at(member, k, tau), state, prev)
}

/// One RK4 step of `h` seconds with the palm given `tau` seconds into the step by `palm`: the
/// contact law decides the mode at the step's start (given the previous step's contact, for a
/// slide that reverses), and the step's later stages keep it. What [`simulate`] does between two
/// knots, for a caller that moves the palm itself (the live simulation of `phasedp serve`).
pub fn step_with_palm(
    body: &Body,
    h: f64,
    palm_at: impl Fn(f64) -> PalmState,
    state: &BodyState,
    prev: Option<&ContactForce>,
) -> (BodyState, ContactForce) {
    let palm = palm_at(0.0);
    let (mut k1, mut c) = derivative(body, state, &palm, None);
    let stuck = stick_after_reversal(body, state, &palm, &c, prev);
    let state = &stuck.unwrap_or(*state);
    if stuck.is_some() {
        (k1, c) = derivative(body, state, &palm, None);
    }
    // RK4 with the contact held; for a held stick, the first stage whose sticking force leaves
    // the cone (the sign of its tangential force).
    let rk4 = |c: &ContactForce, k1: &[f64; 6]| -> (BodyState, Option<f64>) {
        let mut breach = None;
        let mut stage = |d: &[f64; 6], f: f64| {
            let (dd, cf) = derivative(body, &advance(state, d, f * h), &palm_at(f * h), Some(c));
            let outside = cf.force.y < 0.0
                || cf.force.x.abs() > body.friction * cf.force.y * (1.0 + STICK_SLACK);
            if c.mode == Mode::Stick && outside {
                breach.get_or_insert(cf.force.x.signum());
            }
            dd
        };
        let k2 = stage(k1, 0.5);
        let k3 = stage(&k2, 0.5);
        let k4 = stage(&k3, 1.0);
        let d: [f64; 6] =
            std::array::from_fn(|i| (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) / 6.0);
        (advance(state, &d, h), breach)
    };
    let (next, breach) = rk4(&c, &k1);
    let Some(sign) = breach else {
        return (next, c);
    };
    // Sticking breaks inside the step: slide for the whole step, the way it breaks.
    let held = ContactForce {
        mode: Mode::Slip,
        force: DVec2::new(sign * body.friction, 1.0),
        ..c
    };
    let (k1, slip) = derivative(body, state, &palm, Some(&held));
    let slip = ContactForce {
        friction_margin: 0.0,
        ..slip
    };
    (rk4(&slip, &k1).0, slip)
}

/// An open-loop replay of the palm motion from `state` at the first knot: the state after each
/// knot, and the contact force at the start of each step (zero-length steps are skipped).
pub fn simulate(body: &Body, member: &Member, state: BodyState) -> Vec<(BodyState, ContactForce)> {
    let mut state = state;
    let mut out: Vec<(BodyState, ContactForce)> = Vec::with_capacity(member.knots.len());
    for k in 0..member.knots.len().saturating_sub(1) {
        if member.knots[k + 1].t == member.knots[k].t {
            continue;
        }
        let (next, c) = step(body, member, k, &state, out.last().map(|o| &o.1));
        state = next;
        out.push((state, c));
    }
    out
}

/// The body state of a plan at knot `k`: the tipping corner on the pivot, turned by θ.
pub fn plan_state(body: &Body, member: &Member, k: usize) -> BodyState {
    let knot = &member.knots[k];
    on_pivot(body, knot.pivot, knot.pivot_vel, knot.theta, knot.theta_dot)
}

/// The body with its tipping corner at `pivot` moving at `pivot_vel` (m, m/s), turned by θ and
/// spinning at θ̇ (rad, rad/s).
pub fn on_pivot(
    body: &Body,
    pivot: DVec2,
    pivot_vel: DVec2,
    theta: f64,
    theta_dot: f64,
) -> BodyState {
    let rho = rotate(theta, body.corners()[0]);
    BodyState {
        centre: pivot - rho,
        angle: theta,
        velocity: pivot_vel - theta_dot * perp(rho),
        spin: theta_dot,
    }
}

/// The outcome of checking one member.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MemberCheck {
    /// The member's name.
    pub name: String,
    /// Whether it passed every test below.
    pub passed: bool,
    /// The largest |θ_sim − θ_plan| inside any window, rad.
    pub max_theta_error_rad: f64,
    /// The smallest friction margin `1 − |fx| / (μ fn)` met while sticking (0 while sliding).
    pub min_friction_margin: f64,
    /// The smallest normal force met, N.
    pub min_normal_force_n: f64,
    /// The largest `|q̈1| / a1` and `|q̈2| / a2` of the palm motion.
    pub max_palm_accel_ratio: [f64; 2],
    /// Knots where the simulation slid, stuck or separated against the plan.
    pub mode_mismatches: usize,
    /// Knots at which the corner moved along the palm faster than [`SLIP_DETECT`].
    pub slip_knots: usize,
    /// Why it failed: each kind of failure once, first occurrence.
    pub failures: Vec<String>,
    /// How far the corner slid along the palm in the simulation, m (signed along x): the
    /// simulated slip velocity integrated over the plan (each window starts from the plan's).
    pub simulated_slide_m: f64,
    /// `(t s, simulated slide so far m)` at every knot, for members that plan to slide.
    #[serde(skip)]
    pub slide_trace: Vec<(f64, f64)>,
}

/// Replays `member` in windows of [`WINDOW_S`] and checks it against its plan: θ within
/// [`THETA_TOLERANCE`], the planned mode (stick, or slip where the member's `slip_vel` says so),
/// a non-negative normal force, the friction cone, and the palm's acceleration bounds.
///
/// Long for a reason: the windowed replay of one member and every verdict it records, in one pass
/// over the windows.
pub fn check_member(model: &TippingModel, body: &Body, member: &Member) -> MemberCheck {
    let knots = &member.knots;
    let mut check = MemberCheck {
        name: member.name.clone(),
        passed: true,
        max_theta_error_rad: 0.0,
        min_friction_margin: f64::INFINITY,
        min_normal_force_n: f64::INFINITY,
        max_palm_accel_ratio: [0.0, 0.0],
        mode_mismatches: 0,
        slip_knots: 0,
        failures: Vec::new(),
        simulated_slide_m: 0.0,
        slide_trace: Vec::new(),
    };
    let slides = knots.iter().any(|k| k.slip_vel != 0.0);
    // One message per kind of failure (the text before " at t =").
    let fail = |check: &mut MemberCheck, why: String| {
        check.passed = false;
        let kind = |s: &str| s.split(" at t =").next().unwrap_or("").to_string();
        if !check.failures.iter().any(|f| kind(f) == kind(&why)) {
            check.failures.push(why);
        }
    };
    for k in knots {
        check.max_palm_accel_ratio[0] =
            check.max_palm_accel_ratio[0].max(k.palm_acc.x.abs() / model.max_accel.x);
        check.max_palm_accel_ratio[1] =
            check.max_palm_accel_ratio[1].max(k.palm_acc.y.abs() / model.max_accel.y);
        if !(k.beta.is_finite() && k.palm_acc.is_finite()) {
            fail(
                &mut check,
                format!(
                    "no palm motion at t = {:.4} s (the plan leaves the cone)",
                    k.t
                ),
            );
            return check;
        }
    }
    for (axis, ratio) in check.max_palm_accel_ratio.into_iter().enumerate() {
        if ratio > 1.0 + 1e-9 {
            fail(
                &mut check,
                format!(
                    "the palm's acceleration along {} reaches {:.4} times its bound",
                    ["x", "y"][axis],
                    ratio
                ),
            );
        }
    }
    let mut window_start = 0;
    let mut state = plan_state(body, member, 0);
    let mut prev: Option<ContactForce> = None;
    for k in 0..knots.len().saturating_sub(1) {
        if knots[k].t - knots[window_start].t >= WINDOW_S {
            window_start = k;
            state = plan_state(body, member, k);
            prev = None;
        }
        if knots[k + 1].t == knots[k].t {
            continue;
        }
        let (next, c) = step(body, member, k, &state, prev.as_ref());
        prev = Some(c);
        state = next;
        let error = (state.angle - knots[k + 1].theta).abs();
        check.max_theta_error_rad = check.max_theta_error_rad.max(error);
        if c.mode == Mode::Separated {
            fail(
                &mut check,
                format!(
                    "the block separates from the palm at t = {:.4} s",
                    knots[k].t
                ),
            );
            check.mode_mismatches += 1;
        } else {
            // The mode as it shows in the motion: does the corner move along the palm?
            let rho = rotate(state.angle, body.corners()[c.corner]);
            let palm = palm_at(member, k, knots[k + 1].t - knots[k].t);
            let slip = state.velocity.x - state.spin * rho.y - palm.velocity.x;
            check.simulated_slide_m += slip * (knots[k + 1].t - knots[k].t);
            if slides {
                check
                    .slide_trace
                    .push((knots[k + 1].t, check.simulated_slide_m));
            }
            let slipping = slip.abs() > SLIP_DETECT;
            check.slip_knots += slipping as usize;
            // The planned mode, where it holds on both sides of the knot.
            let near = &knots[k..(k + 3).min(knots.len())];
            let planned_slip = near.iter().all(|n| {
                n.slip_vel.abs() > PLANNED_SLIP_SPEED && n.slip_vel.signum() == slip.signum()
            });
            let planned_stick = near.iter().all(|n| n.slip_vel.abs() < 1e-9);
            let what = if slipping && planned_stick {
                Some("slips")
            } else if !slipping && near.iter().all(|n| n.slip_vel.abs() > PLANNED_SLIP_SPEED) {
                Some("sticks")
            } else if slipping
                && !planned_stick
                && !planned_slip
                && near.iter().all(|n| n.slip_vel.abs() > PLANNED_SLIP_SPEED)
            {
                Some("slides the wrong way")
            } else {
                None
            };
            if let Some(what) = what {
                check.mode_mismatches += 1;
                fail(
                    &mut check,
                    format!(
                        "the contact {what} at t = {:.4} s against the plan",
                        knots[k].t
                    ),
                );
            }
        }
        if c.mode != Mode::Separated {
            check.min_normal_force_n = check.min_normal_force_n.min(c.force.y);
            check.min_friction_margin = check.min_friction_margin.min(c.friction_margin);
        }
    }
    if check.max_theta_error_rad > THETA_TOLERANCE {
        let e = check.max_theta_error_rad;
        fail(
            &mut check,
            format!("θ drifts {e:.3e} rad from the plan inside a window (tolerance {THETA_TOLERANCE:e})"),
        );
    }
    if !check.min_normal_force_n.is_finite() {
        check.min_normal_force_n = 0.0;
    }
    if !check.min_friction_margin.is_finite() {
        check.min_friction_margin = 0.0;
    }
    check
}
