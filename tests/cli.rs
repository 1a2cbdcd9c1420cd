//! The `recall` binary as a user runs it: task inspection, a task served over standard
//! input and output, config errors, and a tiny training run that writes a complete run
//! directory whose dynamics signature `recall env signature` prints too.

mod support;

use std::io::Write;
use std::path::Path;
use std::process::{Command, Output, Stdio};

use serde_json::Value;

fn recall(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_recall")).args(args).current_dir(dir).output().expect("recall runs")
}

fn stdout_lines(output: &Output) -> Vec<Value> {
    assert!(output.status.success(), "recall failed: {}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8(output.stdout.clone()).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn env_list_json_gives_every_spec() {
    let dir = tempfile::tempdir().unwrap();
    let tasks = stdout_lines(&recall(&["env", "list", "--json"], dir.path()));
    let pendulum = tasks.iter().find(|t| t["name"] == "Pendulum").expect("Pendulum is listed");
    assert_eq!(pendulum["obs_dim"], 3);
    assert_eq!(pendulum["act_dim"], 1);
    assert_eq!(pendulum["action_low"], serde_json::json!([-2.0]));
    assert_eq!(pendulum["action_high"], serde_json::json!([2.0]));
    assert_eq!(pendulum["velocity_entries"], serde_json::json!([2]));
    assert_eq!(pendulum["max_episode_steps"], 200);
    let table = recall(&["env", "list"], dir.path());
    assert!(String::from_utf8_lossy(&table.stdout).contains("Pendulum"));
}

#[test]
fn env_rollout_is_one_reproducible_json_line_per_step() {
    let dir = tempfile::tempdir().unwrap();
    let run = || stdout_lines(&recall(&["env", "rollout", "Pendulum/POMDP-RV", "--seed", "3"], dir.path()));
    let lines = run();
    assert_eq!(lines.len(), 201, "the reset line and 200 steps");
    assert_eq!(lines[0]["observation"].as_array().unwrap().len(), 2, "RV leaves cos and sin");
    assert_eq!(lines[200]["truncated"], true);
    assert!(lines[1..200].iter().all(|l| l["truncated"] == false && l["terminated"] == false));
    assert_eq!(lines, run(), "the same seed gives the same rollout");
}

#[test]
fn env_rollout_follows_an_actions_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("actions.jsonl"), "[2.0]\n[-5.0]\n\n[0.5]\n").unwrap();
    let lines =
        stdout_lines(&recall(&["env", "rollout", "Pendulum", "--seed", "1", "--actions", "actions.jsonl"], dir.path()));
    assert_eq!(lines.len(), 4, "the reset line and one line per action");
    assert_eq!(lines[2]["action"], serde_json::json!([-5.0]));
    // The reward of the first step is computed from the reset state and the torque 2.
    let o = lines[0]["observation"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect::<Vec<_>>();
    let theta = o[1].atan2(o[0]);
    let expected = -(theta * theta + 0.1 * o[2] * o[2] + 0.001 * 4.0);
    assert!((lines[1]["reward"].as_f64().unwrap() - expected).abs() < 1e-5);
    std::fs::write(dir.path().join("bad.jsonl"), "[1.0, 2.0]\n").unwrap();
    let bad = recall(&["env", "rollout", "Pendulum", "--actions", "bad.jsonl"], dir.path());
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("bad.jsonl:1"), "{}", String::from_utf8_lossy(&bad.stderr));
}

#[test]
fn env_stdio_serves_the_rollout_a_seed_and_actions_give_and_answers_bad_requests_with_errors() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("actions.jsonl"), "[0.5]\n[-1.0]\n").unwrap();
    let task = "InvertedPendulum/POMDP-FLK(0.2)";
    let rollout =
        stdout_lines(&recall(&["env", "rollout", task, "--seed", "4", "--actions", "actions.jsonl"], dir.path()));
    assert_eq!(rollout.len(), 3, "the reset and both actions");
    let requests =
        "{\"step\": [0.5]}\n{\"reset\": 4}\n{\"step\": [0.5, 1.0]}\nnot json\n{\"step\": [0.5]}\n{\"step\": [-1.0]}\n";
    let mut child = Command::new(env!("CARGO_BIN_EXE_recall"))
        .args(["env", "stdio", task])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(requests.as_bytes()).unwrap();
    let replies = stdout_lines(&child.wait_with_output().unwrap());
    assert_eq!(replies.len(), 7, "the spec, then one reply per request");
    assert_eq!(replies[0]["spec"]["name"], task);
    assert_eq!(replies[0]["spec"]["obs_dim"], 5);
    let error = |i: usize| replies[i]["error"].as_str().unwrap_or_else(|| panic!("{}", replies[i])).to_string();
    assert!(error(1).contains("line 1: step called on `InvertedPendulum` before reset"), "{}", error(1));
    assert!(error(3).contains("line 3: action has 2 entries"), "{}", error(3));
    assert!(error(4).contains("line 4: expected {\"reset\": SEED}"), "{}", error(4));
    // Refused requests change nothing: the episode is the rollout's, step for step.
    assert_eq!(replies[2]["observation"], rollout[0]["observation"]);
    for (reply, step) in replies[5..].iter().zip(&rollout[1..]) {
        for key in ["observation", "reward", "terminated", "truncated"] {
            assert_eq!(reply[key], step[key], "{key}");
        }
    }
}

#[test]
fn an_unknown_task_is_an_error_that_lists_the_known_ones() {
    let dir = tempfile::tempdir().unwrap();
    let out = recall(&["env", "rollout", "Hoper"], dir.path());
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown task `Hoper`") && err.contains("Pendulum"), "{err}");
}

#[test]
fn a_bad_config_key_is_named() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("bad.toml"), "[algo]\ngama = 0.9\n").unwrap();
    let out = recall(&["train", "bad.toml"], dir.path());
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("algo.gama"), "{}", String::from_utf8_lossy(&out.stderr));
    let out = recall(&["train", "--set", "algo.gamma=2"], dir.path());
    assert!(String::from_utf8_lossy(&out.stderr).contains("algo.gamma"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn a_config_error_is_one_line_that_names_the_file_and_gives_its_cause_once() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("bad.toml"), "[algo]\ngama = 0.9\n").unwrap();
    let cases: [&[&str]; 3] =
        [&["train", "missing.toml"], &["train", "bad.toml"], &["train", "--set", "task=Pendulum/POMDP-FLK(2)"]];
    let causes = ["missing.toml: No such file or directory", "unknown field `gama`", "p = 2 is out of range"];
    for (args, cause) in cases.into_iter().zip(causes) {
        let out = recall(args, dir.path());
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.matches(cause).count(), 1, "{args:?}: {err}");
        let cause_end = cause.split(": ").last().unwrap();
        assert_eq!(err.matches(cause_end).count(), 1, "{args:?} says why once: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    }
}

#[test]
fn a_malformed_listen_endpoint_is_refused_before_the_run_directory_is_made() {
    let dir = tempfile::tempdir().unwrap();
    let out = recall(&["train", "--listen", "7447", "--runs-dir", "runs"], dir.path());
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--listen `7447` is not a Zenoh endpoint") && !err.contains("listening on"), "{err}");
    assert!(!dir.path().join("runs").exists(), "nothing was written");
}

#[test]
fn a_tiny_training_run_writes_its_run_directory() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec!["train", "--quiet", "--run-name", "tiny"];
    args.extend(support::TINY_RUN.iter().flat_map(|set| ["--set", set]));
    let out = recall(&args, dir.path());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let run = dir.path().join("runs/tiny");
    let progress = std::fs::read_to_string(run.join("progress.txt")).unwrap();
    let rows: Vec<&str> = progress.lines().collect();
    assert_eq!(rows.len(), 3, "a header and two epochs:\n{progress}");
    assert!(rows[0].starts_with("Epoch\tAverageEpRet"));
    let config: Value = serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["exp_name"], "lstm-td3-5");
    let kernel = config["matrix_kernel"].as_str().unwrap();
    assert!(["avx512f", "fma", "scalar", std::env::consts::ARCH].contains(&kernel), "{kernel}");
    let signature = config["task_signature"].as_array().unwrap();
    assert_eq!(signature.len(), 300, "five values for each of 60 steps");
    let task = config["task"].as_str().unwrap();
    let printed = stdout_lines(&recall(&["env", "signature", task], dir.path()));
    assert_eq!(printed.len(), 1);
    assert_eq!(printed[0]["task"], task);
    assert_eq!(
        &printed[0]["task_signature"], &config["task_signature"],
        "`recall env signature` prints what a run records"
    );
    assert!(run.join("config.toml").exists() && run.join("checkpoints/latest.safetensors").exists());
}

/// Kills the child when the test ends, passed or failed.
struct Killed(std::process::Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn health_says_yes_or_no_in_its_exit_status_and_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let answer = |args: &[&str]| {
        let mut all = vec!["health"];
        all.extend_from_slice(args);
        all.extend(["--connect", &endpoint, "--timeout", "2"]);
        let output = recall(&all, dir.path());
        (output.status.code(), String::from_utf8_lossy(&output.stderr).trim().to_string())
    };
    let (code, said) = answer(&["--role", "router"]);
    assert_eq!(code, Some(1), "no router is up yet: {said}");
    assert_eq!(said, format!("error: no router at {endpoint} took a session"), "one line, no Zenoh dump");

    let _router = Killed(
        Command::new(env!("CARGO_BIN_EXE_recall"))
            .args(["router", "--listen", &endpoint])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while answer(&["--role", "router"]).0 != Some(0) {
        assert!(std::time::Instant::now() < deadline, "the router never answered");
    }
    let (code, said) = answer(&["--role", "learner", "--run", "r1"]);
    assert_eq!(code, Some(1), "{said}");
    assert_eq!(said, "error: no learner is up: nothing holds recall/r1/alive/learner/*");
    let (code, said) = answer(&["--role", "actor"]);
    assert_eq!((code, said.as_str()), (Some(1), "error: --role actor needs --run NAME"));
}

#[test]
fn a_router_open_beyond_loopback_is_refused_unless_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let output = recall(&["router", "--listen", "tcp/0.0.0.0:0"], dir.path());
    assert_eq!(output.status.code(), Some(1));
    let said = String::from_utf8_lossy(&output.stderr);
    assert!(said.contains("refusing to listen on tcp/0.0.0.0:0 without --users"), "{said}");
    assert!(said.contains("--open"), "{said}");
}

/// `recall bench scaling` runs a distributed run of real processes and reports it: here
/// one actor of two environments acting alone, for two seconds, with its figure.
#[test]
fn bench_scaling_measures_a_run_and_draws_it() {
    let dir = tempfile::tempdir().unwrap();
    let args = ["bench", "scaling", "--task", "Pendulum", "--algos", "td3", "--actors", "1", "--envs", "2"];
    let output = recall(&[&args[..], &["--seconds", "2", "--acting-only", "--plot", "scaling"]].concat(), dir.path());
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    let row = stdout.lines().find(|l| l.starts_with("| TD3 | 1 × 2 |")).unwrap_or_else(|| panic!("{stdout}"));
    let steps_per_sec: f64 = row.split('|').nth(3).unwrap().trim().parse().unwrap();
    assert!(steps_per_sec > 0.0, "{row}");
    for extension in ["png", "svg"] {
        assert!(dir.path().join(format!("scaling.{extension}")).exists(), "{extension}");
    }
}

/// docs/architecture.md's crate table names every workspace crate, and for each exactly
/// the workspace crates it depends on, as `cargo metadata` says.
#[test]
fn the_crate_table_says_what_each_crate_depends_on() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let output = Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--no-deps", "--offline"])
        .current_dir(&root)
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let metadata: Value = serde_json::from_slice(&output.stdout).unwrap();
    let mut actual = std::collections::BTreeMap::new();
    for package in metadata["packages"].as_array().unwrap() {
        let name = package["name"].as_str().unwrap();
        if !name.starts_with("recall") {
            continue;
        }
        let deps: std::collections::BTreeSet<String> = package["dependencies"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|d| d["kind"].is_null() && d["name"].as_str().unwrap().starts_with("recall"))
            .map(|d| d["name"].as_str().unwrap().to_string())
            .collect();
        actual.insert(name.to_string(), deps);
    }
    let doc = std::fs::read_to_string(root.join("docs/architecture.md")).unwrap();
    let mut documented = std::collections::BTreeMap::new();
    for line in doc.lines().filter(|l| l.starts_with("| `crates/")) {
        let cells: Vec<&str> = line.split(" | ").collect();
        let name = cells[0].trim_start_matches("| `crates/").trim_end_matches('`').to_string();
        let deps: std::collections::BTreeSet<String> = cells[cells.len() - 1]
            .split(|c: char| !(c.is_ascii_alphanumeric() || c == '-'))
            .filter(|word| word.starts_with("recall-"))
            .map(String::from)
            .collect();
        documented.insert(name, deps);
    }
    assert_eq!(documented, actual, "docs/architecture.md's crate table against cargo metadata");
}

/// docs/cli.md is every command's help as clap prints it now.
#[test]
fn docs_cli_is_what_clap_prints() {
    let dir = tempfile::tempdir().unwrap();
    let output = recall(&["cli-reference"], dir.path());
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let printed = String::from_utf8(output.stdout).unwrap();
    let doc = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/cli.md")).unwrap();
    if let Some((n, (d, p))) = doc.lines().zip(printed.lines()).enumerate().find(|(_, (d, p))| d != p) {
        panic!(
            "docs/cli.md line {}: {d:?}, clap prints {p:?}; run `cargo run --release -- cli-reference > docs/cli.md`",
            n + 1
        );
    }
    assert_eq!(doc, printed, "docs/cli.md: run `cargo run --release -- cli-reference > docs/cli.md`");
}
