//! The execute job: a plan (with margins), then each family member run in closed loop on the
//! independent rigid body without restarts ([`crate::model::tipping::execute`]), over trials with
//! errors the plan does not know; the success rate, the worst run, the open-loop growth rate.

use super::plan::{PlanKeys, PlanOptions, PlanResult};
use super::summary::{to_json, Base, Subject};
use super::{secs, with_total, Saved, Timings};
use crate::error::{Error, Result};
use crate::model::tipping::execute::{self as run, Law, Reference, MODEL_ERROR_KEYS};
use crate::model::tipping::physics::{Body, Mode};
use crate::model::tipping::plan::PlanKind;
use crate::model::tipping::scenario::{Margin, Scenario};
use crate::model::TippingModel;
use crate::output::{plot, Staged};
use crate::progress::Progress;
use crate::solver::backend::Backend;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;
use std::time::Instant;

pub use crate::model::tipping::execute::{
    Controller, ExecuteOptions, RunReport, Sample, Tracker, DEFAULT_GAIN, DEFAULT_ROOM,
};

/// Where the plan's margins come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Margins {
    /// The scenario's margins where it sets any, else the recommended ones
    /// ([`Scenario::with_recommended_margins`]): what a robot should run.
    Recommended,
    /// Exactly the scenario's margins, none when it sets none: the limit.
    AsSet,
}

/// What to execute.
#[derive(Clone, Debug, PartialEq)]
pub struct ExecuteRequest {
    /// The plan (as for `plan`; sliding plans are refused).
    pub plan: PlanOptions,
    /// The closed loop and the errors.
    pub execute: ExecuteOptions,
    /// The margins the plan keeps.
    pub margins: Margins,
}

/// The most trials of one batch.
pub const MAX_TRIALS: usize = 10_000;
/// The most rows execution.csv holds (later samples of long batches are thinned evenly).
pub const MAX_CSV_ROWS: usize = 400_000;

impl ExecuteRequest {
    /// A rolling plan of `duration` seconds (None: time-optimal) with `family` members, run
    /// with `execute`; `limit`: at the zero-margin limit, else with the recommended margins.
    pub fn new(duration: Option<f64>, family: usize, execute: ExecuteOptions, limit: bool) -> Self {
        ExecuteRequest {
            plan: PlanOptions {
                duration,
                family,
                schedule: None,
                slide: false,
                slide_distance: None,
            },
            execute,
            margins: if limit {
                Margins::AsSet
            } else {
                Margins::Recommended
            },
        }
    }

    /// Checks every option, naming it.
    pub fn validate(&self) -> Result<()> {
        let o = &self.execute;
        if self.plan.slide || self.plan.slide_distance.is_some() {
            return Err(Error::option(
                "slide",
                "given",
                "execute runs rolling plans: a planned slide is not tracked in closed loop (run it with `plan --slide`)",
            ));
        }
        if o.controller == Controller::Policy && self.plan.duration.is_some() {
            return Err(Error::option(
                "duration",
                "given",
                "the policy is the time-optimal feedback, whatever the plan's duration: a duration applies to the tracking controller (`track`)",
            ));
        }
        if !(o.period.is_finite() && (1e-5..=0.05).contains(&o.period)) {
            return Err(Error::option(
                "period",
                format!("{} s", o.period),
                "must be a control period from 1e-5 s to 0.05 s",
            ));
        }
        if !(o.delay.is_finite() && (0.0..=0.1).contains(&o.delay)) {
            return Err(Error::option(
                "delay",
                format!("{} s", o.delay),
                "must be a measurement delay from 0 to 0.1 s",
            ));
        }
        if !(o.gain.is_finite() && o.gain > 0.0 && o.gain * o.period <= 1.0) {
            return Err(Error::option(
                "gain",
                format!("{} /s", o.gain),
                format!(
                    "must be positive and at most 1 / period = {} /s",
                    1.0 / o.period
                ),
            ));
        }
        if !(o.room.is_finite() && (0.0..=1.0).contains(&o.room)) {
            return Err(Error::option(
                "room",
                o.room,
                "must be the fraction of the margins the controller may use, from 0 to 1",
            ));
        }
        if !(1..=MAX_TRIALS).contains(&o.trials) {
            return Err(Error::option(
                "trials",
                o.trials,
                format!("must be a whole number of trials from 1 to {MAX_TRIALS}"),
            ));
        }
        for (name, pair, limit) in [
            ("start_error", o.start_error, [0.5, 5.0]),
            ("noise", o.noise, [0.1, 1.0]),
        ] {
            if !(pair
                .iter()
                .zip(limit)
                .all(|(x, l)| x.is_finite() && *x >= 0.0 && *x <= l))
            {
                return Err(Error::option(
                    name,
                    format!("{},{}", pair[0], pair[1]),
                    format!(
                        "must be two non-negative numbers DTHETA,DTHETADOT of at most {} rad and {} rad/s",
                        limit[0], limit[1]
                    ),
                ));
            }
        }
        for (key, rel) in &o.model_error {
            if !MODEL_ERROR_KEYS.contains(&key.as_str()) {
                return Err(Error::option(
                    "model_error",
                    key,
                    format!("the key must be one of {}", MODEL_ERROR_KEYS.join(", ")),
                ));
            }
            if !(rel.is_finite() && rel.abs() < 0.5) {
                return Err(Error::option(
                    "model_error",
                    format!("{key}={rel}"),
                    "the relative error must be a number between −0.5 and 0.5 (e.g. contact.friction=-0.05)",
                ));
            }
        }
        Ok(())
    }
}

/// Parses `KEY=REL` (the command line's and Python's spelling of one model error).
pub fn parse_model_error(text: &str) -> Result<(String, f64)> {
    let wrong = || {
        Error::option(
            "model_error",
            text,
            "write KEY=REL, e.g. contact.friction=-0.05",
        )
    };
    let (key, rel) = text.split_once('=').ok_or_else(wrong)?;
    let rel: f64 = rel.trim().parse().map_err(|_| wrong())?;
    Ok((key.trim().to_string(), rel))
}

/// Parses `A,B` (start errors and noise).
pub fn parse_pair(name: &str, text: &str) -> Result<[f64; 2]> {
    let wrong = || {
        Error::option(
            name,
            text,
            "write two numbers DTHETA,DTHETADOT (rad, rad/s), e.g. 0.01,0.1",
        )
    };
    let (a, b) = text.split_once(',').ok_or_else(wrong)?;
    Ok([
        a.trim().parse().map_err(|_| wrong())?,
        b.trim().parse().map_err(|_| wrong())?,
    ])
}

/// Everything `execute` computed.
#[derive(Clone, Debug)]
pub struct ExecuteResult {
    /// The request.
    pub request: ExecuteRequest,
    /// The scenario executed: the given one with the margins it was planned with.
    pub scenario: Scenario,
    /// The plan made with the margins, its family and its windowed physics check.
    pub plan: PlanResult,
    /// The margins the plan kept, and where they came from (`"recommended"`, `"scenario"`, `"none"`).
    pub margins: (Margin, &'static str),
    /// The time-optimal duration without margins (the limit), s.
    pub t_star_limit_s: Option<f64>,
    /// Every run, trial by trial, member by member.
    pub runs: Vec<RunReport>,
    /// Per member: the open-loop growth rate (1/s) and the θ error at the end for a 1e-6 rad/s kick.
    pub open_loop: Vec<(String, Option<(f64, f64)>)>,
    /// Wall seconds per phase.
    pub timings: Timings,
}

/// Plans with margins and executes every member in closed loop.
pub fn execute(
    scenario: &Scenario,
    request: &ExecuteRequest,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<ExecuteResult> {
    request.validate()?;
    scenario.validate()?;
    let (planned, source) = with_margins(scenario, request.margins);
    planned.validate()?;
    let o = &request.execute;
    // Plans run on the CPU (the curves are f64; the grid is used only by the DP fallback).
    let plan = super::plan::plan(&planned, &request.plan, backend, progress)?;
    if let Some(reason) = &plan.unreachable {
        return Err(Error::Unreachable(reason.clone()));
    }
    let t_star_limit_s = {
        let limit = planned.without_margins();
        crate::model::tipping::plan::time_optimal(&TippingModel::new(&limit), &limit)
            .ok()
            .map(|p| p.duration())
    };
    if progress.cancelled() {
        return Err(Error::Cancelled);
    }

    let t = Instant::now();
    // A policy: the time-optimal feedback of a solve of the planned scenario (with its margins).
    let solved = match o.controller {
        Controller::Policy => Some(super::solve::solve(
            &planned,
            &crate::solver::dp::SolveOptions::default(),
            backend,
            progress,
        )?),
        Controller::Track => None,
    };
    let t_solve = secs(t);

    let t = Instant::now();
    let control_model = TippingModel::new(&run::control_scenario(&planned, o.room));
    let truth = run::true_scenario(&planned, &o.model_error);
    let body = Body::new(&truth);
    let reference = Reference::new(&plan.plan, planned.goal.theta_dot);
    let policy = |state: [f64; 2], bounds: [f64; 2], period: f64| -> Option<f64> {
        let s = solved.as_ref()?;
        crate::solver::rollout::period_choice(&s.problem, &s.solution, state, bounds, period)
    };
    let law = match o.controller {
        Controller::Track => Law::Track(&reference, o.gain),
        Controller::Policy => Law::Policy(&policy),
    };
    let members = plan.schedules.len().min(plan.members.len());
    let jobs: Vec<(usize, usize)> = (0..o.trials)
        .flat_map(|trial| (0..members).map(move |m| (trial, m)))
        .collect();
    let one = |&(trial, m): &(usize, usize)| {
        let r = run::Run {
            plan_model: &plan.model,
            control_model: &control_model,
            scenario: &planned,
            body: &body,
            reference: &reference,
            law: &law,
            schedule: &plan.schedules[m],
            options: o,
        };
        run::execute(
            &r,
            trial,
            &plan.members[m].name,
            run::trial_start(&planned, o, trial),
        )
    };
    let runs: Vec<RunReport> = {
        use rayon::prelude::*;
        let chunk = 4 * rayon::current_num_threads();
        let mut out = Vec::with_capacity(jobs.len());
        for (k, batch) in jobs.chunks(chunk).enumerate() {
            if progress.cancelled() {
                return Err(Error::Cancelled);
            }
            out.extend(batch.par_iter().map(one).collect::<Vec<_>>());
            progress.update(
                "runs",
                ((k + 1) * chunk).min(jobs.len()) as u64,
                jobs.len() as u64,
                "",
            );
        }
        out
    };
    let open_loop = plan.members[..members]
        .iter()
        .map(|m| (m.name.clone(), run::growth_rate(&Body::new(&planned), m)))
        .collect();
    let t_run = secs(t);
    let mut timings = plan.timings.clone();
    if solved.is_some() {
        timings.push(("solve".into(), t_solve));
    }
    timings.push(("execute".into(), t_run));
    Ok(ExecuteResult {
        request: request.clone(),
        margins: (planned.margin.clone(), source),
        scenario: planned,
        plan,
        t_star_limit_s,
        runs,
        open_loop,
        timings,
    })
}

/// The planned scenario: the recommended margins where the request asks for them and the
/// scenario sets none; and where its margins came from.
fn with_margins(scenario: &Scenario, margins: Margins) -> (Scenario, &'static str) {
    match margins {
        Margins::Recommended if scenario.margin.is_none() => (scenario.for_robot(), "recommended"),
        _ if scenario.margin.is_none() => (scenario.clone(), "none"),
        _ => (scenario.clone(), "scenario"),
    }
}

/// The tracking law of `execute` for one member (`member`, from 0, in the family's order) as a
/// controller the caller steps, with the plan it tracks.
pub fn tracker(
    scenario: &Scenario,
    request: &ExecuteRequest,
    member: usize,
    progress: &dyn Progress,
) -> Result<(run::Tracker, PlanResult)> {
    request.validate()?;
    scenario.validate()?;
    let (planned, _) = with_margins(scenario, request.margins);
    planned.validate()?;
    let plan = super::plan::plan(&planned, &request.plan, &Backend::Cpu, progress)?;
    if let Some(reason) = &plan.unreachable {
        return Err(Error::Unreachable(reason.clone()));
    }
    let schedule = plan.schedules.get(member).cloned().ok_or_else(|| {
        Error::option(
            "member",
            member,
            format!(
                "must be a member of the family, from 0 to {}",
                plan.schedules.len().saturating_sub(1)
            ),
        )
    })?;
    let control = run::control_scenario(&planned, request.execute.room);
    let tracker = run::Tracker::new(
        plan.model,
        TippingModel::new(&control),
        planned.clone(),
        Reference::new(&plan.plan, planned.goal.theta_dot),
        schedule,
        request.execute.clone(),
    );
    Ok((tracker, plan))
}

impl ExecuteResult {
    /// The errors the plan did not know, in words for the figure.
    fn conditions(&self) -> String {
        let o = &self.request.execute;
        let mut parts = vec![format!(
            "{} trial{} of the body without restarts, commands every {} ms",
            o.trials,
            if o.trials == 1 { "" } else { "s" },
            plot::short(1e3 * o.period)
        )];
        if o.start_error != [0.0, 0.0] {
            parts.push(format!(
                "start off by up to ±{} rad, ±{} rad/s",
                plot::short(o.start_error[0]),
                plot::short(o.start_error[1])
            ));
        }
        for (key, rel) in &o.model_error {
            parts.push(format!("true {key} {:+}%", plot::short(100.0 * rel)));
        }
        if o.noise != [0.0, 0.0] {
            parts.push(format!(
                "sensor noise σ ({}, {})",
                plot::short(o.noise[0]),
                plot::short(o.noise[1])
            ));
        }
        if o.delay > 0.0 {
            parts.push(format!("delay {} ms", plot::short(1e3 * o.delay)));
        }
        parts.join("  ·  ")
    }

    /// How many runs succeeded.
    pub fn succeeded(&self) -> usize {
        self.runs.iter().filter(|r| r.succeeded).count()
    }

    /// The largest open-loop growth rate over the members, 1/s.
    pub fn growth_rate_per_s(&self) -> Option<f64> {
        self.open_loop
            .iter()
            .filter_map(|(_, g)| g.map(|g| g.0))
            .reduce(f64::max)
    }

    /// What summary.json holds; `csv_every_period` once execution.csv is written.
    fn summary_with(&self, timings: &[(String, f64)], csv_every_period: Option<usize>) -> Value {
        let p = &self.plan;
        let runs = &self.runs;
        let fold = |f: fn(&RunReport) -> f64, max: bool| {
            runs.iter()
                .map(f)
                .reduce(|a, b| if max { a.max(b) } else { a.min(b) })
                .unwrap_or(f64::NAN)
        };
        let o = &self.request.execute;
        let (margin, source) = &self.margins;
        let duration = p.plan.duration();
        let succeeded = self.succeeded();
        to_json(&ExecuteSummary {
            base: Base::new(
                "execute",
                Subject::Scenario(&self.scenario),
                &p.grid,
                &p.backend,
                timings,
            ),
            plan: PlanKeys::of(p),
            margins: MarginsKey {
                friction: margin.friction,
                normal_force_n: margin.normal_force,
                palm_accel: margin.palm_accel,
                speed_rad_s: margin.speed,
                source,
                t_star_limit_s: self.t_star_limit_s,
                duration_over_limit: self.t_star_limit_s.map(|t| duration / t),
                time_optimal: p.plan.kind == PlanKind::TimeOptimal,
            },
            growth_rate_per_s: self.growth_rate_per_s(),
            open_loop: self
                .open_loop
                .iter()
                .map(|(name, g)| OpenLoopKey {
                    member: name,
                    growth_rate_per_s: g.map(|g| g.0),
                    theta_error_at_end_rad_per_1e_6_rad_s: g.map(|g| g.1),
                })
                .collect(),
            execution: ExecutionKey {
                controller: o.controller.name(),
                method: "the physics check's rigid body integrated without restarts (RK4, 10 steps a period), the palm commanded every period from the measured state and held",
                period_s: o.period,
                delay_s: o.delay,
                gain_per_s: o.gain,
                room: o.room,
                trials: o.trials,
                seed: o.seed,
                start_error: o.start_error,
                noise: o.noise,
                model_error: o
                    .model_error
                    .iter()
                    .map(|(key, relative)| ModelErrorKey { key, relative: *relative })
                    .collect(),
                runs: runs.len(),
                succeeded,
                success_rate: (!runs.is_empty()).then(|| succeeded as f64 / runs.len() as f64),
                success: "the goal set entered, no lift-off, the pivot's travel along the palm at most 1e-5 m",
                worst: WorstKey {
                    max_theta_error_rad: fold(|r| r.max_theta_error_rad, true),
                    max_phase_error_rad_s: fold(|r| r.max_phase_error_rad_s, true),
                    max_slip_m: fold(|r| r.max_slip_m, true),
                    lifted_off: runs.iter().any(|r| r.lifted_off),
                    min_normal_force_n: fold(|r| r.min_normal_force_n, false),
                    min_friction_margin: fold(|r| r.min_friction_margin, false),
                    max_time_s: fold(|r| r.time_s, true),
                },
                per_run: runs,
                csv_every_period,
            },
        })
    }

    /// What summary.json holds (the timings of the computation so far).
    pub fn summary(&self) -> Value {
        self.summary_with(&with_total(&self.timings, &[]), None)
    }

    /// execution.csv's rows: every `every`-th sample of every run (and each run's last).
    fn csv_every(&self) -> usize {
        let total: usize = self.runs.iter().map(|r| r.samples.len()).sum();
        total.div_ceil(MAX_CSV_ROWS).max(1)
    }

    /// Writes execution.csv, execution.png and summary.json into `dir`.
    pub fn save(&self, dir: &Path) -> Result<Saved> {
        let t = Instant::now();
        let png = plot::execution::render(&plot::execution::ExecutionFigure {
            scenario: &self.scenario,
            plan: &self.plan.plan,
            runs: &self.runs,
            controller: self.request.execute.controller,
            succeeded: self.succeeded(),
            margins: &self.margins.0,
            conditions: self.conditions(),
        })?;
        let t_render = secs(t);
        let t = Instant::now();
        let mut out = Staged::new(dir)?;
        let header: Vec<String> = [
            "trial",
            "member",
            "t",
            "theta",
            "theta_dot",
            "theta_plan",
            "palm_x",
            "palm_y",
            "normal_force_n",
            "friction_margin",
            "mode",
        ]
        .map(String::from)
        .to_vec();
        let every = self.csv_every();
        let rows = self.runs.iter().flat_map(|r| {
            let n = r.samples.len();
            r.samples
                .iter()
                .enumerate()
                .filter(move |(k, _)| k % every == 0 || *k + 1 == n)
                .map(move |(_, s)| {
                    vec![
                        r.trial.to_string(),
                        r.member.clone(),
                        s.t.to_string(),
                        s.theta.to_string(),
                        s.theta_dot.to_string(),
                        s.theta_plan.to_string(),
                        s.palm.x.to_string(),
                        s.palm.y.to_string(),
                        s.normal_force_n.to_string(),
                        s.friction_margin.to_string(),
                        match s.mode {
                            Mode::Stick => "rolling",
                            Mode::Slip => "sliding",
                            Mode::Separated => "separated",
                        }
                        .to_string(),
                    ]
                })
        });
        crate::output::write_csv(&mut out, "execution.csv", &header, rows)?;
        out.write_bytes("execution.png", &png)?;
        let t_write = secs(t);
        let timings = with_total(&self.timings, &[("render", t_render), ("write", t_write)]);
        super::commit_with_summary(out, timings, |t| self.summary_with(t, Some(every)))
    }
}

/// execute's summary.json.
#[derive(Serialize)]
struct ExecuteSummary<'a> {
    #[serde(flatten)]
    base: Base<'a>,
    #[serde(flatten)]
    plan: PlanKeys<'a>,
    margins: MarginsKey<'a>,
    growth_rate_per_s: Option<f64>,
    open_loop: Vec<OpenLoopKey<'a>>,
    execution: ExecutionKey<'a>,
}

/// `"margins"`: what the plan kept back, and what it cost in time.
#[derive(Serialize)]
struct MarginsKey<'a> {
    friction: f64,
    normal_force_n: f64,
    palm_accel: f64,
    speed_rad_s: f64,
    source: &'a str,
    t_star_limit_s: Option<f64>,
    duration_over_limit: Option<f64>,
    time_optimal: bool,
}

/// One of `"open_loop"`: a member played without feedback.
#[derive(Serialize)]
struct OpenLoopKey<'a> {
    member: &'a str,
    growth_rate_per_s: Option<f64>,
    #[serde(rename = "theta_error_at_end_rad_per_1e-6_rad_s")]
    theta_error_at_end_rad_per_1e_6_rad_s: Option<f64>,
}

/// `"execution"`: the closed-loop runs.
#[derive(Serialize)]
struct ExecutionKey<'a> {
    controller: &'static str,
    method: &'static str,
    period_s: f64,
    delay_s: f64,
    gain_per_s: f64,
    room: f64,
    trials: usize,
    seed: u64,
    start_error: [f64; 2],
    noise: [f64; 2],
    model_error: Vec<ModelErrorKey<'a>>,
    runs: usize,
    succeeded: usize,
    success_rate: Option<f64>,
    success: &'static str,
    worst: WorstKey,
    per_run: &'a [RunReport],
    #[serde(skip_serializing_if = "Option::is_none")]
    csv_every_period: Option<usize>,
}

#[derive(Serialize)]
struct ModelErrorKey<'a> {
    key: &'a str,
    relative: f64,
}

/// `"worst"`: the worst of every run.
#[derive(Serialize)]
struct WorstKey {
    max_theta_error_rad: f64,
    max_phase_error_rad_s: f64,
    max_slip_m: f64,
    lifted_off: bool,
    min_normal_force_n: f64,
    min_friction_margin: f64,
    max_time_s: f64,
}
