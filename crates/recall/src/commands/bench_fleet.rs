//! `recall bench fleet`: the distributed design past this machine's cores. For each fleet
//! size it starts a real `recall router`, `recall replay` and `recall env serve`, then N
//! simulated actors in this process, each with its own Zenoh session as a rollout worker
//! has: each claims an instance, declares its liveliness, and sends recorded HalfCheetah
//! transitions at a fixed rate through the actor's own [`Outbox`] (numbered chunks, kept
//! until acknowledged, sent again after a silence), with no physics and no forward pass.
//! Meanwhile a parameter snapshot of LSTM-TD3's actor is broadcast every second.
//!
//! It reports claims served, transitions stored per second, the acknowledgement latency,
//! the broadcast time to all N (each simulated actor decodes every snapshot), and the
//! router's and replay server's CPU and memory; then it checks that every transition sent
//! was stored exactly once and fails otherwise.

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail, ensure};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use recall_algo::Agent;
use recall_env::build;
use recall_node::context::Rejections;
use recall_node::convert::append_step;
use recall_node::outbox::Outbox;
use recall_node::remote_env::claim_instance;
use recall_node::{Connection, Mode, Role, RunContext, StopSignal};
use recall_proto::{
    EnvCommand, EpisodeSummary, Metric, MetricBody, ParamSnapshot, StepCommand, TransitionChunk, decode, encode,
};
use recall_run::rollout::Acting;
use recall_run::{EpisodeRunner, StepRecord};
use zenoh::Wait;

use super::bench_net::{free_endpoint, quantiles, spawn_logged as spawn, usage};

const RUN: &str = "bench-fleet";
/// Transitions per chunk, as `node.chunk_size`'s default.
const CHUNK: usize = 50;
/// Simulated actor `i` opens its session `i` times this after the first.
const OPEN_EVERY: Duration = Duration::from_millis(10);
/// The recorded episode every simulated actor replays.
const EPISODE: usize = 1000;

/// The config every process of the bench runs: nothing holds inserts back (no learner).
const OVERRIDES: [&str; 6] = [
    "task=\"HalfCheetah\"",
    "train.schedule=\"async\"",
    "train.total_steps=1000000000",
    "train.update_after=1000000000",
    "replay.snapshot_every_secs=0",
    "replay.snapshot_every_inserts=0",
];

pub fn fleet(actor_counts: &[usize], rate: f64, seconds: f64) -> anyhow::Result<()> {
    ensure!(rate > 0.0 && seconds > 0.0, "--rate and --seconds must be positive");
    let recorded = record_episode()?;
    println!(
        "| actors | claims served | stored | acknowledgement | broadcast to all | router CPU, peak memory | replay CPU, peak memory | this process's CPU |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    for &actors in actor_counts {
        let logs = tempfile::tempdir().context("a directory for the processes' logs")?;
        if let Err(error) = fleet_case(actors, rate, seconds, &recorded, logs.path()) {
            let kept = logs.keep();
            return Err(error.context(format!("{actors} simulated actors (the processes' logs: {})", kept.display())));
        }
    }
    Ok(())
}

/// One HalfCheetah episode under uniform random actions, as an actor would have sent it.
fn record_episode() -> anyhow::Result<Vec<StepRecord>> {
    let config = super::bench_net::config("HalfCheetah", &[])?;
    let mut runner = EpisodeRunner::new(build(&config.task), 0, EPISODE);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    runner.reset(0, 0)?;
    let records: Vec<StepRecord> =
        (0..EPISODE).map(|_| runner.step(Acting::Uniform(&mut rng))).collect::<Result<_, _>>()?;
    let ends = records.iter().position(|r| r.terminated || r.truncated);
    ensure!(ends == Some(EPISODE - 1), "the recorded HalfCheetah episode ended after {ends:?} steps, not {EPISODE}");
    Ok(records)
}

/// What every simulated actor shares with the bench.
struct Shared {
    stop: AtomicBool,
    /// Simulated actors ready to send (claimed, subscribed).
    ready: AtomicUsize,
    /// From then on acknowledgements are timed.
    measuring: AtomicBool,
    acks: Mutex<Vec<Duration>>,
    /// (version, when a simulated actor had decoded it).
    arrivals: Arc<Mutex<Vec<(u64, Instant)>>>,
}

/// What one simulated actor did.
struct Sent {
    id: String,
    claimed: Option<Duration>,
    transitions: u64,
    resent: u64,
}

fn fleet_case(actors: usize, rate: f64, seconds: f64, recorded: &[StepRecord], logs: &Path) -> anyhow::Result<()> {
    let endpoint = free_endpoint()?;
    let router = spawn(&["router".into(), "--listen".into(), endpoint.clone()], &logs.join("router.log"))?;
    std::thread::sleep(Duration::from_millis(500));
    let role = |role: &[&str], extra: &[&str]| {
        let mut args: Vec<String> = role.iter().map(|s| s.to_string()).collect();
        args.extend(["--run", RUN, "--connect", &endpoint].map(String::from));
        for o in OVERRIDES {
            args.extend(["--set".into(), o.into()]);
        }
        args.extend(extra.iter().map(|s| s.to_string()));
        args
    };
    let replay = spawn(&role(&["replay"], &[]), &logs.join("replay.log"))?;
    let _env = spawn(&role(&["env", "serve"], &["--instances", &actors.to_string()]), &logs.join("env.log"))?;
    let config = super::bench_net::config("HalfCheetah", &OVERRIDES[1..])?;
    let connection = Connection { mode: Some(Mode::Client), connect: vec![endpoint.clone()], ..Connection::default() };
    let context = RunContext::new(connection.open(Mode::Client)?, RUN, config.clone(), StopSignal::default())?;
    recall_node::all_in_one::wait_until_alive(&context, &[Role::Replay, Role::Env]);
    let replay_metric: Arc<Mutex<Option<(Instant, MetricBody)>>> = Arc::default();
    let _watcher = {
        let latest = replay_metric.clone();
        context
            .session
            .declare_subscriber(context.keys.metrics("replay", "replay0"))
            .callback(move |sample| {
                if let Ok(metric @ Metric { body: MetricBody::Replay { .. }, .. }) =
                    Metric::from_json(&sample.payload().to_bytes())
                {
                    *latest.lock().expect("never poisoned") = Some((Instant::now(), metric.body));
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?
    };
    let spec = build(&config.task).spec().clone();
    let snapshot = Agent::new(&config, spec.obs_dim, spec.act_dim, &spec.action_bounds)?.actor_snapshot();
    let shared = Shared {
        stop: AtomicBool::new(false),
        ready: AtomicUsize::new(0),
        measuring: AtomicBool::new(false),
        acks: Mutex::default(),
        arrivals: Arc::default(),
    };
    let (sent, published, window, usage_before, usage_after, stored_in_window) =
        std::thread::scope(|scope| -> anyhow::Result<_> {
            let handles: Vec<_> = (0..actors)
                .map(|i| {
                    let (shared, connection, config) = (&shared, &connection, &config);
                    scope.spawn(move || simulated_actor(i, connection, config, rate, recorded, shared))
                })
                .collect();
            let deadline = Instant::now() + Duration::from_secs(60 + actors as u64 / 2);
            while shared.ready.load(Ordering::SeqCst) < actors {
                if Instant::now() > deadline || handles.iter().any(|h| h.is_finished()) {
                    shared.stop.store(true, Ordering::SeqCst);
                    bail!("only {} of {actors} simulated actors got ready", shared.ready.load(Ordering::SeqCst));
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            // A second of sending before measuring: every actor's first acknowledgement.
            std::thread::sleep(Duration::from_secs(1));
            shared.measuring.store(true, Ordering::SeqCst);
            let stored = || match &*replay_metric.lock().expect("never poisoned") {
                Some((at, MetricBody::Replay { inserted, .. })) => Some((*at, *inserted)),
                _ => None,
            };
            let processes = [router.0.id(), replay.0.id(), std::process::id()];
            let usage_before = processes.map(usage);
            let (started, stored_at_start) = (Instant::now(), stored());
            let mut published = BTreeMap::new();
            let mut version = 0;
            while started.elapsed().as_secs_f64() < seconds {
                version += 1;
                let bytes = encode(&ParamSnapshot { version, updates: version, safetensors: snapshot.clone() });
                published.insert(version, Instant::now());
                context.put_bytes(&context.keys.params(), bytes)?;
                std::thread::sleep(Duration::from_secs(1).min(Duration::from_secs_f64(seconds / 2.0)));
            }
            let window = started.elapsed();
            let usage_after = processes.map(usage);
            let stored_at_end = stored();
            shared.stop.store(true, Ordering::SeqCst);
            let sent: Vec<Sent> = handles
                .into_iter()
                .map(|h| h.join().expect("a simulated actor panicked"))
                .collect::<anyhow::Result<_>>()?;
            let stored_in_window = match (stored_at_start, stored_at_end) {
                (Some((from, a)), Some((to, b))) if to > from => Some((b - a) as f64 / (to - from).as_secs_f64()),
                _ => None,
            };
            Ok((sent, published, window, usage_before, usage_after, stored_in_window))
        })?;
    // Every transition sent was stored once: the replay server's count by actor says so,
    // once its metrics come after the last acknowledgement.
    let settled = Instant::now();
    let deadline = settled + Duration::from_secs(10);
    let by_actor = loop {
        if let Some((at, MetricBody::Replay { stored_by_actor, gaps, .. })) =
            &*replay_metric.lock().expect("never poisoned")
            && *at > settled + Duration::from_millis(1100)
        {
            ensure!(*gaps == 0, "the replay server counted {gaps} chunks that never came");
            break stored_by_actor.clone();
        }
        ensure!(Instant::now() < deadline, "no replay metrics after the simulated actors stopped");
        std::thread::sleep(Duration::from_millis(100));
    };
    for actor in &sent {
        let stored = by_actor.get(&actor.id).copied().unwrap_or(0);
        ensure!(
            stored == actor.transitions,
            "{} sent {} transitions, the replay server stored {stored}",
            actor.id,
            actor.transitions
        );
    }
    let claims: Vec<Duration> = sent.iter().filter_map(|s| s.claimed).collect();
    let arrivals = std::mem::take(&mut *shared.arrivals.lock().expect("never poisoned"));
    let mut broadcast = Vec::new();
    let mut incomplete = 0;
    for (version, at) in &published {
        let times: Vec<Instant> = arrivals.iter().filter(|(v, _)| v == version).map(|(_, t)| *t).collect();
        match times.iter().max() {
            Some(last) if times.len() == actors => broadcast.push(last.duration_since(*at)),
            _ => incomplete += 1,
        }
    }
    let acks = std::mem::take(&mut *shared.acks.lock().expect("never poisoned"));
    ensure!(!acks.is_empty(), "no chunk was acknowledged while measuring");
    let (ack_median, ack_p99) = quantiles(acks);
    let cpu = |i: usize| (usage_after[i].as_ref().ok(), usage_before[i].as_ref().ok());
    let cell = |i: usize| match cpu(i) {
        (Some(after), Some(before)) => format!(
            "{:.0}% of a core, {:.0} MiB",
            100.0 * (after.cpu_secs - before.cpu_secs) / window.as_secs_f64(),
            after.peak_mib
        ),
        _ => "n/a".into(),
    };
    let broadcast = match broadcast.is_empty() {
        true => format!("never all {actors}"),
        false => {
            let (m, p99) = quantiles(broadcast);
            let missed =
                if incomplete > 0 { format!(" ({incomplete} of {} not all)", published.len()) } else { String::new() };
            format!("median {:.1} ms, p99 {:.1} ms{missed}", m / 1e3, p99 / 1e3)
        }
    };
    let resent: u64 = sent.iter().map(|s| s.resent).sum();
    let stored = stored_in_window.map_or("n/a".into(), |r| format!("{r:.0} transitions/s"));
    println!(
        "| {actors} at {rate} steps/s | {} of {actors}, median {:.0} ms | {stored} (offered {:.0}), {resent} chunks resent | median {:.1} ms, p99 {:.1} ms | {broadcast} | {} | {} | {} |",
        claims.len(),
        quantiles(if claims.is_empty() { vec![Duration::ZERO] } else { claims }).0 / 1e3,
        actors as f64 * rate,
        ack_median / 1e3,
        ack_p99 / 1e3,
        cell(0),
        cell(1),
        cell(2),
    );
    context.session.close().wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    drop((router, replay));
    Ok(())
}

/// One simulated actor: claims an instance, then sends the recorded episode's transitions
/// at `rate` per second in chunks of [`CHUNK`] until told to stop, and waits for what is
/// unacknowledged.
fn simulated_actor(
    index: usize,
    connection: &Connection,
    config: &recall_config::RunConfig,
    rate: f64,
    recorded: &[StepRecord],
    shared: &Shared,
) -> anyhow::Result<Sent> {
    let id = format!("fleet{index}");
    // A fleet comes up over a few seconds: a router refuses handshakes beyond the 100 it
    // has pending at once (Zenoh's `transport/unicast/accept_pending`).
    std::thread::sleep(OPEN_EVERY * index as u32);
    let context = RunContext::new(connection.open(Mode::Client)?, RUN, config.clone(), StopSignal::default())?;
    let rejections = Arc::new(Rejections::default());
    let _alive = context
        .session
        .liveliness()
        .declare_token(context.keys.alive(Role::Actor.as_str(), &id))
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let asked = Instant::now();
    let claim = claim_instance(&context, &id, &rejections)?;
    let claimed = claim.as_ref().map(|_| asked.elapsed());
    let arrivals = shared.arrivals.clone();
    let _params = context
        .session
        .declare_subscriber(context.keys.params())
        .callback(move |sample| {
            if let Ok(snapshot) = decode::<ParamSnapshot>(&sample.payload().to_bytes()) {
                arrivals.lock().expect("never poisoned").push((snapshot.version, Instant::now()));
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut outbox = Outbox::new(&context, &id, rejections)?;
    shared.ready.fetch_add(1, Ordering::SeqCst);
    let every = Duration::from_secs_f64(CHUNK as f64 / rate);
    // Actors start spread over one chunk's interval, as a fleet started by hand would.
    let mut next = Instant::now() + every.mul_f64(index as f64 * 0.618 % 1.0);
    let mut in_flight: VecDeque<Instant> = VecDeque::new();
    let (mut chunks, mut episode) = (0usize, 0u64);
    while !shared.stop.load(Ordering::SeqCst) {
        let now = Instant::now();
        if now < next {
            outbox.wait_for_ack(&context, (next - now).min(Duration::from_millis(20)))?;
        } else {
            next += every;
            let at = (chunks * CHUNK) % EPISODE;
            let mut chunk = TransitionChunk::empty(&id, episode, 0, recorded[0].obs.len(), recorded[0].act.len());
            recorded[at..at + CHUNK].iter().for_each(|record| append_step(&mut chunk, record));
            chunks += 1;
            if at + CHUNK == EPISODE {
                chunk.episode_end = Some(EpisodeSummary { ret: 0.0, len: EPISODE as u32 });
                episode += 1;
            }
            in_flight.push_back(Instant::now());
            outbox.send(&context, chunk)?;
        }
        // Acknowledgements are cumulative: what is no longer unacknowledged was, in order.
        let acknowledged = in_flight.len().saturating_sub(outbox.unacked() as usize / CHUNK);
        for sent in in_flight.drain(..acknowledged) {
            if shared.measuring.load(Ordering::Relaxed) {
                shared.acks.lock().expect("never poisoned").push(sent.elapsed());
            }
        }
    }
    outbox.settle(&context, Duration::from_secs(5));
    if let Some(claim) = claim {
        let release = EnvCommand { actor: id.clone(), episode: 0, step: 0, command: StepCommand::Release };
        context.put(&context.keys.env_command(&claim.env_id), &release)?;
    }
    let sent = Sent { id, claimed, transitions: outbox.sent, resent: outbox.resent };
    context.session.close().wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(sent)
}
