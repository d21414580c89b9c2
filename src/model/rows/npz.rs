//! A problem's `.npz` file (numpy's `np.savez` or `np.savez_compressed`): reading, bounded and
//! strict (known arrays only, shapes checked from the headers before any data is read), and
//! writing (`np.load` reads it).

use super::{problem_error, Array, Arrays, RowProblem, MAX_ROWS, MAX_STAGES};
use crate::error::{Error, Result};
use std::io::{Read, Write};
use std::path::Path;

/// The largest problem file read, bytes: 4 arrays of [`MAX_STAGES`] × [`MAX_ROWS`] f64 and room.
pub const MAX_FILE_BYTES: u64 = 256 << 20;

/// The arrays a problem file may hold.
pub const ARRAY_NAMES: [&str; 9] = [
    "s",
    "a",
    "b",
    "c",
    "d",
    "start",
    "goal",
    "sdot_range",
    "grid",
];

/// What a file is, with its SHA-256 (hex), as summary.json reports it.
#[derive(Clone, Debug, PartialEq)]
pub struct Loaded {
    /// The problem.
    pub problem: RowProblem,
    /// The file's SHA-256, lower-case hex.
    pub sha256: String,
}

/// Reads and validates the problem in `path`.
pub fn load(path: &Path) -> Result<Loaded> {
    let name = path.display().to_string();
    let bytes = crate::input::read_bounded(path, MAX_FILE_BYTES)
        .map_err(|r| problem_error(&name, format!("the file {}", r.words())))?;
    let problem = from_bytes(&bytes, &name)?;
    Ok(Loaded {
        problem,
        sha256: sha256_hex(&bytes),
    })
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The problem in the bytes of an `.npz` file named `source`.
pub fn from_bytes(bytes: &[u8], source: &str) -> Result<RowProblem> {
    let err = |message: String| problem_error(source, message);
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| err(format!("is not an .npz file (a zip of .npy arrays): {e}")))?;
    let mut arrays = Arrays::default();
    let mut seen = Vec::new();
    for index in 0..archive.len() {
        let mut entry = archive
            .by_index(index)
            .map_err(|e| err(format!("entry {index} cannot be read: {e}")))?;
        let entry_name = entry.name().to_string();
        let name = entry_name
            .strip_suffix(".npy")
            .unwrap_or(&entry_name)
            .to_string();
        if !ARRAY_NAMES.contains(&name.as_str()) {
            return Err(err(format!(
                "holds an array `{}` that a problem does not have; the arrays are {}",
                crate::text::cut(&name, 40),
                ARRAY_NAMES.join(", ")
            )));
        }
        if seen.contains(&name) {
            return Err(err(format!("holds array `{name}` twice")));
        }
        seen.push(name.clone());
        let array = read_npy(&mut entry, &name, source)?;
        let slot = match name.as_str() {
            "s" => &mut arrays.s,
            "a" => &mut arrays.a,
            "b" => &mut arrays.b,
            "c" => &mut arrays.c,
            "start" => &mut arrays.start,
            "goal" => &mut arrays.goal,
            "sdot_range" => &mut arrays.sdot_range,
            "d" => arrays.d.insert(Array::default()),
            _ => arrays.grid.insert(Array::default()),
        };
        *slot = array;
    }
    for required in ["s", "a", "b", "c", "start", "goal", "sdot_range"] {
        if !seen.iter().any(|n| n == required) {
            return Err(err(format!(
                "has no array `{required}`; a problem needs s, a, b, c, start, goal and sdot_range (d and grid are optional)"
            )));
        }
    }
    RowProblem::new(arrays, source)
}

/// The most values one array may hold: `(N, m)` at the bounds.
const MAX_VALUES: usize = MAX_STAGES * MAX_ROWS;

/// One `.npy` entry: float64, float32 or whole-number dtypes, C or Fortran order, as f64 in C
/// order. The shape is checked against [`MAX_VALUES`] before the data is read.
fn read_npy(entry: &mut impl Read, name: &str, source: &str) -> Result<Array> {
    let err = |message: String| problem_error(source, format!("array `{name}` {message}"));
    let mut magic = [0u8; 8];
    entry
        .read_exact(&mut magic)
        .map_err(|e| err(format!("cannot be read: {e}")))?;
    if &magic[..6] != b"\x93NUMPY" {
        return Err(err("is not an .npy array".into()));
    }
    let header_len = if magic[6] == 1 {
        let mut len = [0u8; 2];
        entry.read_exact(&mut len).map_err(|e| err(e.to_string()))?;
        u16::from_le_bytes(len) as usize
    } else {
        let mut len = [0u8; 4];
        entry.read_exact(&mut len).map_err(|e| err(e.to_string()))?;
        u32::from_le_bytes(len) as usize
    };
    if header_len > 1 << 16 {
        return Err(err(format!("has a header of {header_len} bytes")));
    }
    let mut header = vec![0u8; header_len];
    entry
        .read_exact(&mut header)
        .map_err(|e| err(format!("has a short header: {e}")))?;
    let header = String::from_utf8_lossy(&header);
    let descr = header_field(&header, "descr").ok_or_else(|| err("has no dtype".into()))?;
    let fortran = header_field(&header, "fortran_order").is_some_and(|v| v.starts_with("True"));
    let shape = parse_shape(&header).ok_or_else(|| err("has no readable shape".into()))?;
    let count = shape
        .iter()
        .try_fold(1usize, |n, &d| n.checked_mul(d))
        .filter(|&n| n <= MAX_VALUES)
        .ok_or_else(|| {
            err(format!(
                "has shape {shape:?}, more than the {MAX_VALUES} values a problem's array may hold ({MAX_STAGES} stage points × {MAX_ROWS} rows)"
            ))
        })?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let (size, convert): (usize, fn(&[u8]) -> f64) = match descr {
        "<f8" => (8, |b| f64::from_le_bytes(b.try_into().unwrap())),
        "<f4" => (4, |b| f32::from_le_bytes(b.try_into().unwrap()) as f64),
        "<i8" => (8, |b| i64::from_le_bytes(b.try_into().unwrap()) as f64),
        "<i4" => (4, |b| i32::from_le_bytes(b.try_into().unwrap()) as f64),
        "<u8" => (8, |b| u64::from_le_bytes(b.try_into().unwrap()) as f64),
        "<u4" => (4, |b| u32::from_le_bytes(b.try_into().unwrap()) as f64),
        other => {
            return Err(err(format!(
                "has dtype {other}; allowed are little-endian float64, float32, int64, int32, uint64 and uint32"
            )))
        }
    };
    let mut raw = vec![0u8; count * size];
    entry
        .read_exact(&mut raw)
        .map_err(|e| err(format!("holds fewer than its {count} values: {e}")))?;
    let mut data: Vec<f64> = raw.chunks_exact(size).map(convert).collect();
    if fortran && shape.len() == 2 {
        let (rows, cols) = (shape[0], shape[1]);
        data = (0..rows * cols)
            .map(|k| data[(k % cols) * rows + k / cols])
            .collect();
    }
    Ok(Array { shape, data })
}

/// The text after `'key':` in an .npy header dict, up to the next comma at depth 0.
fn header_field<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let at = header.find(&format!("'{key}'"))?;
    let rest = header[at + key.len() + 2..]
        .trim_start()
        .strip_prefix(':')?;
    let rest = rest.trim_start();
    let end = rest.find(',').unwrap_or(rest.len());
    Some(rest[..end].trim())
}

fn parse_shape(header: &str) -> Option<Vec<usize>> {
    let at = header.find("'shape'")?;
    let open = at + header[at..].find('(')?;
    let close = open + header[open..].find(')')?;
    header[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| t.trim_end_matches('L').parse().ok())
        .collect()
}

/// Writes `problem` to `path` as an uncompressed `.npz` (float64 arrays; `grid`, when set, as
/// int64), through a temporary file renamed into place: an earlier file stays whole until the
/// new one is.
pub fn save(problem: &RowProblem, path: &Path) -> Result<()> {
    let io = |action, e| Error::Io {
        action,
        path: path.to_path_buf(),
        source: e,
    };
    let (n, m) = (problem.stages(), problem.rows);
    let mut arrays: Vec<(&str, Vec<usize>, Vec<u8>)> = vec![
        ("s", vec![n], f64_bytes(&problem.s)),
        ("a", vec![n, m], f64_bytes(&problem.a)),
        ("b", vec![n, m], f64_bytes(&problem.b)),
        ("c", vec![n, m], f64_bytes(&problem.c)),
        ("d", vec![n, m], f64_bytes(&problem.d)),
        ("start", vec![2], f64_bytes(&problem.start)),
        ("goal", vec![3], f64_bytes(&problem.goal)),
        ("sdot_range", vec![2], f64_bytes(&problem.sdot_range)),
    ];
    if let Some(g) = problem.grid {
        let bytes = g.iter().flat_map(|&v| (v as i64).to_le_bytes()).collect();
        arrays.push(("grid", vec![2], bytes));
    }
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .large_file(false);
    for (name, shape, bytes) in &arrays {
        let descr = if *name == "grid" { "<i8" } else { "<f8" };
        zip.start_file(format!("{name}.npy"), options)
            .map_err(|e| io("write", std::io::Error::other(e)))?;
        zip.write_all(&crate::npy::header_with_descr(descr, shape))
            .and_then(|_| zip.write_all(bytes))
            .map_err(|e| io("write", e))?;
    }
    let bytes = zip
        .finish()
        .map_err(|e| io("write", std::io::Error::other(e)))?
        .into_inner();
    let tmp = path.with_extension("npz.partial");
    std::fs::write(&tmp, &bytes).map_err(|e| io("write", e))?;
    std::fs::rename(&tmp, path).map_err(|e| io("write", e))
}

fn f64_bytes(values: &[f64]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}
