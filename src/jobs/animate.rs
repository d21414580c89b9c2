//! The animate job: a plan (twice T* by default, so the family has nullspace room) and its
//! family drawn as a GIF.

use super::plan::{make_plan, PlanKeys, PlanOptions, PlanResult};
use super::summary::{to_json, Base, Subject};
use super::{secs, with_total, Saved};
use crate::error::{Error, Result};
use crate::model::tipping::scenario::Scenario;
use crate::output::plot;
use crate::output::Staged;
use crate::progress::Progress;
use crate::solver::backend::Backend;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;
use std::time::Instant;

/// The most frames a GIF has (a longer plan plays fewer frames a second).
pub use crate::output::plot::animate::MAX_FRAMES;

/// What to animate.
#[derive(Clone, Debug, PartialEq)]
pub struct AnimateOptions {
    /// The plan (without a duration, animate plans twice the optimum T* so the family has
    /// nullspace room: along the time-optimal plan every member is the same).
    pub plan: PlanOptions,
    /// Family members drawn side by side (1 to 6).
    pub panels: usize,
    /// Slow motion: seconds of GIF per second of plan (at most 1000).
    pub slowdown: f64,
    /// Frames per second of the GIF (1 to 50); fewer where the GIF would exceed 400 frames.
    pub fps: u32,
}

impl Default for AnimateOptions {
    fn default() -> Self {
        AnimateOptions {
            plan: PlanOptions::default(),
            panels: 3,
            slowdown: 10.0,
            fps: 20,
        }
    }
}

impl AnimateOptions {
    /// Checks the options of the animation itself.
    pub fn validate(&self) -> Result<()> {
        if self.panels == 0 || self.panels > 6 {
            return Err(Error::option(
                "panels",
                self.panels,
                "must be between 1 and 6",
            ));
        }
        if !(self.slowdown.is_finite() && self.slowdown > 0.0 && self.slowdown <= 1000.0) {
            return Err(Error::option(
                "slowdown",
                self.slowdown,
                "must be a number in (0, 1000]",
            ));
        }
        if self.fps == 0 || self.fps > 50 {
            return Err(Error::option(
                "fps",
                self.fps,
                "must be between 1 and 50 frames per second",
            ));
        }
        Ok(())
    }
}

/// A plan to animate.
#[derive(Clone, Debug)]
pub struct AnimateResult {
    /// The plan, its family and their checks.
    pub plan: PlanResult,
    /// The options.
    pub options: AnimateOptions,
}

/// Plans `scenario` for an animation (twice T* unless a duration or sliding is asked for).
pub fn animate(
    scenario: &Scenario,
    options: &AnimateOptions,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<AnimateResult> {
    options.validate()?;
    let default_factor = if options.plan.slide { None } else { Some(2.0) };
    let plan = make_plan(
        scenario,
        &options.plan,
        backend,
        progress,
        "animate",
        default_factor,
    )?;
    Ok(AnimateResult {
        plan,
        options: options.clone(),
    })
}

impl AnimateResult {
    /// Renders the GIF.
    pub fn render(&self) -> Result<plot::animate::Gif> {
        let p = &self.plan;
        plot::animate::render(&plot::animate::Animation {
            figure: plot::family::FamilyFigure {
                model: &p.model,
                scenario: &p.scenario,
                members: &p.members,
                checks: &p.checks,
                plan: &p.plan,
            },
            panels: self.options.panels,
            slowdown: self.options.slowdown,
            fps: self.options.fps,
        })
    }

    fn summary_with(&self, timings: &[(String, f64)], gif: Option<&plot::animate::Gif>) -> Value {
        let p = &self.plan;
        to_json(&AnimateSummary {
            base: Base::new(
                "animate",
                Subject::Scenario(&p.scenario),
                &p.grid,
                &p.backend,
                timings,
            ),
            plan: PlanKeys::of(p),
            animation: gif.map(|gif| AnimationKey {
                frames: gif.frames,
                fps: gif.fps,
                fps_asked: self.options.fps,
                frames_capped: gif.frames >= plot::animate::MAX_FRAMES
                    && gif.fps < self.options.fps as f64,
                slowdown: self.options.slowdown,
                members_shown: &gif.members_shown,
                size_px: [gif.width, gif.height],
            }),
        })
    }

    /// What summary.json holds before the GIF is rendered (no `"animation"` yet).
    pub fn summary(&self) -> Value {
        self.summary_with(&with_total(&self.plan.timings, &[]), None)
    }

    /// Renders plan.gif and writes it and summary.json into `dir`; returns the GIF's facts too.
    pub fn save(&self, dir: &Path) -> Result<(Saved, plot::animate::Gif)> {
        let t = Instant::now();
        let gif = self.render()?;
        let t_render = secs(t);
        let mut out = Staged::new(dir)?;
        out.write_bytes("plan.gif", &gif.bytes)?;
        let timings = with_total(&self.plan.timings, &[("render", t_render)]);
        let saved = super::commit_with_summary(out, timings, |t| self.summary_with(t, Some(&gif)))?;
        Ok((saved, gif))
    }
}

/// animate's summary.json.
#[derive(Serialize)]
struct AnimateSummary<'a> {
    #[serde(flatten)]
    base: Base<'a>,
    #[serde(flatten)]
    plan: PlanKeys<'a>,
    #[serde(skip_serializing_if = "Option::is_none")]
    animation: Option<AnimationKey<'a>>,
}

/// `"animation"`: the GIF's frames and size.
#[derive(Serialize)]
struct AnimationKey<'a> {
    frames: usize,
    fps: f64,
    fps_asked: u32,
    frames_capped: bool,
    slowdown: f64,
    members_shown: &'a [usize],
    size_px: [u32; 2],
}
