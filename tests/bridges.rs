//! Recall's outputs read by the tools users already have, in the venv of
//! tests/requirements.txt: a run's TensorBoard events by TensorBoard's own reader, and
//! exported actors by onnxruntime, which must act as Recall does.

mod support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recall_config::Algorithm;
use recall_lab::eval::TrainedAgent;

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
    tiny_run_with(dir, &[])
}

/// [`tiny_run`] with more arguments (a config, more `--set`s) after the small sizes.
fn tiny_run_with(dir: &Path, extra: &[&str]) -> PathBuf {
    let mut train = Command::new(RECALL);
    train.args(["train", "--quiet", "--run-name", "tiny"]).current_dir(dir);
    for set in support::TINY_RUN {
        train.args(["--set", set]);
    }
    train.args(extra);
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

/// A tensor as tests/check_onnx.py reads it.
fn array(shape: &[usize], values: Vec<f64>) -> serde_json::Value {
    serde_json::json!({ "shape": shape, "values": values })
}

/// `count` random observations and histories, some longer than their length says (the
/// positions after it hold garbage, which the actor must not read), with Recall's actions.
fn cases(trained: &TrainedAgent, count: usize) -> serde_json::Value {
    let (o, a) = (trained.task_spec().obs_dim, trained.task_spec().act_dim);
    let l = trained.history_length();
    let recurrent = trained.config.algo.name == Algorithm::LstmTd3;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-3.0..3.0)).collect() };
    let (mut obs, mut hist_obs, mut hist_act, mut hist_len, mut actions) = (vec![], vec![], vec![], vec![], vec![]);
    for k in 0..count {
        let (o_row, ho_row, ha_row) = (draw(o), draw(l * o), draw(l * a));
        let len = if recurrent { (k % (l + 1)) as u32 } else { 0 };
        let action = trained.agent().policy().act(&o_row, &ho_row, &ha_row, len, None).unwrap();
        obs.extend(o_row);
        hist_obs.extend(ho_row);
        hist_act.extend(ha_row);
        hist_len.push(f64::from(len));
        actions.extend(action);
    }
    let floats = |v: Vec<f32>| v.into_iter().map(f64::from).collect::<Vec<_>>();
    let mut cases = serde_json::json!({
        "obs": array(&[count, o], floats(obs)),
        "action": array(&[count, a], floats(actions)),
    });
    if recurrent {
        cases["hist_obs"] = array(&[count, l, o], floats(hist_obs));
        cases["hist_act"] = array(&[count, l, a], floats(hist_act));
        cases["hist_len"] = array(&[count], hist_len);
    }
    cases
}

/// Trains a tiny run of `algo` with `sets`, exports its actor and checks onnxruntime's
/// actions against Recall's on 300 random inputs.
fn exported_actor_acts_as_recalls(algo: &str, sets: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let config = repo().join(format!("configs/algos/{algo}.toml"));
    let mut extra = vec![config.to_str().unwrap()];
    for set in sets {
        extra.extend(["--set", set]);
    }
    let run = tiny_run_with(dir.path(), &extra);
    let model = dir.path().join("policy.onnx");
    let exported = Command::new(RECALL).arg("export").arg(&run).arg("--onnx").arg(&model).output().unwrap();
    let said = succeeded("recall export", exported);
    assert!(said.starts_with("wrote "), "{said}");
    let trained = TrainedAgent::load(&run).unwrap();
    let cases_path = dir.path().join("cases.json");
    std::fs::write(&cases_path, cases(&trained, 300).to_string()).unwrap();
    let check =
        Command::new(support::python()).arg(repo().join("tests/check_onnx.py")).arg(&model).arg(&cases_path).output();
    let said = succeeded("tests/check_onnx.py", check.unwrap());
    assert!(said.starts_with("ok: 300 actions"), "{said}");
}

#[test]
fn an_exported_lstm_td3_actor_acts_as_recalls_in_onnxruntime() {
    exported_actor_acts_as_recalls("lstm-td3-5", &[]);
}

#[test]
fn an_exported_gru_actor_without_past_actions_or_cfe_acts_as_recalls() {
    exported_actor_acts_as_recalls("lstm-td3-5-no-cfe", &["algo.past_actions=false", "network.memory_cell=\"gru\""]);
}

#[test]
fn an_exported_actor_with_no_history_window_acts_as_recalls() {
    exported_actor_acts_as_recalls("lstm-td3-0", &[]);
}

#[test]
fn an_exported_td3_actor_acts_as_recalls() {
    exported_actor_acts_as_recalls("td3", &["network.mlp=[32,32]"]);
}

#[test]
fn a_sac_run_is_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let config = repo().join("configs/algos/sac.toml");
    let run = tiny_run_with(dir.path(), &[config.to_str().unwrap(), "--set", "network.mlp=[16]"]);
    let model = dir.path().join("policy.onnx");
    let out = Command::new(RECALL).arg("export").arg(&run).arg("--onnx").arg(&model).output().unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("SAC") && stderr.contains("TD3 family"), "{stderr}");
    assert!(!model.exists() && !dir.path().join("policy.onnx.partial").exists(), "nothing is written");
}
