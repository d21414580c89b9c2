//! Conversions between Python and the library: arguments in (strictly, bounded), results out.

use super::py_err;
use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// A JSON value as the Python object `json.loads` makes of it.
pub(crate) fn to_python(py: Python<'_>, value: &serde_json::Value) -> PyResult<Py<PyAny>> {
    let json = py.import("json")?;
    Ok(json.call_method1("loads", (value.to_string(),))?.unbind())
}

/// An `(ND, NT)` float32 array from a row-major vector, without a copy.
pub(crate) fn field<'py, T: numpy::Element>(
    py: Python<'py>,
    data: Vec<T>,
    grid: &phasedp::jobs::Grid,
) -> PyResult<Py<PyAny>> {
    let array = data.into_pyarray(py);
    Ok(array.reshape([grid.nd(), grid.nt()])?.into_any().unbind())
}

/// A whole-number argument as Python gave it, of any size: [`whole`] checks it against the
/// library's range and names the keyword (the binding would raise OverflowError beyond 2^63,
/// naming nothing).
pub(crate) enum Whole {
    /// Within i64.
    Fits(i64),
    /// Beyond i64: its repr, cut.
    Huge(String),
}

impl<'a, 'py> FromPyObject<'a, 'py> for Whole {
    type Error = PyErr;

    fn extract(obj: pyo3::Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        match obj.extract::<i64>() {
            Ok(v) => Ok(Whole::Fits(v)),
            Err(e) if e.is_instance_of::<pyo3::exceptions::PyOverflowError>(obj.py()) => {
                let shown = obj.repr().map(|r| r.to_string()).unwrap_or_default();
                let cut: String = shown.chars().take(24).collect();
                Ok(Whole::Huge(if cut.len() < shown.len() {
                    format!("{cut}…")
                } else {
                    shown
                }))
            }
            Err(e) => Err(e),
        }
    }
}

/// A whole-number argument as the type the library takes, or a ValueError naming the keyword
/// (not the binding's "can't convert negative int to unsigned" or OverflowError).
pub(crate) fn whole<T: TryFrom<i64>>(name: &str, value: Whole) -> PyResult<T> {
    let refuse = |shown: String| {
        PyValueError::new_err(format!(
            "option `{name}=` = {shown} is not allowed: must be a whole number from 0 up to {}",
            max_of::<T>()
        ))
    };
    match value {
        Whole::Fits(v) => T::try_from(v).map_err(|_| refuse(v.to_string())),
        Whole::Huge(shown) => Err(refuse(shown)),
    }
}

/// The largest i64 that converts to `T` (by bisection: `T` is an unsigned or signed integer).
fn max_of<T: TryFrom<i64>>() -> i64 {
    let (mut lo, mut hi) = (0i64, i64::MAX);
    if T::try_from(hi).is_ok() {
        return hi;
    }
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if T::try_from(mid).is_ok() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// The most rows of a β schedule (a schedule file's million).
pub(crate) const MAX_SCHEDULE_ROWS: usize = 1_000_000;

/// A β schedule, `[(t, fraction), ...]`, converted strictly: a list or tuple (or a 2-D numpy
/// array of two columns) of at most [`MAX_SCHEDULE_ROWS`] pairs of real numbers (a bool is not
/// one; str, bytes, dict, set and iterators are not lists), else a TypeError or ValueError naming
/// `schedule=`.
pub(crate) fn schedule_rows(value: &Bound<'_, PyAny>) -> PyResult<Vec<(f64, f64)>> {
    use pyo3::exceptions::PyTypeError;
    let kind = |v: &Bound<'_, PyAny>| {
        v.get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_default()
    };
    let numpy = |v: &Bound<'_, PyAny>| v.get_type().module().is_ok_and(|m| m == "numpy");
    let value = if numpy(value) && kind(value) == "ndarray" {
        value.call_method0("tolist")?
    } else {
        value.clone()
    };
    let Some(rows) = sequence(&value) else {
        return Err(PyTypeError::new_err(format!(
            "schedule= must be a list of (t, fraction) pairs, not a {}",
            kind(&value)
        )));
    };
    if rows.len() > MAX_SCHEDULE_ROWS {
        return Err(PyValueError::new_err(format!(
            "schedule= has {} rows; at most {MAX_SCHEDULE_ROWS}",
            rows.len()
        )));
    }
    let number = |v: &Bound<'_, PyAny>, row: usize| -> PyResult<f64> {
        let is_bool =
            v.is_instance_of::<pyo3::types::PyBool>() || (numpy(v) && kind(v).starts_with("bool"));
        match v.extract::<f64>() {
            Ok(x) if !is_bool => Ok(x),
            _ => Err(PyTypeError::new_err(format!(
                "schedule= row {} holds a {}; t and fraction must be numbers",
                row + 1,
                kind(v)
            ))),
        }
    };
    rows.iter()
        .enumerate()
        .map(|(k, row)| match sequence(row).as_deref() {
            Some([t, fraction]) => Ok((number(t, k)?, number(fraction, k)?)),
            Some(items) => Err(PyValueError::new_err(format!(
                "schedule= row {} has {} items; a row is (t, fraction)",
                k + 1,
                items.len()
            ))),
            None => Err(PyTypeError::new_err(format!(
                "schedule= row {} is a {}; a row is a (t, fraction) pair",
                k + 1,
                kind(row)
            ))),
        })
        .collect()
}

/// The items of a list or tuple (no other sequence), or None.
fn sequence<'py>(v: &Bound<'py, PyAny>) -> Option<Vec<Bound<'py, PyAny>>> {
    use pyo3::types::{PyList, PyTuple};
    if let Ok(list) = v.cast::<PyList>() {
        Some(list.iter().collect())
    } else {
        v.cast::<PyTuple>().ok().map(|t| t.iter().collect())
    }
}

/// The most items of a list value (scenario arrays hold two).
const MAX_LIST_ITEMS: usize = 16;

/// A Python number or flat list of numbers as the TOML value `--set` would read, converted
/// strictly: a bool (Python's or numpy's) is not a number; str, bytes, dict, set and iterators are
/// not lists; a list holds at most [`MAX_LIST_ITEMS`] numbers and nothing nested (so nothing is
/// walked deeper or longer than that).
pub(crate) fn toml_value(key: &str, value: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    use pyo3::types::{PyFloat, PyInt, PyList, PyTuple};
    let shown = || {
        let r = value.repr().map(|r| r.to_string()).unwrap_or_default();
        if r.chars().count() > 60 {
            format!("{}…", r.chars().take(60).collect::<String>())
        } else {
            r
        }
    };
    let wrong = |why: &str| {
        py_err(phasedp::Error::invalid(
            key,
            shown(),
            format!(
                "the value must be a number or a list of numbers, e.g. 1.3 or [2048, 2048] ({why})"
            ),
        ))
    };
    let kind = value
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_default();
    let module = value
        .get_type()
        .module()
        .map(|m| m.to_string())
        .unwrap_or_default();
    let numpy = module == "numpy";
    if value.is_instance_of::<pyo3::types::PyBool>() || (numpy && kind.starts_with("bool")) {
        return Err(wrong("a bool is not a number"));
    }
    let number = value.is_instance_of::<PyInt>()
        || value.is_instance_of::<PyFloat>()
        || (numpy
            && (kind.starts_with("int") || kind.starts_with("uint") || kind.starts_with("float")));
    if number {
        if let Ok(i) = value.extract::<i64>() {
            return Ok(toml::Value::Integer(i));
        }
        if let Ok(x) = value.extract::<f64>() {
            return Ok(toml::Value::Float(x));
        }
        return Err(wrong("a number too large"));
    }
    let items: Vec<Bound<'_, PyAny>> = if let Ok(list) = value.cast::<PyList>() {
        if list.len() > MAX_LIST_ITEMS {
            return Err(wrong(&format!(
                "a list of {} items; at most {MAX_LIST_ITEMS}",
                list.len()
            )));
        }
        list.iter().collect()
    } else if let Ok(tuple) = value.cast::<PyTuple>() {
        if tuple.len() > MAX_LIST_ITEMS {
            return Err(wrong(&format!(
                "a tuple of {} items; at most {MAX_LIST_ITEMS}",
                tuple.len()
            )));
        }
        tuple.iter().collect()
    } else if numpy && kind == "ndarray" {
        let n: usize = value.getattr("size")?.extract()?;
        let ndim: usize = value.getattr("ndim")?.extract()?;
        if ndim != 1 || n > MAX_LIST_ITEMS {
            return Err(wrong("an array must be one-dimensional and short"));
        }
        let list = value.call_method0("tolist")?;
        return toml_value(key, &list);
    } else {
        return Err(wrong(&format!("a {kind} is neither")));
    };
    let mut out = Vec::with_capacity(items.len());
    for item in &items {
        let nested = item.is_instance_of::<PyList>() || item.is_instance_of::<PyTuple>();
        if nested {
            return Err(wrong("a list of lists"));
        }
        out.push(toml_value(key, item)?);
    }
    Ok(toml::Value::Array(out))
}
