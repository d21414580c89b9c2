//! `phasedp plan` and `phasedp animate`: a phase-plane plan, its family of palm motions, the
//! physics check of every member, and the files and figures.

use super::{finite_or_null, summary, Common, SolveArgs};
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::family::{self, FrictionStretch, Member, Schedule, Slide};
use crate::grid::Grid;
use crate::model::TippingModel;
use crate::output::Staged;
use crate::physics::{self, MemberCheck};
use crate::plan::{self, Plan, PlanKind};
use crate::plot;
use crate::scenario::Scenario;
use clap::Args;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of `plan`.
#[derive(Debug, Args, Clone)]
pub struct PlanArgs {
    /// A plan that takes exactly this many seconds (at least the optimum T*): full U up to a
    /// cruise speed, cruise, full L. Default: the time-optimal plan.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// How many palm motions (nullspace schedules) to generate: constant β fractions spread over
    /// [0, 1], then smooth sweeps across the interval.
    #[arg(long, default_value_t = 5, value_name = "N")]
    pub family: usize,
    /// One more member whose β fraction follows a CSV of `t, fraction` rows (seconds, [0, 1];
    /// times increasing; an optional header row).
    #[arg(long, value_name = "FILE")]
    pub schedule: Option<PathBuf>,
    /// Plan with sliding: in a stretch where the friction cone sets the limit, the palm slides
    /// under the pivot (constant relative acceleration, then deceleration back to rest).
    #[arg(long, conflicts_with = "duration")]
    pub slide: bool,
}

/// Options of `animate`.
#[derive(Debug, Args, Clone)]
pub struct AnimateArgs {
    /// The plan (as for `plan`; without --duration, animate plans twice the optimum T* so the
    /// family has nullspace room: along the time-optimal plan every member is the same).
    #[command(flatten)]
    pub plan: PlanArgs,
    /// Family members drawn side by side.
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub panels: usize,
    /// Slow motion: seconds of GIF per second of plan.
    #[arg(long, default_value_t = 10.0, value_name = "FACTOR")]
    pub slowdown: f64,
    /// Frames per second of the GIF.
    #[arg(long, default_value_t = 20, value_name = "FPS")]
    pub fps: u32,
}

/// Reads a schedule CSV: `t, fraction` rows, an optional header, times strictly increasing and
/// fractions in [0, 1].
pub fn read_schedule(path: &Path) -> Result<Vec<(f64, f64)>> {
    let bad = |what: String, allowed: &str| Error::InvalidOption {
        option: "--schedule".into(),
        value: format!("{} {what}", path.display()),
        allowed: allowed.into(),
    };
    let text = std::fs::read_to_string(path).map_err(|e| {
        bad(
            "(unreadable)".into(),
            &format!("must be a readable CSV file ({e})"),
        )
    })?;
    let mut rows: Vec<(f64, f64)> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let numbers: Option<Vec<f64>> = fields.iter().map(|f| f.parse::<f64>().ok()).collect();
        let Some(numbers) = numbers else {
            if rows.is_empty() && n == 0 {
                continue; // a header row
            }
            return Err(bad(
                format!("line {} (`{line}`)", n + 1),
                "each row must be two numbers: t (s), fraction",
            ));
        };
        let [t, f] = numbers[..] else {
            return Err(bad(
                format!("line {} (`{line}`)", n + 1),
                "each row must be two numbers: t (s), fraction",
            ));
        };
        if !(t.is_finite() && t >= 0.0) {
            return Err(bad(
                format!("line {} (t = {t})", n + 1),
                "times must be finite and >= 0 s",
            ));
        }
        if !(0.0..=1.0).contains(&f) {
            return Err(bad(
                format!("line {} (fraction {f})", n + 1),
                "fractions must lie in [0, 1] (0: β at the bottom of its interval, 1: at the top)",
            ));
        }
        if let Some(&(prev, _)) = rows.last() {
            if t <= prev {
                return Err(bad(
                    format!("line {} (t = {t} after t = {prev})", n + 1),
                    "times must increase strictly, row by row",
                ));
            }
        }
        rows.push((t, f));
    }
    if rows.is_empty() {
        return Err(bad(
            "(no rows)".into(),
            "needs at least one `t, fraction` row",
        ));
    }
    Ok(rows)
}

/// Everything `plan` and `animate` compute before they write.
pub struct Planned {
    /// The scenario.
    pub scenario: Scenario,
    /// Its model.
    pub model: TippingModel,
    /// The grid (used only by the DP fallback).
    pub grid: Grid,
    /// The backend (used only by the DP fallback and the figure's cone field).
    pub backend: Backend,
    /// The plan.
    pub plan: Plan,
    /// Why the curves failed, when the DP's rollout stands in.
    pub fallback: Option<String>,
    /// The time-optimal duration, s, when known.
    pub t_star: Option<f64>,
    /// The family (and the sliding member last, with --slide).
    pub members: Vec<Member>,
    /// The physics check of each member.
    pub checks: Vec<MemberCheck>,
    /// Friction-limited stretches of the first member.
    pub stretches: Vec<FrictionStretch>,
    /// The slide, with --slide.
    pub slide: Option<Slide>,
    /// How many slides were possible (one per friction stretch with room), with --slide.
    pub slide_candidates: usize,
    /// The DP's V(start), s, when the fallback ran.
    pub dp_start_cost: Option<f64>,
    /// Why there is no plan at all (the goal cannot be reached): the plan is then only the start
    /// and the family is empty.
    pub unreachable: Option<String>,
    /// Wall seconds: plan, family + check.
    pub timings: Vec<(&'static str, f64)>,
}

impl Planned {
    /// Whether every member passed (vacuously when there is no plan).
    pub fn passed(&self) -> bool {
        self.checks.iter().all(|c| c.passed)
    }
}

/// Plans, builds the family and checks it. `default_factor`: the duration (as a multiple of
/// T*) used when `--duration` is not given (None: the time-optimal plan).
pub fn make_plan(
    common: &Common,
    args: &PlanArgs,
    command: &str,
    default_factor: Option<f64>,
) -> Result<Planned> {
    let bad_duration = |d: f64, allowed: String| Error::InvalidOption {
        option: "--duration".into(),
        value: format!("{d} s"),
        allowed,
    };
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(bad_duration(
                d,
                "must be a positive number of seconds".into(),
            ));
        }
    }
    if args.family == 0 || args.family > 64 {
        return Err(Error::InvalidOption {
            option: "--family".into(),
            value: args.family.to_string(),
            allowed: "must be between 1 and 64 members".into(),
        });
    }
    let table = args.schedule.as_deref().map(read_schedule).transpose()?;
    let scenario = common.scenario()?;
    let model = TippingModel::new(&scenario);
    let [s0, s1] = scenario.start.state;
    if model.bounds(s0, s1).is_none() {
        return Err(Error::invalid(
            "start.state",
            format!("[{s0}, {s1}]"),
            "rolling contact cannot be kept there (the start must be a feasible state)",
        ));
    }
    let grid = Grid::new(&scenario);
    // The only grid work here is the figure's small cone field (and the DP fallback, which opens
    // its own): `auto` stays on the CPU rather than probe for a GPU.
    let backend = match common.backend {
        crate::backend::BackendChoice::Auto => Backend::Cpu,
        choice => Backend::open(choice)?,
    };
    let say = |line: String| {
        if !common.quiet {
            eprintln!("{line}");
        }
    };

    let t = Instant::now();
    let optimum = plan::time_optimal(&model, &scenario);
    let optimum_s = optimum.as_ref().ok().map(|p| p.duration());
    let duration = args
        .duration
        .or_else(|| default_factor.and_then(|k| optimum.as_ref().ok().map(|p| k * p.duration())));
    let mut fallback = None;
    let mut dp_start_cost = None;
    let mut unreachable = None;
    let plan = match (duration, optimum) {
        (Some(d), _) => {
            plan::with_duration(&model, &scenario, d).map_err(|e| bad_duration(d, e.to_string()))?
        }
        (None, Ok(p)) => p,
        (None, Err(why)) => {
            say(format!(
                "phasedp {command}: {why}; falling back to the DP's time-optimal rollout"
            ));
            fallback = Some(why.to_string());
            match dp_plan(common, &scenario, &model) {
                Ok((p, cost)) => {
                    dp_start_cost = cost;
                    p
                }
                Err(Error::Unreachable(reason)) => {
                    unreachable = Some(reason);
                    start_only(&scenario)
                }
                Err(e) => return Err(e),
            }
        }
    };
    let t_star = match plan.kind {
        PlanKind::TimeOptimal => Some(plan.duration()),
        PlanKind::FixedDuration { .. } => optimum_s,
        PlanKind::DpRollout => None,
    };
    let t_plan = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let mut schedules = family::default_schedules(args.family);
    if let Some(rows) = table {
        schedules.push(Schedule::Table(rows));
    }
    let mut members: Vec<Member> = if unreachable.is_some() {
        Vec::new()
    } else {
        schedules
            .iter()
            .map(|s| family::member(&model, &plan, s, &s.label()))
            .collect()
    };
    let stretches = members
        .first()
        .map_or(Vec::new(), |m| family::friction_stretches(&model, m));
    let mut slide = None;
    let body = physics::Body::new(&scenario);
    let mut slide_candidates = 0;
    if args.slide && !members.is_empty() {
        // The longest slide that the physics check confirms (sliding on the cone's edge can be
        // unstable); if none is confirmed, the plan rolls throughout.
        let candidates = family::sliding_members(&model, &members[0]);
        slide_candidates = candidates.len();
        let confirmed = candidates
            .into_iter()
            .find(|(m, _)| physics::check_member(&model, &body, m).passed);
        match confirmed {
            Some((m, s)) => {
                members.push(m);
                slide = Some(s);
            }
            None if slide_candidates == 0 => say(format!(
                "phasedp {command}: no friction-limited stretch leaves the palm room to slide within its bounds; the plan rolls throughout"
            )),
            None => say(format!(
                "phasedp {command}: none of the {slide_candidates} possible slides passes the physics check (sliding on the friction cone's edge diverges here); the plan rolls throughout"
            )),
        }
    }
    let checks: Vec<MemberCheck> = {
        use rayon::prelude::*;
        members
            .par_iter()
            .map(|m| physics::check_member(&model, &body, m))
            .collect()
    };
    let t_check = t.elapsed().as_secs_f64();
    Ok(Planned {
        scenario,
        model,
        grid,
        backend,
        plan,
        fallback,
        t_star,
        members,
        checks,
        stretches,
        slide,
        slide_candidates,
        dp_start_cost,
        unreachable,
        timings: vec![("plan", t_plan), ("family_and_physics", t_check)],
    })
}

/// The plan of a scenario without one: the start alone.
fn start_only(scenario: &Scenario) -> Plan {
    let [theta, theta_dot] = scenario.start.state;
    Plan {
        points: vec![plan::PlanPoint {
            t: 0.0,
            theta,
            theta_dot,
            theta_ddot: f64::NAN,
        }],
        switch: None,
        kind: PlanKind::DpRollout,
        forward_curve: Vec::new(),
        backward_curve: Vec::new(),
        step: 0.0,
        cruise_step: 0.0,
        integration_error_s: 0.0,
    }
}

/// The DP's time-optimal rollout as a plan (when the curves fail), with its V(start).
fn dp_plan(
    common: &Common,
    scenario: &Scenario,
    model: &TippingModel,
) -> Result<(Plan, Option<f64>)> {
    let prepared = super::prepare(common, &SolveArgs::default(), "plan (DP fallback)", 1)?;
    let solution = prepared
        .backend
        .solve(&prepared.problem, &prepared.options, |_, _| {})?;
    let [s0, s1] = scenario.start.state;
    let cost = crate::rollout::choice(&prepared.problem, &solution, s0 as f32, s1 as f32)
        .map(|c| c.cost as f64)
        .filter(|c| c.is_finite());
    let Some(cost) = cost else {
        return Err(Error::Unreachable(
            "the goal cannot be reached from the start while keeping rolling contact (the DP finds no plan either)".into(),
        ));
    };
    let plan = plan::from_controller(model, scenario, 1e-5, 10.0 * cost + 1.0, |_, theta, v| {
        crate::rollout::choice(&prepared.problem, &solution, theta as f32, v as f32)
            .filter(|c| c.cost.is_finite())
            .map(|c| c.theta_ddot as f64)
    })
    .map_err(Error::Unreachable)?;
    Ok((plan, Some(cost)))
}

/// Every `stride`-th index of `0..n` and the last, so tables stay a few thousand rows.
fn thinned(n: usize, max_rows: usize) -> impl Iterator<Item = usize> {
    let stride = n.div_ceil(max_rows).max(1);
    (0..n).filter(move |k| k % stride == 0 || *k + 1 == n)
}

/// The plan's `summary.json` keys (shared by `plan` and `animate`).
fn plan_summary(p: &Planned) -> serde_json::Map<String, Value> {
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
                "stretch": {"t_start_s": s.stretch.t.0, "t_end_s": s.stretch.t.1},
            })
        }),
    );
    map
}

fn report(common: &Common, p: &Planned, command: &str) {
    if common.quiet {
        return;
    }
    if let Some(reason) = &p.unreachable {
        eprintln!("phasedp {command}: no plan: {reason} (duration_s: null)");
        return;
    }
    let what = match p.plan.kind {
        PlanKind::TimeOptimal => "time-optimal plan".to_string(),
        PlanKind::FixedDuration { cruise_speed } => {
            format!("fixed-duration plan (cruise at {cruise_speed:.4} rad/s)")
        }
        PlanKind::DpRollout => "DP rollout (the curves failed)".to_string(),
    };
    eprintln!(
        "phasedp {command}: {what}, {:.6} s{}; integration error {:.2e} s",
        p.plan.duration(),
        p.plan.switch.map_or(String::new(), |[a, b]| format!(
            ", switch at ({a:.4} rad, {b:.4} rad/s)"
        )),
        p.plan.integration_error_s
    );
    let failed: Vec<&MemberCheck> = p.checks.iter().filter(|c| !c.passed).collect();
    if failed.is_empty() {
        eprintln!(
            "physics check passed for all {} members (θ within {:.2e} rad, least friction margin {:.2e}, least normal force {:.4} N)",
            p.checks.len(),
            p.checks.iter().map(|c| c.max_theta_error_rad).fold(0.0, f64::max),
            p.checks.iter().map(|c| c.min_friction_margin).fold(f64::INFINITY, f64::min),
            p.checks.iter().map(|c| c.min_normal_force_n).fold(f64::INFINITY, f64::min),
        );
    }
    for c in failed {
        eprintln!(
            "PHYSICS CHECK FAILED for member `{}`: {}",
            c.name,
            c.failures.join("; ")
        );
    }
}

/// The error when a member fails (files are written so it can be looked at).
fn failed_error(p: &Planned) -> Error {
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

/// `phasedp plan`.
pub fn plan(common: &Common, args: &PlanArgs) -> Result<()> {
    let total = Instant::now();
    let p = make_plan(common, args, "plan", None)?;
    let t = Instant::now();
    let mut background = p.scenario.clone();
    background.grid.size = [240, 240];
    let field = p.backend.cone_field(&p.model, &Grid::new(&background))?;
    let plan_png = plot::plan::render(&plot::plan::PlanFigure {
        scenario: &p.scenario,
        field: &field,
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
    let t_render = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let mut out = Staged::new(&common.out)?;
    let slide_member = p
        .slide
        .map(|_| p.members.last().expect("the sliding member"));
    out.write("plan.csv", |w| {
        use std::io::Write;
        writeln!(
            w,
            "t,theta,theta_dot,theta_ddot,alpha,beta_min,beta_max,mode"
        )?;
        for (k, q) in p.plan.points.iter().enumerate() {
            let (alpha, lo, hi) = family::nullspace_at(&p.model, q);
            let slipping = slide_member
                .is_some_and(|m| m.knots[k].slip_vel.abs() > physics::PLANNED_SLIP_SPEED);
            writeln!(
                w,
                "{},{},{},{},{},{},{},{}",
                q.t,
                q.theta,
                q.theta_dot,
                q.theta_ddot,
                alpha,
                lo,
                hi,
                if slipping { "slip" } else { "stick" }
            )?;
        }
        Ok(())
    })?;
    out.write("palm_family.csv", |w| {
        use std::io::Write;
        writeln!(w, "member,t,palm_x,palm_y,block_x,block_y,theta")?;
        for (index, m) in p.members.iter().enumerate() {
            for k in thinned(m.knots.len(), 4000) {
                let knot = &m.knots[k];
                let c = knot.centre(&p.model);
                writeln!(
                    w,
                    "{index},{},{},{},{},{},{}",
                    knot.t, knot.palm.x, knot.palm.y, c.x, c.y, knot.theta
                )?;
            }
        }
        Ok(())
    })?;
    out.write_bytes("plan.png", &plan_png)?;
    out.write_bytes("palm_family.png", &family_png)?;
    let t_write = t.elapsed().as_secs_f64();
    let mut timings = p.timings.clone();
    timings.extend([
        ("render", t_render),
        ("write", t_write),
        ("total", total.elapsed().as_secs_f64()),
    ]);
    let mut map = summary("plan", &p.scenario, &p.grid, &p.backend, &timings);
    map.extend(plan_summary(&p));
    let text = serde_json::to_string_pretty(&Value::Object(map)).expect("JSON of plain values");
    out.write_bytes("summary.json", text.as_bytes())?;
    out.commit()?;
    report(common, &p, "plan");
    if !common.quiet {
        eprintln!(
            "wrote plan.csv, palm_family.csv, plan.png, palm_family.png, summary.json to {}",
            common.out.display()
        );
    }
    if p.passed() {
        Ok(())
    } else {
        Err(failed_error(&p))
    }
}

/// `phasedp animate`.
pub fn animate(common: &Common, args: &AnimateArgs) -> Result<()> {
    let total = Instant::now();
    if args.panels == 0 || args.panels > 6 {
        return Err(Error::InvalidOption {
            option: "--panels".into(),
            value: args.panels.to_string(),
            allowed: "must be between 1 and 6".into(),
        });
    }
    if !(args.slowdown.is_finite() && args.slowdown > 0.0 && args.slowdown <= 1000.0) {
        return Err(Error::InvalidOption {
            option: "--slowdown".into(),
            value: args.slowdown.to_string(),
            allowed: "must be a number in (0, 1000]".into(),
        });
    }
    if args.fps == 0 || args.fps > 50 {
        return Err(Error::InvalidOption {
            option: "--fps".into(),
            value: args.fps.to_string(),
            allowed: "must be between 1 and 50 frames per second".into(),
        });
    }
    let default_factor = if args.plan.slide { None } else { Some(2.0) };
    let p = make_plan(common, &args.plan, "animate", default_factor)?;
    let t = Instant::now();
    let gif = plot::animate::render(&plot::animate::Animation {
        figure: plot::family::FamilyFigure {
            model: &p.model,
            scenario: &p.scenario,
            members: &p.members,
            checks: &p.checks,
            plan: &p.plan,
        },
        panels: args.panels,
        slowdown: args.slowdown,
        fps: args.fps,
    })?;
    let t_render = t.elapsed().as_secs_f64();
    let mut out = Staged::new(&common.out)?;
    out.write_bytes("plan.gif", &gif.bytes)?;
    let mut timings = p.timings.clone();
    timings.extend([
        ("render", t_render),
        ("total", total.elapsed().as_secs_f64()),
    ]);
    let mut map = summary("animate", &p.scenario, &p.grid, &p.backend, &timings);
    map.extend(plan_summary(&p));
    map.insert(
        "animation".into(),
        json!({"frames": gif.frames, "fps": args.fps, "slowdown": args.slowdown, "members_shown": gif.members_shown, "size_px": [gif.width, gif.height]}),
    );
    let text = serde_json::to_string_pretty(&Value::Object(map)).expect("JSON of plain values");
    out.write_bytes("summary.json", text.as_bytes())?;
    out.commit()?;
    report(common, &p, "animate");
    if !common.quiet {
        eprintln!(
            "wrote plan.gif ({} frames, {}x{} px) and summary.json to {}",
            gif.frames,
            gif.width,
            gif.height,
            common.out.display()
        );
    }
    if p.passed() {
        Ok(())
    } else {
        Err(failed_error(&p))
    }
}
