//! What a plan writes: its summary.json keys, the tables (plan.csv, palm_family.csv) and
//! `save`.

use super::*;
use crate::jobs::summary::{to_json, Base, Subject};
use serde::Serialize;

/// Every `stride`-th index of `0..n` and the last, so tables stay a few thousand rows.
fn thinned(n: usize, max_rows: usize) -> impl Iterator<Item = usize> {
    let stride = n.div_ceil(max_rows).max(1);
    (0..n).filter(move |k| k % stride == 0 || *k + 1 == n)
}

/// The plan's `summary.json` keys (shared by `plan`, `animate` and `execute`, flattened into
/// each).
#[derive(Serialize)]
pub(crate) struct PlanKeys<'a> {
    duration_s: Option<f64>,
    no_plan_reason: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    unreachable_reason: Option<&'a str>,
    switch: Option<SwitchKey>,
    t_star_s: Option<f64>,
    plan: PlanKey<'a>,
    physics_check: PhysicsCheckKey<'a>,
    family: Vec<MemberKey<'a>>,
    friction_stretches: Vec<StretchKey>,
    slide_candidates: usize,
    slide: Option<SlideKey>,
}

#[derive(Serialize)]
struct SwitchKey {
    theta: f64,
    theta_dot: f64,
}

/// `"plan"`: the curve's kind and integration.
#[derive(Serialize)]
struct PlanKey<'a> {
    kind: &'static str,
    cruise_speed_rad_s: Option<f64>,
    samples: usize,
    integration: &'static str,
    integration_step_s: f64,
    cruise_step_s: f64,
    integration_error_s: f64,
    fallback_reason: Option<&'a str>,
    dp_start_cost_s: Option<f64>,
}

/// `"physics_check"`: every member on the rigid body, restarted every window.
#[derive(Serialize)]
struct PhysicsCheckKey<'a> {
    passed: Option<bool>,
    members: usize,
    members_failed: usize,
    windowed: bool,
    max_theta_error_rad: f64,
    min_friction_margin: f64,
    min_normal_force_n: f64,
    method: &'static str,
    window_s: f64,
    theta_tolerance_rad: f64,
    friction_margin: &'static str,
    per_member: &'a [MemberCheck],
}

#[derive(Serialize)]
struct MemberKey<'a> {
    member: usize,
    name: &'a str,
}

#[derive(Serialize)]
struct StretchKey {
    t_start_s: f64,
    t_end_s: f64,
    friction_pushes: &'static str,
}

#[derive(Serialize)]
struct SlideKey {
    t_start_s: f64,
    t_reverse_s: f64,
    t_stop_s: f64,
    relative_accel_m_s2: f64,
    peak_relative_speed_m_s: f64,
    distance_m: f64,
    palm_reserve_m_s2: Option<f64>,
    stretch: StretchSpanKey,
}

#[derive(Serialize)]
struct StretchSpanKey {
    t_start_s: f64,
    t_end_s: f64,
}

impl<'a> PlanKeys<'a> {
    pub(crate) fn of(p: &'a PlanResult) -> PlanKeys<'a> {
        let (kind, cruise_speed_rad_s) = match p.plan.kind {
            PlanKind::TimeOptimal => ("time_optimal", None),
            PlanKind::FixedDuration { cruise_speed } => ("fixed_duration", Some(cruise_speed)),
            PlanKind::DpRollout => ("dp_rollout", None),
            PlanKind::FrictionEdge { .. } => ("friction_edge", None),
        };
        let failed = p.checks.iter().filter(|c| !c.passed).count();
        let most = |f: fn(&MemberCheck) -> f64| p.checks.iter().map(f).fold(0.0, f64::max);
        let least =
            |f: fn(&MemberCheck) -> f64| p.checks.iter().map(f).fold(f64::INFINITY, f64::min);
        let unreachable = p.unreachable.as_deref();
        PlanKeys {
            duration_s: unreachable.is_none().then(|| p.plan.duration()),
            no_plan_reason: unreachable,
            unreachable_reason: unreachable,
            switch: p.plan.switch.map(|[theta, theta_dot]| SwitchKey { theta, theta_dot }),
            t_star_s: p.t_star,
            plan: PlanKey {
                kind,
                cruise_speed_rad_s,
                samples: p.plan.points.len(),
                integration: p.plan.integration.describe(),
                integration_step_s: p.plan.step,
                cruise_step_s: p.plan.cruise_step,
                integration_error_s: p.plan.integration_error_s,
                fallback_reason: p.fallback.as_deref(),
                dp_start_cost_s: p.dp_start_cost,
            },
            physics_check: PhysicsCheckKey {
                passed: unreachable.is_none().then_some(failed == 0),
                members: p.checks.len(),
                members_failed: failed,
                windowed: true,
                max_theta_error_rad: most(|c| c.max_theta_error_rad),
                min_friction_margin: least(|c| c.min_friction_margin),
                min_normal_force_n: least(|c| c.min_normal_force_n),
                method: "rigid body (x, y, φ), one unilateral Coulomb contact at the lowest corner (stick / slip / separate), RK4 over the palm's knots, restarted from the plan's state every window",
                window_s: physics::WINDOW_S,
                theta_tolerance_rad: physics::THETA_TOLERANCE,
                friction_margin: "1 − |f_t| / (μ f_n): 1 unloaded, 0 on the cone's edge",
                per_member: &p.checks,
            },
            family: p
                .members
                .iter()
                .enumerate()
                .map(|(member, m)| MemberKey { member, name: &m.name })
                .collect(),
            friction_stretches: p
                .stretches
                .iter()
                .map(|s| StretchKey {
                    t_start_s: s.t.0,
                    t_end_s: s.t.1,
                    friction_pushes: if s.side > 0.0 { "+x" } else { "-x" },
                })
                .collect(),
            slide_candidates: p.slide_candidates,
            slide: p.slide.map(|s| SlideKey {
                t_start_s: s.t.0,
                t_reverse_s: s.t.1,
                t_stop_s: s.t.2,
                relative_accel_m_s2: s.accel,
                peak_relative_speed_m_s: s.peak_speed,
                distance_m: s.distance,
                palm_reserve_m_s2: p.slide_reserve,
                stretch: StretchSpanKey {
                    t_start_s: s.stretch.t.0,
                    t_end_s: s.stretch.t.1,
                },
            }),
        }
    }
}

/// plan's summary.json.
#[derive(Serialize)]
struct PlanSummary<'a> {
    #[serde(flatten)]
    base: Base<'a>,
    #[serde(flatten)]
    plan: PlanKeys<'a>,
}

/// The error when a member fails (files are written so it can be looked at).
fn failed_error(p: &PlanResult) -> Error {
    let names: Vec<&str> = p
        .checks
        .iter()
        .filter(|c| !c.passed)
        .map(|c| c.name.as_str())
        .collect();
    Error::PhysicsCheck(format!(
        "{} of {} palm motions failed the physics check ({}); see summary.json",
        names.len(),
        p.checks.len(),
        names.join(", ")
    ))
}

/// A table of named columns (plan.csv, palm_family.csv), each a number or a word per row.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// Column names, in order.
    pub names: Vec<&'static str>,
    /// Columns of numbers (SI units), one per name but the last `words` names.
    pub numbers: Vec<Vec<f64>>,
    /// Columns of words (for example `mode`: `stick` / `slip`), after the numbers.
    pub words: Vec<Vec<&'static str>>,
}

impl Table {
    /// Rows as text, numbers written as Rust writes f64 (shortest round trip).
    fn rows(&self) -> impl Iterator<Item = Vec<String>> + '_ {
        let n = self.numbers.first().map_or(0, Vec::len);
        (0..n).map(move |k| {
            self.numbers
                .iter()
                .map(|c| c[k].to_string())
                .chain(self.words.iter().map(|c| c[k].to_string()))
                .collect()
        })
    }
}

fn write_table(out: &mut Staged, name: &str, table: &Table) -> Result<()> {
    let header: Vec<String> = table.names.iter().map(|n| n.to_string()).collect();
    crate::output::write_csv(out, name, &header, table.rows())
}

impl PlanResult {
    /// plan.csv: `t, theta, theta_dot, theta_ddot, alpha, beta_min, beta_max` (s, rad, rad/s,
    /// rad/s², m/s²) and `mode` (`slip` where the sliding member slides, else `stick`).
    pub fn plan_table(&self) -> Table {
        let slide_member = self.slide.and_then(|_| self.members.last());
        let n = self.plan.points.len();
        let mut numbers: Vec<Vec<f64>> = (0..7).map(|_| Vec::with_capacity(n)).collect();
        let mut mode = Vec::with_capacity(self.plan.points.len());
        for (k, q) in self.plan.points.iter().enumerate() {
            let (alpha, lo, hi) = family::nullspace_at(&self.model, q);
            let row = [q.t, q.theta, q.theta_dot, q.theta_ddot, alpha, lo, hi];
            for (column, x) in numbers.iter_mut().zip(row) {
                column.push(x);
            }
            let slipping = slide_member
                .is_some_and(|m| m.knots[k].slip_vel.abs() > physics::PLANNED_SLIP_SPEED);
            mode.push(if slipping { "slip" } else { "stick" });
        }
        Table {
            names: vec![
                "t",
                "theta",
                "theta_dot",
                "theta_ddot",
                "alpha",
                "beta_min",
                "beta_max",
                "mode",
            ],
            numbers,
            words: vec![mode],
        }
    }

    /// palm_family.csv: `member, t, palm_x, palm_y, block_x, block_y, theta` (index, s, m, rad),
    /// every member's knots thinned to at most 4000 rows.
    pub fn family_table(&self) -> Table {
        let mut numbers = vec![Vec::new(); 7];
        for (index, m) in self.members.iter().enumerate() {
            for k in thinned(m.knots.len(), 4000) {
                let knot = &m.knots[k];
                let c = knot.centre(&self.model);
                let row = [
                    index as f64,
                    knot.t,
                    knot.palm.x,
                    knot.palm.y,
                    c.x,
                    c.y,
                    knot.theta,
                ];
                for (column, x) in numbers.iter_mut().zip(row) {
                    column.push(x);
                }
            }
        }
        Table {
            names: vec![
                "member", "t", "palm_x", "palm_y", "block_x", "block_y", "theta",
            ],
            numbers,
            words: Vec::new(),
        }
    }

    /// What summary.json holds (the timings of the computation so far).
    pub fn summary(&self) -> Value {
        self.summary_with(&with_total(&self.timings, &[]))
    }

    fn summary_with(&self, timings: &[(String, f64)]) -> Value {
        to_json(&PlanSummary {
            base: Base::new(
                "plan",
                Subject::Scenario(&self.scenario),
                &self.grid,
                &self.backend,
                timings,
            ),
            plan: PlanKeys::of(self),
        })
    }

    /// The error to report when a member failed the physics check (the files are written
    /// first, so that the failure can be looked at).
    pub fn physics_error(&self) -> Option<Error> {
        (!self.passed()).then(|| failed_error(self))
    }

    /// Writes plan.csv, palm_family.csv, plan.png, palm_family.png and summary.json into `dir`.
    pub fn save(&self, dir: &Path) -> Result<Saved> {
        let p = self;
        let t = Instant::now();
        let plan_png = plot::plan::render(&plot::plan::PlanFigure {
            scenario: &p.scenario,
            field: &p.field,
            plan: &p.plan,
            stretches: &p.stretches,
            slide: p.slide.as_ref(),
            passed: p.passed(),
            fallback: p.fallback.as_deref(),
            no_plan: p.unreachable.as_deref(),
        })?;
        let family_png = plot::family::render(&plot::family::FamilyFigure {
            model: &p.model,
            scenario: &p.scenario,
            members: &p.members,
            checks: &p.checks,
            plan: &p.plan,
        })?;
        // The sliding member is last, with its check.
        let slide_png = match (&p.slide, p.members.last(), p.checks.last()) {
            (Some(slide), Some(member), Some(check)) => {
                Some(plot::slide::render(&plot::slide::SlideFigure {
                    scenario: &p.scenario,
                    member,
                    check,
                    slide,
                })?)
            }
            _ => None,
        };
        let t_render = secs(t);

        let t = Instant::now();
        let mut out = Staged::new(dir)?;
        if let Some(png) = &slide_png {
            out.write_bytes("slide.png", png)?;
        }
        write_table(&mut out, "plan.csv", &p.plan_table())?;
        write_table(&mut out, "palm_family.csv", &p.family_table())?;
        out.write_bytes("plan.png", &plan_png)?;
        out.write_bytes("palm_family.png", &family_png)?;
        let t_write = secs(t);
        let timings = with_total(&p.timings, &[("render", t_render), ("write", t_write)]);
        crate::jobs::commit_with_summary(out, timings, |t| p.summary_with(t))
    }
}
