//! The commands on a problem of rows (`--problem FILE.npz`).

use super::{describe, open, phases, say_passes, wrote, Bar, Common, SolveArgs};
use crate::error::Result;
use crate::jobs;
use crate::jobs::{Backend, Method};

/// The first line of a command on a problem: the file, its rows, the grid, the backend.
pub(super) fn header(
    common: &Common,
    command: &str,
    input: &jobs::problem::ProblemInput,
    method: Option<Method>,
    backend: &Backend,
) -> Result<()> {
    let grid = input.grid(common.grid_size()?)?;
    common.say(&format!(
        "phasedp {command}: problem {} ({} rows at {} stage points), grid {}x{}{} on {}",
        input.file,
        input.problem.rows,
        input.problem.stages(),
        grid.nt(),
        grid.nd(),
        method.map_or(String::new(), |m| format!(", {m:?}")),
        describe(&backend.info())
    ));
    Ok(())
}

/// `phasedp cone --problem FILE.npz`.
pub(super) fn cone(
    common: &Common,
    input: &jobs::problem::ProblemInput,
    progress: &Bar,
) -> Result<()> {
    let backend = open(common)?;
    header(common, "cone", input, None, &backend)?;
    let result = jobs::problem::cone(input, common.grid_size()?, &backend, progress)?;
    let saved = result.save(&common.out)?;
    common.say(&format!(
        "feasible fraction {:.4}; at the start L = {}, U = {}",
        result.field.feasible_fraction(),
        result
            .at_start
            .map_or("-".into(), |b| format!("{:.6}", b.0)),
        result
            .at_start
            .map_or("-".into(), |b| format!("{:.6}", b.1)),
    ));
    common.say(&format!(
        "{}; {}",
        phases(&saved.timings),
        wrote(common, &saved.files)
    ));
    Ok(())
}

/// `phasedp solve --problem FILE.npz`.
pub(super) fn solve(
    common: &Common,
    args: &SolveArgs,
    input: &jobs::problem::ProblemInput,
    progress: &Bar,
) -> Result<()> {
    let options = args.options()?;
    let backend = open(common)?;
    header(common, "solve", input, Some(options.method), &backend)?;
    let result = jobs::problem::solve(input, common.grid_size()?, &options, &backend, progress)?;
    progress.finish();
    let saved = result.save(&common.out)?;
    match result.start_cost_s {
        Some(c) => common.say(&format!(
            "V(start) = {c:.6} s; rollout {:.6} s, {}",
            result.rollout.duration(),
            if result.rollout.reached_goal {
                "reached the goal"
            } else {
                "did NOT reach the goal"
            }
        )),
        None => common.say(&format!(
            "{} (start_cost_s: null)",
            result.unreachable_reason().unwrap_or_default()
        )),
    }
    say_passes(common, &result.solution, &saved);
    Ok(())
}
