//! `phasedp._phasedp`: the Python face of the engine. A thin adapter over `phasedp::jobs`:
//! arguments converted, every computation run with the GIL released (`Python::detach`), errors
//! mapped to exceptions (bad input `ValueError` with the CLI's sentence, cancellation
//! `KeyboardInterrupt`, anything else `RuntimeError`), arrays handed to numpy without a copy
//! (each `Vec` the engine returns becomes the array's buffer). Nothing is computed here.

use numpy::{IntoPyArray, PyArray1, PyArrayMethods};
use phasedp::jobs;
use phasedp::jobs::{Backend, BackendChoice};
use phasedp::jobs::{Method, SolveOptions};
use phasedp::progress::Progress;
use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

mod convert;
mod execute;
mod problem;

use convert::{field, to_python, toml_value, whole, Whole};

/// The engine's error as a Python exception.
fn py_err(e: phasedp::Error) -> PyErr {
    // The library names an option by its own name (`budget_factor`); Python spells it as the
    // keyword it is (`budget_factor=`). Scenario keys (`grid.size`) stay as they are.
    let e = e.spelt(|name| {
        if name.contains('.') {
            name.to_string()
        } else {
            format!("{name}=")
        }
    });
    match e {
        phasedp::Error::Cancelled => PyKeyboardInterrupt::new_err(e.to_string()),
        e if e.is_invalid_input() => PyValueError::new_err(e.to_string()),
        e => PyRuntimeError::new_err(e.to_string()),
    }
}

/// Progress from the engine: the caller's `progress(done, total)` and Ctrl-C, both checked with
/// the GIL taken for a moment between passes or points.
struct PyProgress {
    callback: Option<Py<PyAny>>,
    interrupted: AtomicBool,
    /// Whether the job reported any progress (a job with no passes gets one call at its end).
    called: AtomicBool,
    error: std::sync::Mutex<Option<PyErr>>,
}

impl PyProgress {
    fn new(callback: Option<Py<PyAny>>) -> Self {
        PyProgress {
            callback,
            interrupted: AtomicBool::new(false),
            called: AtomicBool::new(false),
            error: std::sync::Mutex::new(None),
        }
    }

    /// The callback's own exception, if it raised one (it stops the job, then is re-raised).
    fn take_error(&self) -> Option<PyErr> {
        self.error.lock().ok().and_then(|mut e| e.take())
    }
}

impl Progress for PyProgress {
    fn update(&self, _what: &str, done: u64, total: u64, _detail: &str) {
        self.called.store(true, Ordering::SeqCst);
        Python::attach(|py| {
            if let Some(callback) = &self.callback {
                if let Err(e) = callback.call1(py, (done, total)) {
                    if let Ok(mut slot) = self.error.lock() {
                        slot.get_or_insert(e);
                    }
                    self.interrupted.store(true, Ordering::SeqCst);
                }
            }
        });
    }

    fn cancelled(&self) -> bool {
        if self.interrupted.load(Ordering::SeqCst) {
            return true;
        }
        let stop = Python::attach(|py| py.check_signals().is_err());
        if stop {
            self.interrupted.store(true, Ordering::SeqCst);
        }
        stop
    }
}

/// Runs `job` without the GIL and maps its error (a progress callback's own exception first).
fn run<T: Send>(
    py: Python<'_>,
    progress: Option<Py<PyAny>>,
    job: impl FnOnce(&PyProgress) -> phasedp::Result<T> + Send,
) -> PyResult<T> {
    if let Some(callback) = &progress {
        if !callback.bind(py).is_callable() {
            return Err(pyo3::exceptions::PyTypeError::new_err(format!(
                "progress: must be a callable progress(done, total) or None, not {}",
                callback
                    .bind(py)
                    .repr()
                    .map(|r| r.to_string())
                    .unwrap_or_default()
            )));
        }
    }
    let watcher = PyProgress::new(progress);
    let out = py.detach(|| job(&watcher));
    // A job without passes (a cone field, an exact plan) still reports that it is done.
    if out.is_ok() && !watcher.called.load(Ordering::SeqCst) {
        watcher.update("done", 1, 1, "");
    }
    if let Some(e) = watcher.take_error() {
        return Err(e);
    }
    out.map_err(py_err)
}

fn backend(choice: &str) -> phasedp::Result<Backend> {
    Backend::open(choice.parse::<BackendChoice>()?)
}

/// A scenario: every physical and numerical setting of a run (the canonical one by default).
#[pyclass(module = "phasedp", frozen)]
#[derive(Clone)]
struct Scenario {
    inner: phasedp::jobs::Scenario,
}

#[pymethods]
impl Scenario {
    /// The canonical scenario.
    #[new]
    fn new() -> Self {
        Scenario {
            inner: phasedp::jobs::Scenario::default(),
        }
    }

    /// A scenario from a TOML file (the CLI's `--config`).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let inner = phasedp::jobs::Scenario::load(Some(&path), &[]).map_err(py_err)?;
        Ok(Scenario { inner })
    }

    /// A copy with `--set`-style overrides, e.g. `{"contact.friction": 1.3, "grid.size": [2048,
    /// 2048]}`, validated.
    fn with_values(&self, values: &Bound<'_, PyDict>) -> PyResult<Self> {
        let mut inner = self.inner.clone();
        for (key, value) in values.iter() {
            let key: String = key.extract().map_err(|_| {
                pyo3::exceptions::PyTypeError::new_err(format!(
                    "values: the keys must be scenario keys as str, e.g. \"contact.friction\", not {}",
                    key.repr().map(|r| r.to_string()).unwrap_or_default()
                ))
            })?;
            let value = toml_value(&key, &value)?;
            inner.set(&key, &value).map_err(py_err)?;
        }
        inner.validate().map_err(py_err)?;
        Ok(Scenario { inner })
    }

    /// Every resolved value, nested as in the TOML file and summary["scenario"].
    fn to_dict(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        to_python(py, &serde_json::json!(self.inner))
    }

    fn __repr__(&self) -> String {
        format!("phasedp.Scenario({})", serde_json::json!(self.inner))
    }

    fn __eq__(&self, other: &Scenario) -> bool {
        self.inner == other.inner
    }
}

/// `(theta, theta_dot)`: the float64 coordinates of the grid's nodes (columns, rows).
#[pyfunction]
fn grid_axes(py: Python<'_>, scenario: &Scenario) -> PyResult<(Py<PyAny>, Py<PyAny>)> {
    scenario.inner.validate().map_err(py_err)?;
    let g = phasedp::jobs::Grid::new(&scenario.inner);
    let theta: Vec<f64> = (0..g.nt()).map(|i| g.theta.coord(i)).collect();
    let theta_dot: Vec<f64> = (0..g.nd()).map(|j| g.theta_dot.coord(j)).collect();
    Ok((
        theta.into_pyarray(py).into_any().unbind(),
        theta_dot.into_pyarray(py).into_any().unbind(),
    ))
}

/// The exact (grid-free) time-optimal duration T*, s, where the optimum is one switch of
/// bang-bang control; None otherwise.
#[pyfunction]
fn optimum(scenario: &Scenario) -> Option<f64> {
    phasedp::jobs::optimum(&scenario.inner).map(|b| b.time)
}

/// The feasible cone at every node.
#[pyclass(module = "phasedp", frozen)]
struct ConeResult {
    inner: ConeInner,
    /// L, rad/s², float32 (ND, NT), NaN where infeasible.
    #[pyo3(get)]
    lower: Py<PyAny>,
    /// U, rad/s², float32 (ND, NT).
    #[pyo3(get)]
    upper: Py<PyAny>,
    /// Whether rolling contact can be kept, bool (ND, NT).
    #[pyo3(get)]
    feasible: Py<PyAny>,
    /// summary.json for the same inputs.
    #[pyo3(get)]
    summary: Py<PyAny>,
}

#[pymethods]
impl ConeResult {
    /// Writes lower.npy, upper.npy, feasible.npy, cone.png and summary.json into `dir`.
    fn save(&self, py: Python<'_>, dir: PathBuf) -> PyResult<Vec<PathBuf>> {
        let saved = run(py, None, |_| match &self.inner {
            ConeInner::Block(r) => r.save(&dir),
            ConeInner::Problem(r) => r.save(&dir),
        })?;
        Ok(saved.files)
    }
}

/// A cone field of the block or of a problem of rows.
enum ConeInner {
    Block(jobs::cone::ConeResult),
    Problem(jobs::problem::ProblemConeResult),
}

/// What a job is run on: the block's scenario, or a problem of rows.
enum Subject {
    Block(phasedp::jobs::Scenario),
    Problem(phasedp::jobs::problem::ProblemInput),
}

/// A `Scenario` or a `Problem` argument, or a TypeError saying which it must be.
fn subject(value: &Bound<'_, PyAny>) -> PyResult<Subject> {
    if let Ok(s) = value.cast::<Scenario>() {
        return Ok(Subject::Block(s.get().inner.clone()));
    }
    if let Ok(p) = value.cast::<problem::Problem>() {
        return Ok(Subject::Problem(p.get().input.clone()));
    }
    Err(pyo3::exceptions::PyTypeError::new_err(format!(
        "scenario: must be a phasedp.Scenario or a phasedp.Problem, not {}",
        value.repr().map(|r| r.to_string()).unwrap_or_default()
    )))
}

/// `[L, U]` and feasibility at every node of the grid of a scenario or a problem.
#[pyfunction]
#[pyo3(signature = (scenario, backend = "auto", progress = None))]
fn cone(
    py: Python<'_>,
    scenario: &Bound<'_, PyAny>,
    backend: &str,
    progress: Option<Py<PyAny>>,
) -> PyResult<ConeResult> {
    let choice = backend.to_string();
    let subject = subject(scenario)?;
    let inner = run(py, progress, |p| {
        let backend = self::backend(&choice)?;
        Ok(match &subject {
            Subject::Block(s) => ConeInner::Block(jobs::cone::cone(s, &backend, p)?),
            Subject::Problem(input) => {
                ConeInner::Problem(jobs::problem::cone(input, None, &backend, p)?)
            }
        })
    })?;
    let (f, summary) = match &inner {
        ConeInner::Block(r) => (&r.field, r.summary()),
        ConeInner::Problem(r) => (&r.field, r.summary()),
    };
    let grid = f.grid;
    let feasible: Vec<bool> = f.feasible.iter().map(|&x| x != 0).collect();
    Ok(ConeResult {
        lower: field(py, f.lower.clone(), &grid)?,
        upper: field(py, f.upper.clone(), &grid)?,
        feasible: field(py, feasible, &grid)?,
        summary: to_python(py, &summary)?,
        inner,
    })
}

/// A trajectory as a dict of equal-length float64 arrays.
fn trajectory(py: Python<'_>, columns: &[(&str, Vec<f64>)]) -> PyResult<Py<PyAny>> {
    let dict = PyDict::new(py);
    for (name, column) in columns {
        dict.set_item(*name, column.clone().into_pyarray(py))?;
    }
    Ok(dict.into_any().unbind())
}

/// The rollout's columns, named for the block (`theta`, ...) or for a problem (`s`, ...).
fn rollout_columns(
    rollout: &phasedp::jobs::Rollout,
    of_problem: bool,
) -> Vec<(&'static str, Vec<f64>)> {
    let s = &rollout.samples;
    let names = if of_problem {
        ["s", "s_dot", "s_ddot"]
    } else {
        ["theta", "theta_dot", "theta_ddot"]
    };
    vec![
        ("t", s.iter().map(|p| p.t).collect()),
        (names[0], s.iter().map(|p| p.theta).collect()),
        (names[1], s.iter().map(|p| p.theta_dot).collect()),
        (names[2], s.iter().map(|p| p.theta_ddot).collect()),
    ]
}

fn solve_options(
    method: &str,
    tolerance: f64,
    max_passes: Option<u32>,
    dt: Option<f64>,
) -> phasedp::Result<SolveOptions> {
    let method: Method = method.parse()?;
    let defaults = SolveOptions::for_method(method);
    Ok(SolveOptions {
        method,
        tolerance: tolerance as f32,
        max_passes: max_passes.unwrap_or(defaults.max_passes),
        dt: dt.map(|d| d as f32),
        threads: None,
        extrapolate: false,
    })
}

/// A solved cost-to-go.
#[pyclass(module = "phasedp", frozen)]
struct SolveResult {
    inner: SolveInner,
    /// The cost-to-go V, s, float32 (ND, NT), inf where the goal cannot be reached.
    #[pyo3(get)]
    value: Py<PyAny>,
    /// The chosen θ̈, rad/s², float32 (ND, NT), NaN where there is no control.
    #[pyo3(get)]
    policy: Py<PyAny>,
    /// The palm acceleration (q̈1, q̈2), m/s², float32 (ND, NT, 2), for the policy's θ̈ with the
    /// β of least |q̈|; NaN where there is no control. None for a problem of rows.
    #[pyo3(get)]
    policy_palm: Option<Py<PyAny>>,
    /// V at the start, s (the grid's value), or None where the goal cannot be reached.
    #[pyo3(get)]
    start_cost_s: Option<f64>,
    /// The exact grid-free optimum T*, s, where the one-switch plan exists.
    #[pyo3(get)]
    t_star_s: Option<f64>,
    /// Why the goal cannot be reached, or None.
    #[pyo3(get)]
    unreachable_reason: Option<String>,
    /// The feedback rollout from the start: t, theta, theta_dot, theta_ddot (for a problem:
    /// t, s, s_dot, s_ddot).
    #[pyo3(get)]
    trajectory: Py<PyAny>,
    /// summary.json for the same inputs.
    #[pyo3(get)]
    summary: Py<PyAny>,
}

#[pymethods]
impl SolveResult {
    /// Writes cost_to_go.npy, policy.npy, policy_palm.npy, trajectory.csv, cost_to_go.png and
    /// summary.json.
    fn save(&self, py: Python<'_>, dir: PathBuf) -> PyResult<Vec<PathBuf>> {
        let saved = run(py, None, |_| match &self.inner {
            SolveInner::Block(r) => r.save(&dir),
            SolveInner::Problem(r) => r.save(&dir),
        })?;
        Ok(saved.files)
    }
}

/// A solve of the block or of a problem of rows.
enum SolveInner {
    Block(Box<jobs::solve::SolveResult>),
    Problem(Box<jobs::problem::ProblemSolveResult>),
}

/// The time-optimal cost-to-go and feedback controller, and the rollout from the start, of a
/// scenario or a problem.
#[pyfunction]
#[pyo3(signature = (scenario, method = "march", backend = "auto", extrapolate = false, tolerance = 1e-7, max_passes = None, dt = None, progress = None))]
#[allow(clippy::too_many_arguments)]
fn solve(
    py: Python<'_>,
    scenario: &Bound<'_, PyAny>,
    method: &str,
    backend: &str,
    extrapolate: bool,
    tolerance: f64,
    max_passes: Option<Whole>,
    dt: Option<f64>,
    progress: Option<Py<PyAny>>,
) -> PyResult<SolveResult> {
    let max_passes = max_passes.map(|n| whole("max_passes", n)).transpose()?;
    let options = SolveOptions {
        extrapolate,
        ..solve_options(method, tolerance, max_passes, dt).map_err(py_err)?
    };
    let choice = backend.to_string();
    let subject = subject(scenario)?;
    let inner = run(py, progress, |p| {
        let backend = self::backend(&choice)?;
        Ok(match &subject {
            Subject::Block(s) => {
                SolveInner::Block(Box::new(jobs::solve::solve(s, &options, &backend, p)?))
            }
            Subject::Problem(input) => SolveInner::Problem(Box::new(jobs::problem::solve(
                input, None, &options, &backend, p,
            )?)),
        })
    })?;
    let out = match inner {
        SolveInner::Block(r) => {
            let grid = *r.grid();
            SolveResult {
                value: field(py, r.value(), &grid)?,
                policy: field(py, r.policy(), &grid)?,
                policy_palm: Some(
                    r.policy_palm()
                        .into_pyarray(py)
                        .reshape([grid.nd(), grid.nt(), 2])?
                        .into_any()
                        .unbind(),
                ),
                start_cost_s: r.start_cost_s,
                t_star_s: r.t_star_s,
                unreachable_reason: r.unreachable_reason.clone(),
                trajectory: trajectory(py, &rollout_columns(&r.rollout, false))?,
                summary: to_python(py, &r.summary())?,
                inner: SolveInner::Block(r),
            }
        }
        SolveInner::Problem(r) => {
            let grid = *r.grid();
            SolveResult {
                value: field(py, r.value(), &grid)?,
                policy: field(py, r.policy(), &grid)?,
                policy_palm: None,
                start_cost_s: r.start_cost_s,
                t_star_s: None,
                unreachable_reason: r.unreachable_reason(),
                trajectory: trajectory(py, &rollout_columns(&r.rollout, true))?,
                summary: to_python(py, &r.summary())?,
                inner: SolveInner::Problem(r),
            }
        }
    };
    Ok(out)
}

/// Time-to-go, time-to-come and the funnel.
#[pyclass(module = "phasedp", frozen)]
struct ReachResult {
    inner: jobs::reach::ReachResult,
    /// Least time to the goal, s, float32 (ND, NT), inf where unreachable.
    #[pyo3(get)]
    time_to_go: Py<PyAny>,
    /// Least time from the start, s, float32 (ND, NT), inf where unreachable.
    #[pyo3(get)]
    time_to_come: Py<PyAny>,
    /// States on some start-to-goal trajectory within the budget, bool (ND, NT).
    #[pyo3(get)]
    funnel: Py<PyAny>,
    /// summary.json for the same inputs.
    #[pyo3(get)]
    summary: Py<PyAny>,
}

#[pymethods]
impl ReachResult {
    /// Writes time_to_go.npy, time_to_come.npy, funnel.npy, reach.png and summary.json.
    fn save(&self, py: Python<'_>, dir: PathBuf) -> PyResult<Vec<PathBuf>> {
        Ok(run(py, None, |_| self.inner.save(&dir))?.files)
    }
}

/// Time-to-go, time-to-come and the funnel within `budget` seconds (or `budget_factor` times
/// the grid's optimum).
#[pyfunction]
#[pyo3(signature = (scenario, budget = None, budget_factor = 1.25, method = "march", backend = "auto", extrapolate = false, progress = None))]
#[allow(clippy::too_many_arguments)]
fn reach(
    py: Python<'_>,
    scenario: &Bound<'_, PyAny>,
    budget: Option<f64>,
    budget_factor: f64,
    method: &str,
    backend: &str,
    extrapolate: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<ReachResult> {
    let options = SolveOptions {
        extrapolate,
        ..solve_options(method, 1e-7, None, None).map_err(py_err)?
    };
    let budget = match budget {
        Some(b) => jobs::reach::Budget::Seconds(b),
        None => jobs::reach::Budget::Factor(budget_factor),
    };
    let choice = backend.to_string();
    let subject = subject(scenario)?;
    let inner = run(py, progress, |p| {
        let backend = self::backend(&choice)?;
        match &subject {
            Subject::Block(s) => jobs::reach::reach(s, &options, budget, &backend, p),
            Subject::Problem(input) => {
                jobs::reach::reach_problem(input, None, &options, budget, &backend, p)
            }
        }
    })?;
    let grid = *inner.grid();
    let funnel: Vec<bool> = inner.funnel().into_iter().map(|f| f != 0).collect();
    Ok(ReachResult {
        time_to_go: field(py, inner.time_to_go(), &grid)?,
        time_to_come: field(py, inner.time_to_come(), &grid)?,
        funnel: field(py, funnel, &grid)?,
        summary: to_python(py, &inner.summary())?,
        inner,
    })
}

/// A plan, its family of palm motions and the physics check of each.
#[pyclass(module = "phasedp", frozen)]
struct PlanResult {
    inner: jobs::plan::PlanResult,
    /// The plan's duration, s, or None where there is no plan.
    #[pyo3(get)]
    duration_s: Option<f64>,
    /// The switch `(theta, theta_dot)`, or None.
    #[pyo3(get)]
    switch: Option<(f64, f64)>,
    /// plan.csv as a dict of arrays: t, theta, theta_dot, theta_ddot, alpha, beta_min, beta_max
    /// (float64) and mode (str).
    #[pyo3(get)]
    trajectory: Py<PyAny>,
    /// One dict per member: name, passed, check (the physics check's numbers), and the arrays t,
    /// palm_x, palm_y, block_x, block_y, theta of palm_family.csv.
    #[pyo3(get)]
    members: Py<PyAny>,
    /// summary["physics_check"].
    #[pyo3(get)]
    physics_check: Py<PyAny>,
    /// summary.json for the same inputs.
    #[pyo3(get)]
    summary: Py<PyAny>,
}

#[pymethods]
impl PlanResult {
    /// Writes plan.csv, palm_family.csv, plan.png, palm_family.png (slide.png with a slide) and
    /// summary.json.
    fn save(&self, py: Python<'_>, dir: PathBuf) -> PyResult<Vec<PathBuf>> {
        Ok(run(py, None, |_| self.inner.save(&dir))?.files)
    }
}

/// A phase-plane plan (time-optimal, or of `duration` seconds), `family` palm motions, a β
/// `schedule` of `(t, fraction)` rows, sliding with `slide` (or by `slide_distance` metres, as
/// `--slide-distance`); every member checked by the independent physics simulation.
#[pyfunction]
#[pyo3(signature = (scenario, duration = None, family = Whole::Fits(5), slide = false, schedule = None, backend = "cpu", progress = None, slide_distance = None, steps = None), text_signature = "(scenario, duration=None, family=5, slide=False, schedule=None, backend=\"cpu\", progress=None, slide_distance=None, steps=None)")]
#[allow(clippy::too_many_arguments)]
fn plan(
    py: Python<'_>,
    scenario: &Bound<'_, PyAny>,
    duration: Option<f64>,
    family: Whole,
    slide: bool,
    schedule: Option<Vec<(f64, f64)>>,
    backend: &str,
    progress: Option<Py<PyAny>>,
    slide_distance: Option<f64>,
    steps: Option<Whole>,
) -> PyResult<Py<PyAny>> {
    let scenario = match subject(scenario)? {
        Subject::Block(s) => s,
        Subject::Problem(input) => {
            let given = [
                ("duration", duration.is_some()),
                ("family", !matches!(family, Whole::Fits(5))),
                ("slide", slide),
                ("schedule", schedule.is_some()),
                ("slide_distance", slide_distance.is_some()),
            ];
            if let Some((name, _)) = given.iter().find(|(_, g)| *g) {
                return Err(PyValueError::new_err(format!(
                    "{name}= is for the block's plan; a Problem's plan is the time-optimal profile ({name}= for problems is not built yet)"
                )));
            }
            let steps = steps.map(|n| whole("steps", n)).transpose()?;
            return problem::plan(py, input, steps, backend, progress);
        }
    };
    if steps.is_some() {
        return Err(PyValueError::new_err(
            "steps= is for a Problem's plan; the block's plan is exact",
        ));
    }
    let family = whole("family", family)?;
    let options = jobs::plan::PlanOptions {
        duration,
        family,
        schedule,
        slide,
        slide_distance,
    };
    let choice = backend.to_string();
    let inner = run(py, progress, |p| {
        jobs::plan::plan(&scenario, &options, &self::backend(&choice)?, p)
    })?;
    let summary = inner.summary();
    let table = inner.plan_table();
    let traj = PyDict::new(py);
    for (name, column) in table.names.iter().zip(&table.numbers) {
        traj.set_item(*name, column.clone().into_pyarray(py))?;
    }
    for (name, column) in table.names[table.numbers.len()..].iter().zip(&table.words) {
        traj.set_item(*name, PyList::new(py, column)?)?;
    }
    let family_table = inner.family_table();
    let members = PyList::empty(py);
    for (index, m) in inner.members.iter().enumerate() {
        let rows: Vec<usize> = (0..family_table.numbers[0].len())
            .filter(|&k| family_table.numbers[0][k] == index as f64)
            .collect();
        let member = PyDict::new(py);
        member.set_item("name", &m.name)?;
        member.set_item("passed", inner.checks.get(index).map(|c| c.passed))?;
        // The member's check as the summary writes it, from the typed check itself.
        let check = inner
            .checks
            .get(index)
            .map(|c| serde_json::to_value(c).unwrap_or_default());
        member.set_item("check", to_python(py, &check.unwrap_or_default())?)?;
        for (name, column) in family_table.names.iter().zip(&family_table.numbers).skip(1) {
            let values: Vec<f64> = rows.iter().map(|&k| column[k]).collect();
            member.set_item(*name, PyArray1::from_vec(py, values))?;
        }
        members.append(member)?;
    }
    let result = PlanResult {
        duration_s: summary["duration_s"].as_f64(),
        switch: inner.plan.switch.map(|[a, b]| (a, b)),
        trajectory: traj.into_any().unbind(),
        members: members.into_any().unbind(),
        physics_check: to_python(py, &summary["physics_check"])?,
        summary: to_python(py, &summary)?,
        inner,
    };
    Ok(Py::new(py, result)?.into_any())
}

/// A sweep's table.
#[pyclass(module = "phasedp", frozen)]
struct SweepResult {
    inner: jobs::sweep::SweepResult,
    /// sweep.csv as a dict of numpy columns: point (int64), the swept keys and the numbers
    /// (float64, NaN where empty), feasible_from_rest (bool).
    #[pyo3(get)]
    table: Py<PyAny>,
    /// summary.json for the same inputs.
    #[pyo3(get)]
    summary: Py<PyAny>,
}

#[pymethods]
impl SweepResult {
    /// Writes sweep.csv, sweep.png and summary.json.
    fn save(&self, py: Python<'_>, dir: PathBuf) -> PyResult<Vec<PathBuf>> {
        Ok(run(py, None, |_| self.inner.save(&dir))?.files)
    }
}

/// A sweep of one or two keys: `vary={key: (start, stop, count)}`, a solve per point.
#[pyfunction]
#[pyo3(signature = (scenario, vary, shard = None, method = "march", backend = "auto", progress = None))]
fn sweep(
    py: Python<'_>,
    scenario: &Scenario,
    vary: &Bound<'_, PyDict>,
    shard: Option<(usize, usize)>,
    method: &str,
    backend: &str,
    progress: Option<Py<PyAny>>,
) -> PyResult<SweepResult> {
    let mut varies = Vec::new();
    for (key, range) in vary.iter() {
        let key: String = key.extract()?;
        let (start, stop, count): (f64, f64, usize) = range.extract().map_err(|_| {
            py_err(phasedp::Error::option(
                "vary",
                &key,
                "each key takes a (start, stop, count) tuple",
            ))
        })?;
        let v = phasedp::jobs::sweep::table::Vary {
            key,
            start,
            stop,
            count,
        };
        v.check().map_err(py_err)?;
        varies.push(v);
    }
    let shard = match shard {
        Some((index, count)) => Some(
            phasedp::jobs::sweep::table::Shard::parse(&format!("{index}/{count}"))
                .map_err(py_err)?,
        ),
        None => None,
    };
    let options = jobs::sweep::SweepOptions {
        vary: varies,
        shard,
        solve: solve_options(method, 1e-7, None, None).map_err(py_err)?,
    };
    let choice = backend.to_string();
    let inner = run(py, progress, |p| {
        jobs::sweep::sweep(&scenario.inner, &options, &self::backend(&choice)?, p)
    })?;
    let table = PyDict::new(py);
    // Typed columns from the table's cells (the CSV's own), never re-parsed from text.
    use phasedp::jobs::sweep::table::{cells, header, Cell};
    let rows: Vec<Vec<Cell>> = inner.points.iter().map(cells).collect();
    for (c, name) in header(&inner.keys()).iter().enumerate() {
        let column = rows.iter().map(|r| r[c]);
        match rows.first().map(|r| r[c]) {
            Some(Cell::Int(_)) => {
                let v: Vec<i64> = column
                    .map(|x| if let Cell::Int(k) = x { k } else { 0 })
                    .collect();
                table.set_item(name, v.into_pyarray(py))?;
            }
            Some(Cell::Flag(_)) => {
                let v: Vec<bool> = column.map(|x| matches!(x, Cell::Flag(true))).collect();
                table.set_item(name, v.into_pyarray(py))?;
            }
            _ => {
                let v: Vec<f64> = column
                    .map(|x| match x {
                        Cell::Number(n) => n.unwrap_or(f64::NAN),
                        Cell::Int(k) => k as f64,
                        Cell::Flag(f) => f as u8 as f64,
                    })
                    .collect();
                table.set_item(name, v.into_pyarray(py))?;
            }
        }
    }
    Ok(SweepResult {
        table: table.into_any().unbind(),
        summary: to_python(py, &inner.summary())?,
        inner,
    })
}

/// The engine of `phasedp` for Python.
#[pymodule]
fn _phasedp(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // NumPy's C API is imported now, at `import phasedp`: imported lazily by the first array a
    // job returns, a Ctrl-C during that import panicked ("Failed to access NumPy array API
    // capsule") instead of raising KeyboardInterrupt.
    let _ = numpy::PyArray1::<f32>::zeros(m.py(), 0, false);
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<Scenario>()?;
    m.add_class::<problem::Problem>()?;
    m.add_class::<problem::ProblemPlanResult>()?;
    m.add_class::<ConeResult>()?;
    m.add_class::<SolveResult>()?;
    m.add_class::<ReachResult>()?;
    m.add_class::<PlanResult>()?;
    m.add_class::<SweepResult>()?;
    m.add_class::<execute::ExecuteResult>()?;
    m.add_class::<execute::Tracker>()?;
    m.add_function(wrap_pyfunction!(grid_axes, m)?)?;
    m.add_function(wrap_pyfunction!(optimum, m)?)?;
    m.add_function(wrap_pyfunction!(cone, m)?)?;
    m.add_function(wrap_pyfunction!(solve, m)?)?;
    m.add_function(wrap_pyfunction!(reach, m)?)?;
    m.add_function(wrap_pyfunction!(plan, m)?)?;
    m.add_function(wrap_pyfunction!(sweep, m)?)?;
    m.add_function(wrap_pyfunction!(execute::execute, m)?)?;
    m.add_function(wrap_pyfunction!(execute::tracker, m)?)?;
    Ok(())
}
