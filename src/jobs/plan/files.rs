//! What a plan writes: its summary.json keys, the tables (plan.csv, palm_family.csv) and
//! `save`.

use super::*;

/// Every `stride`-th index of `0..n` and the last, so tables stay a few thousand rows.
fn thinned(n: usize, max_rows: usize) -> impl Iterator<Item = usize> {
    let stride = n.div_ceil(max_rows).max(1);
    (0..n).filter(move |k| k % stride == 0 || *k + 1 == n)
}

/// The plan's `summary.json` keys (shared by `plan` and `animate`).
pub(crate) fn plan_summary(p: &PlanResult) -> serde_json::Map<String, Value> {
    let mut map = serde_json::Map::new();
    map.insert(
        "duration_s".into(),
        if p.unreachable.is_some() {
            Value::Null
        } else {
            json!(p.plan.duration())
        },
    );
    map.insert("no_plan_reason".into(), json!(p.unreachable));
    crate::jobs::insert_reason(&mut map, p.unreachable.as_deref());
    map.insert(
        "switch".into(),
        p.plan
            .switch
            .map_or(Value::Null, |[a, b]| json!({"theta": a, "theta_dot": b})),
    );
    map.insert(
        "t_star_s".into(),
        p.t_star.map_or(Value::Null, |t| json!(t)),
    );
    let (kind, cruise) = match p.plan.kind {
        PlanKind::TimeOptimal => ("time_optimal", Value::Null),
        PlanKind::FixedDuration { cruise_speed } => ("fixed_duration", json!(cruise_speed)),
        PlanKind::DpRollout => ("dp_rollout", Value::Null),
        PlanKind::FrictionEdge { .. } => ("friction_edge", Value::Null),
    };
    map.insert(
        "plan".into(),
        json!({
            "kind": kind,
            "cruise_speed_rad_s": cruise,
            "samples": p.plan.points.len(),
            "integration": "RK4 in time on the f64 model, fixed step; error = |T(step) − T(step/2)|",
            "integration_step_s": p.plan.step,
            "cruise_step_s": p.plan.cruise_step,
            "integration_error_s": finite_or_null(p.plan.integration_error_s),
            "fallback_reason": p.fallback,
            "dp_start_cost_s": p.dp_start_cost,
        }),
    );
    let failed = p.checks.iter().filter(|c| !c.passed).count();
    let fold = |f: fn(&MemberCheck) -> f64, max: bool| {
        p.checks
            .iter()
            .map(f)
            .fold(if max { 0.0 } else { f64::INFINITY }, |a, b| {
                if max {
                    a.max(b)
                } else {
                    a.min(b)
                }
            })
    };
    map.insert(
        "physics_check".into(),
        json!({
            "passed": if p.unreachable.is_some() { Value::Null } else { json!(failed == 0) },
            "members": p.checks.len(),
            "members_failed": failed,
            "windowed": true,
            "max_theta_error_rad": fold(|c| c.max_theta_error_rad, true),
            "min_friction_margin": finite_or_null(fold(|c| c.min_friction_margin, false)),
            "min_normal_force_n": finite_or_null(fold(|c| c.min_normal_force_n, false)),
            "method": "rigid body (x, y, φ), one unilateral Coulomb contact at the lowest corner (stick / slip / separate), RK4 over the palm's knots, restarted from the plan's state every window",
            "window_s": physics::WINDOW_S,
            "theta_tolerance_rad": physics::THETA_TOLERANCE,
            "friction_margin": "1 − |f_t| / (μ f_n): 1 unloaded, 0 on the cone's edge",
            "per_member": p.checks,
        }),
    );
    map.insert(
        "family".into(),
        Value::Array(
            p.members
                .iter()
                .enumerate()
                .map(|(k, m)| json!({"member": k, "name": m.name}))
                .collect(),
        ),
    );
    map.insert(
        "friction_stretches".into(),
        Value::Array(
            p.stretches
                .iter()
                .map(|s| json!({"t_start_s": s.t.0, "t_end_s": s.t.1, "friction_pushes": if s.side > 0.0 {"+x"} else {"-x"}}))
                .collect(),
        ),
    );
    map.insert("slide_candidates".into(), json!(p.slide_candidates));
    map.insert(
        "slide".into(),
        p.slide.map_or(Value::Null, |s| {
            json!({
                "t_start_s": s.t.0, "t_reverse_s": s.t.1, "t_stop_s": s.t.2,
                "relative_accel_m_s2": s.accel, "peak_relative_speed_m_s": s.peak_speed,
                "distance_m": s.distance,
                "palm_reserve_m_s2": p.slide_reserve,
                "stretch": {"t_start_s": s.stretch.t.0, "t_end_s": s.stretch.t.1},
            })
        }),
    );
    map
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
        let timings = with_total(&self.timings, &[]);
        let mut map = base_summary("plan", &self.scenario, &self.grid, &self.backend, &timings);
        map.extend(plan_summary(self));
        Value::Object(map)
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
        crate::jobs::commit_with_summary(out, timings, |t| {
            let mut map = base_summary("plan", &p.scenario, &p.grid, &p.backend, t);
            map.extend(plan_summary(p));
            Value::Object(map)
        })
    }
}
