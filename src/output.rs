//! The output directory: every file is staged under a temporary name and renamed into place only
//! when the whole run has succeeded, so a failed run leaves earlier outputs as they were.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// A set of files being written into one directory, all or nothing.
#[derive(Debug)]
pub struct Staged {
    dir: PathBuf,
    files: Vec<(PathBuf, PathBuf)>,
}

impl Staged {
    /// Prepares `dir` (created if missing).
    pub fn new(dir: &Path) -> Result<Staged> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io("create directory", dir, e))?;
        Ok(Staged {
            dir: dir.to_path_buf(),
            files: Vec::new(),
        })
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes `name` through `write` into a temporary file; it is renamed on [`Staged::commit`].
    pub fn write(
        &mut self,
        name: &str,
        write: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
    ) -> Result<()> {
        let final_path = self.dir.join(name);
        let temp = self
            .dir
            .join(format!(".{name}.partial-{}", std::process::id()));
        let file = std::fs::File::create(&temp).map_err(|e| Error::io("write", &temp, e))?;
        let mut out = std::io::BufWriter::new(file);
        self.files.push((temp.clone(), final_path));
        write(&mut out)
            .and_then(|_| {
                use std::io::Write;
                out.flush()
            })
            .map_err(|e| Error::io("write", &temp, e))
    }

    /// Writes bytes already in memory.
    pub fn write_bytes(&mut self, name: &str, bytes: &[u8]) -> Result<()> {
        self.write(name, |out| std::io::Write::write_all(out, bytes))
    }

    /// Renames every staged file into place.
    pub fn commit(mut self) -> Result<Vec<PathBuf>> {
        let files = std::mem::take(&mut self.files);
        let mut done = Vec::new();
        for (temp, final_path) in files {
            std::fs::rename(&temp, &final_path)
                .map_err(|e| Error::io("rename into", &final_path, e))?;
            done.push(final_path);
        }
        Ok(done)
    }
}

impl Drop for Staged {
    /// A run that did not commit removes its temporary files.
    fn drop(&mut self) {
        for (temp, _) in &self.files {
            let _ = std::fs::remove_file(temp);
        }
    }
}
