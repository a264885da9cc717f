//! A private iceoryx2 namespace per run or test: a unique `global.prefix` and an owner-only
//! root directory, so runs (and parallel tests) never collide, and everything left behind is
//! removed afterwards.

use std::os::unix::fs::DirBuilderExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

use anyhow::Context;
use plant::runtime::bus::BusArgs;

/// The prefix and root of one run's iceoryx2 files; removes them when dropped (unless
/// borrowed from a parent process).
#[derive(Debug)]
pub struct Namespace {
    pub prefix: String,
    pub root: PathBuf,
    keep: bool,
}

impl Namespace {
    /// A fresh namespace `<tag><unique>_` with its root `/tmp/dip-iox-<tag><unique>`, created
    /// owner-only (refused if the directory already exists: someone else's is not ours).
    ///
    /// The paths stay short: iceoryx2's event listeners are unix sockets under the root, and a
    /// socket path has at most 107 bytes.
    pub fn new(tag: &str) -> anyhow::Result<Self> {
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let k = NEXT.fetch_add(1, Ordering::Relaxed);
        let unique = format!(
            "{}{}{}",
            base36(u64::from(std::process::id())),
            base36(nanos_now() % 46_656),
            base36(u64::from(k))
        );
        let name = format!("{tag}{unique}");
        let root = PathBuf::from("/tmp").join(format!("dip-iox-{name}"));
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&root)
            .with_context(|| format!("cannot create the iceoryx2 root {}", root.display()))?;
        Ok(Self {
            prefix: format!("{name}_"),
            root,
            keep: false,
        })
    }

    /// A namespace given by a parent process (the pong side); the parent cleans up.
    pub fn borrowed(prefix: String, root: PathBuf) -> Self {
        Self {
            prefix,
            root,
            keep: true,
        }
    }

    /// The bus arguments of this namespace, as the plant and the controller take them.
    pub fn bus_args(&self) -> BusArgs {
        BusArgs {
            iox_prefix: Some(self.prefix.clone()),
            iox_root: Some(self.root.clone()),
            ..Default::default()
        }
    }

    /// The flags that hand this namespace to `plant run` / `controller run`.
    pub fn args(&self) -> [std::ffi::OsString; 4] {
        [
            "--iox-prefix".into(),
            self.prefix.clone().into(),
            "--iox-root".into(),
            self.root.clone().into_os_string(),
        ]
    }

    /// The files in /dev/shm with this prefix.
    pub fn shm_files(&self) -> Vec<PathBuf> {
        with_prefix(Path::new("/dev/shm"), &self.prefix)
    }

    /// Removes the root directory and every file in /dev/shm and the temporary directory with
    /// this prefix.
    pub fn cleanup(&self) {
        let _ = std::fs::remove_dir_all(&self.root);
        let dirs = [PathBuf::from("/dev/shm"), std::env::temp_dir()];
        for path in dirs.iter().flat_map(|d| with_prefix(d, &self.prefix)) {
            if path.is_dir() {
                let _ = std::fs::remove_dir_all(&path);
            } else {
                let _ = std::fs::remove_file(&path);
            }
        }
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        if !self.keep {
            self.cleanup();
        }
    }
}

fn with_prefix(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect()
}

/// `v` in base 36 (short unique names).
pub fn base36(mut v: u64) -> String {
    const DIGITS: &[u8; 36] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::new();
    loop {
        out.push(char::from(DIGITS[(v % 36) as usize]));
        v /= 36;
        if v == 0 {
            break;
        }
    }
    out.iter().rev().collect()
}

/// Nanoseconds of the wall clock (only to tell apart runs of the same pid).
pub fn nanos_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_namespace_is_owner_only_unique_and_removed_on_drop() {
        use std::os::unix::fs::PermissionsExt;
        let a = Namespace::new("t").unwrap();
        let b = Namespace::new("t").unwrap();
        assert_ne!(a.prefix, b.prefix);
        let mode = std::fs::metadata(&a.root).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o700);
        let shm = PathBuf::from("/dev/shm").join(format!("{}x", a.prefix));
        std::fs::write(&shm, b"x").unwrap();
        assert_eq!(a.shm_files(), vec![shm.clone()]);
        let root = a.root.clone();
        drop(a);
        assert!(!root.exists());
        assert!(!shm.exists());
        assert!(b.root.exists());
    }

    #[test]
    fn base36_writes_digits_then_letters() {
        assert_eq!(base36(0), "0");
        assert_eq!(base36(35), "z");
        assert_eq!(base36(36), "10");
    }
}
