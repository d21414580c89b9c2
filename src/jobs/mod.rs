//! The engine's front door: one entry point per job a front end runs, each validating every
//! input once, at the boundary, and returning a plain result that owns its arrays.
//!
//! | job | entry point | result |
//! | --- | --- | --- |
//! | the feasible cone at every node | [`cone::cone`] | [`cone::ConeResult`] |
//! | the time-optimal cost-to-go and controller | [`solve::solve`] | [`solve::SolveResult`] |
//! | time-to-go, time-to-come, the funnel | [`reach::reach`] | [`reach::ReachResult`] |
//! | a parameter sweep, and the merge of its shards | [`sweep::sweep`], [`sweep::merge`] | [`sweep::SweepResult`] |
//! | a phase-plane plan, its palm family, the physics check | [`plan::plan`] | [`plan::PlanResult`] |
//! | the plan as a GIF | [`animate::animate`] | [`animate::AnimateResult`] |
//! | the family run in closed loop on the rigid body | [`execute::execute`] | [`execute::ExecuteResult`] |
//! | the tracking law, stepped by the caller | [`execute::tracker`] | [`execute::Tracker`] |
//! | the plan alone, for a live simulation | [`plan::plan_only`] | [`crate::model::tipping::plan::Plan`] |
//! | the controllable simulation | [`plan::live`] | [`crate::model::tipping::live::Live`] |
//!
//! Every result has `summary()`, the object the CLI writes to summary.json (its timings so far),
//! and `save(dir)`, which renders the figures and writes the files of the command, staged and
//! swapped into `dir` as one ([`crate::output::Staged`]). The CLI, the Python package and the
//! server call these and nothing below them, so the same bad input gets the same sentence
//! everywhere.

use crate::error::{Error, Result};
use crate::progress::Progress;
use serde_json::Value;
use std::path::PathBuf;

pub mod cone;
pub mod execute;

// What the front ends need of the layers below, re-exported here so that they import `jobs`
// (and the error and progress types) only.
pub use crate::model::tipping::bang_bang::optimum;
pub use crate::model::tipping::family::Knot;
pub use crate::model::tipping::live::{Finish, Live, Snapshot};
pub use crate::model::tipping::physics::MemberCheck;
pub use crate::model::tipping::plan::{Plan, PlanPoint};
pub use crate::model::tipping::scenario::Scenario;
pub use crate::output::check_out_dir;
pub use crate::solver::backend::{Backend, BackendChoice, BackendInfo};
pub use crate::solver::dp::{Method, Solution, SolveOptions};
pub use crate::solver::grid::Grid;
pub use crate::solver::rollout::Rollout;
/// A value cut to a length for an error sentence, as the library's own sentences cut theirs.
pub use crate::text::cut;

/// The backend a plan runs on: plans are f64 curves on the CPU, and their only grid work (the
/// figure's small cone field, the DP fallback) does not pay for a GPU probe, so `auto` stays on
/// the CPU; `gpu` or `cpu` are taken at their word. The one place this policy is written.
pub fn backend_for_plans(choice: BackendChoice) -> Result<Backend> {
    match choice {
        BackendChoice::Auto => Ok(Backend::Cpu),
        choice => Backend::open(choice),
    }
}
pub mod animate;
pub mod plan;
pub mod problem;
pub mod reach;
pub mod solve;
mod summary;
pub mod sweep;

/// Wall seconds per phase, in the order they ran (`"cone"`, `"solve"`, `"render"`, ...).
pub type Timings = Vec<(String, f64)>;

/// What [`Staged`](crate::output::Staged) wrote: the files and the timings of the save itself.
#[derive(Clone, Debug, PartialEq)]
pub struct Saved {
    /// The files, in the output directory.
    pub files: Vec<PathBuf>,
    /// The render and write phases, s.
    pub timings: Timings,
}

/// `timings` with `extra` appended and `"total"` (the sum of the phases) last.
pub(crate) fn with_total(timings: &[(String, f64)], extra: &[(&str, f64)]) -> Timings {
    let mut all: Timings = timings
        .iter()
        .filter(|(k, _)| k != "total")
        .cloned()
        .collect();
    all.extend(extra.iter().map(|(k, v)| (k.to_string(), *v)));
    let total = all.iter().map(|(_, v)| v).sum();
    all.push(("total".into(), total));
    all
}

/// Writes summary.json (made by `summary` from the final timings) last and commits the run's
/// files: the end of every `save`.
pub(crate) fn commit_with_summary(
    mut out: crate::output::Staged,
    timings: Timings,
    summary: impl FnOnce(&[(String, f64)]) -> Value,
) -> Result<Saved> {
    let text = serde_json::to_string_pretty(&summary(&timings)).unwrap_or_else(|_| "{}".into());
    out.write_bytes("summary.json", text.as_bytes())?;
    Ok(Saved {
        files: out.commit()?,
        timings,
    })
}

/// Seconds since `t`.
pub(crate) fn secs(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64()
}

/// Runs `f` on `backend`; where the backend is a GPU chosen by `auto` and the GPU cannot take
/// the grid (too large for its limits, out of memory, a driver error), says so in one line and
/// runs `f` on the CPU instead. Returns the result and the backend that ran it.
pub(crate) fn on_backend<'b, T>(
    backend: &'b Backend,
    progress: &dyn Progress,
    f: impl Fn(&Backend) -> Result<T>,
) -> Result<(T, &'b Backend)> {
    static CPU: Backend = Backend::Cpu;
    match f(backend) {
        Err(e @ (Error::GridTooLarge { .. } | Error::Gpu(_))) if backend.falls_back() => {
            progress.notice(&format!("{e}; running on the CPU instead (backend auto)"));
            Ok((f(&CPU)?, &CPU))
        }
        other => other.map(|t| (t, backend)),
    }
}

/// Checks that the start state is feasible (every job that starts there needs it).
pub(crate) fn check_start(model: &crate::model::TippingModel, scenario: &Scenario) -> Result<()> {
    let [s0, s1] = scenario.start.state;
    if model.bounds(s0, s1).is_none() {
        return Err(Error::invalid(
            "start.state",
            format!("[{s0}, {s1}]"),
            "rolling contact cannot be kept there (the start must be a feasible state)",
        ));
    }
    Ok(())
}
