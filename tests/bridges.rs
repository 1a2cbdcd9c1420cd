//! Recall's outputs read by the tools users already have, in the venv of
//! tests/requirements.txt: a run's TensorBoard events by TensorBoard's own reader.

mod support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const RECALL: &str = env!("CARGO_BIN_EXE_recall");

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn succeeded(what: &str, output: Output) -> String {
    let (stdout, stderr) = (String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "{what} failed:\n{stdout}\n{stderr}");
    stdout.into_owned()
}

/// A two-epoch LSTM-TD3 run on Pendulum with small networks, in `dir/runs/tiny`.
fn tiny_run(dir: &Path) -> PathBuf {
    let sets = [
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
    let mut train = Command::new(RECALL);
    train.args(["train", "--quiet", "--run-name", "tiny"]).current_dir(dir);
    for set in sets {
        train.args(["--set", set]);
    }
    succeeded("recall train", train.output().unwrap());
    dir.join("runs/tiny")
}

#[test]
fn tensorboard_reads_every_progress_column_and_each_updates_losses() {
    let dir = tempfile::tempdir().unwrap();
    let run = tiny_run(dir.path());
    let read = Command::new(support::python()).arg(repo().join("tests/read_tensorboard.py")).arg(&run).output();
    let said = succeeded("tests/read_tensorboard.py", read.unwrap());
    assert!(said.starts_with("ok: "), "{said}");
}
