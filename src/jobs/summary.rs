//! The summary.json objects, typed: one `#[derive(Serialize)]` struct per job, the keys every
//! summary shares ([`Base`]) flattened into each. Each job builds its struct from its result
//! and [`to_json`] turns it into the object written (keys sorted, as they always were; a
//! non-finite number written as null). INTERFACE.md's summary.json section is the contract;
//! `tests/summaries.rs` holds every command to it key by key.

use crate::model::rows::RowProblem;
use crate::model::tipping::scenario::Scenario;
use crate::solver::backend::BackendInfo;
use crate::solver::dp::Method;
use crate::solver::grid::{Axis, Grid};
use crate::solver::rollout::Rollout;
use serde::{Serialize, Serializer};
use serde_json::Value;

/// The object a summary struct serialises to.
pub(crate) fn to_json(summary: &impl Serialize) -> Value {
    // A summary is plain data with string keys: serialising it cannot fail.
    serde_json::to_value(summary).unwrap_or(Value::Null)
}

/// The keys every summary.json has.
#[derive(Serialize)]
pub(crate) struct Base<'a> {
    /// The command that ran (`"solve"`, `"plan"`, ...).
    pub command: &'a str,
    /// The crate's version.
    pub version: &'static str,
    /// What the job ran on, under `"scenario"` or `"problem"`.
    #[serde(flatten)]
    pub subject: Subject<'a>,
    /// The grid, `{"theta": [min, max, n], "theta_dot": [min, max, n]}`.
    pub grid: GridKey,
    /// The backend that ran the grid work.
    pub backend: &'a BackendInfo,
    /// The GPU's work counters, where a GPU ran it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gpu: Option<&'a crate::solver::gpu::work::GpuWork>,
    /// Wall seconds per phase, in the order they ran, `"total"` last.
    #[serde(serialize_with = "timings_object")]
    pub timings_s: &'a [(String, f64)],
}

impl<'a> Base<'a> {
    pub fn new(
        command: &'a str,
        subject: Subject<'a>,
        grid: &Grid,
        backend: &'a BackendInfo,
        timings: &'a [(String, f64)],
    ) -> Base<'a> {
        Base {
            command,
            version: env!("CARGO_PKG_VERSION"),
            subject,
            grid: GridKey::of(grid),
            backend,
            gpu: backend.gpu_work.as_ref(),
            timings_s: timings,
        }
    }
}

/// What a job ran on.
#[derive(Serialize)]
pub(crate) enum Subject<'a> {
    /// A block's scenario, every key.
    #[serde(rename = "scenario")]
    Scenario(&'a Scenario),
    /// A problem of rows.
    #[serde(rename = "problem")]
    Problem(ProblemKey<'a>),
}

/// `"problem"`: where the rows came from and their shape.
#[derive(Serialize)]
pub(crate) struct ProblemKey<'a> {
    /// The file's path as given, or `"arrays"` for a problem made in memory.
    pub file: &'a str,
    /// The file's SHA-256, hex (null in memory).
    pub sha256: Option<&'a str>,
    pub stages: usize,
    pub rows: usize,
    pub start: [f64; 2],
    pub goal: [f64; 3],
    pub sdot_range: [f64; 2],
}

impl<'a> ProblemKey<'a> {
    pub fn of(problem: &RowProblem, file: &'a str, sha256: Option<&'a str>) -> ProblemKey<'a> {
        ProblemKey {
            file,
            sha256,
            stages: problem.stages(),
            rows: problem.rows,
            start: problem.start,
            goal: problem.goal,
            sdot_range: problem.sdot_range,
        }
    }
}

/// An axis as `[min, max, n]`.
type AxisKey = (f64, f64, usize);

/// `"grid"`.
#[derive(Serialize)]
pub(crate) struct GridKey {
    pub theta: AxisKey,
    pub theta_dot: AxisKey,
}

impl GridKey {
    pub fn of(grid: &Grid) -> GridKey {
        let axis = |a: &Axis| (a.min, a.max, a.n);
        GridKey {
            theta: axis(&grid.theta),
            theta_dot: axis(&grid.theta_dot),
        }
    }
}

fn timings_object<S: Serializer>(timings: &&[(String, f64)], s: S) -> Result<S::Ok, S::Error> {
    s.collect_map(timings.iter().map(|(k, v)| (k, v)))
}

/// `"rollout"`: the greedy rollout from the start.
#[derive(Serialize)]
pub(crate) struct RolloutKey {
    pub duration_s: f64,
    pub reached_goal: bool,
    pub samples: usize,
}

impl RolloutKey {
    pub fn of(rollout: &Rollout) -> RolloutKey {
        RolloutKey {
            duration_s: rollout.duration(),
            reached_goal: rollout.reached_goal,
            samples: rollout.samples.len(),
        }
    }
}

/// The time step of value iteration, null for the march (which has none).
pub(crate) fn dt_of(method: Method, dt: f32) -> Option<f32> {
    (method == Method::ValueIteration).then_some(dt)
}
