//! `recall bench step | replay | broadcast | end-to-end`: the Zenoh figures of
//! docs/benchmarks.md, each between real processes on loopback (this one and children
//! it starts: `recall env serve`, `recall replay`, `recall bench pong`,
//! `recall bench listen`).
//!
//! - step: an actor's step exchange with an env server (the actor's own `RemoteEnv`),
//!   beside a raw Zenoh put/subscribe ping-pong of the same payload, in the same run;
//! - replay: transitions/s a replay server stores from synthetic actors while a learner
//!   samples batches of 100 with l = 5, and the sample latency;
//! - broadcast: from publishing a parameter snapshot to the last of 8 listeners holding
//!   the policy built from it;
//! - end-to-end: environment steps per second of `recall train` on Pendulum with 1 and 2
//!   actors, and the learner's share of time spent waiting for batches;
//! - secure-step: the same step exchange through a router, open, requiring logins, and
//!   requiring logins over mutual TLS, two interleaved rounds in one run.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recall_algo::{Agent, Policy};
use recall_config::RunConfig;
use recall_env::{Env, build};
use recall_node::all_in_one::{Embedded, train, wait_until_alive};
use recall_node::context::Rejections;
use recall_node::remote_env::{RemoteEnv, claim_instance};
use recall_node::{Connection, Mode, Role, RunContext, StopSignal};
use recall_proto::{
    EnvCommand, InsertAck, Metric, MetricBody, ParamSnapshot, SampleReply, SampleRequest, StepCommand, TransitionChunk,
    decode, encode,
};
use recall_run::RunDir;
use zenoh::Wait;
use zenoh::qos::CongestionControl;

/// A child process killed when dropped.
pub(crate) struct ChildProcess(pub(crate) Child);

impl Drop for ChildProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub(crate) fn spawn(args: &[String]) -> anyhow::Result<ChildProcess> {
    let exe = std::env::current_exe().context("finding the recall binary")?;
    let child = Command::new(exe).args(args).stdin(Stdio::null()).stdout(Stdio::null()).spawn()?;
    Ok(ChildProcess(child))
}

/// A child `recall` process whose warnings and errors go to the file `log`.
pub(crate) fn spawn_logged(args: &[String], log: &std::path::Path) -> anyhow::Result<ChildProcess> {
    let exe = std::env::current_exe().context("finding the recall binary")?;
    let stderr = std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
    let child = Command::new(exe)
        .args(args)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()?;
    Ok(ChildProcess(child))
}

/// CPU seconds and peak resident memory of a process, from `/proc`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Usage {
    pub(crate) cpu_secs: f64,
    pub(crate) peak_mib: f64,
}

pub(crate) fn usage(pid: u32) -> anyhow::Result<Usage> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).context("reading /proc/<pid>/stat")?;
    // Fields after the command name, which is in parentheses: utime and stime are the
    // 12th and 13th, in clock ticks (USER_HZ, 100 on Linux).
    let fields: Vec<&str> = stat.rsplit_once(')').context("a /proc stat line")?.1.split_whitespace().collect();
    let ticks: f64 = fields[11].parse::<f64>()? + fields[12].parse::<f64>()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let peak_kib: f64 = status
        .lines()
        .find_map(|line| line.strip_prefix("VmHWM:"))
        .and_then(|rest| rest.split_whitespace().next())
        .context("VmHWM in /proc/<pid>/status")?
        .parse()?;
    Ok(Usage { cpu_secs: ticks / 100.0, peak_mib: peak_kib / 1024.0 })
}

pub(crate) fn free_endpoint() -> anyhow::Result<String> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

fn client(endpoints: &[String]) -> Connection {
    Connection { mode: Some(Mode::Peer), connect: endpoints.to_vec(), ..Connection::default() }
}

/// Median and 99th percentile in microseconds.
pub(crate) fn quantiles(mut samples: Vec<Duration>) -> (f64, f64) {
    samples.sort();
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize].as_secs_f64() * 1e6;
    (at(0.5), at(0.99))
}

pub(crate) fn config(task: &str, overrides: &[&str]) -> anyhow::Result<RunConfig> {
    let mut all = vec![format!("task=\"{task}\"")];
    all.extend(overrides.iter().map(|s| s.to_string()));
    Ok(RunConfig::from_toml("bench", "", &all)?)
}

pub fn step(steps: usize) -> anyhow::Result<()> {
    let (env_endpoint, pong_endpoint) = (free_endpoint()?, free_endpoint()?);
    let run = "bench-step";
    let _env = spawn(
        &["env", "serve", "--run", run, "--listen", &env_endpoint, "--set", "task=\"Pendulum\""].map(String::from),
    )?;
    let _pong = spawn(&["bench", "pong", "--listen", &pong_endpoint].map(String::from))?;
    std::thread::sleep(Duration::from_millis(500));
    let session = client(&[env_endpoint, pong_endpoint]).open(Mode::Peer)?;
    let context = RunContext::new(session, run, config("Pendulum", &[])?, StopSignal::default())?;
    wait_until_alive(&context, &[Role::Env]);
    let rejections = Arc::new(Rejections::default());
    let claim = claim_instance(&context, "bench", &rejections)?.context("the env server offered no instance")?;
    let mut env = RemoteEnv::new(&context, "bench", claim, rejections)?;
    let command_bytes =
        encode(&EnvCommand { actor: "bench".into(), episode: 1, step: 0, command: StepCommand::Act(vec![0.5]) }).len();
    let raw_before = ping_pong(&context, command_bytes, steps / 2)?;
    let recall = remote_steps(&mut env, steps)?;
    let raw_after = ping_pong(&context, command_bytes, steps / 2)?;
    let raw: Vec<Duration> = raw_before.into_iter().chain(raw_after).collect();
    let ((rm, r99), (zm, z99)) = (quantiles(recall), quantiles(raw));
    println!("| exchange | payload | median µs | p99 µs |");
    println!("| --- | --- | --- | --- |");
    println!("| actor ↔ env step (Pendulum, RemoteEnv) | {command_bytes} B | {rm:.0} | {r99:.0} |");
    println!("| raw Zenoh put/subscribe ping-pong | {command_bytes} B | {zm:.0} | {z99:.0} |");
    println!("ratio of medians: {:.2}", rm / zm);
    drop(env);
    context.session.close().wait().map_err(|e| anyhow::anyhow!("{e}"))
}

/// How `secure_step` reaches its router.
#[derive(Clone, Copy)]
enum Guard {
    Open,
    Login,
    LoginOverMutualTls,
}

pub fn secure_step(steps: usize, secrets: &std::path::Path) -> anyhow::Result<()> {
    let file = |name: &str| secrets.join(name).display().to_string();
    if !secrets.join("users.txt").exists() || !secrets.join("ca.pem").exists() {
        bail!(
            "{} holds no users.txt and ca.pem: make it with `bash deploy/make-secrets.sh --out DIR`",
            secrets.display()
        );
    }
    println!("| router | median µs | p99 µs |");
    println!("| --- | --- | --- |");
    for round in 0..2 {
        for guard in [Guard::Open, Guard::Login, Guard::LoginOverMutualTls] {
            let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
            let scheme = if matches!(guard, Guard::LoginOverMutualTls) { "tls" } else { "tcp" };
            let endpoint = format!("{scheme}/127.0.0.1:{port}");
            let login = |user: &str| -> Vec<String> {
                let mut args = Vec::new();
                if !matches!(guard, Guard::Open) {
                    args.extend(["--credentials".into(), file(&format!("{user}.cred"))]);
                }
                if matches!(guard, Guard::LoginOverMutualTls) {
                    args.extend(["--tls-ca".into(), file("ca.pem")]);
                    args.extend(["--tls-cert".into(), file(&format!("{user}.pem"))]);
                    args.extend(["--tls-key".into(), file(&format!("{user}.key"))]);
                }
                args
            };
            let mut router: Vec<String> = ["router", "--listen", &endpoint].map(String::from).into();
            match guard {
                Guard::Open => {}
                Guard::Login => router.extend(["--users".into(), file("users.txt")]),
                Guard::LoginOverMutualTls => {
                    router.extend(["--users".into(), file("users.txt"), "--mtls".into()]);
                    router.extend(login("router").into_iter().skip(2));
                }
            }
            let _router = spawn(&router)?;
            std::thread::sleep(Duration::from_millis(500));
            let run = "bench-secure-step";
            let mut env: Vec<String> = ["env", "serve", "--run", run, "--connect", &endpoint].map(String::from).into();
            env.extend(["--set".into(), "task=\"Pendulum\"".into()]);
            env.extend(login("env"));
            let _env = spawn(&env)?;
            let mut actor = Connection { connect: vec![endpoint.clone()], ..Connection::default() };
            if !matches!(guard, Guard::Open) {
                actor.credentials = Some(secrets.join("actor.cred"));
            }
            if matches!(guard, Guard::LoginOverMutualTls) {
                actor.tls_ca = Some(secrets.join("ca.pem"));
                (actor.tls_cert, actor.tls_key) = (Some(secrets.join("actor.pem")), Some(secrets.join("actor.key")));
            }
            let session = actor.open(Mode::Peer)?;
            let context = RunContext::new(session, run, config("Pendulum", &[])?, StopSignal::default())?;
            wait_until_alive(&context, &[Role::Env]);
            let rejections = Arc::new(Rejections::default());
            let claim =
                claim_instance(&context, "actor", &rejections)?.context("the env server offered no instance")?;
            let mut remote = RemoteEnv::new(&context, "actor", claim, rejections)?;
            let (median, p99) = quantiles(remote_steps(&mut remote, steps)?);
            let name = match guard {
                Guard::Open => "open (tcp)",
                Guard::Login => "logins (tcp, --users)",
                Guard::LoginOverMutualTls => "logins over mutual TLS (tls, --users --mtls)",
            };
            println!("| {name}, round {} | {median:.0} | {p99:.0} |", round + 1);
            drop(remote);
            context.session.close().wait().map_err(|e| anyhow::anyhow!("{e}"))?;
        }
    }
    Ok(())
}

fn remote_steps(env: &mut RemoteEnv, steps: usize) -> anyhow::Result<Vec<Duration>> {
    let mut obs = vec![0.0; env.spec().obs_dim];
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut times = Vec::with_capacity(steps);
    env.reset(0, &mut obs)?;
    while times.len() < steps {
        let action = [rng.random_range(-2.0..2.0f32)];
        let clock = Instant::now();
        let step = env.step(&action, &mut obs)?;
        times.push(clock.elapsed());
        if step.terminated || step.truncated {
            env.reset(times.len() as u64, &mut obs)?;
        }
    }
    Ok(times)
}

fn ping_pong(context: &RunContext, bytes: usize, rounds: usize) -> anyhow::Result<Vec<Duration>> {
    let session = &context.session;
    let replies = session.declare_subscriber("recall-bench/pong").wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    let publisher = session
        .declare_publisher("recall-bench/ping")
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    // Until the pong process has matched our subscriber and publisher.
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        publisher.put(vec![0u8; bytes]).wait().map_err(|e| anyhow::anyhow!("{e}"))?;
        if replies.recv_timeout(Duration::from_millis(100)).map_err(|e| anyhow::anyhow!("{e}"))?.is_some() {
            break;
        }
        if Instant::now() > deadline {
            bail!("the pong process did not answer");
        }
    }
    while replies.try_recv().map_err(|e| anyhow::anyhow!("{e}"))?.is_some() {}
    let mut times = Vec::with_capacity(rounds);
    for _ in 0..rounds {
        let clock = Instant::now();
        publisher.put(vec![1u8; bytes]).wait().map_err(|e| anyhow::anyhow!("{e}"))?;
        replies.recv().map_err(|e| anyhow::anyhow!("{e}"))?;
        times.push(clock.elapsed());
    }
    Ok(times)
}

/// The other end of the raw ping-pong: answers every ping with the same bytes.
pub fn pong(connection: &Connection) -> anyhow::Result<()> {
    let session = connection.open(Mode::Peer)?;
    let publisher = session
        .declare_publisher("recall-bench/pong")
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let pings = session.declare_subscriber("recall-bench/ping").wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    while let Ok(sample) = pings.recv() {
        publisher.put(sample.payload().clone()).wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(())
}

/// Replay ingest while a learner samples, without and with a data directory (the journal
/// written before each acknowledgement), side by side.
pub fn replay(seconds: f64, actors: usize) -> anyhow::Result<()> {
    println!("| replay server | stored while sampling | sample (batch 100, l = 5) | acknowledgement after sending |");
    println!("| --- | --- | --- | --- |");
    for data in [false, true] {
        replay_case(seconds, actors, data)?;
    }
    Ok(())
}

fn replay_case(seconds: f64, actors: usize, with_data: bool) -> anyhow::Result<()> {
    let endpoint = free_endpoint()?;
    let run = "bench-replay";
    let overrides = [
        "train.total_steps=100000000",
        "train.schedule=\"async\"",
        "train.update_after=1000",
        "replay.samples_per_insert=1000",
        "replay.snapshot_every_secs=0",
        "replay.snapshot_every_inserts=0",
        "replay.max_actor_rate=0",
        "algo.history_length=5",
    ];
    let mut args: Vec<String> = ["replay", "--run", run, "--listen", &endpoint].map(String::from).into();
    args.extend(["--set".into(), "task=\"HalfCheetah\"".into()]);
    for o in overrides {
        args.extend(["--set".into(), o.into()]);
    }
    let data = tempfile::tempdir().context("a data directory")?;
    if with_data {
        args.extend(["--data".into(), data.path().display().to_string()]);
    }
    let _replay = spawn(&args)?;
    std::thread::sleep(Duration::from_millis(500));
    let config = config("HalfCheetah", &overrides)?;
    let spec = build(&config.task).spec().clone();
    let session = client(&[endpoint]).open(Mode::Peer)?;
    let context = RunContext::new(session, run, config, StopSignal::default())?;
    wait_until_alive(&context, &[Role::Replay]);
    let stop = Arc::new(AtomicBool::new(false));
    let measuring = Arc::new(AtomicBool::new(false));
    let inserted = Arc::new(AtomicU64::new(0));
    let watcher = {
        let inserted = inserted.clone();
        context
            .session
            .declare_subscriber(context.keys.metrics("replay", "replay0"))
            .callback(move |sample| {
                if let Ok(Metric { body: MetricBody::Replay { inserted: n, .. }, .. }) =
                    Metric::from_json(&sample.payload().to_bytes())
                {
                    inserted.store(n, Ordering::SeqCst);
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?
    };
    let acknowledged = Arc::new(std::sync::Mutex::new(Vec::new()));
    let latencies = std::thread::scope(|scope| -> anyhow::Result<Vec<Duration>> {
        for actor in 0..actors {
            let (context, stop, spec, measuring, acknowledged) = (&context, &stop, &spec, &measuring, &acknowledged);
            scope.spawn(move || {
                synthetic_actor(context, &format!("synthetic{actor}"), spec, stop, measuring, acknowledged)
            });
        }
        let mut drawn = 0;
        let mut latencies = Vec::new();
        let started = Instant::now();
        let measure_from = Duration::from_secs(2);
        let mut at_start = None;
        while started.elapsed().as_secs_f64() < seconds {
            let request = SampleRequest { batch_size: 100, history_length: 5, drawn };
            let clock = Instant::now();
            let replies = context.request_sample(&request)?;
            let mut got_batch = false;
            while let Ok(reply) = replies.recv() {
                if let Ok(sample) = reply.result() {
                    got_batch |=
                        matches!(decode::<SampleReply>(&sample.payload().to_bytes()), Ok(SampleReply::Batch(_)));
                }
            }
            drawn += u64::from(got_batch);
            if got_batch && started.elapsed() > measure_from {
                measuring.store(true, Ordering::Relaxed);
                latencies.push(clock.elapsed());
                at_start.get_or_insert((Instant::now(), inserted.load(Ordering::SeqCst)));
            }
        }
        stop.store(true, Ordering::Relaxed);
        let (from, stored_then) = at_start.context("no batch was sampled")?;
        std::thread::sleep(Duration::from_millis(1100));
        let rate = (inserted.load(Ordering::SeqCst) - stored_then) as f64 / from.elapsed().as_secs_f64();
        let case = if with_data { "with a data directory (journal)" } else { "in memory only" };
        print!("| {case}, {actors} synthetic actors | {rate:.0} transitions/s |");
        Ok(latencies)
    })?;
    let (m, p99) = quantiles(latencies.clone());
    let acks = std::mem::take(&mut *acknowledged.lock().expect("never poisoned"));
    anyhow::ensure!(!acks.is_empty(), "no chunk was acknowledged");
    let (ack_m, ack_p99) = quantiles(acks);
    println!(" median {m:.0} µs, p99 {p99:.0} µs | median {ack_m:.0} µs, p99 {ack_p99:.0} µs |");
    drop(watcher);
    context.session.close().wait().map_err(|e| anyhow::anyhow!("{e}"))
}

/// Chunks a synthetic actor sends ahead of their acknowledgements.
const WINDOW: usize = 64;

/// Sends chunks of 50 HalfCheetah transitions (episodes of 20 chunks) as fast as the replay
/// server acknowledges them, at most [`WINDOW`] ahead, and times each chunk's
/// acknowledgement once `measuring`.
fn synthetic_actor(
    context: &RunContext,
    id: &str,
    spec: &recall_env::TaskSpec,
    stop: &AtomicBool,
    measuring: &AtomicBool,
    acknowledged: &std::sync::Mutex<Vec<Duration>>,
) {
    let Ok(acks) = context.session.declare_subscriber(context.keys.replay_ack(id)).wait() else { return };
    let (o, a, n) = (spec.obs_dim, spec.act_dim, 50);
    let (mut episode, mut seq) = (0, 0);
    let mut in_flight = std::collections::VecDeque::new();
    while !stop.load(Ordering::Relaxed) {
        episode += 1;
        for i in 0..21 {
            let chunk = TransitionChunk {
                life: 0,
                seq,
                oldest_kept: in_flight.front().map_or(seq, |(s, _)| *s),
                ..TransitionChunk::empty(id, episode, 0, o, a)
            };
            // The 21st chunk of an episode carries no transitions and cuts it short.
            let chunk = if i < 20 {
                TransitionChunk {
                    obs: vec![0.1; n * o],
                    act: vec![0.2; n * a],
                    reward: vec![1.0; n],
                    next_obs: vec![0.1; n * o],
                    terminated: vec![false; n],
                    truncated: vec![false; n],
                    ..chunk
                }
            } else {
                TransitionChunk { cut_short: true, ..chunk }
            };
            in_flight.push_back((seq, Instant::now()));
            seq += 1;
            let _ = context.put_bulk(&context.keys.replay_insert(), &chunk);
            // At most WINDOW chunks unacknowledged: the actor waits for the replay server.
            let mut next_ack = acks.try_recv().ok().flatten();
            if next_ack.is_none() && in_flight.len() >= WINDOW {
                next_ack = acks.recv_timeout(Duration::from_secs(1)).ok().flatten();
            }
            while let Some(sample) = next_ack.take() {
                next_ack = acks.try_recv().ok().flatten();
                let Ok(ack) = decode::<InsertAck>(&sample.payload().to_bytes()) else { continue };
                while in_flight.front().is_some_and(|(s, _)| *s < ack.below) {
                    let (_, sent) = in_flight.pop_front().expect("checked above");
                    if measuring.load(Ordering::Relaxed) {
                        acknowledged.lock().expect("never poisoned").push(sent.elapsed());
                    }
                }
            }
        }
    }
}

pub fn broadcast(listeners: usize, rounds: usize) -> anyhow::Result<()> {
    let endpoint = free_endpoint()?;
    let session = Connection::embedded(vec![endpoint.clone()]).open(Mode::Peer)?;
    let config = config("HalfCheetah", &[])?;
    let spec = build(&config.task).spec().clone();
    let agent = Agent::new(&config, spec.obs_dim, spec.act_dim, &spec.action_bounds)?;
    let safetensors = agent.actor_snapshot();
    let acks = session.declare_subscriber("recall-bench/ack/*").wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    let _children: Vec<ChildProcess> = (0..listeners)
        .map(|i| spawn(&["bench", "listen", "--index", &i.to_string(), "--connect", &endpoint].map(String::from)))
        .collect::<anyhow::Result<_>>()?;
    // Every listener answers a hello before the measured rounds.
    let hello = encode(&ParamSnapshot { version: 0, updates: 0, safetensors: safetensors.clone() });
    let mut ready = std::collections::HashSet::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    while ready.len() < listeners {
        session.put("recall-bench/params", hello.clone()).wait().map_err(|e| anyhow::anyhow!("{e}"))?;
        while let Ok(Some(ack)) = acks.recv_timeout(Duration::from_millis(200)) {
            ready.insert(ack.key_expr().to_string());
        }
        if Instant::now() > deadline {
            bail!("only {} of {listeners} listeners answered", ready.len());
        }
    }
    while acks.try_recv().map_err(|e| anyhow::anyhow!("{e}"))?.is_some() {}
    let mut times = Vec::new();
    for version in 1..=rounds as u64 {
        let bytes = encode(&ParamSnapshot { version, updates: version, safetensors: safetensors.clone() });
        let clock = Instant::now();
        session
            .put("recall-bench/params", bytes)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut holding = 0;
        while holding < listeners {
            let ack = acks.recv().map_err(|e| anyhow::anyhow!("{e}"))?;
            let acked = u64::from_le_bytes(ack.payload().to_bytes()[..8].try_into()?);
            holding += usize::from(acked == version);
        }
        times.push(clock.elapsed());
    }
    let (m, p99) = quantiles(times);
    println!(
        "| parameter broadcast (LSTM-TD3 actor, HalfCheetah, {} B) to {listeners} listeners holding the policy | median {:.1} ms, p99 {:.1} ms over {rounds} rounds |",
        hello.len(),
        m / 1e3,
        p99 / 1e3
    );
    session.close().wait().map_err(|e| anyhow::anyhow!("{e}"))
}

/// A broadcast listener: decodes each snapshot, builds the policy, acknowledges.
pub fn listen(connection: &Connection, index: usize) -> anyhow::Result<()> {
    let session = connection.open(Mode::Peer)?;
    let config = config("HalfCheetah", &[])?;
    let spec = build(&config.task).spec().clone();
    let snapshots = session.declare_subscriber("recall-bench/params").wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    let ack_key = format!("recall-bench/ack/{index}");
    while let Ok(sample) = snapshots.recv() {
        let snapshot: ParamSnapshot = decode(&sample.payload().to_bytes())?;
        Policy::from_snapshot(&config, spec.obs_dim, spec.act_dim, &spec.action_bounds, &snapshot.safetensors)?;
        session.put(&ack_key, snapshot.version.to_le_bytes().to_vec()).wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(())
}

pub fn end_to_end(steps: usize) -> anyhow::Result<()> {
    println!("| run | actors | env steps/s | learner updates/s | learner waiting |");
    println!("| --- | --- | --- | --- | --- |");
    for (actors, schedule) in [(1, "sync"), (2, "async")] {
        let total = steps.to_string();
        let overrides = [
            format!("train.total_steps={total}"),
            "train.start_steps=1000".into(),
            "train.test_episodes=1".into(),
            format!("train.schedule=\"{schedule}\""),
            format!("node.actors={actors}"),
        ];
        let overrides: Vec<&str> = overrides.iter().map(String::as_str).collect();
        let config = config("Pendulum/POMDP-FLK(0.2)", &overrides)?;
        let dir = tempfile_dir()?;
        let run_dir = RunDir::create(&dir, &config)?;
        let clock = Instant::now();
        let embedded = Embedded { run: format!("bench-e2e-{actors}"), listen: Vec::new() };
        train(config, &embedded, Some(run_dir), StopSignal::default(), &mut ())?;
        let seconds = clock.elapsed().as_secs_f64();
        let (mut waits, mut updates_per_sec) = (Vec::new(), 0.0);
        for line in std::fs::read_to_string(dir.join("metrics.jsonl"))?.lines() {
            if let Ok(Metric { body: MetricBody::Learner { updates, wait_share, updates_per_sec: u, .. }, .. }) =
                Metric::from_json(line.as_bytes())
                && updates > 0
            {
                waits.push(wait_share);
                updates_per_sec = u;
            }
        }
        let wait = waits.iter().sum::<f64>() / waits.len().max(1) as f64;
        println!(
            "| LSTM-TD3(5), Pendulum/POMDP-FLK(0.2), {steps} steps, {schedule} | {actors} | {:.0} | {updates_per_sec:.1} | {:.0}% |",
            steps as f64 / seconds,
            100.0 * wait
        );
        std::fs::remove_dir_all(&dir)?;
    }
    Ok(())
}

fn tempfile_dir() -> anyhow::Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("recall-bench-e2e-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
