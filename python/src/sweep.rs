//! `phasedp.sweep`: a parameter sweep, converted from and to Python.

use super::*;

/// A sweep's table.
#[pyclass(module = "phasedp", frozen)]
pub(crate) struct SweepResult {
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
pub(crate) fn sweep(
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
