//! The output directory, all or nothing: a run writes its files into a fresh staging directory
//! beside `--out` and swaps it in only when the whole run has succeeded, so a failed or
//! interrupted run leaves earlier outputs as they were.
//!
//! The swap: the files of the old directory that the run does not replace are hard-linked into
//! the staging directory, which then trades places with the old one in one `renameat2(...,
//! RENAME_EXCHANGE)` (Linux); the old one is removed after. Where that is not possible (another
//! platform, a filesystem without the call, an output directory holding sub-directories, or the
//! working directory itself) the staged files are renamed into place one by one, `summary.json`
//! last. Stale staging directories and partial files of runs that were killed are removed by the
//! next run that writes beside them.

/// The `.npy` format, shared with the problem files of [`crate::model::rows::npz`].
pub use crate::npy;
pub mod plot;

use crate::error::{Error, Result};
use crate::solver::grid::Grid;
use std::path::{Path, PathBuf};

/// A set of files being written into one directory, all or nothing.
#[derive(Debug)]
pub struct Staged {
    dir: PathBuf,
    stage: PathBuf,
    names: Vec<String>,
    done: bool,
}

const STAGE_TAG: &str = ".phasedp-staging-";

/// Refuses an output path that exists and is not a directory (checked before any computation).
pub fn check_out_dir(dir: &Path) -> Result<()> {
    match std::fs::metadata(dir) {
        Ok(m) if !m.is_dir() => Err(Error::option(
            "out",
            dir.display(),
            "is a file, not a directory: name a directory (it is created if missing)",
        )),
        _ => Ok(()),
    }
}

impl Staged {
    /// Prepares a staging directory for `dir` (which is created on commit if missing).
    pub fn new(dir: &Path) -> Result<Staged> {
        check_out_dir(dir)?;
        let dir = match std::fs::canonicalize(dir) {
            Ok(real) => real,
            Err(_) => {
                std::fs::create_dir_all(dir).map_err(|e| Error::io("create directory", dir, e))?;
                std::fs::canonicalize(dir).map_err(|e| Error::io("open directory", dir, e))?
            }
        };
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        let parent = dir.parent().map(Path::to_path_buf);
        remove_stale(&dir, parent.as_deref(), &name);
        let pid = std::process::id();
        let tag = format!("{STAGE_TAG}{pid}-{}", unique());
        // Beside the directory where the parent is writable (so the two can swap), else inside it.
        let beside = parent.as_ref().map(|p| p.join(format!(".{name}{tag}")));
        let stage = match beside {
            Some(path) if std::fs::create_dir(&path).is_ok() => path,
            _ => {
                let path = dir.join(tag);
                std::fs::create_dir(&path).map_err(|e| Error::io("create directory", &path, e))?;
                path
            }
        };
        Ok(Staged {
            dir,
            stage,
            names: Vec::new(),
            done: false,
        })
    }

    /// The directory the files go to.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes `name` through `write` into the staging directory.
    pub fn write(
        &mut self,
        name: &str,
        write: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
    ) -> Result<()> {
        let path = self.stage.join(name);
        let file = std::fs::File::create(&path).map_err(|e| Error::io("write", &path, e))?;
        let mut out = std::io::BufWriter::new(file);
        self.names.push(name.to_string());
        write(&mut out)
            .and_then(|_| {
                use std::io::Write;
                out.flush()
            })
            .map_err(|e| Error::io("write", &path, e))
    }

    /// Writes two files side by side (`write` gets both), staged as [`Staged::write`] stages one.
    pub fn write_two(
        &mut self,
        names: [&str; 2],
        write: impl FnOnce(
            &mut std::io::BufWriter<std::fs::File>,
            &mut std::io::BufWriter<std::fs::File>,
        ) -> std::io::Result<()>,
    ) -> Result<()> {
        let paths = names.map(|n| self.stage.join(n));
        let open = |path: &PathBuf| {
            std::fs::File::create(path)
                .map(std::io::BufWriter::new)
                .map_err(|e| Error::io("write", path, e))
        };
        let (mut a, mut b) = (open(&paths[0])?, open(&paths[1])?);
        self.names.extend(names.map(String::from));
        write(&mut a, &mut b)
            .and_then(|_| {
                use std::io::Write;
                a.flush()?;
                b.flush()
            })
            .map_err(|e| Error::io("write", &paths[0], e))
    }

    /// Writes bytes already in memory.
    pub fn write_bytes(&mut self, name: &str, bytes: &[u8]) -> Result<()> {
        self.write(name, |out| std::io::Write::write_all(out, bytes))
    }

    /// Puts every staged file in place: one directory swap where possible, else one rename per
    /// file with `summary.json` last. Returns the final paths.
    pub fn commit(mut self) -> Result<Vec<PathBuf>> {
        let finals: Vec<PathBuf> = self.names.iter().map(|n| self.dir.join(n)).collect();
        let inside = self.stage.parent() == Some(self.dir.as_path());
        if !inside && self.swap()? {
            self.done = true;
            return Ok(finals);
        }
        let mut names = self.names.clone();
        names.sort_by_key(|n| n == "summary.json");
        for name in &names {
            let to = self.dir.join(name);
            std::fs::rename(self.stage.join(name), &to)
                .map_err(|e| Error::io("rename into", &to, e))?;
        }
        let _ = std::fs::remove_dir_all(&self.stage);
        self.done = true;
        Ok(finals)
    }

    /// Swaps the staging directory with the output directory; false where it cannot.
    fn swap(&self) -> Result<bool> {
        let cwd = std::env::current_dir().ok();
        if cwd.as_deref() == Some(self.dir.as_path()) {
            return Ok(false);
        }
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return Ok(false);
        };
        let mut keep = Vec::new();
        for entry in entries.flatten() {
            let name = entry.file_name();
            let is_file = entry.file_type().is_ok_and(|t| t.is_file());
            if !is_file {
                return Ok(false); // sub-directories and links stay where they are
            }
            if !self.names.iter().any(|n| *n == name.to_string_lossy()) {
                keep.push(name);
            }
        }
        for name in &keep {
            if std::fs::hard_link(self.dir.join(name), self.stage.join(name)).is_err() {
                return Ok(false);
            }
        }
        // The swapped-in directory keeps the old one's owner, group and mode (a private 700
        // stays private, a shared 2775 shared); where they cannot be copied, files are renamed
        // into the directory in place instead.
        if !same_owner_and_mode(&self.dir, &self.stage) {
            for name in &keep {
                let _ = std::fs::remove_file(self.stage.join(name));
            }
            return Ok(false);
        }
        if !exchange(&self.stage, &self.dir) {
            for name in &keep {
                let _ = std::fs::remove_file(self.stage.join(name));
            }
            return Ok(false);
        }
        // The stage path now holds the old directory.
        let _ = std::fs::remove_dir_all(&self.stage);
        Ok(true)
    }
}

impl Drop for Staged {
    /// A run that did not commit removes its staging directory.
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_dir_all(&self.stage);
        }
    }
}

/// Gives `to` the owner, group and mode of `from`; false where it cannot.
#[cfg(unix)]
fn same_owner_and_mode(from: &Path, to: &Path) -> bool {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let (Ok(a), Ok(b)) = (std::fs::metadata(from), std::fs::metadata(to)) else {
        return false;
    };
    if (a.uid(), a.gid()) != (b.uid(), b.gid())
        && std::os::unix::fs::chown(to, Some(a.uid()), Some(a.gid())).is_err()
    {
        return false;
    }
    let mode = a.mode() & 0o7777;
    std::fs::set_permissions(to, std::fs::Permissions::from_mode(mode)).is_ok()
        && std::fs::metadata(to).is_ok_and(|m| m.mode() & 0o7777 == mode)
}

/// Elsewhere the mode is left to the system.
#[cfg(not(unix))]
fn same_owner_and_mode(_from: &Path, _to: &Path) -> bool {
    true
}

/// A number unique within this process.
fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

/// Atomically exchanges two paths (Linux `renameat2` with `RENAME_EXCHANGE`).
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> bool {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    let (Ok(a), Ok(b)) = (
        CString::new(a.as_os_str().as_bytes()),
        CString::new(b.as_os_str().as_bytes()),
    ) else {
        return false;
    };
    // SAFETY: both are valid NUL-terminated paths; the call reads them and touches nothing else.
    let rc = unsafe {
        libc::syscall(
            libc::SYS_renameat2,
            libc::AT_FDCWD,
            a.as_ptr(),
            libc::AT_FDCWD,
            b.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    rc == 0
}

#[cfg(not(target_os = "linux"))]
fn exchange(_: &Path, _: &Path) -> bool {
    false
}

/// Whether process `pid` is alive (unknown counts as alive).
fn alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        // SAFETY: signal 0 only checks that the process exists.
        let rc = unsafe { libc::kill(pid as libc::pid_t, 0) };
        rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}

/// The pid in a staging or partial name (`...-<pid>-<n>` or `...partial-<pid>`).
fn owner(name: &str, tag: &str) -> Option<u32> {
    let rest = &name[name.find(tag)? + tag.len()..];
    rest.split('-').next()?.parse().ok()
}

/// Removes what killed runs left: staging directories beside or inside `dir`, and the
/// `.NAME.partial-PID` files of earlier versions inside it.
fn remove_stale(dir: &Path, parent: Option<&Path>, name: &str) {
    let beside = format!(".{name}{STAGE_TAG}");
    let places = [(parent, beside.as_str()), (Some(dir), STAGE_TAG)];
    for (place, prefix) in places {
        let Some(entries) = place.and_then(|p| std::fs::read_dir(p).ok()) else {
            continue;
        };
        for entry in entries.flatten() {
            let file = entry.file_name().to_string_lossy().into_owned();
            if file.starts_with(prefix) && owner(&file, STAGE_TAG).is_some_and(|p| !alive(p)) {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
    }
    if let Ok(entries) = std::fs::read_dir(dir) {
        for entry in entries.flatten() {
            let file = entry.file_name().to_string_lossy().into_owned();
            if file.starts_with('.') && owner(&file, ".partial-").is_some_and(|p| !alive(p)) {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
}

/// Writes an `(ND, NT)` field given row-major as `.npy`.
pub fn write_field<T: npy::NpyElement>(
    out: &mut Staged,
    name: &str,
    grid: &Grid,
    data: &[T],
) -> Result<()> {
    out.write(name, |w| npy::write(w, &[grid.nd(), grid.nt()], data))
}

/// Writes an `(ND, NT)` field given node by node, `at(i, j)`, in bands of rows (no full copy
/// in memory), a band's columns computed in parallel.
pub fn write_field_with<T: npy::NpyElement + Default + Send + Sync>(
    out: &mut Staged,
    name: &str,
    grid: &Grid,
    at: impl Fn(usize, usize) -> T + Sync,
) -> Result<()> {
    let (nt, nd) = (grid.nt(), grid.nd());
    out.write(name, |w| {
        use std::io::Write;
        w.write_all(&npy::header::<T>(&[nd, nt]))?;
        for_each_band(nt, nd, at, |band| w.write_all(bytemuck::cast_slice(band)))
    })
}

/// Writes two fields computed together node by node, `at(i, j) = (x, [p, q])`: `names[0]` an
/// `(ND, NT)` float32 `.npy` of the x, `names[1]` an `(ND, NT, 2)` one of the pairs (the policy's
/// θ̈ and the palm command made from it: each θ̈ computed once).
pub fn write_field_and_pairs_with(
    out: &mut Staged,
    names: [&str; 2],
    grid: &Grid,
    at: impl Fn(usize, usize) -> (f32, [f32; 2]) + Sync,
) -> Result<()> {
    let (nt, nd) = (grid.nt(), grid.nd());
    out.write_two(names, |field, pairs| {
        use std::io::Write;
        field.write_all(&npy::header::<f32>(&[nd, nt]))?;
        pairs.write_all(&npy::header::<f32>(&[nd, nt, 2]))?;
        let (mut xs, mut twos) = (Vec::new(), Vec::new());
        for_each_band(nt, nd, at, |band| {
            xs.clear();
            twos.clear();
            for &(x, two) in band {
                xs.push(x);
                twos.extend(two);
            }
            field.write_all(bytemuck::cast_slice(&xs))?;
            pairs.write_all(bytemuck::cast_slice(&twos))
        })
    })
}

/// Hands `emit` the field `at(i, j)` a band of 64 rows at a time, row-major (`(rows, NT)`). A
/// band's columns are split among the worker threads (a node's `at` may cost a backup's worth
/// of work: the policy's θ̈), and within a part `at` is called column by column, so a
/// column-major source is read contiguously (row by row it would stride a column's length
/// between nodes).
fn for_each_band<T: Copy + Default + Send + Sync>(
    nt: usize,
    nd: usize,
    at: impl Fn(usize, usize) -> T + Sync,
    mut emit: impl FnMut(&[T]) -> std::io::Result<()>,
) -> std::io::Result<()> {
    use rayon::prelude::*;
    const BAND: usize = 64;
    // Columns per task: enough work per task, and several tasks per thread.
    let part = nt.div_ceil(4 * rayon::current_num_threads()).max(16);
    let mut band = vec![T::default(); BAND * nt];
    // Each part: its columns' values, column by column, then placed row by row.
    let mut parts: Vec<Vec<T>> = vec![Vec::new(); nt.div_ceil(part)];
    for j0 in (0..nd).step_by(BAND) {
        let rows = BAND.min(nd - j0);
        parts.par_iter_mut().enumerate().for_each(|(p, values)| {
            values.clear();
            for i in p * part..((p + 1) * part).min(nt) {
                values.extend((0..rows).map(|r| at(i, j0 + r)));
            }
        });
        for (p, values) in parts.iter().enumerate() {
            for (c, column) in values.chunks_exact(rows).enumerate() {
                let i = p * part + c;
                for (r, &v) in column.iter().enumerate() {
                    band[r * nt + i] = v;
                }
            }
        }
        emit(&band[..rows * nt])?;
    }
    Ok(())
}

/// Writes a CSV table: a header row, then one row per record.
pub fn write_csv<I, R>(out: &mut Staged, name: &str, header: &[String], rows: I) -> Result<()>
where
    I: IntoIterator<Item = R>,
    R: IntoIterator<Item = String>,
{
    out.write(name, |w| {
        let mut csv = csv::Writer::from_writer(w);
        csv.write_record(header)?;
        for row in rows {
            csv.write_record(row)?;
        }
        csv.flush()?;
        Ok(())
    })
}
