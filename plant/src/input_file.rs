//! Reading the files a user names (parameters, presets, fault specifications, input CSVs).
//!
//! Only regular files, and at most a limit: `/dev/zero` or a huge file is refused before it
//! fills memory, and a FIFO is refused instead of blocking the process. The errors do not name
//! the file: each reader puts them behind its own "cannot read ... FILE:".

use std::fs::{File, Metadata};
use std::io::Read as _;
use std::os::unix::fs::{FileTypeExt as _, OpenOptionsExt as _};
use std::path::Path;

/// Limit on a configuration file (parameters, preset, fault specification), bytes: 1 MiB,
/// some thousand times the largest shipped one.
pub const CONFIG_LIMIT: u64 = 1 << 20;

/// Limit on a data file (the input CSV of `plant simulate`), bytes: 64 MiB, about two million
/// rows.
pub const DATA_LIMIT: u64 = 64 << 20;

/// Why a file was not read.
#[derive(Debug, thiserror::Error)]
pub enum InputFileError {
    #[error("{0}")]
    Io(std::io::Error),
    #[error("it is a {0}, not a regular file")]
    NotRegular(&'static str),
    #[error("it is {size} bytes, over the limit of {limit} bytes")]
    TooLarge { size: u64, limit: u64 },
    #[error("it grew past the limit of {limit} bytes while being read")]
    Grew { limit: u64 },
    #[error("it is not UTF-8 text (line {line})")]
    NotUtf8 { line: usize },
}

/// Reads a configuration file of at most [`CONFIG_LIMIT`] bytes and parses it with `parse`
/// (its text and the path as errors show it); a file that cannot be read is `io_error`'s.
pub fn parse_config<T, E>(
    path: &Path,
    io_error: impl FnOnce(String, InputFileError) -> E,
    parse: impl FnOnce(&str, &str) -> Result<T, E>,
) -> Result<T, E> {
    let origin = path.display().to_string();
    match read_to_string(path, CONFIG_LIMIT) {
        Ok(text) => parse(&text, &origin),
        Err(error) => Err(io_error(origin, error)),
    }
}

/// Reads the regular file at `path` as UTF-8 text of at most `limit` bytes.
pub fn read_to_string(path: &Path, limit: u64) -> Result<String, InputFileError> {
    // Checked before opening: opening a FIFO for reading blocks until a writer comes.
    check(&std::fs::metadata(path).map_err(InputFileError::Io)?, limit)?;
    // Non-blocking, and checked again on what was opened, in case the path changed meanwhile.
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(InputFileError::Io)?;
    check(&file.metadata().map_err(InputFileError::Io)?, limit)?;
    text(read_at_most(file, limit)?)
}

fn check(meta: &Metadata, limit: u64) -> Result<(), InputFileError> {
    if !meta.is_file() {
        return Err(InputFileError::NotRegular(kind(meta)));
    }
    if meta.len() > limit {
        return Err(InputFileError::TooLarge {
            size: meta.len(),
            limit,
        });
    }
    Ok(())
}

fn kind(meta: &Metadata) -> &'static str {
    let t = meta.file_type();
    if t.is_dir() {
        "directory"
    } else if t.is_fifo() {
        "FIFO"
    } else if t.is_char_device() {
        "character device"
    } else if t.is_block_device() {
        "block device"
    } else if t.is_socket() {
        "socket"
    } else {
        "special file"
    }
}

fn read_at_most(file: File, limit: u64) -> Result<Vec<u8>, InputFileError> {
    let mut bytes = Vec::new();
    // One byte more than the limit tells a file that grew from one that is exactly at it.
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(InputFileError::Io)?;
    if bytes.len() as u64 > limit {
        return Err(InputFileError::Grew { limit });
    }
    Ok(bytes)
}

fn text(bytes: Vec<u8>) -> Result<String, InputFileError> {
    String::from_utf8(bytes).map_err(|e| {
        let valid = e.utf8_error().valid_up_to();
        let line = e.as_bytes()[..valid]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        InputFileError::NotUtf8 { line }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;
    use std::sync::atomic::{AtomicU32, Ordering};

    /// A fresh directory for one test, removed when dropped.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new() -> Self {
            static COUNT: AtomicU32 = AtomicU32::new(0);
            let n = COUNT.fetch_add(1, Ordering::Relaxed);
            let dir =
                std::env::temp_dir().join(format!("plant-input-file-{}-{n}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            std::fs::remove_dir_all(&self.0).ok();
        }
    }

    #[test]
    fn a_file_within_the_limit_is_read() {
        let dir = TempDir::new();
        let path = dir.0.join("p.toml");
        std::fs::write(&path, "m2 = 0.15\n").unwrap();
        assert_eq!(read_to_string(&path, 10).unwrap(), "m2 = 0.15\n");
    }

    #[test]
    fn a_file_over_the_limit_is_refused_with_its_size_and_the_limit() {
        let dir = TempDir::new();
        let path = dir.0.join("p.toml");
        std::fs::write(&path, "m2 = 0.15\n").unwrap();
        let err = read_to_string(&path, 9).unwrap_err().to_string();
        assert_eq!(err, "it is 10 bytes, over the limit of 9 bytes");
    }

    #[test]
    fn dev_zero_is_refused_as_a_device() {
        let err = read_to_string(Path::new("/dev/zero"), CONFIG_LIMIT).unwrap_err();
        assert_eq!(
            err.to_string(),
            "it is a character device, not a regular file"
        );
    }

    #[test]
    fn a_fifo_is_refused_without_blocking() {
        let dir = TempDir::new();
        let path = dir.0.join("fifo");
        let c_path = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).unwrap();
        // SAFETY: a valid NUL-terminated path; mkfifo touches nothing else.
        assert_eq!(unsafe { libc::mkfifo(c_path.as_ptr(), 0o600) }, 0);
        let err = read_to_string(&path, CONFIG_LIMIT).unwrap_err();
        assert_eq!(err.to_string(), "it is a FIFO, not a regular file");
    }

    #[test]
    fn a_directory_and_a_missing_file_are_refused() {
        let dir = TempDir::new();
        let err = read_to_string(&dir.0, CONFIG_LIMIT).unwrap_err();
        assert_eq!(err.to_string(), "it is a directory, not a regular file");
        let err = read_to_string(&dir.0.join("absent"), CONFIG_LIMIT).unwrap_err();
        assert!(matches!(err, InputFileError::Io(_)), "{err}");
    }

    #[test]
    fn non_utf8_text_is_refused_with_its_line() {
        let dir = TempDir::new();
        let path = dir.0.join("p.toml");
        std::fs::write(&path, b"m2 = 0.15\nl2 = \xff\n").unwrap();
        let err = read_to_string(&path, CONFIG_LIMIT).unwrap_err();
        assert_eq!(err.to_string(), "it is not UTF-8 text (line 2)");
    }
}
