//! What several of the root tests share.
// Each test binary uses a part of it.
#![allow(dead_code)]

pub mod processes;

/// The `--set`s of a two-epoch LSTM-TD3 run on Pendulum with small networks: 600 steps,
/// epochs of 300, one test episode.
pub const TINY_RUN: [&str; 10] = [
    "train.total_steps=600",
    "train.start_steps=200",
    "train.update_after=200",
    "train.steps_per_epoch=300",
    "train.test_episodes=1",
    "algo.batch_size=16",
    "network.memory_pre=[16]",
    "network.memory_size=16",
    "network.current=[16]",
    "network.integrate=[16]",
];

use std::path::PathBuf;
use std::process::Command;
use std::sync::Mutex;

/// The Python interpreter the tests run: `RECALL_PYTHON`, or the venv `target/python-venv`,
/// made on first use from tests/requirements.txt and brought up to date when it changes.
pub fn python() -> PathBuf {
    if let Ok(python) = std::env::var("RECALL_PYTHON") {
        return python.into();
    }
    static MAKING: Mutex<()> = Mutex::new(());
    let _one_at_a_time = MAKING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let venv = repo.join("target/python-venv");
    let python = venv.join("bin/python");
    if !python.exists() {
        let made = Command::new("python3").args(["-m", "venv"]).arg(&venv).status();
        assert!(made.is_ok_and(|s| s.success()), "python3 -m venv {} failed", venv.display());
    }
    // The venv keeps a copy of the requirements it was made with; a changed list is installed.
    let (wanted, had) = (repo.join("tests/requirements.txt"), venv.join("recall-requirements.txt"));
    let requirements = std::fs::read_to_string(&wanted).expect("tests/requirements.txt");
    if std::fs::read_to_string(&had).ok().as_ref() != Some(&requirements) {
        let installed = Command::new(venv.join("bin/pip"))
            .args(["install", "--quiet", "--disable-pip-version-check", "-r"])
            .arg(&wanted)
            .status();
        assert!(installed.is_ok_and(|s| s.success()), "pip install -r tests/requirements.txt failed");
        std::fs::write(&had, requirements).unwrap();
    }
    python
}
