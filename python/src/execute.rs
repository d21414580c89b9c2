//! `phasedp.execute` and `phasedp.tracker`: closed-loop execution, converted from and to Python.

use super::{py_err, run, to_python, Scenario, Whole};
use numpy::PyArray1;
use phasedp::jobs;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::path::PathBuf;

/// Closed-loop runs of a plan's family on the rigid body, and their report.
#[pyclass(module = "phasedp", frozen)]
pub(crate) struct ExecuteResult {
    inner: jobs::execute::ExecuteResult,
    /// summary["execution"]["success_rate"].
    #[pyo3(get)]
    success_rate: f64,
    /// summary["growth_rate_per_s"]: how fast errors grow along the plan open loop, 1/s.
    #[pyo3(get)]
    growth_rate_per_s: Option<f64>,
    /// One dict per run: trial, member, reached_goal, succeeded, time_s, max_theta_error_rad,
    /// max_slip_m, lifted_off, min_normal_force_n, min_friction_margin, and the arrays t, theta,
    /// theta_dot, theta_plan, palm_x, palm_y, normal_force_n, friction_margin (every period).
    #[pyo3(get)]
    runs: Py<PyAny>,
    /// summary.json for the same inputs.
    #[pyo3(get)]
    summary: Py<PyAny>,
}

#[pymethods]
impl ExecuteResult {
    /// Writes execution.csv, execution.png and summary.json.
    fn save(&self, py: Python<'_>, dir: PathBuf) -> PyResult<Vec<PathBuf>> {
        Ok(run(py, None, |_| self.inner.save(&dir))?.files)
    }
}

/// Executes a plan's family in closed loop on the independent rigid body (`phasedp execute`):
/// `controller` "track" or "policy", the control `period` (s), measurement `delay` (s), `trials`
/// with `seed`, `start_error` and `noise` as (rad, rad/s) pairs, `model_error` as {key: rel};
/// `limit=True` plans without the recommended margins.
#[pyfunction]
#[pyo3(signature = (scenario, duration = None, family = Whole::Fits(5), controller = "track", period = 1e-3, delay = 0.0, trials = Whole::Fits(1), seed = Whole::Fits(0), start_error = (0.0, 0.0), noise = (0.0, 0.0), model_error = None, limit = false, backend = "cpu", progress = None), text_signature = "(scenario, duration=None, family=5, controller=\"track\", period=1e-3, delay=0.0, trials=1, seed=0, start_error=(0.0, 0.0), noise=(0.0, 0.0), model_error=None, limit=False, backend=\"cpu\", progress=None)")]
#[allow(clippy::too_many_arguments)]
pub(crate) fn execute(
    py: Python<'_>,
    scenario: &Scenario,
    duration: Option<f64>,
    family: Whole,
    controller: &str,
    period: f64,
    delay: f64,
    trials: Whole,
    seed: Whole,
    start_error: (f64, f64),
    noise: (f64, f64),
    model_error: Option<std::collections::BTreeMap<String, f64>>,
    limit: bool,
    backend: &str,
    progress: Option<Py<PyAny>>,
) -> PyResult<ExecuteResult> {
    use phasedp::jobs::execute::{Controller, ExecuteOptions};
    let (family, trials) = (
        super::whole("family", family)?,
        super::whole("trials", trials)?,
    );
    let seed: u64 = super::whole("seed", seed)?;
    let controller = match controller {
        "track" => Controller::Track,
        "policy" => Controller::Policy,
        other => {
            return Err(py_err(phasedp::Error::option(
                "controller",
                other,
                "must be \"track\" or \"policy\"",
            )))
        }
    };
    let execute = ExecuteOptions {
        controller,
        period,
        delay,
        trials,
        seed,
        start_error: [start_error.0, start_error.1],
        noise: [noise.0, noise.1],
        model_error: model_error.unwrap_or_default().into_iter().collect(),
        ..ExecuteOptions::default()
    };
    let request = jobs::execute::ExecuteRequest::new(duration, family, execute, limit);
    let choice = backend.to_string();
    let inner = run(py, progress, |p| {
        jobs::execute::execute(&scenario.inner, &request, &super::backend(&choice)?, p)
    })?;
    let summary = inner.summary();
    let runs = PyList::empty(py);
    for r in &inner.runs {
        let d = PyDict::new(py);
        d.set_item("trial", r.trial)?;
        d.set_item("member", &r.member)?;
        d.set_item("reached_goal", r.reached_goal)?;
        d.set_item("succeeded", r.succeeded)?;
        d.set_item("time_s", r.time_s)?;
        d.set_item("max_theta_error_rad", r.max_theta_error_rad)?;
        d.set_item("max_slip_m", r.max_slip_m)?;
        d.set_item("lifted_off", r.lifted_off)?;
        d.set_item("min_normal_force_n", r.min_normal_force_n)?;
        d.set_item("min_friction_margin", r.min_friction_margin)?;
        let column = |f: fn(&phasedp::jobs::execute::Sample) -> f64| {
            PyArray1::from_vec(py, r.samples.iter().map(f).collect())
        };
        d.set_item("t", column(|s| s.t))?;
        d.set_item("theta", column(|s| s.theta))?;
        d.set_item("theta_dot", column(|s| s.theta_dot))?;
        d.set_item("theta_plan", column(|s| s.theta_plan))?;
        d.set_item("palm_x", column(|s| s.palm.x))?;
        d.set_item("palm_y", column(|s| s.palm.y))?;
        d.set_item("normal_force_n", column(|s| s.normal_force_n))?;
        d.set_item("friction_margin", column(|s| s.friction_margin))?;
        runs.append(d)?;
    }
    Ok(ExecuteResult {
        success_rate: inner.succeeded() as f64 / inner.runs.len().max(1) as f64,
        growth_rate_per_s: inner.growth_rate_per_s(),
        runs: runs.into_any().unbind(),
        summary: to_python(py, &summary)?,
        inner,
    })
}

/// The tracking law of `execute` for one family member, stepped by the caller (a simulator or
/// a robot): `command(t, theta, theta_dot)` once a control period.
#[pyclass(module = "phasedp")]
pub(crate) struct Tracker {
    inner: std::sync::Mutex<phasedp::jobs::execute::Tracker>,
    /// The plan it tracks: dict of arrays t, theta, theta_dot, theta_ddot (float64).
    #[pyo3(get)]
    plan: Py<PyAny>,
    /// The member's open-loop palm motion: dict of arrays t, palm_x, palm_y, palm_vx, palm_vy,
    /// palm_ax, palm_ay (float64; the acceleration is linear in time between knots).
    #[pyo3(get)]
    palm: Py<PyAny>,
    /// The scenario it plans for (with its margins), as Scenario.to_dict().
    #[pyo3(get)]
    scenario: Py<PyAny>,
    /// The control period, s.
    #[pyo3(get)]
    period: f64,
}

#[pymethods]
impl Tracker {
    /// The palm acceleration (ax, ay) in m/s² to hold for the next period, from the measured
    /// angle theta (rad) and rate theta_dot (rad/s) at time t (s); None: keep the last one.
    fn command(&self, t: f64, theta: f64, theta_dot: f64) -> Option<(f64, f64)> {
        let mut inner = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        inner.command(t, theta, theta_dot).map(|a| (a.x, a.y))
    }
}

/// The tracking law of `phasedp execute` for family member `member` of the plan of `duration`
/// seconds (None: time-optimal), with the recommended margins unless `limit`.
#[pyfunction]
#[pyo3(signature = (scenario, duration = None, member = Whole::Fits(0), family = Whole::Fits(5), period = 1e-3, limit = false), text_signature = "(scenario, duration=None, member=0, family=5, period=1e-3, limit=False)")]
pub(crate) fn tracker(
    py: Python<'_>,
    scenario: &Scenario,
    duration: Option<f64>,
    member: Whole,
    family: Whole,
    period: f64,
    limit: bool,
) -> PyResult<Tracker> {
    let (member, family) = (
        super::whole("member", member)?,
        super::whole("family", family)?,
    );
    let execute = jobs::execute::ExecuteOptions {
        period,
        ..Default::default()
    };
    let request = jobs::execute::ExecuteRequest::new(duration, family, execute, limit);
    let (inner, plan) = run(py, None, |p| {
        jobs::execute::tracker(&scenario.inner, &request, member, p)
    })?;
    let points = PyDict::new(py);
    let column = |f: fn(&phasedp::jobs::PlanPoint) -> f64| {
        PyArray1::from_vec(py, plan.plan.points.iter().map(f).collect())
    };
    points.set_item("t", column(|p| p.t))?;
    points.set_item("theta", column(|p| p.theta))?;
    points.set_item("theta_dot", column(|p| p.theta_dot))?;
    points.set_item("theta_ddot", column(|p| p.theta_ddot))?;
    let palm = PyDict::new(py);
    let knots = &plan.members[member].knots;
    palm.set_item(
        "t",
        PyArray1::from_vec(py, knots.iter().map(|k| k.t).collect()),
    )?;
    palm.set_item(
        "palm_x",
        PyArray1::from_vec(py, knots.iter().map(|k| k.palm.x).collect()),
    )?;
    palm.set_item(
        "palm_y",
        PyArray1::from_vec(py, knots.iter().map(|k| k.palm.y).collect()),
    )?;
    type Of = fn(&phasedp::jobs::Knot) -> f64;
    let more: [(&str, Of); 4] = [
        ("palm_vx", |k| k.palm_vel.x),
        ("palm_vy", |k| k.palm_vel.y),
        ("palm_ax", |k| k.palm_acc.x),
        ("palm_ay", |k| k.palm_acc.y),
    ];
    for (name, of) in more {
        palm.set_item(name, PyArray1::from_vec(py, knots.iter().map(of).collect()))?;
    }
    let values = serde_json::to_value(&inner.scenario).unwrap_or_default();
    Ok(Tracker {
        plan: points.into_any().unbind(),
        palm: palm.into_any().unbind(),
        scenario: to_python(py, &values)?,
        period,
        inner: std::sync::Mutex::new(inner),
    })
}
