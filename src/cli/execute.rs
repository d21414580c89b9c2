//! `phasedp execute`: arguments to [`crate::jobs::execute`], and the report.

use super::plan::{plan_backend, PlanArgs};
use super::{Bar, Common};
use crate::error::{Error, Result};
use crate::jobs::execute::{self, ExecuteRequest, Margins};
use crate::jobs::execute::{Controller, ExecuteOptions, DEFAULT_GAIN, DEFAULT_ROOM};
use clap::{Args, ValueEnum};

/// The feedback law, as the command line spells it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ControllerArg {
    /// Follow the plan's curve θ̇(θ) in the phase plane.
    Track,
    /// The time-optimal feedback of `solve` (a solve of the planned scenario runs first): each
    /// period the θ̈ whose held motion lands where the cost-to-go is least.
    Policy,
}

/// Options of `execute`.
#[derive(Debug, Args, Clone)]
pub struct ExecuteArgs {
    /// The plan (as for `plan`).
    #[command(flatten)]
    pub plan: PlanArgs,
    /// The feedback law that commands the palm.
    #[arg(long, value_enum, default_value = "track")]
    pub controller: ControllerArg,
    /// The control period, s (the palm's acceleration is held between commands).
    #[arg(long, default_value_t = 1e-3, value_name = "SECONDS")]
    pub period: f64,
    /// Measurement delay, s (whole periods; the controller knows it and predicts the state over it from its own commands).
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub delay: f64,
    /// The tracking law's gain, 1/s (the velocity error decays as e^(−gain·t)).
    #[arg(long, default_value_t = DEFAULT_GAIN, value_name = "PER_SECOND")]
    pub gain: f64,
    /// The fraction of the plan's margins the controller may use for corrections.
    #[arg(long, default_value_t = DEFAULT_ROOM, value_name = "FRACTION")]
    pub room: f64,
    /// Trials, each with its own draw of the start error and the noise.
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub trials: usize,
    /// Seed of the draws.
    #[arg(long, default_value_t = 0, value_name = "S")]
    pub seed: u64,
    /// Start errors DTHETA,DTHETADOT (rad, rad/s): each trial draws uniformly within ±.
    #[arg(long, value_name = "DTHETA,DTHETADOT", allow_hyphen_values = true)]
    pub start_error: Option<String>,
    /// The body's true value of a scenario key is the planned one times 1 + REL (repeatable),
    /// e.g. --model-error contact.friction=-0.05.
    #[arg(long, value_name = "KEY=REL", allow_hyphen_values = true)]
    pub model_error: Vec<String>,
    /// Measurement noise, standard deviations DTHETA,DTHETADOT (rad, rad/s).
    #[arg(long, value_name = "DTHETA,DTHETADOT", allow_hyphen_values = true)]
    pub noise: Option<String>,
    /// Plan at the limit: no margins unless the scenario sets them (by default a scenario
    /// without margins is planned with the recommended ones).
    #[arg(long)]
    pub limit: bool,
}

/// `--model_error` → `--model-error`.
impl ExecuteArgs {
    /// The library's request.
    pub fn request(&self) -> Result<ExecuteRequest> {
        let pair = |name: &str, text: &Option<String>| -> Result<[f64; 2]> {
            text.as_deref()
                .map_or(Ok([0.0, 0.0]), |t| execute::parse_pair(name, t))
        };
        let request = ExecuteRequest {
            plan: self.plan.options()?,
            execute: ExecuteOptions {
                controller: match self.controller {
                    ControllerArg::Track => Controller::Track,
                    ControllerArg::Policy => Controller::Policy,
                },
                period: self.period,
                delay: self.delay,
                gain: self.gain,
                room: self.room,
                trials: self.trials,
                seed: self.seed,
                start_error: pair("start_error", &self.start_error)?,
                noise: pair("noise", &self.noise)?,
                model_error: self
                    .model_error
                    .iter()
                    .map(|t| execute::parse_model_error(t))
                    .collect::<Result<_>>()?,
            },
            margins: if self.limit {
                Margins::AsSet
            } else {
                Margins::Recommended
            },
        };
        request.validate()?;
        Ok(request)
    }
}

/// `phasedp execute`.
pub fn execute(common: &Common, args: &ExecuteArgs, progress: &Bar) -> Result<()> {
    let request = args.request().map_err(|e: Error| e.spelt(super::flag))?;
    let scenario = common.scenario()?;
    let backend = plan_backend(common)?;
    let r = execute::execute(&scenario, &request, &backend, progress)
        .map_err(|e| e.spelt(super::flag))?;
    let saved = r.save(&common.out)?;
    if !common.quiet {
        let (m, source) = &r.margins;
        eprintln!(
            "phasedp execute: {}, {:.6} s, margins ({source}): friction {}, normal force {:.4} N, palm {}, speed {} rad/s{}",
            r.plan.plan.kind.describe(),
            r.plan.plan.duration(),
            m.friction,
            m.normal_force,
            m.palm_accel,
            m.speed,
            r.t_star_limit_s.map_or(String::new(), |t| format!(
                "; {:.2}% slower than the limit T* = {t:.6} s",
                100.0 * (r.plan.plan.duration() / t - 1.0)
            )),
        );
        let runs = r.runs.len();
        let worst = |f: fn(&crate::jobs::execute::RunReport) -> f64| {
            r.runs.iter().map(f).fold(0.0, f64::max)
        };
        eprintln!(
            "closed loop ({}): {} of {runs} runs succeeded; worst |θ − θ_plan| {:.2e} rad, slip {:.2e} m, least normal force {:.4} N",
            request.execute.controller.name(),
            r.succeeded(),
            worst(|x| x.max_theta_error_rad),
            worst(|x| x.max_slip_m),
            r.runs.iter().map(|x| x.min_normal_force_n).fold(f64::INFINITY, f64::min),
        );
        if let Some(g) = r.growth_rate_per_s() {
            eprintln!(
                "open loop: errors grow at up to {g:.2} /s along the plan (×{:.3e} over {:.3} s)",
                (g * r.plan.plan.duration()).exp(),
                r.plan.plan.duration()
            );
        }
        for x in r.runs.iter().filter(|x| !x.succeeded).take(5) {
            eprintln!(
                "run failed: trial {} member `{}`: {}{}",
                x.trial,
                x.member,
                x.ended,
                if x.reached_goal {
                    format!(
                        " (slip {:.2e} m, lifted off: {})",
                        x.max_slip_m, x.lifted_off
                    )
                } else {
                    String::new()
                }
            );
        }
    }
    common.say(&format!(
        "wrote execution.csv, execution.png, summary.json to {} ({} files)",
        common.out.display(),
        saved.files.len()
    ));
    Ok(())
}
