//! The bus's trust model: the iceoryx2 root must be the user's own, the global management
//! file is made owner-only, and a damaged one ends node creation with a message naming it
//! instead of a hang.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::time::Duration;

use tests::Fixture;

const TIMEOUT: Duration = Duration::from_secs(60);

fn global_mgmt_files(fx: &Fixture) -> Vec<std::path::PathBuf> {
    fx.shm_files()
        .into_iter()
        .filter(|p| p.to_string_lossy().ends_with("global_mgmt"))
        .collect()
}

/// `plant run` on this fixture's prefix with the iceoryx2 root `root`, giving up on its
/// controller after 0.2 s.
fn plant_on_root(fx: &Fixture, root: &std::path::Path) -> std::process::Command {
    let mut cmd = std::process::Command::new(tests::bin("plant"));
    cmd.args([
        "run",
        "--peer-timeout",
        "0.2",
        "--iox-prefix",
        &fx.ns.prefix,
    ])
    .arg("--iox-root")
    .arg(root);
    cmd
}

#[test]
fn a_root_others_may_write_is_refused_unless_trusted() {
    let fx = Fixture::new("trust");
    let shared = fx.dir.join("shared");
    std::fs::create_dir_all(&shared).unwrap();
    std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o777)).unwrap();
    let run = |extra: &[&str]| {
        let mut cmd = plant_on_root(&fx, &shared);
        cmd.args(extra);
        let mut p = fx.spawn("plant", cmd);
        let status = p.wait_within(TIMEOUT).unwrap();
        (status.code(), p.stderr_text())
    };
    let (code, err) = run(&[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("iceoryx2 root")
            && err.contains("mode 777")
            && err.contains("--iox-trust-root"),
        "{err}"
    );
    // Trusted knowingly: the run gets as far as waiting for its controller.
    let (code, err) = run(&["--iox-trust-root"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("no controller appeared"), "{err}");
}

#[test]
fn a_root_created_for_the_loop_is_owner_only_and_the_global_file_is_made_private() {
    let fx = Fixture::new("private");
    let root = fx.dir.join("fresh/root");
    let mut p = fx.spawn("plant", plant_on_root(&fx, &root));
    assert_eq!(
        p.wait_within(TIMEOUT).unwrap().code(),
        Some(2),
        "{}",
        p.stderr_text()
    );
    let mode = std::fs::metadata(&root).unwrap().mode() & 0o777;
    assert_eq!(mode, 0o700, "root mode {mode:o}");
    let files = global_mgmt_files(&fx);
    assert!(!files.is_empty(), "no global management file");
    for f in files {
        let mode = std::fs::metadata(&f).unwrap().mode() & 0o777;
        assert_eq!(mode, 0o600, "{} mode {mode:o}", f.display());
    }
}

#[test]
fn a_truncated_global_management_file_ends_node_creation_with_its_name() {
    let fx = Fixture::new("trunc");
    let mut first = fx.spawn("first", fx.plant("trunc", "p1", &["--peer-timeout", "0.2"]));
    first.wait_within(TIMEOUT).unwrap();
    let files = global_mgmt_files(&fx);
    assert_eq!(files.len(), 1, "{files:?}");
    std::fs::File::create(&files[0]).unwrap();
    let mut second = fx.spawn(
        "second",
        fx.plant("trunc", "p2", &["--peer-timeout", "0.2"]),
    );
    let status = second.wait_within(TIMEOUT).unwrap();
    let err = second.stderr_text();
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(
        err.contains("node creation did not finish") && err.contains(&*files[0].to_string_lossy()),
        "{err}"
    );
}

#[test]
fn a_root_another_user_owns_or_a_symlink_is_refused() {
    let fx = Fixture::new("owner");
    // SAFETY: no arguments, no side effects.
    let me = unsafe { libc::geteuid() };
    // Another user's directory: made so as root (owned by nobody, private to them); any
    // other user finds one in `/`, which is root's.
    let theirs = if me == 0 {
        let dir = fx.dir.join("squatted");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
        std::os::unix::fs::chown(&dir, Some(65534), Some(65534)).unwrap();
        dir
    } else {
        std::path::PathBuf::from("/")
    };
    let owner = std::fs::metadata(&theirs).unwrap().uid();
    assert_ne!(owner, me);
    let link = fx.dir.join("link");
    std::os::unix::fs::symlink(&fx.dir, &link).unwrap();
    for (root, named) in [
        (&theirs, format!("owned by uid {owner}")),
        (&link, "is not a directory (a symlink".to_owned()),
    ] {
        let mut p = fx.spawn("plant", plant_on_root(&fx, root));
        let status = p.wait_within(TIMEOUT).unwrap();
        let err = p.stderr_text();
        assert_eq!(status.code(), Some(2), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.contains(&*root.to_string_lossy()) && err.contains(&named),
            "{}: {err}",
            root.display()
        );
    }
}
