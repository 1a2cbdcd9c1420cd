//! Recall's roles as separate `recall` processes talking Zenoh over loopback: a router,
//! an env server, actors, a replay server, a learner and an evaluator train Pendulum,
//! while `recall watch` and a Python client that no Recall code helps read the metrics.
//! Mid-run one actor is killed with SIGKILL, garbage is published on two topics, and the
//! env server is killed while a second one takes over. Another run kills its learner late
//! and resumes it from its checkpoint, and a third kills its replay server, which reloads its
//! snapshot and journal. The README's commands are run as written. A run on
//! a secured router shows that strangers cannot log in and that a role's user can do
//! nothing but its own part.

mod support;

use std::path::Path;
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use recall_proto::{
    Control, Keys, Metric, MetricBody, PROTOCOL_VERSION, ParamSnapshot, TransitionChunk, decode, encode,
};
use serde_json::Value;
use zenoh::Wait;

use support::processes::{
    Logs, Process, RECALL, dead_env_server_handled, field, free_port, metrics, newest, role_args, wait_for,
};

/// How many parameter versions actor `id` has reported acting with.
fn held_versions(all: &[Value], id: &str) -> usize {
    let versions: std::collections::BTreeSet<u64> = all
        .iter()
        .filter(|m| m["kind"] == "actor" && m["id"] == id)
        .filter_map(|m| m["params_version"].as_u64())
        .filter(|v| *v > 0)
        .collect();
    versions.len()
}

/// The `--set` values of a short TD3 run on Pendulum under `schedule`: [32, 32] networks,
/// `total` steps in epochs of `epoch`, 500 start steps, one test episode; then `extra`,
/// whose keys win over these.
fn quick_td3(schedule: &str, total: u64, epoch: u64, extra: &[&str]) -> Vec<String> {
    let mut sets: Vec<String> = [
        "task=\"Pendulum\"".to_string(),
        "algo.name=\"td3\"".into(),
        "network.mlp=[32, 32]".into(),
        format!("train.schedule=\"{schedule}\""),
        format!("train.total_steps={total}"),
        "train.start_steps=500".into(),
        "train.update_after=500".into(),
        format!("train.steps_per_epoch={epoch}"),
        "train.test_episodes=1".into(),
    ]
    .into();
    sets.extend(extra.iter().map(|s| s.to_string()));
    sets
}

#[test]
fn separate_processes_train_and_survive_a_killed_actor_and_garbage() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let run = "distributed";
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let connect: Vec<String> = ["--mode", "client", "--connect", &endpoint].map(String::from).into();
    let sets = [
        "task=\"Pendulum\"",
        "algo.history_length=2",
        "network.memory_pre=[16]",
        "network.memory_size=16",
        "network.current=[16]",
        "network.integrate=[16]",
        "network.mlp=[32, 32]",
        "train.schedule=\"async\"",
        // Long enough that the kill below lands while transitions are still stored.
        "train.total_steps=100000",
        "train.start_steps=1000",
        "train.update_after=500",
        "train.steps_per_epoch=20000",
        "train.test_episodes=2",
        "replay.samples_per_insert=0.04",
        "replay.rate_tolerance=100",
        "node.actors=2",
        "node.params_every=20",
        // Every step reaches the replay server at once, so a killed actor's episode
        // always has stored steps to mark truncated.
        "node.chunk_size=1",
    ];
    let role = |name: &str, extra: &[&str]| role_args(name, run, &endpoint, &sets, extra);
    let router = Process::recall(dir, "router", &["router".into(), "--listen".into(), endpoint.clone()]);
    std::thread::sleep(Duration::from_millis(500));
    let watch_args: Vec<String> =
        ["watch", "--run", run, "--json"].iter().map(|s| s.to_string()).chain(connect.clone()).collect();
    let watch = Process::recall(dir, "watch", &watch_args);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/watch_metrics.py");
    let python = support::python();
    let python_client = Process::start(
        dir,
        "python",
        python.to_str().unwrap(),
        &[script.display().to_string(), endpoint.clone(), run.into(), "240".into()],
    );
    let runs = dir.join("runs").display().to_string();
    let mut env = Process::recall(dir, "env", &role("env serve", &["--id", "env0", "--instances", "2"]));
    let mut replay = Process::recall(dir, "replay", &role("replay", &[]));
    let mut learner = Process::recall(dir, "learner", &role("learner", &["--runs-dir", &runs]));
    let mut evaluator = Process::recall(dir, "evaluator", &role("evaluator", &[]));
    let mut actor0 = Process::recall(dir, "actor0", &role("actor", &["--index", "0"]));
    let mut actor1 = Process::recall(dir, "actor1", &role("actor", &["--index", "1"]));
    let mut everyone: Vec<Logs> =
        [&router, &env, &replay, &learner, &evaluator, &actor0, &actor1, &watch].map(Process::logs).into();

    wait_for("both actors act with parameters from the learner", Duration::from_secs(90), &everyone, || {
        let all = metrics(&watch);
        ["actor0", "actor1"].iter().all(|id| held_versions(&all, id) >= 2)
    });

    // SIGKILL: no goodbye, only the liveliness token times out with the connection.
    actor1.child.kill().unwrap();
    actor1.child.wait().unwrap();
    let killed_at = metrics(&watch).len();
    wait_for("the env server frees the killed actor's instance", Duration::from_secs(30), &everyone, || {
        metrics(&watch)[killed_at..].iter().any(|m| m["kind"] == "env" && m["claimed"] == 1)
    });
    let mut actor2 = Process::recall(dir, "actor2", &role("actor", &["--index", "2"]));
    everyone.push(actor2.logs());
    wait_for("a new actor takes the freed instance and acts", Duration::from_secs(30), &everyone, || {
        let all = metrics(&watch);
        field(newest(&all, "actor", "actor2"), "steps") > 0
            && newest(&all, "env", "env0").is_some_and(|m| m["claimed"] == 2)
    });
    // A kill between two episodes (after one's last step, before the next one's first:
    // about one chance in 100 here) leaves nothing to cut, and the replay server says so.
    wait_for(
        "the replay server stores the killed actor's episode as truncated",
        Duration::from_secs(30),
        &everyone,
        || {
            field(newest(&metrics(&watch), "replay", "replay0"), "cut_short") >= 1
                || logged_line(&replay, &["actor gone between episodes", "\"actor1\""]).is_some()
        },
    );

    // Garbage and a message from a future protocol version on two topics.
    let session = zenoh::open(zenoh::Config::from_json5(&format!(
        "{{ mode: 'client', connect: {{ endpoints: ['{endpoint}'] }}, scouting: {{ multicast: {{ enabled: false }} }} }}"
    )).unwrap())
    .wait()
    .unwrap();
    let keys = Keys::new(run).unwrap();
    let mut future = b"RC".to_vec();
    future.extend_from_slice(&(PROTOCOL_VERSION + 1).to_le_bytes());
    future.extend_from_slice(&[5, 0, 0, 0]);
    for key in [keys.replay_insert(), keys.params()] {
        session.put(&key, b"not a recall message".to_vec()).wait().unwrap();
        session.put(&key, future.clone()).wait().unwrap();
    }
    let updates_then = field(newest(&metrics(&watch), "learner", "learner0"), "updates");
    wait_for("the rejections are counted and training goes on", Duration::from_secs(60), &everyone, || {
        let all = metrics(&watch);
        field(newest(&all, "replay", "replay0"), "rejected") >= 2
            && field(newest(&all, "actor", "actor0"), "rejected") >= 2
            && field(newest(&all, "learner", "learner0"), "updates") > updates_then + 50
    });
    session.close().wait().unwrap();

    // The env server dies: its actors time out, cut their episodes short (truncated, not
    // terminal) and claim elsewhere; a second server has one instance for one of them.
    // Only one cut is certain: an actor whose instance dies on an episode's first step has
    // stored nothing to cut (about one chance in 200 per actor, Pendulum's episode length).
    let mut env1 = Process::recall(dir, "env1", &role("env serve", &["--id", "env1", "--instances", "1"]));
    everyone.push(env1.logs());
    let cut_before = field(newest(&metrics(&watch), "replay", "replay0"), "cut_short");
    env.child.kill().unwrap();
    env.child.wait().unwrap();
    wait_for("an actor of the dead env server acts on the other one", Duration::from_secs(60), &everyone, || {
        dead_env_server_handled(&metrics(&watch), ["actor0", "actor2"], "env1", cut_before)
    });

    learner.finishes(Duration::from_secs(400));
    for process in [&mut env1, &mut replay, &mut evaluator, &mut actor0, &mut actor2] {
        process.finishes(Duration::from_secs(30));
    }
    let all = metrics(&watch);
    let tests: Vec<&Value> = all.iter().filter(|m| m["kind"] == "test").collect();
    assert_eq!(tests.len(), 5, "one test per epoch of 20000 steps in 100000");
    assert!(tests.iter().all(|t| t["returns"].as_array().unwrap().len() == 2));
    let progress = std::fs::read_to_string(dir.join("runs").join(run).join("progress.txt")).unwrap();
    assert_eq!(progress.lines().count(), 1 + 5, "a header and one row per epoch:\n{progress}");

    let mut python_client = python_client;
    python_client.finishes(Duration::from_secs(60));
    let seen: Value = serde_json::from_str(std::fs::read_to_string(&python_client.stdout).unwrap().trim()).unwrap();
    for kind in ["episode", "learner", "replay", "test", "finished"] {
        assert!(seen["kinds"][kind].as_u64().unwrap_or(0) > 0, "Python saw no `{kind}` metric: {seen}");
    }
    assert!(seen["last_test_return"].is_number(), "{seen}");
}

/// Sends `signal` (`STOP`, `CONT`) to a child process.
fn signal(process: &Process, signal: &str) {
    let status = Command::new("kill").arg(format!("-{signal}")).arg(process.child.id().to_string()).status();
    assert!(status.is_ok_and(|s| s.success()), "kill -{signal} {} failed", process.name);
}

/// The first line of `process`'s log that contains every one of `parts`.
fn logged_line(process: &Process, parts: &[&str]) -> Option<String> {
    let log = std::fs::read_to_string(&process.stderr).ok()?;
    log.lines().find(|l| parts.iter().all(|part| l.contains(part))).map(str::to_string)
}

/// The number after `key=` in the first line of `process`'s log that contains `line`.
fn logged_number(process: &Process, line: &str, key: &str) -> Option<u64> {
    let line = logged_line(process, &[line])?;
    let rest = line.split(&format!("{key}=")).nth(1)?;
    rest.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
}

/// The learner is killed once 80% of the budget is stored, a whole epoch after its last
/// checkpoint, and restarted with the same command (it resumes by itself). The batches it drew after that checkpoint
/// (about 600) are far more than the 50 the rate limiter lets a learner run ahead, so the
/// resumed learner must be owed them again: it finishes every update the budget owes and
/// the last epoch is tested. (When the replay server counted the batches it had handed
/// out, the resumed learner ended about 600 updates short and the run waited forever.)
/// The actor is paused from the kill until the resumed learner is up, so the last epoch
/// cannot end before the new learner's recorder listens for it.
#[test]
fn a_restarted_learner_resumes_from_its_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let run = "restart";
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let sets = quick_td3(
        "async",
        30_000,
        6_000,
        &[
            // Checkpoints at the end of epoch 3 (18 000 steps) only, before the finish.
            "train.checkpoint_every=3",
            "replay.samples_per_insert=0.1",
            "replay.rate_tolerance=50",
            // The paused actor's pending step must not time out.
            "node.env_timeout_ms=20000",
        ],
    );
    let sets: Vec<&str> = sets.iter().map(String::as_str).collect();
    let owed = (30000 - 500) / 10;
    let role = |name: &str, extra: &[&str]| role_args(name, run, &endpoint, &sets, extra);
    let runs = dir.join("runs");
    let runs_arg = runs.display().to_string();
    let _router = Process::recall(dir, "router", &["router".into(), "--listen".into(), endpoint.clone()]);
    std::thread::sleep(Duration::from_millis(500));
    let watch_args: Vec<String> =
        ["watch", "--run", run, "--json", "--mode", "client", "--connect", &endpoint].map(String::from).into();
    let watch = Process::recall(dir, "watch", &watch_args);
    // The epoch markers, as soon as the replay server publishes them.
    let session = zenoh::open(zenoh::Config::from_json5(&format!(
        "{{ mode: 'client', connect: {{ endpoints: ['{endpoint}'] }}, scouting: {{ multicast: {{ enabled: false }} }} }}"
    )).unwrap())
    .wait()
    .unwrap();
    let (ended, epochs) = std::sync::mpsc::channel();
    let _markers = session
        .declare_subscriber(Keys::new(run).unwrap().metrics("replay", "*"))
        .callback(move |sample| {
            if let Ok(Metric { body: MetricBody::Epoch { epoch, .. }, .. }) =
                Metric::from_json(&sample.payload().to_bytes())
            {
                let _ = ended.send(epoch);
            }
        })
        .wait()
        .unwrap();
    let mut env = Process::recall(dir, "env", &role("env serve", &[]));
    let mut replay = Process::recall(dir, "replay", &role("replay", &[]));
    let mut evaluator = Process::recall(dir, "evaluator", &role("evaluator", &[]));
    let mut actor = Process::recall(dir, "actor0", &role("actor", &[]));
    let mut learner = Process::recall(dir, "learner", &role("learner", &["--runs-dir", &runs_arg]));
    let mut everyone: Vec<Logs> = [&env, &replay, &evaluator, &actor, &learner, &watch].map(Process::logs).into();

    let deadline = Instant::now() + Duration::from_secs(120);
    while epochs.recv_timeout(deadline.saturating_duration_since(Instant::now())) != Ok(4) {
        assert!(
            Instant::now() < deadline,
            "epoch 4 did not end:\n{}",
            everyone.iter().map(Logs::tail).collect::<String>()
        );
    }
    signal(&actor, "STOP");
    learner.child.kill().unwrap();
    learner.child.wait().unwrap();
    let drawn_before = field(newest(&metrics(&watch), "learner", "learner0"), "updates");
    let killed_at = metrics(&watch).len();
    let mut learner = Process::recall(dir, "learner2", &role("learner", &["--runs-dir", &runs_arg]));
    everyone.push(learner.logs());
    let mut resumed = 0;
    wait_for("the restarted learner loads the checkpoint and reports", Duration::from_secs(60), &everyone, || {
        resumed = logged_number(&learner, "resumed from a checkpoint", "batches").unwrap_or(0);
        resumed > 0 && metrics(&watch)[killed_at..].iter().any(|m| m["kind"] == "learner")
    });
    assert!(epochs.try_iter().all(|epoch| epoch < 5), "the last epoch ended before the learner was back");
    signal(&actor, "CONT");
    assert!(
        drawn_before > resumed + 50,
        "the killed learner had drawn {drawn_before} batches, its checkpoint holds {resumed}: \
         more than the rate tolerance must be lost for this test to mean anything"
    );
    learner.finishes(Duration::from_secs(60));
    for process in [&mut env, &mut replay, &mut evaluator, &mut actor] {
        process.finishes(Duration::from_secs(30));
    }
    let all = metrics(&watch);
    let last_test = all.iter().rev().find(|m| m["kind"] == "test").expect("the last epoch was tested");
    assert_eq!((last_test["epoch"].as_u64(), last_test["last"].as_bool()), (Some(5), Some(true)));
    assert!(field(Some(last_test), "updates") >= owed, "the last test had {last_test}; the budget owes {owed}");
    let progress = std::fs::read_to_string(runs.join(run).join("progress.txt")).unwrap();
    let last = progress.lines().last().unwrap();
    let steps_column = progress.lines().next().unwrap().split('\t').position(|c| c == "TotalEnvInteracts").unwrap();
    assert_eq!(last.split('\t').nth(steps_column).unwrap().parse::<f64>().unwrap(), 30000.0, "{progress}");
    session.close().wait().unwrap();
}

/// Every metric of `run` published from now on, as JSON, kept by a subscriber of the test.
fn collect_metrics(session: &zenoh::Session, run: &str) -> (zenoh::pubsub::Subscriber<()>, Arc<Mutex<Vec<Value>>>) {
    let all = Arc::new(Mutex::new(Vec::new()));
    let sink = all.clone();
    let subscriber = session
        .declare_subscriber(Keys::new(run).unwrap().all_metrics())
        .callback(move |sample| {
            if let Ok(value) = serde_json::from_slice::<Value>(&sample.payload().to_bytes()) {
                sink.lock().unwrap().push(value);
            }
        })
        .wait()
        .unwrap();
    (subscriber, all)
}

/// The replay server is killed with SIGKILL in the middle of an async run with two actors,
/// while it writes a snapshot, and restarted with the same command a few seconds later. It reloads its last snapshot and
/// replays its journal; the actors send again what it had not acknowledged (and what they
/// sent while it was down). Once the run is over, every transition an actor sent was stored
/// once or refused as beyond the budget, and the budget was stored exactly.
#[test]
fn a_killed_replay_server_reloads_its_snapshot_and_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let run = "replay-kill";
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let total = 30_000;
    let sets = quick_td3(
        "async",
        total,
        6_000,
        &[
            "replay.samples_per_insert=0.05",
            "replay.rate_tolerance=50",
            "replay.snapshot_every_secs=0",
            "replay.snapshot_every_inserts=0",
        ],
    );
    let sets: Vec<&str> = sets.iter().map(String::as_str).collect();
    let role = |name: &str, extra: &[&str]| role_args(name, run, &endpoint, &sets, extra);
    let data = dir.join("replay-data");
    let data_arg = data.display().to_string();
    let runs_arg = dir.join("runs").display().to_string();
    let _router = Process::recall(dir, "router", &["router".into(), "--listen".into(), endpoint.clone()]);
    std::thread::sleep(Duration::from_millis(500));
    let session = client(&endpoint, None).unwrap();
    let (_subscriber, all) = collect_metrics(&session, run);
    let replay_args = role("replay", &["--data", &data_arg]);
    let mut replay = Process::recall(dir, "replay", &replay_args);
    let mut env = Process::recall(dir, "env", &role("env serve", &["--id", "env0", "--instances", "2"]));
    let mut evaluator = Process::recall(dir, "evaluator", &role("evaluator", &[]));
    let mut learner = Process::recall(dir, "learner", &role("learner", &["--runs-dir", &runs_arg]));
    let mut actors: Vec<Process> = (0..2)
        .map(|i| Process::recall(dir, &format!("actor{i}"), &role("actor", &["--index", &i.to_string()])))
        .collect();
    let mut everyone: Vec<Logs> = [&replay, &env, &evaluator, &learner].map(Process::logs).into();
    everyone.extend(actors.iter().map(Process::logs));
    let replay_metric = |field_name: &str| field(newest(&all.lock().unwrap(), "replay", "replay0"), field_name);

    // Snapshots only when asked for, as an operator asks.
    for (asked, stored) in [(1, 3_000), (2, 6_000)] {
        wait_for(&format!("{stored} steps are stored"), Duration::from_secs(90), &everyone, || {
            replay_metric("inserted") >= stored
        });
        let mut snapshot =
            Process::recall(dir, "snapshot", &["snapshot", "--run", run, "--connect", &endpoint].map(String::from));
        snapshot.finishes(Duration::from_secs(30));
        wait_for(&format!("snapshot {asked} is written"), Duration::from_secs(30), &everyone, || {
            replay_metric("snapshots") >= asked
        });
    }
    // A third snapshot, and the kill while it is being written: as soon as its temporary
    // file is there.
    let temporary = data.join("snapshot.bin.tmp");
    let mut killed_while_writing = false;
    for _ in 0..20 {
        let _snapshot =
            Process::recall(dir, "snapshot", &["snapshot", "--run", run, "--connect", &endpoint].map(String::from));
        let asked = Instant::now();
        while asked.elapsed() < Duration::from_secs(2) && !temporary.exists() {
            std::thread::sleep(Duration::from_micros(200));
        }
        if temporary.exists() {
            replay.child.kill().unwrap();
            killed_while_writing = true;
            break;
        }
    }
    assert!(killed_while_writing, "no snapshot was caught being written:\n{}", replay.log());
    replay.child.wait().unwrap();
    let stored_before = replay_metric("inserted");
    std::thread::sleep(Duration::from_secs(3));
    let killed_at = all.lock().unwrap().len();
    let mut replay = Process::recall(dir, "replay2", &replay_args);
    everyone.push(replay.logs());
    wait_for("the restarted replay server reports", Duration::from_secs(30), &everyone, || {
        all.lock().unwrap()[killed_at..].iter().any(|m| m["kind"] == "replay")
    });
    let reloaded = all.lock().unwrap()[killed_at..].iter().find(|m| m["kind"] == "replay").cloned().unwrap();
    assert!(field(Some(&reloaded), "inserted") >= stored_before, "{reloaded} after {stored_before} stored");
    assert!(logged_line(&replay, &["loaded the replay snapshot"]).is_some(), "{}", replay.log());
    assert!(logged_line(&replay, &["replaying the journal"]).is_some(), "{}", replay.log());

    learner.finishes(Duration::from_secs(180));
    for process in [&mut replay, &mut env, &mut evaluator].into_iter().chain(actors.iter_mut()) {
        process.finishes(Duration::from_secs(30));
    }
    let all = all.lock().unwrap();
    let last_replay = newest(&all, "replay", "replay0");
    let (inserted, over_budget) = (field(last_replay, "inserted"), field(last_replay, "over_budget"));
    assert_eq!(inserted, total, "the run stops at its step budget: {last_replay:?}");
    assert_eq!(field(last_replay, "gaps"), 0, "no chunk was dropped unacknowledged");
    let mut sent = 0;
    for id in ["actor0", "actor1"] {
        let actor = newest(&all, "actor", id);
        assert_eq!((field(actor, "unacked"), field(actor, "dropped_unacked")), (0, 0), "{actor:?}");
        assert!(field(actor, "resent") > 0, "{id} sent again what the killed server had not acknowledged");
        sent += field(actor, "sent");
    }
    assert_eq!(sent, inserted + over_budget, "every transition sent was stored once or was beyond the budget");
    let stored: u64 =
        last_replay.unwrap()["stored_by_actor"].as_object().unwrap().values().filter_map(Value::as_u64).sum();
    assert_eq!(stored, total);
    session.close().wait().unwrap();
}

/// An async run of 3 actors at `samples_per_insert`, returning every metric and progress.txt.
fn held_run(dir: &Path, run: &str, samples_per_insert: &str) -> (Vec<Value>, String) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let ratio = format!("replay.samples_per_insert={samples_per_insert}");
    let sets = quick_td3("async", 6_000, 1_000, &[&ratio, "replay.rate_tolerance=100"]);
    let sets: Vec<&str> = sets.iter().map(String::as_str).collect();
    let role = |name: &str, extra: &[&str]| role_args(name, run, &endpoint, &sets, extra);
    let runs_arg = dir.join("runs").display().to_string();
    let _router =
        Process::recall(dir, &format!("{run}-router"), &["router".into(), "--listen".into(), endpoint.clone()]);
    std::thread::sleep(Duration::from_millis(500));
    let session = client(&endpoint, None).unwrap();
    let (_subscriber, all) = collect_metrics(&session, run);
    let mut roles = vec![
        Process::recall(dir, &format!("{run}-env"), &role("env serve", &["--instances", "3"])),
        Process::recall(dir, &format!("{run}-replay"), &role("replay", &[])),
        Process::recall(dir, &format!("{run}-evaluator"), &role("evaluator", &[])),
    ];
    roles.extend((0..3).map(|i| Process::recall(dir, &format!("{run}-actor{i}"), &role("actor", &[]))));
    let mut learner = Process::recall(dir, &format!("{run}-learner"), &role("learner", &["--runs-dir", &runs_arg]));
    learner.finishes(Duration::from_secs(240));
    for process in &mut roles {
        process.finishes(Duration::from_secs(30));
    }
    session.close().wait().unwrap();
    let progress = std::fs::read_to_string(dir.join("runs").join(run).join("progress.txt")).unwrap();
    let all = all.lock().unwrap().clone();
    (all, progress)
}

/// Three actors that could each outrun the learner are held to the configured ratio: at the
/// end of every epoch the learner has drawn what the epoch's steps owe, within the rate
/// tolerance (and one chunk), each epoch is tested with parameters within the tolerance of
/// that, and nothing acts once the budget is stored.
#[test]
fn three_fast_actors_are_held_to_the_ratio() {
    let dir = tempfile::tempdir().unwrap();
    for (run, ratio) in [("held-1", 1.0), ("held-quarter", 0.25)] {
        let (all, progress) = held_run(dir.path(), run, &ratio.to_string());
        let (tolerance, chunk, update_after) = (100.0, 50.0, 500.0);
        let epochs: Vec<&Value> = all.iter().filter(|m| m["kind"] == "epoch").collect();
        assert_eq!(epochs.len(), 6, "{run}: one end per epoch");
        for epoch in &epochs {
            let steps = epoch["env_steps"].as_f64().unwrap();
            let drawn = epoch["samples_per_insert"].as_f64().unwrap() * (steps - update_after);
            let owed = ratio * (steps - update_after);
            assert!(
                (drawn - owed).abs() <= tolerance + ratio * chunk + 1.0,
                "{run}: at {steps} steps the learner had drawn {drawn:.0}, the ratio owes {owed:.0}"
            );
        }
        let header: Vec<&str> = progress.lines().next().unwrap().split('\t').collect();
        let column = |name: &str| header.iter().position(|c| *c == name).unwrap();
        for row in progress.lines().skip(1) {
            let cells: Vec<f64> = row.split('\t').map(|c| c.parse().unwrap_or(f64::NAN)).collect();
            let (steps, updates) = (cells[column("TotalEnvInteracts")], cells[column("Updates")]);
            let owed = (ratio * (steps - update_after)).floor();
            assert!(
                updates >= owed - tolerance,
                "{run}: epoch at {steps} steps tested with {updates} updates, owed {owed}"
            );
        }
        // Beyond the budget come at most, per actor, the chunk it was acting on when it
        // heard, and one held back from before.
        let replay = all.iter().rev().find(|m| m["kind"] == "replay").unwrap();
        assert!(
            replay["over_budget"].as_f64().unwrap() <= 3.0 * 2.0 * chunk,
            "{run}: the actors stop within a chunk of the budget: {replay}"
        );
        if ratio == 1.0 {
            // Three actors outrun a learner that must do an update per step.
            assert!(
                all.iter().any(|m| m["kind"] == "replay" && m["held"].as_u64() > Some(0)),
                "{run}: no actor was held"
            );
        }
    }
}

/// One stored step as the test compares it: the episode, then every float
/// (`o, a, r, o'`) and the flags.
type StepFloats = (u64, Vec<f32>, bool, bool);

/// The first `steps` transitions each of `lanes` sends in a run of LSTM-TD3 on a flickering
/// Pendulum whose learner never updates (one fixed policy, no start steps), with an actor
/// process for each entry of `actors` (its extra arguments).
fn first_transitions(
    dir: &Path,
    run: &str,
    actors: &[&[&str]],
    lanes: &[String],
    steps: usize,
) -> Vec<Vec<StepFloats>> {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let sets = [
        "task=\"Pendulum/POMDP-FLK(0.2)\"",
        "algo.name=\"lstm-td3\"",
        "train.schedule=\"async\"",
        "train.start_steps=0",
        "train.update_after=1000000",
        "train.total_steps=2000000",
    ];
    let role = |name: &str, extra: &[&str]| role_args(name, run, &endpoint, &sets, extra);
    let _router =
        Process::recall(dir, &format!("{run}-router"), &["router".into(), "--listen".into(), endpoint.clone()]);
    std::thread::sleep(Duration::from_millis(500));
    let session = client(&endpoint, None).unwrap();
    let chunks = Arc::new(Mutex::new(Vec::new()));
    let sink = chunks.clone();
    let _inserts = session
        .declare_subscriber(Keys::new(run).unwrap().replay_insert())
        .callback(move |sample| {
            let chunk: TransitionChunk = decode(&sample.payload().to_bytes()).unwrap();
            sink.lock().unwrap().push(chunk);
        })
        .wait()
        .unwrap();
    let mut processes = vec![
        Process::recall(dir, &format!("{run}-env"), &role("env serve", &["--instances", "4"])),
        Process::recall(dir, &format!("{run}-replay"), &role("replay", &[])),
        Process::recall(dir, &format!("{run}-learner"), &role("learner", &[])),
    ];
    for (i, extra) in actors.iter().enumerate() {
        processes.push(Process::recall(dir, &format!("{run}-actor{i}"), &role("actor", extra)));
    }
    let logs: Vec<Logs> = processes.iter().map(Process::logs).collect();
    let by_lane = || {
        let mut chunks = chunks.lock().unwrap().clone();
        chunks.sort_by_key(|c| (c.actor.clone(), c.seq));
        chunks.dedup_by_key(|c| (c.actor.clone(), c.seq));
        lanes
            .iter()
            .map(|lane| {
                let mut bits = Vec::new();
                for c in chunks.iter().filter(|c| &c.actor == lane) {
                    let (o, a) = (c.obs_dim as usize, c.act_dim as usize);
                    for t in 0..c.reward.len() {
                        let floats = c.obs[t * o..][..o]
                            .iter()
                            .chain(&c.act[t * a..][..a])
                            .chain([&c.reward[t]])
                            .chain(&c.next_obs[t * o..][..o]);
                        bits.push((c.episode, floats.copied().collect(), c.terminated[t], c.truncated[t]));
                    }
                }
                bits.truncate(steps);
                bits
            })
            .collect::<Vec<_>>()
    };
    wait_for("every lane's first transitions", Duration::from_secs(120), &logs, || {
        by_lane().iter().all(|bits| bits.len() == steps)
    });
    let transitions = by_lane();
    session.close().wait().unwrap();
    transitions
}

/// An actor driving four instances with one batched forward pass sends, lane for lane, the
/// transitions four one-instance actors send (same seeds, the same fixed parameters):
/// batching changes speed, not behaviour. Up to rounding: a batch's matrix products sum in
/// another order than a single row's, so actions differ in their last bits, and the
/// trajectories they lead to by little more.
#[test]
fn an_actor_of_four_envs_sends_what_four_actors_of_one_send() {
    let dir = tempfile::tempdir().unwrap();
    let steps = 260; // past the end of each lane's first 200-step episode
    let batched_lanes: Vec<String> = (0..4).map(|i| format!("actor0.{i}")).collect();
    let batched = first_transitions(dir.path(), "lanes", &[&["--index", "0", "--envs", "4"]], &batched_lanes, steps);
    let single_lanes: Vec<String> = (0..4).map(|i| format!("actor{i}")).collect();
    let indices: Vec<String> = (0..4).map(|i| i.to_string()).collect();
    let actors: Vec<[&str; 2]> = indices.iter().map(|i| ["--index", i.as_str()]).collect();
    let actors: Vec<&[&str]> = actors.iter().map(|a| a.as_slice()).collect();
    let single = first_transitions(dir.path(), "singles", &actors, &single_lanes, steps);
    let mut worst = 0.0f32;
    for (lane, (b, s)) in batched.iter().zip(&single).enumerate() {
        assert_eq!(b.iter().map(|t| t.0).max(), Some(1), "lane {lane} started a second episode");
        for (t, (b, s)) in b.iter().zip(s).enumerate() {
            let differs = b.1.iter().zip(&s.1).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
            worst = worst.max(differs);
            assert!(
                (b.0, b.2, b.3) == (s.0, s.2, s.3) && differs <= 1e-4,
                "lane {lane}, step {t}: the batched actor sent {b:?}, actor{lane} {s:?}"
            );
        }
    }
    println!("largest difference between a lane's and its one-instance actor's floats: {worst:e}");
    let first_actions = |lane: &[StepFloats]| lane[0].1[3];
    assert_ne!(first_actions(&batched[0]), first_actions(&batched[1]), "lanes have their own random streams");
}

/// `recall bench fleet` with 64 simulated actors, each its own session through a real
/// router to a real replay server: every claim is served, and the bench itself fails
/// unless every transition each one sent was stored exactly once.
#[test]
fn a_fleet_of_64_simulated_actors_has_every_transition_stored_once() {
    let output = Command::new(RECALL)
        .args(["bench", "fleet", "--actors", "64", "--rate", "50", "--seconds", "3"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.lines().any(|l| l.starts_with("| 64 at 50 steps/s | 64 of 64,")), "{stdout}");
}

/// A router passes on no message larger than the size limit of its key (docs/security.md),
/// in order with the others: a huge step command never reaches the env server listening
/// there, while transitions are bounded by the codec alone.
#[test]
fn a_router_drops_messages_past_the_size_limit_of_their_key() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _router = Process::recall(dir.path(), "router", &["router".into(), "--listen".into(), endpoint.clone()]);
    std::thread::sleep(Duration::from_millis(500));
    let listener = client(&endpoint, None).unwrap();
    let received = Arc::new(Mutex::new(Vec::new()));
    let sink = received.clone();
    let _subscriber = listener
        .declare_subscriber("recall/r1/**")
        .callback(move |sample| sink.lock().unwrap().push((sample.key_expr().to_string(), sample.payload().len())))
        .wait()
        .unwrap();
    let sender = client(&endpoint, None).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let sent = [
        ("recall/r1/env/e0/action", 1_000),
        ("recall/r1/env/e0/action", 100_000),
        ("recall/r1/control", 10_000),
        ("recall/r1/replay/insert", 100_000),
        ("recall/r1/env/e0/action", 2_000),
    ];
    for (key, size) in sent {
        sender.put(key, vec![7u8; size]).wait().unwrap();
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    while received.lock().unwrap().len() < 3 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(300));
    let received = received.lock().unwrap().clone();
    let expected =
        [("recall/r1/env/e0/action", 1_000), ("recall/r1/replay/insert", 100_000), ("recall/r1/env/e0/action", 2_000)];
    let expected: Vec<(String, usize)> = expected.iter().map(|(k, n)| (k.to_string(), *n)).collect();
    assert_eq!(received, expected, "a 100 kB step command and a 10 kB control message are dropped");
    sender.close().wait().unwrap();
    listener.close().wait().unwrap();
}

/// The rows of a `progress.txt` without its last column (`Time`).
fn rows_without_time(progress: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(progress).unwrap_or_default();
    text.lines().map(|line| line.rsplit_once('\t').map_or(line, |(rest, _)| rest).to_string()).collect()
}

/// Under the sync schedule a learner stopped (SIGTERM) in the middle of a run and started
/// again writes the progress rows of a run that was never stopped, bit for bit: the
/// checkpoint holds its whole state, and the replay server draws the batches the stopped
/// learner had prefetched again from the same random numbers and the same transitions.
#[test]
fn a_sync_learner_stopped_and_resumed_writes_the_rows_of_one_never_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let run = "sync-restart";
    let sets = quick_td3(
        "sync",
        6_000,
        1_000,
        &[
            "train.start_steps=300",
            "train.update_after=300",
            "train.update_every=50",
            "train.max_episode_steps=200",
            "train.test_episodes=2",
        ],
    );
    let sets: Vec<&str> = sets.iter().map(String::as_str).collect();
    let mut train_args: Vec<String> =
        ["train", "--quiet", "--run-name", run, "--runs-dir", "reference"].map(String::from).into();
    for set in &sets {
        train_args.extend(["--set".into(), set.to_string()]);
    }
    let mut reference = Process::recall(dir, "reference", &train_args);

    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let role = |name: &str, extra: &[&str]| role_args(name, run, &endpoint, &sets, extra);
    let runs_arg = dir.join("runs").display().to_string();
    let _router = Process::recall(dir, "router", &["router".into(), "--listen".into(), endpoint.clone()]);
    std::thread::sleep(Duration::from_millis(500));
    let mut env = Process::recall(dir, "env", &role("env serve", &["--id", "env0"]));
    let mut replay = Process::recall(dir, "replay", &role("replay", &[]));
    let mut evaluator = Process::recall(dir, "evaluator", &role("evaluator", &[]));
    let mut actor = Process::recall(dir, "actor0", &role("actor", &["--index", "0"]));
    let mut learner = Process::recall(dir, "learner", &role("learner", &["--runs-dir", &runs_arg]));
    let mut everyone: Vec<Logs> = [&env, &replay, &evaluator, &actor, &learner].map(Process::logs).into();
    let progress = dir.join("runs").join(run).join("progress.txt");
    wait_for("two epochs are written", Duration::from_secs(120), &everyone, || rows_without_time(&progress).len() > 2);
    signal(&learner, "TERM");
    learner.finishes(Duration::from_secs(30));
    let mut learner = Process::recall(dir, "learner2", &role("learner", &["--runs-dir", &runs_arg]));
    everyone.push(learner.logs());
    learner.finishes(Duration::from_secs(180));
    for process in [&mut env, &mut replay, &mut evaluator, &mut actor] {
        process.finishes(Duration::from_secs(30));
    }
    assert!(logged_line(&learner, &["resumed from a checkpoint"]).is_some(), "{}", learner.log());
    reference.finishes(Duration::from_secs(180));
    let expected = rows_without_time(&dir.join("reference").join(run).join("progress.txt"));
    assert_eq!(expected.len(), 7, "a header and six epochs");
    let found = rows_without_time(&progress);
    let header: Vec<&str> = expected[0].split('\t').collect();
    let differences: Vec<String> = (1..expected.len())
        .flat_map(|row| {
            let (want, got) = (expected[row].split('\t'), found.get(row).map_or("", String::as_str).split('\t'));
            want.zip(got.chain(std::iter::repeat("missing")))
                .zip(&header)
                .filter(|((w, g), _)| w != g)
                .map(|((w, g), name)| format!("row {row} {name}: {g}, never stopped {w}"))
                .collect::<Vec<_>>()
        })
        .collect();
    assert!(differences.is_empty() && found.len() == expected.len(), "{}", differences.join("\n"));
}

#[test]
fn all_in_one_listens_for_outside_watchers() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut train = Process::recall(
        dir,
        "train",
        &[
            "train",
            "--quiet",
            "--listen",
            &endpoint,
            "--run-name",
            "watched",
            "--runs-dir",
            &dir.join("runs").display().to_string(),
            "--set",
            "train.total_steps=3000",
            "--set",
            "train.start_steps=1000",
            "--set",
            "train.steps_per_epoch=1000",
            "--set",
            "train.test_episodes=1",
            "--set",
            "algo.history_length=1",
            "--set",
            "network.mlp=[32, 32]",
            "--set",
            "network.integrate=[16]",
            "--set",
            "network.current=[16]",
            "--set",
            "network.memory_pre=[16]",
            "--set",
            "network.memory_size=16",
        ]
        .map(String::from),
    );
    std::thread::sleep(Duration::from_secs(1));
    let mut watch = Process::recall(
        dir,
        "watch",
        &["watch", "--run", "watched", "--mode", "client", "--connect", &endpoint].map(String::from),
    );
    // A watcher may only watch: its stop and its forged snapshot reach no role.
    let outsider = client(&endpoint, None).unwrap();
    let keys = Keys::new("watched").unwrap();
    outsider.put(keys.control(), encode(&Control::Stop { reason: "a watcher says stop".into() })).wait().unwrap();
    let forged = ParamSnapshot { version: u64::MAX, updates: 0, safetensors: Vec::new() };
    outsider.put(keys.params(), encode(&forged)).wait().unwrap();
    train.finishes(Duration::from_secs(180));
    watch.finishes(Duration::from_secs(20));
    let printed = std::fs::read_to_string(&watch.stdout).unwrap();
    assert!(printed.lines().any(|l| l.starts_with("evaluator/evaluator0 test")), "{printed}");
    assert!(printed.lines().any(|l| l.starts_with("recorder/recorder0 finished")), "{printed}");
    let log = std::fs::read_to_string(&train.stderr).unwrap();
    assert!(!log.contains("says stop"), "the run obeyed a watcher's stop:\n{log}");
    let rows = std::fs::read_to_string(dir.join("runs/watched/progress.txt")).unwrap();
    assert_eq!(rows.lines().count(), 1 + 3, "the run went to its end:\n{rows}");
    assert!(printed.lines().all(|l| !l.contains("rejected=1")), "the forged snapshot reached an actor:\n{printed}");
    outsider.close().wait().unwrap();
}

/// The commands of the README's "Distributed runs over Zenoh" block, each split into its
/// words (they hold no quotes).
fn readme_distributed_commands() -> Vec<Vec<String>> {
    let readme = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../README.md")).unwrap();
    let section = readme.split("### Distributed runs over Zenoh").nth(1).expect("the README's distributed section");
    let block = section.split("```sh").nth(1).and_then(|b| b.split("```").next()).expect("its first sh block");
    block
        .lines()
        .filter(|l| l.starts_with("recall "))
        .map(|l| l.split_whitespace().map(String::from).collect())
        .collect()
}

/// The README's commands, as a user copies them (two actors from the same actor line),
/// in a directory holding the config they name; only the port changes, and a shorter
/// budget and smaller networks are appended so the run takes a minute.
#[test]
fn the_readme_distributed_commands_train_as_written() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    std::fs::create_dir(dir.join("configs")).unwrap();
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/distributed.toml");
    std::fs::copy(config, dir.join("configs/distributed.toml")).unwrap();
    let port = free_port().to_string();
    let shorter = [
        "train.total_steps=3000",
        "train.start_steps=500",
        "train.update_after=500",
        "train.steps_per_epoch=1000",
        "train.test_episodes=1",
        "replay.samples_per_insert=0.25",
        "network.memory_pre=[16]",
        "network.memory_size=16",
        "network.current=[16]",
        "network.integrate=[16]",
    ];
    let commands = readme_distributed_commands();
    let roles: Vec<&str> = commands.iter().map(|c| c[1].as_str()).collect();
    assert_eq!(roles, ["router", "env", "replay", "learner", "evaluator", "actor"], "{commands:?}");
    let as_run = |words: &[String]| -> Vec<String> {
        let mut args: Vec<String> = words[1..].iter().map(|w| w.replace("7447", &port)).collect();
        if words[1] != "router" {
            args.extend(shorter.iter().flat_map(|set| ["--set".to_string(), set.to_string()]));
        }
        args
    };
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let _router = Process::recall(dir, "router", &as_run(&commands[0]));
    std::thread::sleep(Duration::from_millis(500));
    let watch =
        Process::recall(dir, "watch", &["watch", "--run", "r1", "--json", "--connect", &endpoint].map(String::from));
    let mut roles: Vec<Process> = commands[1..]
        .iter()
        .chain(std::iter::once(&commands[5]))
        .enumerate()
        .map(|(i, words)| Process::recall(dir, &format!("{}{i}", words[1]), &as_run(words)))
        .collect();
    let learner = roles.iter().position(|p| p.name.starts_with("learner")).unwrap();
    let mut learner = roles.remove(learner);
    learner.finishes(Duration::from_secs(300));
    for process in &mut roles {
        process.finishes(Duration::from_secs(30));
    }
    let progress = std::fs::read_to_string(dir.join("runs/r1/progress.txt")).unwrap();
    assert_eq!(progress.lines().count(), 1 + 3, "a header and one row per epoch:\n{progress}");
    let all = metrics(&watch);
    let replay = all.iter().rev().find(|m| m["kind"] == "replay").expect("the replay server reported");
    let actors = replay["stored_by_actor"].as_object().unwrap();
    assert_eq!(actors.len(), 2, "both actors named themselves apart and were stored: {replay}");
    assert!(dir.join("runs/r1-replay/snapshot.bin").exists(), "the replay server's last snapshot is in its --data");
}

/// A client session to `endpoint`, logged in as `user` with `password` when given.
fn client(endpoint: &str, login: Option<(&str, &str)>) -> zenoh::Result<zenoh::Session> {
    let mut config = zenoh::Config::from_json5(&format!(
        "{{ mode: 'client', connect: {{ endpoints: ['{endpoint}'] }}, scouting: {{ multicast: {{ enabled: false }} }} }}"
    ))
    .unwrap();
    if let Some((user, password)) = login {
        config.insert_json5("transport/auth/usrpwd/user", &format!("\"{user}\"")).unwrap();
        config.insert_json5("transport/auth/usrpwd/password", &format!("\"{password}\"")).unwrap();
    }
    zenoh::open(config).wait()
}

/// The arguments of `recall <name…>` as `user`, with `extra`.
type RoleArgs<'a> = &'a dyn Fn(&str, &str, &[&str]) -> Vec<String>;

/// A run's roles on a secured router, each as its own user with `role(name, user,
/// extra)`'s arguments, once `watch` sees the actor act with the learner's parameters;
/// returns the other roles, the learner and everyone's logs (the router's and watch's too).
fn start_logged_in(
    dir: &Path,
    role: RoleArgs,
    router: &Process,
    watch: &Process,
) -> (Vec<Process>, Process, Vec<Logs>) {
    let runs = dir.join("runs").display().to_string();
    let roles = vec![
        Process::recall(dir, "env", &role("env serve", "env", &["--id", "env0"])),
        Process::recall(dir, "replay", &role("replay", "replay", &[])),
        Process::recall(dir, "evaluator", &role("evaluator", "evaluator", &[])),
        Process::recall(dir, "actor0", &role("actor", "actor", &["--index", "0"])),
    ];
    let learner = Process::recall(dir, "learner", &role("learner", "learner", &["--runs-dir", &runs]));
    let mut everyone: Vec<Logs> = roles.iter().map(Process::logs).collect();
    everyone.extend([learner.logs(), router.logs(), watch.logs()]);
    wait_for("the actor acts with the learner's parameters", Duration::from_secs(60), &everyone, || {
        held_versions(&metrics(watch), "actor0") >= 1
    });
    (roles, learner, everyone)
}

/// A secured router (`--users`) and a run whose roles log in with their own credentials.
/// Strangers and wrong passwords are refused at session open; with an actor's login, a
/// stop on `control`, a forged parameter snapshot and an answer to `replay/sample` reach
/// no one; the viewer reads every role's metrics (from Python too) and cannot stop the
/// run; the router logs what it denied.
#[test]
fn a_secured_router_lets_each_user_do_only_its_roles_part() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let run = "secured";
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let users = ["learner", "replay", "env", "actor", "evaluator", "operator", "viewer", "router"];
    let password = |user: &str| format!("{user}-pw-7f3a");
    let lines: Vec<String> = users.iter().map(|u| format!("{u}:{}", password(u))).collect();
    std::fs::write(dir.join("users.txt"), lines.join("\n") + "\n").unwrap();
    for user in users {
        std::fs::write(dir.join(format!("{user}.cred")), format!("{user}:{}\n", password(user))).unwrap();
    }
    let login = |user: &str| -> Vec<String> {
        vec!["--credentials".into(), dir.join(format!("{user}.cred")).display().to_string()]
    };
    let sets = quick_td3("async", 20_000, 5_000, &["replay.samples_per_insert=0.05", "replay.rate_tolerance=50"]);
    let sets: Vec<&str> = sets.iter().map(String::as_str).collect();
    let role = |name: &str, user: &str, extra: &[&str]| {
        let mut args = role_args(name, run, &endpoint, &sets, extra);
        args.extend(login(user));
        args
    };
    let users_arg = dir.join("users.txt").display().to_string();
    let router =
        Process::recall(dir, "router", &["router", "--listen", &endpoint, "--users", &users_arg].map(String::from));
    std::thread::sleep(Duration::from_millis(500));

    assert!(client(&endpoint, None).is_err(), "a session without credentials was let in");
    assert!(client(&endpoint, Some(("actor", "wrong"))).is_err(), "a wrong password was let in");
    assert!(client(&endpoint, Some(("nobody", "nothing"))).is_err(), "an unknown user was let in");

    let mut watch_args: Vec<String> =
        ["watch", "--run", run, "--json", "--connect", &endpoint].map(String::from).into();
    watch_args.extend(login("viewer"));
    let watch = Process::recall(dir, "watch", &watch_args);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/watch_metrics.py");
    let viewer_file = dir.join("viewer.cred").display().to_string();
    let python_client = Process::start(
        dir,
        "python",
        support::python().to_str().unwrap(),
        &[script.display().to_string(), endpoint.clone(), run.into(), "240".into(), viewer_file],
    );
    let (mut roles, mut learner, everyone) = start_logged_in(dir, &role, &router, &watch);

    // An actor's login: it may hear parameters, not publish them.
    let intruder = client(&endpoint, Some(("actor", &password("actor")))).unwrap();
    let keys = Keys::new(run).unwrap();
    let snapshots = intruder.declare_subscriber(keys.params()).wait().unwrap();
    let sample = snapshots.recv_timeout(Duration::from_secs(30)).unwrap().expect("the actor's user hears parameters");
    let real: ParamSnapshot = decode(&sample.payload().to_bytes()).unwrap();
    let forged = ParamSnapshot { version: u64::MAX, ..real };
    intruder.put(keys.params(), encode(&forged)).wait().unwrap();
    intruder.put(keys.control(), encode(&Control::Stop { reason: "an actor says stop".into() })).wait().unwrap();
    let asked = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let counted = asked.clone();
    let _answering = intruder
        .declare_queryable(keys.replay_sample())
        .callback(move |_| {
            counted.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        })
        .wait()
        .unwrap();
    // The viewer's login: it reads, and may not stop the run either.
    let viewer = client(&endpoint, Some(("viewer", &password("viewer")))).unwrap();
    viewer.put(keys.control(), encode(&Control::Stop { reason: "a viewer says stop".into() })).wait().unwrap();
    let updates_then = field(newest(&metrics(&watch), "learner", "learner0"), "updates");
    wait_for("the learner goes on updating", Duration::from_secs(60), &everyone, || {
        field(newest(&metrics(&watch), "learner", "learner0"), "updates") > updates_then + 100
    });
    assert_eq!(asked.load(std::sync::atomic::Ordering::SeqCst), 0, "sample requests reached the actor's queryable");
    learner.finishes(Duration::from_secs(240));
    for process in &mut roles {
        process.finishes(Duration::from_secs(30));
    }
    for logs in &everyone {
        let log = std::fs::read_to_string(&logs.stderr).unwrap();
        assert!(!log.contains("says stop"), "{} obeyed a stop it should never have heard:\n{log}", logs.name);
    }
    let all = metrics(&watch);
    assert!(
        all.iter().filter(|m| m["kind"] == "actor").all(|m| m["params_version"].as_u64() != Some(u64::MAX)),
        "the actor took the forged snapshot"
    );
    let router_log = std::fs::read_to_string(&router.stderr).unwrap();
    for denied in [&keys.control(), &keys.params(), &keys.replay_sample()] {
        assert!(
            router_log.lines().any(|l| l.contains("denied:") && l.contains(denied.as_str())),
            "the router did not log what it denied on {denied}:\n{router_log}"
        );
    }
    let mut python_client = python_client;
    python_client.finishes(Duration::from_secs(60));
    let seen: Value = serde_json::from_str(std::fs::read_to_string(&python_client.stdout).unwrap().trim()).unwrap();
    for role in ["env", "actor", "replay", "learner", "evaluator", "recorder"] {
        assert!(seen["roles"][role].is_array(), "the viewer's Python client saw nothing from the {role}: {seen}");
    }
    intruder.close().wait().unwrap();
    viewer.close().wait().unwrap();
}

/// A client session over TLS trusting `ca`, showing the certificate of `cert_user` and
/// logging in as `login_user` (each from `secrets`, as make-secrets.sh writes them).
fn tls_client(
    endpoint: &str,
    ca: &Path,
    secrets: &Path,
    cert_user: Option<&str>,
    login_user: &str,
) -> zenoh::Result<zenoh::Session> {
    let mut config = zenoh::Config::from_json5(&format!(
        "{{ mode: 'client', connect: {{ endpoints: ['{endpoint}'] }}, scouting: {{ multicast: {{ enabled: false }} }} }}"
    ))
    .unwrap();
    let set =
        |config: &mut zenoh::Config, key: &str, value: String| config.insert_json5(key, &format!("{value:?}")).unwrap();
    set(&mut config, "transport/link/tls/root_ca_certificate", ca.display().to_string());
    if let Some(user) = cert_user {
        config.insert_json5("transport/link/tls/enable_mtls", "true").unwrap();
        set(
            &mut config,
            "transport/link/tls/connect_certificate",
            secrets.join(format!("{user}.pem")).display().to_string(),
        );
        set(
            &mut config,
            "transport/link/tls/connect_private_key",
            secrets.join(format!("{user}.key")).display().to_string(),
        );
    }
    let login = std::fs::read_to_string(secrets.join(format!("{login_user}.cred"))).unwrap();
    let (user, password) = login.trim().split_once(':').unwrap();
    set(&mut config, "transport/auth/usrpwd/user", user.to_string());
    set(&mut config, "transport/auth/usrpwd/password", password.to_string());
    zenoh::open(config).wait()
}

/// The same roles over `tls/` endpoints, the router requiring mutual TLS. A client that
/// does not trust the run's CA, or shows no certificate, is refused; one that shows the
/// actor's certificate with the learner's login may not publish parameters (a role's
/// rights need its login and its certificate); the run trains to its end.
#[test]
fn a_run_trains_over_mutual_tls_where_certificates_name_the_roles() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let make_secrets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/make-secrets.sh");
    let (secrets, strangers) = (dir.join("secrets"), dir.join("strangers"));
    for out in [&secrets, &strangers] {
        let made = Command::new("bash").arg(&make_secrets).arg("--out").arg(out).output().unwrap();
        assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    }
    let file = |user: &str, ext: &str| secrets.join(format!("{user}.{ext}")).display().to_string();
    let tls = |user: &str| -> Vec<String> {
        [
            "--tls-ca".into(),
            file("ca", "pem"),
            "--tls-cert".into(),
            file(user, "pem"),
            "--tls-key".into(),
            file(user, "key"),
        ]
        .into()
    };
    let run = "tls";
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let mut router_args: Vec<String> =
        ["router", "--listen", &endpoint, "--users", &file("users", "txt"), "--mtls"].map(String::from).into();
    router_args.extend(tls("router"));
    let router = Process::recall(dir, "router", &router_args);
    std::thread::sleep(Duration::from_millis(800));

    let ca = secrets.join("ca.pem");
    assert!(
        tls_client(&endpoint, &strangers.join("ca.pem"), &secrets, Some("viewer"), "viewer").is_err(),
        "a client that does not trust the run's CA got in"
    );
    assert!(tls_client(&endpoint, &ca, &secrets, None, "viewer").is_err(), "a client without a certificate got in");
    assert!(
        tls_client(&endpoint, &ca, &strangers, Some("viewer"), "viewer").is_err(),
        "a certificate from another CA got in"
    );

    let sets = quick_td3("async", 6_000, 2_000, &["replay.samples_per_insert=0.05"]);
    let sets: Vec<&str> = sets.iter().map(String::as_str).collect();
    let role = |name: &str, user: &str, extra: &[&str]| {
        let mut args = role_args(name, run, &endpoint, &sets, extra);
        args.extend(["--credentials".to_string(), file(user, "cred")]);
        args.extend(tls(user));
        args
    };
    let mut watch_args: Vec<String> =
        ["watch", "--run", run, "--json", "--connect", &endpoint].map(String::from).into();
    watch_args.extend(["--credentials".to_string(), file("viewer", "cred")]);
    watch_args.extend(tls("viewer"));
    let watch = Process::recall(dir, "watch", &watch_args);
    let (mut roles, mut learner, _) = start_logged_in(dir, &role, &router, &watch);
    // The actor's certificate with the learner's password: neither identity holds.
    let mixed = tls_client(&endpoint, &ca, &secrets, Some("actor"), "learner").unwrap();
    let keys = Keys::new(run).unwrap();
    let forged = ParamSnapshot { version: u64::MAX, updates: 0, safetensors: Vec::new() };
    mixed.put(keys.params(), encode(&forged)).wait().unwrap();
    learner.finishes(Duration::from_secs(180));
    for process in &mut roles {
        process.finishes(Duration::from_secs(30));
    }
    let all = metrics(&watch);
    assert!(all.iter().any(|m| m["kind"] == "test"), "the run over TLS was never tested");
    assert_eq!(
        field(newest(&all, "actor", "actor0"), "rejected"),
        0,
        "the mixed identity's snapshot reached the actor"
    );
    let progress = std::fs::read_to_string(dir.join("runs").join(run).join("progress.txt")).unwrap();
    assert_eq!(progress.lines().count(), 1 + 3, "{progress}");
    let router_log = std::fs::read_to_string(&router.stderr).unwrap();
    assert!(
        router_log.lines().any(|l| l.contains("denied:") && l.contains(&keys.params())),
        "the router did not log the mixed identity's denied snapshot:\n{router_log}"
    );
    mixed.close().wait().unwrap();
}
