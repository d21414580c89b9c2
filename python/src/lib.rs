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
mod plan;
mod problem;
mod sweep;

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

    /// The block as a Problem of rows over `stages` stage points from the start's θ to the
    /// grid's top (its cone with the margins, after β is eliminated; the start, the goal and the
    /// grid). A speed margin is not a row and is refused.
    #[pyo3(signature = (stages = Whole::Fits(4001)), text_signature = "(self, stages=4001)")]
    fn to_problem(&self, stages: Whole) -> PyResult<problem::Problem> {
        let stages = whole("stages", stages)?;
        let rows = self.inner.to_problem(stages).map_err(py_err)?;
        Ok(problem::problem_value(
            phasedp::jobs::problem::ProblemInput::in_memory(rows),
        ))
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
    m.add_class::<plan::PlanResult>()?;
    m.add_class::<sweep::SweepResult>()?;
    m.add_class::<execute::ExecuteResult>()?;
    m.add_class::<execute::Tracker>()?;
    m.add_function(wrap_pyfunction!(grid_axes, m)?)?;
    m.add_function(wrap_pyfunction!(optimum, m)?)?;
    m.add_function(wrap_pyfunction!(cone, m)?)?;
    m.add_function(wrap_pyfunction!(solve, m)?)?;
    m.add_function(wrap_pyfunction!(reach, m)?)?;
    m.add_function(wrap_pyfunction!(plan::plan, m)?)?;
    m.add_function(wrap_pyfunction!(sweep::sweep, m)?)?;
    m.add_function(wrap_pyfunction!(execute::execute, m)?)?;
    m.add_function(wrap_pyfunction!(execute::tracker, m)?)?;
    Ok(())
}
