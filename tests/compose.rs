//! The deployment as users run it: the image `deploy/build-image.sh` makes from this
//! build's binary, and real containers under Docker Compose (`deploy/*.yml`), watched from
//! the host through the router's published port. Each test brings up its own compose
//! project on its own port, with a short run config, and takes it down with its networks
//! and volumes when it ends, passed or failed.
//!
//! Without a Docker engine the tests say so and pass, unless `RECALL_REQUIRE_DOCKER` is
//! set (`.ci/run` sets it), which makes a missing engine a failure.

mod support;

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

use serde_json::Value;
use zenoh::Wait;

const RECALL: &str = env!("CARGO_BIN_EXE_recall");
const IMAGE: &str = "recall:test";

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A run short enough for a test, long enough to act on it while it trains: TD3 on
/// Pendulum under the async schedule, 5 epochs.
fn config(total_steps: u64) -> String {
    format!(
        r#"exp_name = "compose-test"
task = "Pendulum"
[algo]
name = "td3"
[network]
mlp = [32, 32]
[train]
schedule = "async"
total_steps = {total_steps}
start_steps = 500
update_after = 500
steps_per_epoch = {}
test_episodes = 1
[replay]
samples_per_insert = 0.05
rate_tolerance = 100
"#,
        total_steps / 5
    )
}

/// Whether a Docker engine answers; a test returns early (and says so) when none does,
/// unless `RECALL_REQUIRE_DOCKER` is set. Holds the other compose tests off: each uses
/// both cores.
fn docker_ready() -> Option<MutexGuard<'static, ()>> {
    static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
    let answers = Command::new("docker")
        .arg("info")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !answers {
        assert!(
            std::env::var_os("RECALL_REQUIRE_DOCKER").is_none(),
            "RECALL_REQUIRE_DOCKER is set but no Docker engine answers `docker info`"
        );
        eprintln!("skipped: no Docker engine answers `docker info` (RECALL_REQUIRE_DOCKER=1 makes this a failure)");
        return None;
    }
    let guard = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    build_image();
    Some(guard)
}

/// The image, built once per test run from the binary these tests run.
fn build_image() {
    static BUILT: OnceLock<()> = OnceLock::new();
    BUILT.get_or_init(|| {
        let output = Command::new("bash")
            .arg(repo().join("deploy/build-image.sh"))
            .args(["--binary", RECALL, "--tag", IMAGE])
            .output()
            .unwrap();
        assert!(output.status.success(), "build-image.sh failed:\n{}", String::from_utf8_lossy(&output.stderr));
        let size: u64 = String::from_utf8(
            run(Command::new("docker").args(["image", "inspect", IMAGE, "--format", "{{.Size}}"])).stdout,
        )
        .unwrap()
        .trim()
        .parse()
        .unwrap();
        assert!(size < 60_000_000, "the image is {size} bytes, more than 60 MB");
    });
}

/// `docker compose`, or the older `docker-compose` where the plugin is missing.
fn compose_program() -> &'static [&'static str] {
    static PROGRAM: OnceLock<&'static [&'static str]> = OnceLock::new();
    PROGRAM.get_or_init(|| {
        let plugin = Command::new("docker")
            .args(["compose", "version"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if plugin { &["docker", "compose"] } else { &["docker-compose"] }
    })
}

fn run(command: &mut Command) -> Output {
    let output = command.output().unwrap_or_else(|e| panic!("{command:?}: {e}"));
    assert!(
        output.status.success(),
        "{command:?} failed:\n{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// One compose project: its own name, port, config and run directory.
struct Deployment {
    project: String,
    file: PathBuf,
    dir: tempfile::TempDir,
    port: u16,
    run: String,
    watch: Option<Child>,
}

impl Deployment {
    fn new(name: &str, file: &str, total_steps: u64) -> Self {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("run.toml"), config(total_steps)).unwrap();
        std::fs::create_dir(dir.path().join("runs")).unwrap();
        let secrets = dir.path().join("secrets");
        run(Command::new("bash").arg(repo().join("deploy/make-secrets.sh")).arg("--out").arg(&secrets));
        let project = format!("recall-test-{name}-{}", std::process::id());
        let deployment = Self {
            project,
            file: repo().join("deploy").join(file),
            dir,
            port: free_port(),
            run: "r1".into(),
            watch: None,
        };
        deployment.compose(&["down", "--volumes", "--remove-orphans"]);
        deployment
    }

    /// A 40 000-step run with one env server and two actors, once `stored` of its steps
    /// are stored: a run to act on while it trains.
    fn training(name: &str, stored: u64) -> Self {
        let mut deployment = Self::new(name, "docker-compose.yml", 40_000);
        deployment.up(&[("env", 1), ("actor", 2)]);
        deployment.wait_until(&format!("{stored} steps are stored"), Duration::from_secs(120), || {
            deployment.inserted() > stored
        });
        deployment
    }

    fn command(&self, args: &[&str]) -> Command {
        let (program, first) = compose_program().split_first().unwrap();
        let mut command = Command::new(program);
        command
            .args(first)
            .arg("-f")
            .arg(&self.file)
            .args(["-p", &self.project])
            .args(args)
            .env("RECALL_IMAGE", IMAGE)
            .env("RECALL_CONFIG", self.dir.path().join("run.toml"))
            .env("RECALL_RUNS", self.dir.path().join("runs"))
            .env("RECALL_SECRETS", self.dir.path().join("secrets"))
            .env("RECALL_RUN", &self.run)
            .env("RECALL_PORT", self.port.to_string())
            .env("RECALL_ENV_INSTANCES", "4")
            .stdin(Stdio::null());
        command
    }

    fn compose(&self, args: &[&str]) -> Output {
        run(&mut self.command(args))
    }

    /// `up -d` with these replica counts, then a `recall watch` on the host.
    fn up(&mut self, scale: &[(&str, usize)]) {
        self.scale(scale);
        let out = File::create(self.dir.path().join("watch.out")).unwrap();
        let endpoint = self.endpoint();
        let watch = Command::new(RECALL)
            .args(["watch", "--run", &self.run, "--json", "--connect", &endpoint, "--credentials"])
            .arg(self.credentials("viewer"))
            .stdout(out)
            .stderr(File::create(self.dir.path().join("watch.err")).unwrap())
            .spawn()
            .unwrap();
        self.watch = Some(watch);
    }

    /// Sets the replica counts of a running deployment, leaving the other containers be.
    fn scale(&self, scale: &[(&str, usize)]) {
        let mut args = vec!["up".to_string(), "-d".into(), "--no-recreate".into()];
        for (service, n) in scale {
            args.extend(["--scale".into(), format!("{service}={n}")]);
        }
        self.compose(&args.iter().map(String::as_str).collect::<Vec<_>>());
    }

    /// The credentials file of `user`, as make-secrets.sh wrote it.
    fn credentials(&self, user: &str) -> PathBuf {
        self.dir.path().join("secrets").join(format!("{user}.cred"))
    }

    fn endpoint(&self) -> String {
        format!("tcp/127.0.0.1:{}", self.port)
    }

    fn containers(&self, service: &str) -> Vec<String> {
        let output = self.compose(&["ps", "-q", service]);
        String::from_utf8(output.stdout).unwrap().lines().map(String::from).collect()
    }

    fn logs(&self, service: &str) -> String {
        let output = self.command(&["logs", "--no-color", service]).output().unwrap();
        String::from_utf8_lossy(&output.stdout).into_owned()
    }

    /// Every metric the host's `recall watch` has printed so far.
    fn metrics(&self) -> Vec<Value> {
        let Ok(file) = File::open(self.dir.path().join("watch.out")) else { return Vec::new() };
        BufReader::new(file).lines().map_while(Result::ok).filter_map(|l| serde_json::from_str(&l).ok()).collect()
    }

    fn newest(&self, kind: &str) -> Option<Value> {
        self.metrics().into_iter().rev().find(|m| m["kind"] == kind)
    }

    fn inserted(&self) -> u64 {
        self.newest("replay").and_then(|m| m["inserted"].as_u64()).unwrap_or(0)
    }

    fn wait_until(&self, what: &str, within: Duration, mut done: impl FnMut() -> bool) {
        let deadline = Instant::now() + within;
        while Instant::now() < deadline {
            if done() {
                return;
            }
            std::thread::sleep(Duration::from_millis(500));
        }
        let logs = self.command(&["logs", "--no-color", "--tail", "40"]).output().unwrap();
        panic!("timed out after {within:?} waiting until {what}\n{}", String::from_utf8_lossy(&logs.stdout));
    }

    /// Waits until the learner has ended the run; returns progress.txt.
    fn finishes(&self, within: Duration) -> String {
        self.wait_until("the run is over", within, || {
            self.metrics().iter().any(|m| m["kind"] == "finished" && m["over"] == true)
        });
        let progress = self.dir.path().join("runs").join(&self.run).join("progress.txt");
        std::fs::read_to_string(&progress).unwrap()
    }

    /// The env steps of progress.txt's last row.
    fn last_row_steps(progress: &str) -> f64 {
        let column = progress.lines().next().unwrap().split('\t').position(|c| c == "TotalEnvInteracts").unwrap();
        progress.lines().last().unwrap().split('\t').nth(column).unwrap().parse().unwrap()
    }
}

impl Drop for Deployment {
    fn drop(&mut self) {
        if let Some(mut watch) = self.watch.take() {
            let _ = watch.kill();
            let _ = watch.wait();
        }
        let _ = self.command(&["down", "--volumes", "--remove-orphans", "--timeout", "5"]).output();
    }
}

fn docker(args: &[&str]) -> Output {
    run(Command::new("docker").args(args))
}

#[test]
fn a_scaled_deployment_trains_to_its_budget_and_the_host_reads_every_role() {
    let Some(_one) = docker_ready() else { return };
    let python = support::python();
    let mut deployment = Deployment::new("scaled", "docker-compose.yml", 20_000);
    deployment.up(&[("env", 2), ("actor", 3)]);
    let script = repo().join("tests/watch_metrics.py");
    let python = Command::new(python)
        .arg(&script)
        .args([&deployment.endpoint(), &deployment.run, "240"])
        .arg(deployment.credentials("viewer"))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let health = |credentials: Option<PathBuf>| {
        let mut command = Command::new(RECALL);
        command.args(["health", "--role", "router", "--connect", &deployment.endpoint()]);
        if let Some(credentials) = credentials {
            command.arg("--credentials").arg(credentials);
        }
        command.output().unwrap().status.success()
    };
    assert!(!health(None), "the router let a session without credentials in");
    assert!(health(Some(deployment.credentials("viewer"))), "the viewer could not log in");
    let progress = deployment.finishes(Duration::from_secs(240));
    assert_eq!(progress.lines().count(), 1 + 5, "a header and one row per epoch:\n{progress}");
    assert_eq!(Deployment::last_row_steps(&progress), 20_000.0, "{progress}");
    let seen = python.wait_with_output().unwrap();
    let seen: Value = serde_json::from_slice(&seen.stdout).unwrap();
    for (role, kind) in [
        ("env", "env"),
        ("actor", "actor"),
        ("actor", "episode"),
        ("replay", "replay"),
        ("replay", "epoch"),
        ("learner", "learner"),
        ("evaluator", "test"),
        ("recorder", "finished"),
    ] {
        let kinds = seen["roles"][role].as_array().map(|k| k.iter().any(|k| k == kind));
        assert_eq!(kinds, Some(true), "Python saw no `{kind}` metric from the {role}: {seen}");
    }
    let envs: std::collections::BTreeSet<String> = deployment
        .metrics()
        .iter()
        .filter(|m| m["kind"] == "env")
        .map(|m| m["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(envs.len(), 2, "two env servers named themselves apart: {envs:?}");
    let stored = deployment.newest("replay").unwrap()["stored_by_actor"].clone();
    assert_eq!(stored.as_object().unwrap().len(), 3, "three actors were stored: {stored}");
}

#[test]
fn a_killed_actor_is_stored_truncated_and_its_instance_taken_again() {
    let Some(_one) = docker_ready() else { return };
    let deployment = Deployment::training("kill", 8_000);
    let actors = deployment.containers("actor");
    docker(&["kill", &actors[0]]);
    deployment.wait_until("the env server frees the killed actor's instance", Duration::from_secs(30), || {
        deployment.newest("env").is_some_and(|m| m["claimed"] == 1)
    });
    // The killed container again (Docker's restart policy may already have done it).
    deployment.scale(&[("env", 1), ("actor", 2)]);
    deployment.wait_until("an actor takes the instance again", Duration::from_secs(60), || {
        deployment.newest("env").is_some_and(|m| m["claimed"] == 2)
    });
    let progress = deployment.finishes(Duration::from_secs(240));
    assert_eq!(Deployment::last_row_steps(&progress), 40_000.0, "{progress}");
    let replay = deployment.logs("replay");
    let cut = deployment.newest("replay").unwrap()["cut_short"].as_u64().unwrap();
    // A killed actor restarted in its container keeps its id; its new life's first chunk
    // cuts what the old one left open.
    assert!(cut >= 1 || replay.contains("between episodes: nothing to truncate"), "no episode was cut:\n{replay}");
}

#[test]
fn a_restarted_learner_resumes_from_its_checkpoint() {
    let Some(_one) = docker_ready() else { return };
    let deployment = Deployment::training("restart", 8_000);
    let updates =
        |deployment: &Deployment| deployment.newest("learner").and_then(|m| m["updates"].as_u64()).unwrap_or(0);
    deployment.wait_until("the learner has updated", Duration::from_secs(60), || updates(&deployment) > 100);
    let learner = deployment.containers("learner");
    docker(&["restart", "--time", "60", &learner[0]]);
    let logs = deployment.logs("learner");
    let line = logs.lines().find(|l| l.contains("resumed from a checkpoint")).unwrap_or_else(|| panic!("{logs}"));
    let resumed: u64 =
        line.split("updates=").nth(1).unwrap().split(|c: char| !c.is_ascii_digit()).next().unwrap().parse().unwrap();
    assert!(resumed > 100, "the learner resumed with {resumed} updates: {line}");
    assert!(logs.contains("resuming the run"), "{logs}");
    let progress = deployment.finishes(Duration::from_secs(240));
    assert_eq!(Deployment::last_row_steps(&progress), 40_000.0, "{progress}");
    let last = deployment.newest("finished").unwrap();
    assert!(last["updates"].as_u64().unwrap() >= (40_000 - 500) / 20, "{last}");
}

/// Every metric of the run from now on, heard on the host with the viewer's login: the
/// test's own session, so it hears the roles' last words after `recall watch` has exited.
fn listen_as_viewer(
    deployment: &Deployment,
) -> (zenoh::Session, zenoh::pubsub::Subscriber<()>, Arc<Mutex<Vec<Value>>>) {
    let login = std::fs::read_to_string(deployment.credentials("viewer")).unwrap();
    let (user, password) = login.trim().split_once(':').unwrap();
    let mut config = zenoh::Config::from_json5(&format!(
        "{{ mode: 'client', connect: {{ endpoints: ['{}'] }}, scouting: {{ multicast: {{ enabled: false }} }} }}",
        deployment.endpoint()
    ))
    .unwrap();
    config.insert_json5("transport/auth/usrpwd/user", &format!("\"{user}\"")).unwrap();
    config.insert_json5("transport/auth/usrpwd/password", &format!("\"{password}\"")).unwrap();
    let session = zenoh::open(config).wait().unwrap();
    let all = Arc::new(Mutex::new(Vec::new()));
    let sink = all.clone();
    let subscriber = session
        .declare_subscriber(format!("recall/{}/metrics/**", deployment.run))
        .callback(move |sample| {
            if let Ok(value) = serde_json::from_slice::<Value>(&sample.payload().to_bytes()) {
                sink.lock().unwrap().push(value);
            }
        })
        .wait()
        .unwrap();
    (session, subscriber, all)
}

#[test]
fn a_stopped_and_started_replay_server_loses_nothing() {
    let Some(_one) = docker_ready() else { return };
    let deployment = Deployment::training("replay", 8_000);
    let (session, _subscriber, all) = listen_as_viewer(&deployment);
    deployment.compose(&["stop", "replay"]);
    let stored_before = deployment.inserted();
    std::thread::sleep(Duration::from_secs(3));
    deployment.compose(&["start", "replay"]);
    deployment.wait_until("the replay server reloads its snapshot", Duration::from_secs(60), || {
        deployment.logs("replay").contains("loaded the replay snapshot")
    });
    let logs = deployment.logs("replay");
    let line = logs.lines().find(|l| l.contains("loaded the replay snapshot")).unwrap();
    let loaded: u64 =
        line.split("inserted=").nth(1).unwrap().split(|c: char| !c.is_ascii_digit()).next().unwrap().parse().unwrap();
    assert!(loaded >= stored_before, "{stored_before} were stored when it stopped; it loaded {line}");
    let progress = deployment.finishes(Duration::from_secs(240));
    assert_eq!(Deployment::last_row_steps(&progress), 40_000.0, "{progress}");
    // The actors' last reports come after the run's end.
    std::thread::sleep(Duration::from_secs(3));
    let all = all.lock().unwrap();
    let newest = |kind: &str, id: &str| all.iter().rev().find(|m| m["kind"] == kind && m["id"] == id).cloned();
    let replay = all.iter().rev().find(|m| m["kind"] == "replay").cloned().unwrap();
    let count = |m: &Value, name: &str| m[name].as_u64().unwrap_or_else(|| panic!("{name} in {m}"));
    assert_eq!((count(&replay, "inserted"), count(&replay, "gaps")), (40_000, 0), "{replay}");
    let actors: std::collections::BTreeSet<String> =
        all.iter().filter(|m| m["kind"] == "actor").map(|m| m["id"].as_str().unwrap().to_string()).collect();
    assert_eq!(actors.len(), 2, "{actors:?}");
    let mut sent = 0;
    for id in &actors {
        let actor = newest("actor", id).unwrap();
        assert_eq!((count(&actor, "unacked"), count(&actor, "dropped_unacked")), (0, 0), "{actor}");
        sent += count(&actor, "sent");
    }
    assert_eq!(
        sent,
        40_000 + count(&replay, "over_budget"),
        "every transition sent was stored once or beyond the budget"
    );
    drop(all);
    session.close().wait().unwrap();
}

#[test]
fn actors_scale_up_and_down_while_the_run_goes_on() {
    let Some(_one) = docker_ready() else { return };
    let deployment = Deployment::training("scale", 4_000);
    deployment.scale(&[("env", 1), ("actor", 4)]);
    let stored_by = |deployment: &Deployment| {
        deployment.newest("replay").map_or(0, |m| m["stored_by_actor"].as_object().map_or(0, |a| a.len()))
    };
    deployment.wait_until("four actors are stored", Duration::from_secs(60), || stored_by(&deployment) == 4);
    deployment.scale(&[("env", 1), ("actor", 1)]);
    assert_eq!(deployment.containers("actor").len(), 1);
    let progress = deployment.finishes(Duration::from_secs(240));
    assert_eq!(Deployment::last_row_steps(&progress), 40_000.0, "{progress}");
    assert_eq!(stored_by(&deployment), 4, "the replay saw every actor");
}

#[test]
fn an_actor_cut_off_the_network_for_ten_seconds_stops_nothing_else() {
    let Some(_one) = docker_ready() else { return };
    let deployment = Deployment::training("netcut", 8_000);
    let actor = deployment.containers("actor")[0].clone();
    let network = format!("{}_recall", deployment.project);
    docker(&["network", "disconnect", &network, &actor]);
    std::thread::sleep(Duration::from_secs(10));
    docker(&["network", "connect", &network, &actor]);
    let progress = deployment.finishes(Duration::from_secs(240));
    assert_eq!(Deployment::last_row_steps(&progress), 40_000.0, "{progress}");
    for service in ["router", "replay", "learner", "evaluator", "env"] {
        for container in deployment.containers(service) {
            let restarts = docker(&["inspect", "--format", "{{.RestartCount}}", &container]);
            let restarts = String::from_utf8_lossy(&restarts.stdout).trim().to_string();
            assert_eq!(restarts, "0", "the {service} restarted:\n{}", deployment.logs(service));
        }
    }
}

#[test]
fn actors_behind_their_own_router_train_across_two_networks() {
    let Some(_one) = docker_ready() else { return };
    let mut deployment = Deployment::new("tworouters", "docker-compose.two-hosts.yml", 10_000);
    deployment.up(&[("env", 1), ("actor", 2)]);
    let progress = deployment.finishes(Duration::from_secs(240));
    assert_eq!(progress.lines().count(), 1 + 5, "{progress}");
    for (service, network) in [("actor", "edge"), ("env", "edge"), ("learner", "core"), ("replay", "core")] {
        for container in deployment.containers(service) {
            let networks = docker(&["inspect", "--format", "{{json .NetworkSettings.Networks}}", &container]);
            let networks: Value = serde_json::from_slice(&networks.stdout).unwrap();
            let names: Vec<&String> = networks.as_object().unwrap().keys().collect();
            assert_eq!(names, [&format!("{}_{network}", deployment.project)], "the {service} is on {names:?}");
        }
    }
}
