//! The block-tipping problem of docs/model.md in f64: the reference every fast path is checked against.
//!
//! For a state `(θ, θ̇)` the allowed "shifted accelerations" `s = q̈ − θ̇² r + (0, g)` form a convex
//! polygon `S(θ, θ̇)`: the palm-acceleration box shifted by `c0 = −θ̇² r + (0, g)`, clipped by the
//! friction cone pulled back through the contact map `f/m = M s`, `M = I − ¾ ν νᵀ` (ν = n/|n|).
//! `θ̈ = −(3 / (4d)) ν·s` is linear in `s`, so its range `[L, U]` is found at the polygon's vertices.
//!
//! The f32 twin of [`TippingModel::polygon`] and [`TippingModel::bounds`] is
//! `cpu::common::cone_clip` (and `cone_clip` in `shaders/common.wgsl`): the same steps in the same
//! order, so the three can be read side by side.

pub mod bang_bang;
pub mod execute;
pub mod family;
pub mod live;
pub mod physics;
pub mod plan;
pub mod problem;
pub mod scenario;
mod to_rows;

use crate::model::tipping::scenario::Scenario;
use glam::DVec2;

/// The geometry and bounds of one tipping scenario (mass cancels and is kept only for forces).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TippingModel {
    /// Coulomb friction coefficient μ.
    pub friction: f64,
    /// Gravity g, m/s².
    pub gravity: f64,
    /// Palm acceleration bounds `(a1, a2)`, m/s².
    pub max_accel: DVec2,
    /// `d = ½ √(l² + w²)`, m: pivot to centre of mass.
    pub half_diag: f64,
    /// docs/model.md's geometric `β = atan2(w, l)`, rad: the angle of the diagonal at θ = 0.
    pub corner_angle: f64,
    /// Block mass, kg.
    pub mass: f64,
    /// The least normal force per unit mass a state must allow, m/s² (`margin.normal_force / m`;
    /// 0 without a margin).
    pub min_normal_accel: f64,
    /// `margin.speed`, rad/s: [`TippingModel::bounds`] brakes no harder than a block this much
    /// faster could, and is empty where that faster block cannot keep rolling (0: none).
    pub speed_margin: f64,
}

/// The interval of allowed θ̈ at a feasible state, rad/s².
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    /// `L`, rad/s².
    pub lower: f64,
    /// `U`, rad/s².
    pub upper: f64,
}

/// The body-fixed directions at angle θ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// `r̂ = r/|r| = (cos(θ+β), sin(θ+β))`: pivot towards the centre of mass.
    pub radial: DVec2,
    /// `ν = n/|n| = (−sin(θ+β), cos(θ+β))`: the left normal of `r̂`.
    pub normal: DVec2,
}

impl TippingModel {
    /// The model of a scenario, with its margins: μ (1 − margin.friction), the palm bounds
    /// a (1 − margin.palm_accel), the least normal force margin.normal_force, and the speed
    /// margin.speed that [`TippingModel::bounds`] keeps.
    pub fn new(scenario: &Scenario) -> Self {
        let (l, w) = (scenario.block.length, scenario.block.width);
        let margin = &scenario.margin;
        TippingModel {
            friction: scenario.contact.friction * (1.0 - margin.friction),
            gravity: scenario.world.gravity,
            max_accel: DVec2::from(scenario.palm.max_accel) * (1.0 - margin.palm_accel),
            half_diag: 0.5 * l.hypot(w),
            corner_angle: w.atan2(l),
            mass: scenario.block.mass,
            min_normal_accel: margin.normal_force / scenario.block.mass,
            speed_margin: margin.speed,
        }
    }

    /// `3 / (4d)`, 1/m: `θ̈ = −accel_gain · ν·s` and `θ̈ = accel_gain · α`.
    pub fn accel_gain(&self) -> f64 {
        0.75 / self.half_diag
    }

    /// The tolerance below which `U` counts as zero, rad/s²: rounding of the polygon's vertices
    /// (ε₆₄ · 10⁶ of the largest acceleration the gain can produce, `3/(4d) · (g + a1 + a2)`;
    /// 1.6e-14 rad/s² at μ = l/w, 3.5e-7 rad/s² the tolerance, for the canonical block).
    pub fn zero_tolerance(&self) -> f64 {
        f64::EPSILON
            * 1e6
            * self.accel_gain()
            * (self.gravity + self.max_accel.x + self.max_accel.y)
    }

    /// Why the block cannot leave a start at rest, if it cannot: `U(θ, 0) <= 0` within
    /// [`TippingModel::zero_tolerance`] (an equilibrium, or a state it can only fall back from).
    /// From lying flat (θ = 0) with `a2 < g`, tipping needs `μ > l/w` and `a1 > (l/w)(g − a2)`:
    /// the sentence names whichever threshold fails, with the scenario's numbers.
    pub fn start_blocked(&self, scenario: &Scenario) -> Option<String> {
        let [theta, theta_dot] = scenario.start.state;
        if theta_dot != 0.0 {
            return None;
        }
        let tol = self.zero_tolerance();
        let upper = match self.bounds(theta, 0.0) {
            Some(b) if b.upper > tol => return None,
            Some(b) => b.upper,
            None => return None, // infeasible starts are refused elsewhere
        };
        let (l, w) = (scenario.block.length, scenario.block.width);
        let ratio = l / w;
        let (mu, g, [a1, a2]) = (self.friction, self.gravity, self.max_accel.to_array());
        let size = if upper < -tol {
            "below zero".to_string()
        } else {
            format!("zero within rounding, |U| <= {tol:.1e}")
        };
        let at = format!(
            "the goal cannot be reached from the start: at rest at θ = {theta} rad the largest θ̈ is U = {upper:.3e} rad/s² ({size}), so the block cannot begin to tip"
        );
        let m = &scenario.margin;
        let n = crate::text::sig6;
        let (l, w) = (n(l), n(w));
        let mu_is = match m.friction {
            0.0 => format!("μ = {}", n(mu)),
            f => format!("μ (1 − {f}) = {} with the friction margin", n(mu)),
        };
        let a1_is = match m.palm_accel {
            0.0 => format!("a1 = {} m/s²", n(a1)),
            f => format!("a1 (1 − {f}) = {} m/s² with the palm margin", n(a1)),
        };
        let why = if theta == 0.0 && mu <= ratio * (1.0 + 1e-9) {
            format!(": tipping from lying flat needs μ > l/w, and {mu_is} while l/w = {l}/{w} = {ratio:.6}")
        } else if theta == 0.0 && a2 < g && a1 <= ratio * (g - a2) * (1.0 + 1e-9) {
            format!(
                ": tipping from lying flat needs a1 > (l/w)(g − a2), and {a1_is} while (l/w)(g − a2) = {:.6} m/s²",
                ratio * (g - a2)
            )
        } else {
            String::new()
        };
        Some(format!("{at}{why}"))
    }

    /// The body frame at angle θ (rad).
    pub fn frame(&self, theta: f64) -> Frame {
        let (sin, cos) = (theta + self.corner_angle).sin_cos();
        Frame {
            radial: DVec2::new(cos, sin),
            normal: DVec2::new(-sin, cos),
        }
    }

    /// The centre of the shifted palm box, `c0 = −θ̇² r + (0, g)`, m/s².
    pub fn box_centre(&self, frame: &Frame, theta_dot: f64) -> DVec2 {
        DVec2::new(0.0, self.gravity) - (theta_dot * theta_dot * self.half_diag) * frame.radial
    }

    /// The friction half-planes in `s`: `h · s >= 0` for both returned `h`.
    ///
    /// `|fx| <= μ fy` is `(∓1, μ) · f >= 0`; with `f/m = M s` and `M` symmetric, `h = M (∓1, μ)`.
    pub fn friction_normals(&self, frame: &Frame) -> [DVec2; 2] {
        [
            contact_map(frame.normal, DVec2::new(-1.0, self.friction)),
            contact_map(frame.normal, DVec2::new(1.0, self.friction)),
        ]
    }

    /// `θ̈ = −(3/(4d)) ν·s`, rad/s².
    pub fn theta_ddot(&self, frame: &Frame, s: DVec2) -> f64 {
        -self.accel_gain() * frame.normal.dot(s)
    }

    /// The polygon `S(θ, θ̇)` of allowed `s` (m/s²), counter-clockwise; empty when infeasible.
    pub fn polygon(&self, theta: f64, theta_dot: f64) -> Polygon {
        let frame = self.frame(theta);
        let centre = self.box_centre(&frame, theta_dot);
        let a = self.max_accel;
        let mut poly = Polygon::from_slice(&[
            centre + DVec2::new(-a.x, -a.y),
            centre + DVec2::new(a.x, -a.y),
            centre + DVec2::new(a.x, a.y),
            centre + DVec2::new(-a.x, a.y),
        ]);
        for h in self.friction_normals(&frame) {
            poly = clip_half_plane(&poly, h);
        }
        if self.min_normal_accel > 0.0 {
            // fy / m = (M s)·ŷ = s·(M ŷ) >= the least normal force per unit mass.
            let h = contact_map(frame.normal, DVec2::Y);
            poly = clip_half_plane_at(&poly, h, self.min_normal_accel);
        }
        poly
    }

    /// `[L, U]` at `(θ rad, θ̇ rad/s)`, or `None` where rolling contact cannot be kept.
    ///
    /// With a speed margin `δ` ([`TippingModel::speed_margin`]) the interval is narrowed to what
    /// also holds for a block `δ` faster (`θ̇ + δ sign θ̇`, the same θ): `L` is at least that
    /// block's `L`, and the state is refused where that block cannot keep rolling (it lies
    /// within `δ` of the maximum velocity curve) or where its `L` exceeds this `U`. A block that
    /// runs up to `δ` ahead of such a plan can still brake as hard as the plan does: on a braking
    /// curve the one correction a tracking law has is to brake harder, and a faster block's
    /// braking bound is usually weaker (the centripetal term takes from the normal force).
    pub fn bounds(&self, theta: f64, theta_dot: f64) -> Option<Bounds> {
        let bounds = self.limit_bounds(theta, theta_dot)?;
        if self.speed_margin == 0.0 || theta_dot == 0.0 {
            return Some(bounds);
        }
        let faster =
            self.limit_bounds(theta, theta_dot + self.speed_margin * theta_dot.signum())?;
        let lower = bounds.lower.max(faster.lower);
        (lower <= bounds.upper).then_some(Bounds {
            lower,
            upper: bounds.upper,
        })
    }

    /// `[L, U]` at `(θ rad, θ̇ rad/s)` without the speed margin: the polygon's extremes.
    pub fn limit_bounds(&self, theta: f64, theta_dot: f64) -> Option<Bounds> {
        let frame = self.frame(theta);
        let poly = self.polygon(theta, theta_dot);
        if poly.is_empty() {
            return None;
        }
        let mut bounds = Bounds {
            lower: f64::INFINITY,
            upper: f64::NEG_INFINITY,
        };
        for &s in poly.iter() {
            let theta_ddot = self.theta_ddot(&frame, s);
            bounds.lower = bounds.lower.min(theta_ddot);
            bounds.upper = bounds.upper.max(theta_ddot);
        }
        Some(bounds)
    }

    /// The shifted acceleration `s = α â + β r̂` (m/s²), with `â = −ν`.
    pub fn nullspace_point(&self, frame: &Frame, alpha: f64, beta: f64) -> DVec2 {
        -alpha * frame.normal + beta * frame.radial
    }

    /// The interval of nullspace coordinate β (m/s²) that keeps `s = α â + β r̂` in `S(θ, θ̇)`.
    ///
    /// `α` (m/s²) fixes θ̈ = `accel_gain · α`; β moves `s` along the line through the centre of
    /// mass and changes nothing of θ̈. `None` if no β works (α outside `[L, U] / accel_gain`).
    pub fn beta_interval(&self, theta: f64, theta_dot: f64, alpha: f64) -> Option<(f64, f64)> {
        let frame = self.frame(theta);
        let centre = self.box_centre(&frame, theta_dot);
        let base = self.nullspace_point(&frame, alpha, 0.0);
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        // Each constraint is h·s >= k, i.e. h·base + β h·r̂ >= k.
        let [h1, h2] = self.friction_normals(&frame);
        let a = self.max_accel;
        let normal = (contact_map(frame.normal, DVec2::Y), self.min_normal_accel);
        let constraints = [
            (h1, 0.0),
            (h2, 0.0),
            (DVec2::X, centre.x - a.x),
            (-DVec2::X, -centre.x - a.x),
            (DVec2::Y, centre.y - a.y),
            (-DVec2::Y, -centre.y - a.y),
        ];
        // The least normal force, with a margin (without one, fy >= 0 follows from friction).
        let margin = (self.min_normal_accel > 0.0).then_some(normal);
        // The same interval with every constraint relaxed by rounding's scale (1e-12 of its
        // terms, m/s²), for when the exact one comes out empty by a hair: at α = L or U the point
        // sits on a constraint exactly, and one nearly along r̂ (a small slope, as the palm box's x
        // edge is at θ + β ≈ π/2) turns rounding into a large, spurious gap.
        let (mut relaxed_lo, mut relaxed_hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for (h, k) in constraints.into_iter().chain(margin) {
            let slope = h.dot(frame.radial);
            let slack = h.dot(base) - k;
            let relaxed = slack + 1e-12 * (1.0 + k.abs() + h.dot(base).abs());
            if slope.abs() < 1e-12 {
                if relaxed < 0.0 {
                    return None;
                }
            } else if slope > 0.0 {
                lo = lo.max(-slack / slope);
                relaxed_lo = relaxed_lo.max(-relaxed / slope);
            } else {
                hi = hi.min(-slack / slope);
                relaxed_hi = relaxed_hi.min(-relaxed / slope);
            }
        }
        // At α = L or U the interval is one point; let rounding not make it empty.
        let slop = 1e-9 * (1.0 + lo.abs().max(hi.abs()));
        if lo <= hi {
            Some((lo, hi))
        } else if lo <= hi + slop || relaxed_lo <= relaxed_hi {
            // One point: the exact bounds' middle, kept inside the relaxed interval.
            let mid =
                (0.5 * (lo + hi)).clamp(relaxed_lo.min(relaxed_hi), relaxed_hi.max(relaxed_lo));
            Some((mid, mid))
        } else {
            None
        }
    }

    /// Contact force per unit mass `f/m = M s` (m/s²).
    pub fn force_per_mass(&self, frame: &Frame, s: DVec2) -> DVec2 {
        contact_map(frame.normal, s)
    }

    /// The palm acceleration `q̈ = s + θ̇² r − (0, g)` (m/s²) that realises `s`.
    pub fn palm_accel(&self, frame: &Frame, theta_dot: f64, s: DVec2) -> DVec2 {
        s + (theta_dot * theta_dot * self.half_diag) * frame.radial - DVec2::new(0.0, self.gravity)
    }
}

/// The contact map `M v = v − ¾ (ν·v) ν`, symmetric, eigenvalues 1 (along r̂) and ¼ (along ν).
pub fn contact_map(normal: DVec2, v: DVec2) -> DVec2 {
    v - (0.75 * normal.dot(v)) * normal
}

/// A convex polygon of at most 8 vertices, on the stack (the box has 4; each clip adds at most 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Polygon {
    points: [DVec2; 8],
    len: usize,
}

impl Polygon {
    /// The polygon with these vertices (at most 8).
    pub fn from_slice(points: &[DVec2]) -> Self {
        let mut poly = Polygon {
            points: [DVec2::ZERO; 8],
            len: 0,
        };
        for &p in points {
            poly.push(p);
        }
        poly
    }

    fn push(&mut self, p: DVec2) {
        self.points[self.len] = p;
        self.len += 1;
    }
}

impl std::ops::Deref for Polygon {
    type Target = [DVec2];
    fn deref(&self) -> &[DVec2] {
        &self.points[..self.len]
    }
}

/// Sutherland–Hodgman: the part of a convex polygon where `h · s >= 0`.
pub fn clip_half_plane(poly: &[DVec2], h: DVec2) -> Polygon {
    clip_half_plane_at(poly, h, 0.0)
}

/// [`clip_half_plane`] for the half-plane `h · s >= c`.
pub fn clip_half_plane_at(poly: &[DVec2], h: DVec2, c: f64) -> Polygon {
    let mut out = Polygon::from_slice(&[]);
    for (k, &a) in poly.iter().enumerate() {
        let b = poly[(k + 1) % poly.len()];
        let (da, db) = (h.dot(a) - c, h.dot(b) - c);
        if da >= 0.0 {
            out.push(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            out.push(a + (b - a) * (da / (da - db)));
        }
    }
    out
}
