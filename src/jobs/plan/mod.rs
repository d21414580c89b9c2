//! The plan job: a phase-plane plan (forward U and backward L curves with a switch, or a fixed
//! duration), the nullspace family of palm motions, the independent physics check of every
//! member (the animate job, the plan as a GIF, is `animate.rs`).

use super::solve::prepare;
use super::{check_start, on_backend, secs, with_total, Saved, Timings};
use crate::error::{Error, Result};
use crate::model::tipping::family::{self, FrictionStretch, Member, Schedule, Slide};
use crate::model::tipping::physics::{self, MemberCheck};
use crate::model::tipping::plan::{self, Plan, PlanKind};
use crate::model::tipping::problem::start_cost;
use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;
use crate::output::plot;
use crate::output::Staged;
use crate::progress::Progress;
use crate::solver::backend::{Backend, BackendInfo};
use crate::solver::cone::ConeField;
use crate::solver::dp::SolveOptions;
use crate::solver::grid::Grid;
use serde_json::Value;
use std::path::Path;
use std::time::Instant;

/// The longest plan asked for with a duration, s: the plan's samples, and so its work and
/// memory, grow linearly with its duration (measured: 17 s and 0.85 GB for 1000 s).
pub const MAX_DURATION_S: f64 = 120.0;

/// The most members a family may have.
pub const MAX_FAMILY: usize = 64;

/// What to plan.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanOptions {
    /// A plan of exactly this many seconds (at least the optimum T*), or the time-optimal plan.
    pub duration: Option<f64>,
    /// How many palm motions: constant β fractions spread over [0, 1], then smooth sweeps.
    pub family: usize,
    /// One more member whose β fraction follows `(t s, fraction)` rows (times strictly
    /// increasing, fractions in [0, 1]).
    pub schedule: Option<Vec<(f64, f64)>>,
    /// Slide in a stretch where the friction cone sets the limit.
    pub slide: bool,
    /// Slide this many metres ([`family::slide_by_distance`]: the time-optimal plan where its
    /// friction stretches have room, else a plan along the friction cone's edge); not with
    /// `duration` or `slide`.
    pub slide_distance: Option<f64>,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            duration: None,
            family: 5,
            schedule: None,
            slide: false,
            slide_distance: None,
        }
    }
}

impl PlanOptions {
    /// Checks every option, naming it (the scenario and the start are checked by the job).
    pub fn validate(&self) -> Result<()> {
        if let Some(d) = self.duration {
            if !(d.is_finite() && d > 0.0 && d <= MAX_DURATION_S) {
                return Err(Error::option(
                    "duration",
                    format!("{d} s"),
                    format!("must be a positive number of seconds, at most {MAX_DURATION_S} s (the plan's work and memory grow with its duration)"),
                ));
            }
        }
        if self.family == 0 || self.family > 64 {
            return Err(Error::InvalidOption {
                option: "family".into(),
                value: self.family.to_string(),
                allowed: "must be between 1 and 64 members".into(),
            });
        }
        if let Some(d) = self.slide_distance {
            if !(d.is_finite() && d > 0.0 && d <= family::MAX_SLIDE_DISTANCE) {
                return Err(Error::option(
                    "slide_distance",
                    format!("{d} m"),
                    format!(
                        "must be a positive distance in metres, at most {} m",
                        family::MAX_SLIDE_DISTANCE
                    ),
                ));
            }
            if self.slide || self.duration.is_some() {
                return Err(Error::option(
                    "slide_distance",
                    format!("{d} m"),
                    "brings its own plan (the time-optimal one, or one along the friction cone's edge): give it without slide and duration",
                ));
            }
        }
        if let Some(rows) = &self.schedule {
            check_schedule(rows, "(given)")?;
        }
        Ok(())
    }
}

/// The largest schedule file, bytes (a million rows of `t, fraction`).
pub const MAX_SCHEDULE_BYTES: u64 = 32 << 20;

/// Reads a schedule CSV: `t, fraction` rows, an optional header, times strictly increasing and
/// fractions in [0, 1]. Quoted fields and `#` comment lines are fine.
pub fn read_schedule(path: &Path) -> Result<Vec<(f64, f64)>> {
    let name = path.display().to_string();
    let bad =
        |what: String, allowed: &str| Error::option("schedule", format!("{name} {what}"), allowed);
    let bytes = crate::input::read_bounded(path, MAX_SCHEDULE_BYTES).map_err(|r| {
        Error::option(
            "schedule",
            crate::text::cut(&name, 200),
            format!(
                "must be a CSV file of `t, fraction` rows, at most {MAX_SCHEDULE_BYTES} bytes: it {}",
                r.words()
            ),
        )
    })?;
    let text = String::from_utf8(bytes)
        .map_err(|_| bad("(not text)".into(), "must be a UTF-8 CSV file"))?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let mut rows: Vec<(f64, f64)> = Vec::new();
    for (n, record) in reader.records().enumerate() {
        let record =
            record.map_err(|e| bad(format!("row {}", n + 1), &format!("must be CSV ({e})")))?;
        let line = record.position().map_or(n as u64 + 1, |p| p.line());
        if record.iter().all(str::is_empty) {
            continue;
        }
        let numbers: Option<Vec<f64>> = record.iter().map(|f| f.parse::<f64>().ok()).collect();
        let Some(numbers) = numbers else {
            if rows.is_empty() && n == 0 {
                continue; // a header row
            }
            return Err(bad(
                format!(
                    "line {line} (`{}`)",
                    record.iter().collect::<Vec<_>>().join(",")
                ),
                "each row must be two numbers: t (s), fraction",
            ));
        };
        let [t, f] = numbers[..] else {
            return Err(bad(
                format!(
                    "line {line} (`{}`)",
                    record.iter().collect::<Vec<_>>().join(",")
                ),
                "each row must be two numbers: t (s), fraction",
            ));
        };
        rows.push((t, f));
    }
    check_schedule(&rows, &name)?;
    Ok(rows)
}

/// Checks schedule rows: at least one, finite times >= 0 strictly increasing, fractions in [0, 1].
pub fn check_schedule(rows: &[(f64, f64)], source: &str) -> Result<()> {
    let bad = |what: String, allowed: &str| {
        Error::option("schedule", format!("{source} {what}"), allowed)
    };
    if rows.is_empty() {
        return Err(bad(
            "(no rows)".into(),
            "needs at least one `t, fraction` row",
        ));
    }
    for (n, &(t, f)) in rows.iter().enumerate() {
        if !(t.is_finite() && t >= 0.0) {
            return Err(bad(
                format!("row {} (t = {t})", n + 1),
                "times must be finite and >= 0 s",
            ));
        }
        if !(0.0..=1.0).contains(&f) {
            return Err(bad(
                format!("row {} (fraction {f})", n + 1),
                "fractions must lie in [0, 1] (0: β at the bottom of its interval, 1: at the top)",
            ));
        }
        if n > 0 && t <= rows[n - 1].0 {
            return Err(bad(
                format!("row {} (t = {t} after t = {})", n + 1, rows[n - 1].0),
                "times must increase strictly, row by row",
            ));
        }
    }
    Ok(())
}

/// Plans `scenario`, builds the family and checks every member.
pub fn plan(
    scenario: &Scenario,
    options: &PlanOptions,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<PlanResult> {
    let _work = crate::solver::gpu::work::begin();
    make_plan(scenario, options, backend, progress, "plan", None)
}

/// Everything `plan` and `animate` compute before they write.
#[derive(Clone, Debug)]
pub struct PlanResult {
    /// The scenario.
    pub scenario: Scenario,
    /// Its model.
    pub model: TippingModel,
    /// The grid (used only by the DP fallback).
    pub grid: Grid,
    /// The backend (used only by the DP fallback and the figure's cone field).
    pub backend: BackendInfo,
    /// The cone field behind plan.png (240 × 240 nodes).
    pub field: ConeField,
    /// The plan.
    pub plan: Plan,
    /// Why the curves failed, when the DP's rollout stands in.
    pub fallback: Option<String>,
    /// The time-optimal duration, s, when known.
    pub t_star: Option<f64>,
    /// The family (and the sliding member last, with --slide).
    pub members: Vec<Member>,
    /// The β rule of each rolling member, in the order of `members` (a sliding member has none).
    pub schedules: Vec<Schedule>,
    /// The physics check of each member.
    pub checks: Vec<MemberCheck>,
    /// Friction-limited stretches of the first member.
    pub stretches: Vec<FrictionStretch>,
    /// The slide, with --slide.
    pub slide: Option<Slide>,
    /// How many slides were possible (one per friction stretch with room), with --slide.
    pub slide_candidates: usize,
    /// The palm's x acceleration the plan holds back for a slide of a given distance, m/s².
    pub slide_reserve: Option<f64>,
    /// The DP's V(start), s, when the fallback ran.
    pub dp_start_cost: Option<f64>,
    /// Why there is no plan at all (the goal cannot be reached): the plan is then only the start
    /// and the family is empty.
    pub unreachable: Option<String>,
    /// Wall seconds: plan, family + check.
    pub timings: Timings,
}

impl PlanResult {
    /// Whether every member passed (vacuously when there is no plan).
    pub fn passed(&self) -> bool {
        self.checks.iter().all(|c| c.passed)
    }
}

/// The name of the member whose palm stays nearest home ([`family::near_home_schedule`]).
pub const NEAR_HOME: &str = "palm near home";

/// Plans, builds the family and checks it. `default_factor`: the duration (as a multiple of
/// T*) used when `--duration` is not given (None: the time-optimal plan).
///
/// Long for a reason: the plan, its family and their checks in the order a reader follows them (the
/// choice of plan, the members, the slide, the checks, the background field); its option checks are
/// `PlanOptions::validate`.
pub(super) fn make_plan(
    scenario: &Scenario,
    args: &PlanOptions,
    backend: &Backend,
    progress: &dyn Progress,
    command: &str,
    default_factor: Option<f64>,
) -> Result<PlanResult> {
    args.validate()?;
    let bad_duration = |d: f64, allowed: String| Error::InvalidOption {
        option: "duration".into(),
        value: format!("{d} s"),
        allowed,
    };
    let table = args.schedule.clone();
    scenario.validate()?;
    let scenario = scenario.clone();
    let model = TippingModel::new(&scenario);
    check_start(&model, &scenario)?;
    let grid = Grid::new(&scenario);
    let say = |line: String| progress.notice(&line);

    let t = Instant::now();
    if let Some(reason) = model.start_blocked(&scenario) {
        if let Some(d) = args.duration {
            return Err(bad_duration(
                d,
                format!("no plan of any duration exists: {reason}"),
            ));
        }
    }
    let blocked = model.start_blocked(&scenario);
    let optimum = plan::time_optimal(&model, &scenario);
    let optimum_s = optimum.as_ref().ok().map(|p| p.duration());
    let duration = args
        .duration
        .or_else(|| default_factor.and_then(|k| optimum.as_ref().ok().map(|p| k * p.duration())));
    let mut fallback = None;
    let mut dp_start_cost = None;
    let mut unreachable = None;
    // A slide of a given distance brings its own plan: one that holds palm acceleration back.
    let mut distance_slide = match (args.slide_distance, &blocked) {
        (Some(d), None) => Some(
            family::slide_by_distance(&model, &scenario, d, |m| {
                physics::check_member(&model, &physics::Body::new(&scenario), m).passed
            })
            .map_err(|why| Error::option("slide_distance", format!("{d} m"), why))?,
        ),
        _ => None,
    };
    let plan = match (&distance_slide, duration, optimum) {
        _ if blocked.is_some() => {
            unreachable = blocked;
            start_only(&scenario)
        }
        (Some(slide), _, _) => slide.plan.clone(),
        (None, Some(d), _) => {
            plan::with_duration(&model, &scenario, d).map_err(|e| bad_duration(d, e.to_string()))?
        }
        (None, None, Ok(p)) => p,
        (None, None, Err(why)) => {
            say(format!(
                "phasedp {command}: {why}; falling back to the DP's time-optimal rollout"
            ));
            fallback = Some(why.to_string());
            match dp_plan(&scenario, &model, backend, progress) {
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
        PlanKind::FrictionEdge { .. } => optimum_s,
    };
    let t_plan = secs(t);

    let t = Instant::now();
    let mut schedules = family::default_schedules(args.family);
    if let Some(rows) = table {
        schedules.push(Schedule::Table(rows));
    }
    let mut member_schedules: Vec<Schedule> = Vec::new();
    let mut members: Vec<Member> = if unreachable.is_some() {
        Vec::new()
    } else {
        // After the fractions and sweeps: the palm of least acceleration (policy_palm.npy's
        // choice) and the palm that stays nearest home.
        let mut named: Vec<(Schedule, String)> =
            schedules.iter().map(|s| (s.clone(), s.label())).collect();
        let at = args.family.min(named.len());
        named.insert(at, (Schedule::LeastNorm, Schedule::LeastNorm.label()));
        named.insert(
            at + 1,
            (family::near_home_schedule(&model, &plan), NEAR_HOME.into()),
        );
        member_schedules = named.iter().map(|(s, _)| s.clone()).collect();
        named
            .iter()
            .map(|(s, name)| family::member(&model, &plan, s, name))
            .collect()
    };
    let stretches = members
        .first()
        .map_or(Vec::new(), |m| family::friction_stretches(&model, m));
    let mut slide = None;
    let body = physics::Body::new(&scenario);
    let mut slide_candidates = 0;
    let mut slide_reserve = None;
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
    if let Some(ds) = distance_slide.take() {
        members.push(ds.member);
        slide = Some(ds.slide);
        slide_reserve = Some(ds.reserve);
        slide_candidates = 1;
    }
    let checks: Vec<MemberCheck> = {
        use rayon::prelude::*;
        members
            .par_iter()
            .map(|m| physics::check_member(&model, &body, m))
            .collect()
    };
    let t_check = secs(t);
    if progress.cancelled() {
        return Err(Error::Cancelled);
    }
    let t = Instant::now();
    let mut background = scenario.clone();
    background.grid.size = [240, 240];
    let field = backend.cone_field(&model, &Grid::new(&background))?;
    let t_field = secs(t);
    Ok(PlanResult {
        scenario,
        model,
        grid,
        backend: backend.info(),
        field,
        plan,
        fallback,
        t_star,
        members,
        schedules: member_schedules,
        checks,
        stretches,
        slide,
        slide_candidates,
        slide_reserve,
        dp_start_cost,
        unreachable,
        timings: vec![
            ("plan".into(), t_plan),
            ("family_and_physics".into(), t_check),
            ("figure_field".into(), t_field),
        ],
    })
}

/// A live simulation of `scenario` with the robot's margins ([`Scenario::for_robot`]) along a
/// plan of `duration` seconds, or `factor` times the optimum, or the time-optimal plan
/// ([`plan_only`], which checks them); the block starts on the plan's start, the palm at the
/// origin at rest, β at the middle. Plans run on the CPU ([`super::backend_for_plans`]).
pub fn live(
    scenario: &Scenario,
    duration: Option<f64>,
    factor: Option<f64>,
) -> Result<crate::model::tipping::live::Live> {
    let planned = scenario.for_robot();
    let plan = plan_only(
        &planned,
        duration,
        factor,
        &Backend::Cpu,
        &crate::progress::Silent,
    )?;
    Ok(crate::model::tipping::live::Live::on_plan(
        &planned,
        std::sync::Arc::new(plan),
    ))
}

/// The plan alone, for the live simulation of `phasedp serve` ([`crate::model::tipping::live`]): `duration`
/// seconds, or `factor` times the optimum T*, or the time-optimal plan (the DP's rollout where
/// the curves fail). No family, no physics check, no figure: those are `plan`'s.
pub fn plan_only(
    scenario: &Scenario,
    duration: Option<f64>,
    factor: Option<f64>,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<Plan> {
    scenario.validate()?;
    if let Some(k) = factor {
        if !(k.is_finite() && (1.0..=MAX_DURATION_FACTOR).contains(&k)) {
            return Err(Error::option(
                "duration_factor",
                k.to_string(),
                format!("must be a multiple of the optimum T* between 1 and {MAX_DURATION_FACTOR}"),
            ));
        }
        if duration.is_some() {
            return Err(Error::option(
                "duration_factor",
                k.to_string(),
                "cannot be given with a duration in seconds: give one of them",
            ));
        }
    }
    let model = TippingModel::new(scenario);
    check_start(&model, scenario)?;
    if let Some(reason) = model.start_blocked(scenario) {
        return Err(Error::Unreachable(reason));
    }
    let optimum = plan::time_optimal(&model, scenario);
    let duration = match (duration, factor) {
        (Some(d), _) => Some(d),
        (None, Some(k)) => match &optimum {
            Ok(p) => Some(k * p.duration()),
            Err(why) => {
                return Err(Error::option(
                    "duration_factor",
                    k.to_string(),
                    format!("needs the optimum T*, and the curves give none here ({why}): give a duration in seconds"),
                ))
            }
        },
        (None, None) => None,
    };
    match (duration, optimum) {
        (Some(d), _) => {
            if !(d.is_finite() && d > 0.0 && d <= MAX_DURATION_S) {
                return Err(Error::option(
                    "duration",
                    format!("{d} s"),
                    format!("must be a positive number of seconds, at most {MAX_DURATION_S} s"),
                ));
            }
            plan::with_duration(&model, scenario, d)
                .map_err(|e| Error::option("duration", format!("{d} s"), e.to_string()))
        }
        (None, Ok(p)) => Ok(p),
        (None, Err(_)) => dp_plan(scenario, &model, backend, progress).map(|(p, _)| p),
    }
}

/// The longest plan [`plan_only`] makes from a multiple of T*.
pub const MAX_DURATION_FACTOR: f64 = 20.0;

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
        integration: plan::Integration::Time,
    }
}

/// The DP's time-optimal rollout as a plan (when the curves fail), with its V(start).
fn dp_plan(
    scenario: &Scenario,
    model: &TippingModel,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<(Plan, Option<f64>)> {
    let options = SolveOptions::default();
    let prepared = prepare(
        scenario,
        &options,
        backend,
        progress,
        1,
        "plan (DP fallback)",
    )?;
    let (solution, _) = on_backend(backend, progress, |b| {
        b.solve_with(&prepared.problem, &prepared.options, progress)
    })?;
    let Some(cost) = start_cost(&prepared.problem, &solution, scenario) else {
        return Err(Error::Unreachable(
            crate::model::tipping::plan::unreachable_reason(model, scenario),
        ));
    };
    let plan = plan::from_controller(model, scenario, 1e-5, 10.0 * cost + 1.0, |_, theta, v| {
        crate::solver::rollout::choice(&prepared.problem, &solution, theta as f32, v as f32)
            .filter(|c| c.cost.is_finite())
            .map(|c| c.theta_ddot as f64)
    })
    .map_err(Error::Unreachable)?;
    Ok((plan, Some(cost)))
}

mod files;

pub(crate) use files::PlanKeys;
pub use files::Table;
