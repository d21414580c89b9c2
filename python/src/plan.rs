//! `phasedp.plan`: a plan, its palm family and their physics check, converted from and to Python.

use super::*;

/// A plan, its family of palm motions and the physics check of each.
#[pyclass(module = "phasedp", frozen)]
pub(crate) struct PlanResult {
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
pub(crate) fn plan(
    py: Python<'_>,
    scenario: &Bound<'_, PyAny>,
    duration: Option<f64>,
    family: Whole,
    slide: bool,
    schedule: Option<Bound<'_, PyAny>>,
    backend: &str,
    progress: Option<Py<PyAny>>,
    slide_distance: Option<f64>,
    steps: Option<Whole>,
) -> PyResult<Py<PyAny>> {
    let scenario = match subject(scenario)? {
        Subject::Block(s) => s,
        Subject::Problem(input) => {
            let given = [
                ("family", !matches!(family, Whole::Fits(5))),
                ("slide", slide),
                ("schedule", schedule.is_some()),
                ("slide_distance", slide_distance.is_some()),
            ];
            if let Some((name, _)) = given.iter().find(|(_, g)| *g) {
                return Err(PyValueError::new_err(format!(
                    "{name}= is for the block's plan (a Problem's plan is a profile of s, with no palm)"
                )));
            }
            let steps = steps.map(|n| whole("steps", n)).transpose()?;
            return problem::plan(py, input, steps, duration, backend, progress);
        }
    };
    if steps.is_some() {
        return Err(PyValueError::new_err(
            "steps= is for a Problem's plan; the block's plan is exact",
        ));
    }
    let family = whole("family", family)?;
    let schedule = schedule
        .map(|rows| super::convert::schedule_rows(&rows))
        .transpose()?;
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
