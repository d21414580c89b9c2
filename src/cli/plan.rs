//! `phasedp plan` and `phasedp animate`: arguments to [`crate::jobs::plan`], and the report.

use super::{Bar, Common};
use crate::error::Result;
use crate::jobs::animate::AnimateOptions;
use crate::jobs::plan::{PlanOptions, PlanResult};
use crate::jobs::MemberCheck;
use clap::Args;
use std::path::PathBuf;

/// Options of `plan`.
#[derive(Debug, Args, Clone)]
pub struct PlanArgs {
    /// A plan that takes exactly this many seconds (at least the optimum T*): full U up to a
    /// cruise speed, cruise, full L. Default: the time-optimal plan.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// How many palm motions (nullspace schedules) to generate: constant β fractions spread over
    /// [0, 1], then smooth sweeps across the interval (default 5).
    #[arg(long, value_name = "N")]
    pub family: Option<usize>,
    /// One more member whose β fraction follows a CSV of `t, fraction` rows (seconds, [0, 1];
    /// times increasing; an optional header row).
    #[arg(long, value_name = "FILE")]
    pub schedule: Option<PathBuf>,
    /// Plan with sliding: in a stretch where the friction cone sets the limit, the palm slides
    /// under the pivot (constant relative acceleration, then deceleration back to rest).
    #[arg(long, conflicts_with = "duration")]
    pub slide: bool,
    /// Plan with a slide of this many metres: the plan accelerates with the contact force on the
    /// friction cone's edge and palm acceleration to spare, and in that stretch the pivot slides
    /// along the palm (constant relative acceleration, then deceleration back to rest).
    #[arg(
        long,
        value_name = "METRES",
        allow_negative_numbers = true,
        conflicts_with_all = ["slide", "duration"]
    )]
    pub slide_distance: Option<f64>,
    /// A problem's plan (`--problem`): equal integration steps from the start to the goal
    /// (default 4096; the stage points are added).
    #[arg(long, value_name = "N")]
    pub steps: Option<usize>,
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

impl PlanArgs {
    /// The library's options of the block's plan (the schedule file read); `--steps`, which is a
    /// problem's, is refused (plan, animate and execute read these).
    pub fn options(&self) -> Result<PlanOptions> {
        if let Some(steps) = self.steps {
            return Err(crate::error::Error::option(
                "--steps",
                steps,
                "is for a problem's plan (plan --problem FILE.npz); the block's plan is exact",
            ));
        }
        Ok(PlanOptions {
            duration: self.duration,
            family: self.family.unwrap_or(5),
            schedule: self
                .schedule
                .as_deref()
                .map(crate::jobs::plan::read_schedule)
                .transpose()?,
            slide: self.slide,
            slide_distance: self.slide_distance,
        })
    }
}

fn report(common: &Common, p: &PlanResult, command: &str) {
    if common.quiet {
        return;
    }
    if let Some(reason) = &p.unreachable {
        eprintln!("phasedp {command}: no plan: {reason} (duration_s: null)");
        return;
    }
    let what = p.plan.kind.describe();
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

/// `phasedp plan`.
pub fn plan(common: &Common, args: &PlanArgs, progress: &Bar) -> Result<()> {
    if let Some(input) = common.problem()? {
        return plan_problem(common, args, &input, progress);
    }
    let options = args.options()?;
    let scenario = common.scenario()?;
    let backend = plan_backend(common)?;
    let p = crate::jobs::plan::plan(&scenario, &options, &backend, progress)?;
    let saved = p.save(&common.out)?;
    report(common, &p, "plan");
    common.say(&format!(
        "wrote plan.csv, palm_family.csv, plan.png, palm_family.png, summary.json to {} ({} files)",
        common.out.display(),
        saved.files.len()
    ));
    p.physics_error().map_or(Ok(()), Err)
}

/// The output directory checked, and the backend of a plan ([`crate::jobs::backend_for_plans`]).
pub(crate) fn plan_backend(common: &Common) -> Result<crate::jobs::Backend> {
    crate::jobs::check_out_dir(&common.out)?;
    crate::jobs::backend_for_plans(common.backend)
}

/// `phasedp animate`.
pub fn animate(common: &Common, args: &AnimateArgs, progress: &Bar) -> Result<()> {
    let options = AnimateOptions {
        plan: args.plan.options()?,
        panels: args.panels,
        slowdown: args.slowdown,
        fps: args.fps,
    };
    options.validate()?;
    let scenario = common.scenario()?;
    let backend = plan_backend(common)?;
    let a = crate::jobs::animate::animate(&scenario, &options, &backend, progress)?;
    let (_, gif) = a.save(&common.out)?;
    report(common, &a.plan, "animate");
    if gif.fps < args.fps as f64 {
        common.say(&format!(
            "phasedp animate: {} frames at {} fps would exceed {} frames: the GIF plays {:.1} frames per second (same slow motion, fewer frames)",
            (a.plan.plan.duration() * args.slowdown * args.fps as f64).ceil() as usize + 1,
            args.fps,
            crate::jobs::animate::MAX_FRAMES,
            gif.fps
        ));
    }
    common.say(&format!(
        "wrote plan.gif ({} frames, {}x{} px) and summary.json to {}",
        gif.frames,
        gif.width,
        gif.height,
        common.out.display()
    ));
    a.plan.physics_error().map_or(Ok(()), Err)
}

/// `phasedp plan --problem FILE.npz`: the grid-free time-optimal profile.
fn plan_problem(
    common: &Common,
    args: &PlanArgs,
    input: &crate::jobs::problem::ProblemInput,
    progress: &Bar,
) -> Result<()> {
    let block_only = [
        ("--family", args.family.is_some()),
        ("--schedule", args.schedule.is_some()),
        ("--slide", args.slide),
        ("--slide-distance", args.slide_distance.is_some()),
    ];
    if let Some((flag, _)) = block_only.iter().find(|(_, given)| *given) {
        return Err(crate::error::Error::option(
            flag,
            "(given)",
            "is for the block's plan (a problem's plan is a profile of s, with no palm)",
        ));
    }
    let backend = plan_backend(common)?;
    let p = crate::jobs::problem::plan(
        input,
        args.steps,
        args.duration,
        common.grid_size()?,
        &backend,
        progress,
    )?;
    let saved = p.save(&common.out)?;
    if let Some(reason) = &p.no_profile {
        common.say(&format!(
            "no grid-free plan: {reason}; the DP's rollout instead"
        ));
    }
    match (&p.profile, p.constraint_check) {
        (Some(profile), Some(check)) => common.say(&format!(
            "{} T = {:.9} s, {} switch points; constraint check {:.2e} ({})",
            match p.duration_asked {
                Some((_, cap)) => format!("cruising at ṡ <= {cap:.6}:"),
                None => "time-optimal".into(),
            },
            profile.duration,
            profile.switches.len(),
            check,
            if check <= crate::jobs::problem::CHECK_TOLERANCE {
                "passed"
            } else {
                "FAILED"
            }
        )),
        _ => common.say(&format!(
            "the DP's rollout: {}",
            p.duration()
                .map_or("does not reach the goal".into(), |d| format!("{d:.6} s"))
        )),
    }
    common.say(&format!(
        "wrote plan.csv, plan.png, summary.json to {} ({} files)",
        common.out.display(),
        saved.files.len()
    ));
    Ok(())
}
