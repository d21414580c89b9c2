//! `phasedp.Problem`: a phase-plane problem of constraint rows, made from arrays or loaded from
//! an `.npz` file, and taken by `cone` and `solve` wherever they take a `Scenario`.

use numpy::{IntoPyArray, PyArrayMethods, PyReadonlyArrayDyn};
use phasedp::jobs::problem::{npz, Array, Arrays, ProblemInput, RowProblem};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// A phase-plane problem: a state `(s, ṡ)`, the control `s̈`, and `m` rows
/// `a·s̈ + b·ṡ² + d·ṡ + c <= 0` tabulated at the stage points `s` (linear in `s` between them).
#[pyclass(module = "phasedp", frozen)]
#[derive(Clone)]
pub(crate) struct Problem {
    pub(crate) input: ProblemInput,
}

/// `value` as a float64 array (anything `numpy.asarray` takes), or a ValueError naming `name`.
fn array_arg(py: Python<'_>, name: &str, value: &Bound<'_, PyAny>) -> PyResult<Array> {
    let numpy = py.import("numpy")?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", "float64")?;
    let converted = numpy
        .getattr("asarray")?
        .call((value,), Some(&kwargs))
        .map_err(|e| {
            PyValueError::new_err(format!(
                "{name}: must be an array of numbers ({})",
                e.value(py)
            ))
        })?;
    let array: PyReadonlyArrayDyn<'_, f64> = converted.extract()?;
    let view = array.as_array();
    Ok(Array {
        shape: view.shape().to_vec(),
        data: view.iter().copied().collect(),
    })
}

pub(crate) fn problem_value(input: ProblemInput) -> Problem {
    Problem { input }
}

#[pymethods]
impl Problem {
    /// A problem from its arrays: `s` (N,), `a`, `b`, `c` and optionally `d` (N, m), `start`
    /// (s0, ṡ0), `goal` (s_goal, ṡ_lo, ṡ_hi), `sdot_range` (the grid's ṡ axis), optionally
    /// `grid` (NT, ND). Validated: a bad one raises ValueError naming the array.
    #[new]
    #[pyo3(signature = (s, a, b, c, d = None, *, start, goal, sdot_range, grid = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        s: &Bound<'_, PyAny>,
        a: &Bound<'_, PyAny>,
        b: &Bound<'_, PyAny>,
        c: &Bound<'_, PyAny>,
        d: Option<&Bound<'_, PyAny>>,
        start: &Bound<'_, PyAny>,
        goal: &Bound<'_, PyAny>,
        sdot_range: &Bound<'_, PyAny>,
        grid: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let arrays = Arrays {
            s: array_arg(py, "s", s)?,
            a: array_arg(py, "a", a)?,
            b: array_arg(py, "b", b)?,
            c: array_arg(py, "c", c)?,
            d: d.map(|d| array_arg(py, "d", d)).transpose()?,
            start: array_arg(py, "start", start)?,
            goal: array_arg(py, "goal", goal)?,
            sdot_range: array_arg(py, "sdot_range", sdot_range)?,
            grid: grid.map(|g| array_arg(py, "grid", g)).transpose()?,
        };
        let problem = RowProblem::new(arrays, "arrays").map_err(crate::py_err)?;
        Ok(problem_value(ProblemInput::in_memory(problem)))
    }

    /// A problem from a toppra path and constraint objects through toppra's canonical linear
    /// form, at `stages` equal stage points (`phasedp/_toppra.py`; needs toppra).
    #[staticmethod]
    #[pyo3(signature = (path, constraints, stages = crate::Whole::Fits(1001), **kwargs), text_signature = "(path, constraints, stages=1001, **kwargs)")]
    fn from_toppra(
        py: Python<'_>,
        path: &Bound<'_, PyAny>,
        constraints: &Bound<'_, PyAny>,
        stages: crate::Whole,
        kwargs: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Py<PyAny>> {
        let stages: usize = crate::whole("stages", stages)?;
        let convert = py.import("phasedp._toppra")?.getattr("from_toppra")?;
        Ok(convert.call((path, constraints, stages), kwargs)?.unbind())
    }

    /// The problem in an `.npz` file (the CLI's `--problem`).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        ProblemInput::load(&path)
            .map(problem_value)
            .map_err(crate::py_err)
    }

    /// Writes the problem to an `.npz` file that `Problem.load`, `--problem` and `numpy.load`
    /// read (float64 arrays, `d` always, `grid` where set); an earlier file stays whole until the
    /// new one is.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        npz::save(&self.input.problem, &path).map_err(crate::py_err)
    }

    /// `(L, U)` of `s̈` at `(s, ṡ)` (float64, the rows' own definition), or None outside the cone.
    fn bounds(&self, s: f64, sdot: f64) -> Option<(f64, f64)> {
        self.input.problem.bounds(s, sdot)
    }

    /// Stage points, float64 (N,).
    #[getter]
    fn s(&self, py: Python<'_>) -> Py<PyAny> {
        self.input
            .problem
            .s
            .clone()
            .into_pyarray(py)
            .into_any()
            .unbind()
    }

    /// `a`, `b`, `c`, `d` as float64 (N, m) arrays, in a dict.
    #[getter]
    fn rows(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let p = &self.input.problem;
        let dict = PyDict::new(py);
        for (name, table) in [("a", &p.a), ("b", &p.b), ("c", &p.c), ("d", &p.d)] {
            let array = table
                .clone()
                .into_pyarray(py)
                .reshape([p.stages(), p.rows])?;
            dict.set_item(name, array)?;
        }
        Ok(dict.into_any().unbind())
    }

    /// `(s0, ṡ0)`.
    #[getter]
    fn start(&self) -> (f64, f64) {
        let [s, v] = self.input.problem.start;
        (s, v)
    }

    /// `(s_goal, ṡ_lo, ṡ_hi)`.
    #[getter]
    fn goal(&self) -> (f64, f64, f64) {
        let [s, lo, hi] = self.input.problem.goal;
        (s, lo, hi)
    }

    /// The grid's ṡ axis `(lo, hi)`.
    #[getter]
    fn sdot_range(&self) -> (f64, f64) {
        let [lo, hi] = self.input.problem.sdot_range;
        (lo, hi)
    }

    /// `(NT, ND)` where the problem names a grid, else None (the default 1025 × 1025).
    #[getter]
    fn grid(&self) -> Option<(usize, usize)> {
        self.input.problem.grid.map(|[nt, nd]| (nt, nd))
    }

    fn __repr__(&self) -> String {
        let p = &self.input.problem;
        format!(
            "phasedp.Problem({} rows at {} stage points over s in [{}, {}], start {:?}, goal {:?}, from {})",
            p.rows,
            p.stages(),
            p.s[0],
            p.s[p.stages() - 1],
            p.start,
            p.goal,
            self.input.file
        )
    }

    fn __eq__(&self, other: &Problem) -> bool {
        self.input.problem == other.input.problem
    }
}

/// A Problem's plan: the grid-free time-optimal profile, or the DP's rollout where there is none.
#[pyclass(module = "phasedp", frozen)]
pub(crate) struct ProblemPlanResult {
    inner: phasedp::jobs::problem::ProblemPlanResult,
    /// The duration, s (None where no plan reaches the goal).
    #[pyo3(get)]
    duration_s: Option<f64>,
    /// t, s, s_dot, s_ddot, s_ddot_slope (ds̈/ds, what the constraint check reads s̈ between
    /// the samples with): float64 arrays of the plan's samples.
    #[pyo3(get)]
    trajectory: Py<PyAny>,
    /// The switch points: dicts of s, sdot, from, to.
    #[pyo3(get)]
    switch_points: Py<PyAny>,
    /// The largest relative row value along the plan (<= 1e-9 passes), or None.
    #[pyo3(get)]
    constraint_check: Option<f64>,
    /// Why there is no grid-free plan, or None.
    #[pyo3(get)]
    no_plan_reason: Option<String>,
    /// summary.json for the same inputs.
    #[pyo3(get)]
    summary: Py<PyAny>,
}

#[pymethods]
impl ProblemPlanResult {
    /// Writes plan.csv, plan.png and summary.json into `dir`.
    fn save(&self, py: Python<'_>, dir: PathBuf) -> PyResult<Vec<PathBuf>> {
        Ok(crate::run(py, None, |_| self.inner.save(&dir))?.files)
    }
}

/// `plan(problem)`.
pub(crate) fn plan(
    py: Python<'_>,
    input: ProblemInput,
    steps: Option<usize>,
    duration: Option<f64>,
    backend: &str,
    progress: Option<Py<PyAny>>,
) -> PyResult<Py<PyAny>> {
    let choice = backend.to_string();
    let inner = crate::run(py, progress, |p| {
        let backend = phasedp::jobs::backend_for_plans(choice.parse()?)?;
        phasedp::jobs::problem::plan(&input, steps, duration, None, &backend, p)
    })?;
    let rows = inner.rows();
    let trajectory = PyDict::new(py);
    for (k, name) in ["t", "s", "s_dot", "s_ddot", "s_ddot_slope"].iter().enumerate() {
        let column: Vec<f64> = rows.iter().map(|r| r[k]).collect();
        trajectory.set_item(*name, column.into_pyarray(py))?;
    }
    let summary = inner.summary();
    let result = ProblemPlanResult {
        duration_s: inner.duration(),
        trajectory: trajectory.into_any().unbind(),
        switch_points: crate::convert::to_python(py, &summary["plan"]["switch_points"])?,
        constraint_check: inner.constraint_check,
        no_plan_reason: inner.no_profile.clone(),
        summary: crate::convert::to_python(py, &summary)?,
        inner,
    };
    Ok(Py::new(py, result)?.into_any())
}
