//! A problem's plan: the grid-free time-optimal profile, its constraint check and its files.

use super::*;

/// A problem's plan: the grid-free time-optimal profile ([`crate::model::rows::plan`]), or,
/// where there is none, the DP's rollout on the grid with the reason.
#[derive(Clone, Debug)]
pub struct ProblemPlanResult {
    /// The problem.
    pub input: ProblemInput,
    /// The profile, where one was found.
    pub profile: Option<crate::model::rows::plan::Profile>,
    /// Why there is no grid-free profile, where there is none.
    pub no_profile: Option<String>,
    /// The DP's solve where the plan fell back to it.
    pub fallback: Option<Box<ProblemSolveResult>>,
    /// The constraint check: the largest row value along the plan at
    /// [`CHECK_POINTS_PER_STEP`] points per step, relative to the row's scale.
    pub constraint_check: Option<f64>,
    /// Equal steps of the integration.
    pub steps: usize,
    /// The duration asked for, s, and the speed cap `ṡ <= v` that gives it (None: time-optimal).
    pub duration_asked: Option<(f64, f64)>,
    /// The grid of the figure's small cone field.
    pub figure_grid: Grid,
    /// The figure's cone field, evaluated when a figure is first drawn (a plan asked for from
    /// Python or `serve` draws none).
    field: std::sync::OnceLock<ConeField>,
    /// Wall seconds per phase.
    pub timings: Timings,
}

/// Points per step of the constraint check (10× the plan's samples).
pub const CHECK_POINTS_PER_STEP: usize = crate::model::rows::plan::CHECK_POINTS;
/// The constraint check passes at or below this relative row value.
pub const CHECK_TOLERANCE: f64 = 1e-9;
/// The grid of the plan figure's feasible region.
const FIGURE_GRID: [usize; 2] = [401, 301];

/// The time-optimal plan of a problem over `steps` equal steps (None: the default), or one of
/// `duration` seconds (the time-optimal plan under a speed cap, [`crate::model::rows::plan::with_duration`]), falling
/// back to the DP's rollout on grid `size` where there is no grid-free profile (and refusing a
/// duration there).
pub fn plan(
    input: &ProblemInput,
    steps: Option<usize>,
    duration: Option<f64>,
    size: Option<[usize; 2]>,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<ProblemPlanResult> {
    use crate::model::rows::plan::{
        constraint_check, time_optimal, with_duration, DEFAULT_STEPS, MAX_STEPS,
    };
    let steps = steps.unwrap_or(DEFAULT_STEPS);
    if !(1..=MAX_STEPS).contains(&steps) {
        return Err(Error::option(
            "steps",
            steps,
            format!("must be a whole number of steps from 1 to {MAX_STEPS}"),
        ));
    }
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(Error::option(
                "duration",
                d,
                "must be a positive number of seconds (at least the optimum T*)",
            ));
        }
    }
    let t = Instant::now();
    let (found, duration_asked) = match duration {
        None => (time_optimal(&input.problem, steps), None),
        Some(d) => match with_duration(&input.problem, steps, d) {
            Ok((profile, cap)) => (Ok(profile), Some((d, cap))),
            Err(why) => return Err(Error::option("duration", d, why)),
        },
    };
    let t_plan = secs(t);
    let t = Instant::now();
    let (profile, no_profile) = match found {
        Ok(p) => (Some(p), None),
        Err(why) => (None, Some(why)),
    };
    // The time-optimal profile was read on the problem's own rows as it was refined; a profile
    // of a given duration was planned with a speed cap added, so it is read again on the rows.
    let check = profile.as_ref().map(|p| match duration_asked {
        None => p.check,
        Some(_) => constraint_check(&input.problem, p, CHECK_POINTS_PER_STEP),
    });
    let t_check = secs(t);
    let mut timings = vec![
        ("plan".into(), t_plan),
        ("constraint_check".into(), t_check),
    ];
    let fallback = match &no_profile {
        Some(_) => {
            let t = Instant::now();
            let solved = solve(input, size, &SolveOptions::default(), backend, progress)?;
            timings.push(("fallback_solve".into(), secs(t)));
            Some(Box::new(solved))
        }
        None => None,
    };
    let figure_grid = input.problem.grid_of(Some(FIGURE_GRID));
    Ok(ProblemPlanResult {
        input: input.clone(),
        profile,
        no_profile,
        fallback,
        constraint_check: check,
        steps,
        duration_asked,
        figure_grid,
        field: Default::default(),
        timings,
    })
}

impl ProblemPlanResult {
    /// The plan's duration, s: the profile's, or the fallback rollout's where it reached the
    /// goal.
    pub fn duration(&self) -> Option<f64> {
        match (&self.profile, &self.fallback) {
            (Some(p), _) => Some(p.duration),
            (None, Some(f)) if f.rollout.reached_goal => Some(f.rollout.duration()),
            _ => None,
        }
    }

    /// The plan's samples as `(t, s, ṡ, s̈, ds̈/ds)` (the rollout's `ds̈/ds` is 0: it holds each
    /// control over a step).
    pub fn rows(&self) -> Vec<[f64; 5]> {
        match (&self.profile, &self.fallback) {
            (Some(p), _) => p
                .samples
                .iter()
                .map(|q| [q.t, q.s, q.sdot, q.sddot, q.sddot_slope])
                .collect(),
            (None, Some(f)) => f
                .rollout
                .samples
                .iter()
                .map(|q| [q.t, q.theta, q.theta_dot, q.theta_ddot, 0.0])
                .collect(),
            _ => Vec::new(),
        }
    }

    fn summary_with(&self, timings: &[(String, f64)]) -> Value {
        let backend = self
            .fallback
            .as_ref()
            .map_or_else(|| Backend::Cpu.info(), |f| f.backend.clone());
        let plan = match (&self.profile, self.duration_asked) {
            (Some(p), Some((asked, cap))) => ProblemPlanKey::FixedDuration {
                method: "the grid-free time-optimal profile of the problem with one more row, the speed cap ṡ <= cruise_speed, the cap found so that the profile takes the duration asked",
                duration_s: p.duration,
                duration_asked_s: asked,
                cruise_speed: cap,
                steps: self.steps,
                samples: p.samples.len(),
                switch_points: &p.switches,
            },
            (Some(p), None) => ProblemPlanKey::TimeOptimal {
                method: "grid-free: the least of the envelope reachable from the start (U) and the one controllable to the goal (L), RK4 with step doubling in x = ṡ², held at the maximum velocity curve",
                duration_s: p.duration,
                steps: self.steps,
                samples: p.samples.len(),
                switch_points: &p.switches,
            },
            (None, _) => ProblemPlanKey::DpRollout {
                duration_s: self.duration(),
                why: self.no_profile.as_deref(),
                reached_goal: self.fallback.as_ref().map(|f| f.rollout.reached_goal),
            },
        };
        to_json(&ProblemPlanSummary {
            base: base("plan", &self.input, &self.figure_grid, &backend, timings),
            plan,
            constraint_check: self.constraint_check.map(|worst| ConstraintCheckKey {
                worst_relative: worst,
                points_per_step: CHECK_POINTS_PER_STEP,
                tolerance: CHECK_TOLERANCE,
                passed: worst <= CHECK_TOLERANCE,
                rule: "the largest row value a·s̈ + b·ṡ² + d·ṡ + c along the plan, over |a·s̈| + |b·ṡ²| + |d·ṡ| + |c|, at points between the samples, each a cubic Hermite in s: ṡ² through the samples' values and slopes 2·s̈, s̈ through its values and slopes s_ddot_slope = ds̈/ds, each slope kept between 0 and 3 times the chord's (Fritsch–Carlson)",
            }),
            unreachable_reason: self.no_profile.as_deref(),
        })
    }

    /// What summary.json holds.
    pub fn summary(&self) -> Value {
        self.summary_with(&with_total(&self.timings, &[]))
    }

    /// plan.png, as bytes.
    pub fn figure(&self) -> Result<Vec<u8>> {
        use crate::model::rows::plan::limit_curve;
        let limit = limit_curve(&self.input.problem, 800);
        let (profile, envelopes, switches) = match &self.profile {
            Some(p) => {
                let at = |k: usize| -> Vec<(f64, f64)> {
                    p.samples
                        .iter()
                        .zip(&p.envelopes[k])
                        .map(|(q, &v)| (q.s, v))
                        .collect()
                };
                (
                    p.samples.iter().map(|q| (q.s, q.sdot)).collect(),
                    [at(0), at(1)],
                    p.switches.iter().map(|w| (w.s, w.sdot)).collect(),
                )
            }
            None => (Vec::new(), [Vec::new(), Vec::new()], Vec::new()),
        };
        let subtitle = match (&self.profile, self.constraint_check) {
            (Some(p), Some(check)) => format!(
                "T = {:.6} s, {} switch point{}, {} steps; constraint check {:.1e} ({})",
                p.duration,
                p.switches.len(),
                if p.switches.len() == 1 { "" } else { "s" },
                self.steps,
                check,
                if check <= CHECK_TOLERANCE {
                    "passed"
                } else {
                    "FAILED"
                }
            ),
            _ => format!(
                "no grid-free plan; the DP's rollout{}",
                self.duration()
                    .map_or(" does not reach the goal".into(), |d| format!(
                        " takes {d:.6} s"
                    ))
            ),
        };
        crate::output::plot::profile::render(&crate::output::plot::profile::ProfileFigure {
            field: self.field()?,
            plane: &self.input.plane(),
            limit: &limit,
            profile: &profile,
            envelopes: [&envelopes[0], &envelopes[1]],
            switches: &switches,
            fallback: self.fallback.as_ref().map(|f| &f.rollout),
            subtitle,
            reason: self.no_profile.as_deref(),
            cruise: self.duration_asked.map(|(_, cap)| cap),
        })
    }

    /// The figure's cone field (evaluated on the CPU the first time).
    fn field(&self) -> Result<&ConeField> {
        if let Some(field) = self.field.get() {
            return Ok(field);
        }
        let field = Backend::Cpu.cone_field(&self.input.problem, &self.figure_grid)?;
        Ok(self.field.get_or_init(|| field))
    }

    /// Writes plan.csv (`t, s, s_dot, s_ddot, s_ddot_slope`), plan.png and summary.json.
    pub fn save(&self, dir: &Path) -> Result<Saved> {
        let t = Instant::now();
        let png = self.figure()?;
        let t_render = secs(t);
        let t = Instant::now();
        let mut out = Staged::new(dir)?;
        let header = ["t", "s", "s_dot", "s_ddot", "s_ddot_slope"].map(String::from);
        crate::output::write_csv(
            &mut out,
            "plan.csv",
            &header,
            self.rows()
                .into_iter()
                .map(|r| r.into_iter().map(|x| x.to_string())),
        )?;
        out.write_bytes("plan.png", &png)?;
        let timings = with_total(&self.timings, &[("render", t_render), ("write", secs(t))]);
        crate::jobs::commit_with_summary(out, timings, |t| self.summary_with(t))
    }
}

/// A problem's plan summary.json.
#[derive(Serialize)]
struct ProblemPlanSummary<'a> {
    #[serde(flatten)]
    base: Base<'a>,
    plan: ProblemPlanKey<'a>,
    #[serde(skip_serializing_if = "Option::is_none")]
    constraint_check: Option<ConstraintCheckKey>,
    #[serde(skip_serializing_if = "Option::is_none")]
    unreachable_reason: Option<&'a str>,
}

/// `"plan"`: the grid-free profile, or the DP rollout where there is none.
#[derive(Serialize)]
#[serde(tag = "kind")]
enum ProblemPlanKey<'a> {
    #[serde(rename = "time-optimal")]
    TimeOptimal {
        method: &'static str,
        duration_s: f64,
        steps: usize,
        samples: usize,
        switch_points: &'a [crate::model::rows::plan::Switch],
    },
    #[serde(rename = "fixed-duration")]
    FixedDuration {
        method: &'static str,
        duration_s: f64,
        duration_asked_s: f64,
        cruise_speed: f64,
        steps: usize,
        samples: usize,
        switch_points: &'a [crate::model::rows::plan::Switch],
    },
    #[serde(rename = "dp-rollout")]
    DpRollout {
        duration_s: Option<f64>,
        why: Option<&'a str>,
        reached_goal: Option<bool>,
    },
}

/// `"constraint_check"`: the rows' worst value along the plan.
#[derive(Serialize)]
struct ConstraintCheckKey {
    worst_relative: f64,
    points_per_step: usize,
    tolerance: f64,
    passed: bool,
    rule: &'static str,
}
