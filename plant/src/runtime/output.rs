//! Output files: opened before the work starts, so a bad path is refused up front, and written
//! whole at the end or not at all.
//!
//! [`OutputFile::create`] creates the missing directories and opens a temporary file beside the
//! final path and keeps it open, so the check that the place is writable cannot pass now and
//! fail after a long run. [`OutputFile::write`] fills it, syncs it and renames it over the final
//! path: a reader sees the previous complete file or the new complete file, never a torn one,
//! and a failed write leaves the previous file as it was. A path that exists and is not a
//! regular file (`/dev/null`, a pipe) is written in place, since renaming over it would replace
//! the device. Every error names the path and the OS cause.
//!
//! [`StreamFile`] is the other kind: a file that grows while the run goes (the plant's CSV
//! rows), written in place at its path in blocks of whole lines, so whatever ends the process
//! leaves every block written before it.

use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// An I/O error on an output, naming the path and the cause in one line.
#[derive(Debug, thiserror::Error)]
#[error("cannot {action} {}: {cause}", path.display())]
pub struct OutputError {
    /// What was tried: `create directory`, `create`, `write`.
    pub action: &'static str,
    pub path: PathBuf,
    /// Not a `source`: the message already carries it, and a chain would print it twice.
    pub cause: io::Error,
}

impl OutputError {
    fn new(action: &'static str, path: &Path, cause: io::Error) -> Self {
        Self {
            action,
            path: path.to_owned(),
            cause,
        }
    }
}

/// Creates `dir` and its missing parents.
pub fn create_dir(dir: &Path) -> Result<(), OutputError> {
    fs::create_dir_all(dir).map_err(|e| {
        // "File exists" would not say that the thing in the way is not a directory.
        let e = match fs::metadata(dir) {
            Ok(m) if !m.is_dir() => io::Error::from_raw_os_error(libc::ENOTDIR),
            _ => e,
        };
        OutputError::new("create directory", dir, e)
    })
}

/// Creates `dir` and proves a file can be created in it (the probe file is removed again),
/// for commands whose many outputs are written by path at the end.
pub fn probe_dir(dir: &Path) -> Result<(), OutputError> {
    create_dir(dir)?;
    probe_file(&dir.join(".write-probe"))
}

/// Proves `path` can be written now (its directory created, a file created beside it),
/// leaving no file behind and any existing one untouched.
pub fn probe_file(path: &Path) -> Result<(), OutputError> {
    OutputFile::create(path).map(drop)
}

/// Writes `path` whole with `fill` (see the module documentation).
pub fn write_file(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<&File>) -> io::Result<()>,
) -> Result<(), OutputError> {
    OutputFile::create(path)?.write(fill)
}

/// One output, open for writing; dropping it unwritten leaves the path as it was.
#[derive(Debug)]
pub struct OutputFile {
    path: PathBuf,
    file: File,
    /// The file renamed over `path` once written; `None` when writing in place.
    temp: Option<PathBuf>,
}

impl OutputFile {
    /// Opens the output at `path`, creating missing directories; refuses a directory, and a
    /// place where no file can be created (permissions, a read-only file system, `/proc`).
    pub fn create(path: &Path) -> Result<Self, OutputError> {
        Self::create_tagged(path, "")
    }

    /// As [`OutputFile::create`], with `tag` in the temporary file's name: a second writer of
    /// the same path in this process (the periodic summary beside the final one) must not
    /// share its temporary file.
    pub fn create_tagged(path: &Path, tag: &str) -> Result<Self, OutputError> {
        let err = |e| OutputError::new("create", path, e);
        match fs::metadata(path) {
            Ok(m) if m.is_dir() => return Err(err(io::Error::from_raw_os_error(libc::EISDIR))),
            Ok(m) if !m.is_file() => {
                let file = OpenOptions::new().write(true).open(path).map_err(err)?;
                return Ok(Self {
                    path: path.to_owned(),
                    file,
                    temp: None,
                });
            }
            _ => {}
        }
        let name = path.file_name().ok_or_else(|| {
            err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "the path names no file",
            ))
        })?;
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        create_dir(dir)?;
        remove_stale_temporaries(dir, &name.to_string_lossy());
        // The process id keeps two writers of one directory apart.
        let temp = dir.join(format!(
            ".{}.{}{tag}.tmp",
            name.to_string_lossy(),
            std::process::id()
        ));
        let file = File::create(&temp).map_err(err)?;
        Ok(Self {
            path: path.to_owned(),
            file,
            temp: Some(temp),
        })
    }

    /// The final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes the whole content with `fill`, then puts it at the path (on an error, the temporary
    /// file is removed and the previous file stands).
    pub fn write(
        mut self,
        fill: impl FnOnce(&mut BufWriter<&File>) -> io::Result<()>,
    ) -> Result<(), OutputError> {
        let result = (|| {
            let mut out = BufWriter::new(&self.file);
            fill(&mut out)?;
            out.flush()?;
            drop(out);
            if let Some(temp) = &self.temp {
                // Errors a full disk reports only at write-back surface here, before the rename.
                self.file.sync_all()?;
                fs::rename(temp, &self.path)?;
            }
            Ok(())
        })();
        match result {
            Ok(()) => {
                self.temp = None;
                Ok(())
            }
            Err(e) => Err(OutputError::new("write", &self.path, e)),
        }
    }
}

/// Removes the temporary files `.NAME.PID*.tmp` in `dir` that a killed writer left behind:
/// those whose process no longer exists. A live writer's file (this process's, or another
/// run's writing into the same directory) is left alone; errors only mean a file stays.
fn remove_stale_temporaries(dir: &Path, name: &str) {
    let prefix = format!(".{name}.");
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let file_name = entry.file_name();
        let Some(rest) = file_name
            .to_str()
            .and_then(|f| f.strip_prefix(&prefix))
            .and_then(|f| f.strip_suffix(".tmp"))
        else {
            continue;
        };
        let digits = rest.len() - rest.trim_start_matches(|c: char| c.is_ascii_digit()).len();
        let Ok(pid) = rest[..digits].parse::<libc::pid_t>() else {
            continue;
        };
        if pid > 0 && !process_exists(pid) {
            let _ = fs::remove_file(entry.path());
        }
    }
}

/// Whether a process with id `pid` exists (signal 0 checks without sending anything).
fn process_exists(pid: libc::pid_t) -> bool {
    // SAFETY: kill with signal 0 only checks for the process; it has no memory effects.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
}

/// An output written as it goes (the plant's CSV files), in place at its path: opened, and
/// emptied, before the work starts, then appended to in blocks of whole lines, so a reader (or a
/// crash) sees every block written so far.
#[derive(Debug)]
pub struct StreamFile {
    path: PathBuf,
    file: File,
}

impl StreamFile {
    /// Opens `path` for streaming, creating missing directories; refuses a directory, and a
    /// place where no file can be created.
    pub fn create(path: &Path) -> Result<Self, OutputError> {
        let err = |e| OutputError::new("create", path, e);
        if fs::metadata(path).is_ok_and(|m| m.is_dir()) {
            return Err(err(io::Error::from_raw_os_error(libc::EISDIR)));
        }
        if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            create_dir(dir)?;
        }
        let file = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)
            .map_err(err)?;
        Ok(Self {
            path: path.to_owned(),
            file,
        })
    }

    /// The path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends `block` (whole lines) in one `write_all`.
    pub fn append(&mut self, block: &[u8]) -> Result<(), OutputError> {
        self.file
            .write_all(block)
            .map_err(|e| OutputError::new("write", &self.path, e))
    }

    /// Syncs what was written (the end of the run): a full disk that reports only at
    /// write-back surfaces here.
    pub fn finish(&mut self) -> Result<(), OutputError> {
        match self.file.sync_all() {
            // A device (`/dev/null`) cannot be synced and need not be.
            Err(e) if e.raw_os_error() == Some(libc::EINVAL) => Ok(()),
            r => r.map_err(|e| OutputError::new("write", &self.path, e)),
        }
    }
}

impl Drop for OutputFile {
    fn drop(&mut self) {
        if let Some(temp) = self.temp.take() {
            let _ = fs::remove_file(temp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("output-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn entries(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn a_killed_writers_temporary_is_removed_and_a_live_ones_kept() {
        let dir = scratch("stale");
        // No process has an id above the kernel's limit (at most 2^22).
        let dead = dir.join(".out.json.99999999.tmp");
        let dead_tagged = dir.join(".out.json.99999998.running.tmp");
        let live = dir.join(".out.json.1.tmp");
        let other = dir.join(".other.json.99999999.tmp");
        for f in [&dead, &dead_tagged, &live, &other] {
            fs::write(f, "partial").unwrap();
        }
        OutputFile::create(&dir.join("out.json"))
            .unwrap()
            .write(|w| w.write_all(b"{}"))
            .unwrap();
        assert!(!dead.exists() && !dead_tagged.exists());
        assert!(live.exists() && other.exists());
        assert_eq!(fs::read_to_string(dir.join("out.json")).unwrap(), "{}");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_written_file_replaces_the_old_one_and_leaves_no_temporary() {
        let dir = scratch("replace");
        let path = dir.join("sub/a.txt");
        write_file(&path, |w| w.write_all(b"old\n")).unwrap();
        let out = OutputFile::create(&path).unwrap();
        // Until it is written, the previous content stands.
        assert_eq!(fs::read_to_string(&path).unwrap(), "old\n");
        out.write(|w| w.write_all(b"new\n")).unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), "new\n");
        assert_eq!(entries(&dir.join("sub")), ["a.txt"]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failed_write_keeps_the_previous_content_and_names_the_path() {
        let dir = scratch("fail");
        let path = dir.join("a.txt");
        write_file(&path, |w| w.write_all(b"complete\n")).unwrap();
        let e = write_file(&path, |w| {
            w.write_all(b"half")?;
            Err(io::Error::from_raw_os_error(libc::ENOSPC))
        })
        .unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(&path.display().to_string()), "{msg}");
        assert!(msg.contains("No space left on device"), "{msg}");
        assert_eq!(fs::read_to_string(&path).unwrap(), "complete\n");
        assert_eq!(entries(&dir), ["a.txt"]);
        // Dropped unwritten: nothing changes either.
        drop(OutputFile::create(&path).unwrap());
        assert_eq!(entries(&dir), ["a.txt"]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_full_device_is_an_error_naming_the_path() {
        let dir = scratch("full");
        let path = dir.join("a.csv");
        std::os::unix::fs::symlink("/dev/full", &path).unwrap();
        let e = write_file(&path, |w| w.write_all(&[b'x'; 100_000])).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!("cannot write {}: ", path.display())),
            "{msg}"
        );
        assert!(msg.contains("No space left on device"), "{msg}");
        // Written in place: the link to the device is still there.
        assert!(fs::symlink_metadata(&path).unwrap().is_symlink());
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unwritable_places_are_refused_when_opened() {
        let dir = scratch("refuse");
        let file = dir.join("f");
        fs::write(&file, "x").unwrap();
        for (path, cause) in [
            (file.join("a.csv"), "Not a directory"),
            (dir.clone(), "Is a directory"),
            (PathBuf::from("/proc/self/dip-output-test/a.csv"), ""),
            (PathBuf::from("/proc/self/a.csv"), ""),
        ] {
            let msg = OutputFile::create(&path).unwrap_err().to_string();
            assert!(msg.starts_with("cannot create"), "{msg}");
            assert!(msg.contains(cause), "{msg}");
        }
        let msg = probe_dir(&file).unwrap_err().to_string();
        assert!(
            msg.contains(&format!("directory {}", file.display())),
            "{msg}"
        );
        assert_eq!(fs::read_to_string(&file).unwrap(), "x");
        assert_eq!(entries(&dir), ["f"]);
        fs::remove_dir_all(&dir).unwrap();
    }
}
