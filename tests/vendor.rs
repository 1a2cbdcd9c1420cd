//! The patched dependencies are what their sources say: `vendor/rapier3d` is the pristine
//! rapier3d release (`vendor/rapier3d-0.36.1.crate`) with the patch series of
//! `vendor/rapier3d-patches` applied, byte for byte (`vendor/README.md`).

use std::path::Path;
use std::process::Command;

#[test]
fn vendored_rapier3d_is_the_release_with_the_patch_series() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    // Rebuilt in a directory of the test's own, removed when the test ends, passed or failed.
    let dir = tempfile::tempdir().unwrap();
    let output = Command::new("bash")
        .arg(root.join("vendor/rapier3d-patches/apply.sh"))
        .arg("--check")
        .arg(dir.path().join("rapier3d"))
        .output()
        .expect("bash runs vendor/rapier3d-patches/apply.sh");
    assert!(
        output.status.success(),
        "vendor/rapier3d-patches/apply.sh --check failed:\n{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
}
