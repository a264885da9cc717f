//! A private iceoryx2 namespace per run: a unique `global.prefix` and root directory, so runs
//! (and tests) never collide, and everything left behind is removed afterwards.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

use anyhow::anyhow;
use iceoryx2::prelude::*;

/// The prefix and root of one run's iceoryx2 files; removes them when dropped.
#[derive(Debug)]
pub struct IoxScope {
    pub prefix: String,
    pub root: PathBuf,
    keep: bool,
}

impl IoxScope {
    /// A fresh namespace `bench<pid>n<k>_` under `/tmp/dip-bench-iox/<pid>-<k>/`.
    pub fn new(tag: &str) -> Self {
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let k = NEXT.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        Self {
            prefix: format!("b{tag}{pid}n{k}_"),
            root: std::env::temp_dir()
                .join("dip-bench-iox")
                .join(format!("{tag}-{pid}-{k}")),
            keep: false,
        }
    }

    /// A namespace given by a parent process (the pong side); the parent cleans up.
    pub fn borrowed(prefix: String, root: PathBuf) -> Self {
        Self {
            prefix,
            root,
            keep: true,
        }
    }

    /// The iceoryx2 configuration of this namespace.
    pub fn config(&self) -> anyhow::Result<Config> {
        let mut config = Config::default();
        config.global.prefix = FileName::new(self.prefix.as_bytes())
            .map_err(|e| anyhow!("bad iceoryx2 prefix {:?}: {e:?}", self.prefix))?;
        std::fs::create_dir_all(&self.root)?;
        let mut root = self.root.to_string_lossy().into_owned();
        if !root.ends_with('/') {
            root.push('/');
        }
        let path = iceoryx2::prelude::Path::new(root.as_bytes())
            .map_err(|e| anyhow!("bad iceoryx2 root {root:?}: {e:?}"))?;
        config.global.set_root_path(&path);
        Ok(config)
    }

    /// The flags that hand this namespace to `plant run` / `controller run`.
    pub fn args(&self) -> Vec<String> {
        vec![
            "--iox-prefix".into(),
            self.prefix.clone(),
            "--iox-root".into(),
            self.root.to_string_lossy().into_owned(),
        ]
    }

    /// Removes the root directory and every file in /dev/shm with this prefix.
    pub fn cleanup(&self) {
        let _ = std::fs::remove_dir_all(&self.root);
        remove_with_prefix(Path::new("/dev/shm"), &self.prefix);
        remove_with_prefix(&std::env::temp_dir(), &self.prefix);
    }
}

fn remove_with_prefix(dir: &Path, prefix: &str) {
    if let Ok(entries) = std::fs::read_dir(dir) {
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(prefix) {
                let path = entry.path();
                if path.is_dir() {
                    let _ = std::fs::remove_dir_all(&path);
                } else {
                    let _ = std::fs::remove_file(&path);
                }
            }
        }
    }
}

impl Drop for IoxScope {
    fn drop(&mut self) {
        if !self.keep {
            self.cleanup();
        }
    }
}
