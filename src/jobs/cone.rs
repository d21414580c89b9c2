//! The cone job: `[L, U]` and feasibility at every node of the scenario's grid.

use super::summary::{to_json, Base, Subject};
use super::{on_backend, secs, with_total, Saved, Timings};
use crate::error::Result;
use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;
use crate::output::{write_field, Staged};
use crate::progress::Progress;
use crate::solver::backend::{Backend, BackendInfo};
use crate::solver::cone::ConeField;
use crate::solver::grid::Grid;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;
use std::time::Instant;

/// The cone field of a scenario, with what summary.json reports of it.
#[derive(Clone, Debug)]
pub struct ConeResult {
    /// The scenario, resolved.
    pub scenario: Scenario,
    /// The field, row-major `(ND, NT)`.
    pub field: ConeField,
    /// The backend that ran it.
    pub backend: BackendInfo,
    /// The exact (f64) bounds at the start state, rad/s², where it is feasible.
    pub at_start: Option<crate::model::Bounds>,
    /// Why the goal cannot be reached, where the cone alone shows it: a start that is
    /// infeasible or cannot be left at rest (whether the goal is reachable from a start that can
    /// be left takes a solve).
    pub unreachable_reason: Option<String>,
    /// Wall seconds per phase.
    pub timings: Timings,
}

/// Evaluates the cone field of `scenario` on `backend`.
pub fn cone(scenario: &Scenario, backend: &Backend, progress: &dyn Progress) -> Result<ConeResult> {
    let _work = crate::solver::gpu::work::begin();
    scenario.validate()?;
    let t = Instant::now();
    let model = TippingModel::new(scenario);
    let grid = Grid::new(scenario);
    let (field, ran) = on_backend(backend, progress, |b| b.cone_field(&model, &grid))?;
    let [s0, s1] = scenario.start.state;
    let at_start = model.bounds(s0, s1);
    let unreachable_reason = match at_start {
        None => Some(crate::model::tipping::plan::unreachable_reason(
            &model, scenario,
        )),
        Some(_) => model.start_blocked(scenario),
    };
    Ok(ConeResult {
        scenario: scenario.clone(),
        field,
        backend: ran.info(),
        at_start,
        unreachable_reason,
        timings: vec![("cone".into(), secs(t))],
    })
}

impl ConeResult {
    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.field.grid
    }

    /// The summary.json object, with `timings` as the timings.
    fn summary_with(&self, timings: &[(String, f64)]) -> Value {
        to_json(&ConeSummary {
            base: Base::new(
                "cone",
                Subject::Scenario(&self.scenario),
                self.grid(),
                &self.backend,
                timings,
            ),
            feasible_fraction: self.field.feasible_fraction(),
            lower_at_start: self.at_start.map(|b| b.lower),
            upper_at_start: self.at_start.map(|b| b.upper),
            start_node: NodeKey::of(&self.field, self.scenario.start.state),
            unreachable_reason: self.unreachable_reason.as_deref(),
        })
    }

    /// What summary.json holds (the timings of the computation so far).
    pub fn summary(&self) -> Value {
        self.summary_with(&with_total(&self.timings, &[]))
    }

    /// cone.png, as bytes.
    pub fn figure(&self) -> Result<Vec<u8>> {
        crate::output::plot::cone::render(
            &self.field,
            &crate::output::plot::Plane::of_scenario(&self.scenario),
        )
    }

    /// Writes lower.npy, upper.npy, feasible.npy, cone.png and summary.json into `dir`.
    pub fn save(&self, dir: &Path) -> Result<Saved> {
        let t = Instant::now();
        let png = self.figure()?;
        let t_render = secs(t);
        let t = Instant::now();
        let grid = *self.grid();
        let mut out = Staged::new(dir)?;
        write_field(&mut out, "lower.npy", &grid, &self.field.lower)?;
        write_field(&mut out, "upper.npy", &grid, &self.field.upper)?;
        write_field(&mut out, "feasible.npy", &grid, &self.field.feasible)?;
        out.write_bytes("cone.png", &png)?;
        let t_write = secs(t);
        let timings = with_total(&self.timings, &[("render", t_render), ("write", t_write)]);
        super::commit_with_summary(out, timings, |t| self.summary_with(t))
    }
}

/// cone's summary.json.
#[derive(Serialize)]
struct ConeSummary<'a> {
    #[serde(flatten)]
    base: Base<'a>,
    feasible_fraction: f64,
    lower_at_start: Option<f64>,
    upper_at_start: Option<f64>,
    start_node: NodeKey,
    #[serde(skip_serializing_if = "Option::is_none")]
    unreachable_reason: Option<&'a str>,
}

/// `"start_node"`: the field at the node nearest a state, what the `.npy` files hold there.
#[derive(Serialize)]
struct NodeKey {
    index: [usize; 2],
    theta: f64,
    theta_dot: f64,
    feasible: bool,
    lower: f32,
    upper: f32,
}

impl NodeKey {
    fn of(field: &ConeField, state: [f64; 2]) -> NodeKey {
        let grid = &field.grid;
        let (i, j) = grid.nearest(state);
        let k = grid.index(i, j);
        NodeKey {
            index: [i, j],
            theta: grid.theta.coord(i),
            theta_dot: grid.theta_dot.coord(j),
            feasible: field.feasible[k] != 0,
            lower: field.lower[k],
            upper: field.upper[k],
        }
    }
}
