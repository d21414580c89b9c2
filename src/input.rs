//! Files read from users, bounded: only regular files (a FIFO would block the reader until a
//! writer comes, a device may never end), opened without blocking, at most a given size.

use std::io::Read;
use std::path::Path;

/// Why a file was not read.
#[derive(Debug)]
pub enum Refusal {
    /// It could not be opened or read.
    Io(std::io::Error),
    /// It is not a regular file: a FIFO, a device, a socket or a directory.
    NotAFile(&'static str),
    /// It holds more than the limit, bytes.
    TooLarge(u64),
}

impl Refusal {
    /// The refusal as the end of a sentence: "cannot be read (…)", "is a FIFO, not a file", …
    pub fn words(&self) -> String {
        match self {
            Refusal::Io(e) => format!("cannot be read ({e})"),
            Refusal::NotAFile(kind) => format!("is {kind}, not a regular file"),
            Refusal::TooLarge(max) => format!("is larger than {max} bytes"),
        }
    }
}

/// The bytes of the regular file at `path`, at most `max`.
pub fn read_bounded(path: &Path, max: u64) -> Result<Vec<u8>, Refusal> {
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        // Opening a FIFO for reading blocks until a writer opens it; without blocking it opens
        // at once and is refused below.
        options.custom_flags(libc::O_NONBLOCK);
    }
    let file = options.open(path).map_err(Refusal::Io)?;
    let kind = file.metadata().map_err(Refusal::Io)?.file_type();
    if !kind.is_file() {
        return Err(Refusal::NotAFile(describe(&kind)));
    }
    let mut bytes = Vec::new();
    file.take(max + 1)
        .read_to_end(&mut bytes)
        .map_err(Refusal::Io)?;
    if bytes.len() as u64 > max {
        return Err(Refusal::TooLarge(max));
    }
    Ok(bytes)
}

fn describe(kind: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if kind.is_fifo() {
            return "a FIFO";
        }
        if kind.is_char_device() || kind.is_block_device() {
            return "a device";
        }
        if kind.is_socket() {
            return "a socket";
        }
    }
    if kind.is_dir() {
        "a directory"
    } else {
        "not a file"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_fifos_directories_and_large_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        assert!(matches!(
            read_bounded(Path::new("/dev/zero"), 100),
            Err(Refusal::NotAFile("a device"))
        ));
        assert!(matches!(
            read_bounded(dir.path(), 100),
            Err(Refusal::NotAFile("a directory"))
        ));
        let fifo = dir.path().join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid C string.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        assert!(matches!(
            read_bounded(&fifo, 100),
            Err(Refusal::NotAFile("a FIFO"))
        ));
        let big = dir.path().join("big");
        std::fs::write(&big, vec![b'x'; 101]).unwrap();
        assert!(matches!(
            read_bounded(&big, 100),
            Err(Refusal::TooLarge(100))
        ));
        assert_eq!(read_bounded(&big, 101).unwrap().len(), 101);
    }
}
