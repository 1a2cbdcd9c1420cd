//! `recall bench scaling`: how a distributed run's throughput changes with the number of
//! actors. For each algorithm, actor count and environments per actor it starts a real
//! `recall router`, `recall env serve`, `recall replay`, `recall learner` and the actors
//! (`recall actor --envs K`) on loopback, lets the run reach its steady state (the learner
//! updating), and measures it from the run's own metrics and `/proc` over a window:
//! environment steps and learner updates per second, the ratio they keep (updates per
//! stored step in the window),
//! the learner's share of time waiting for batches, the parameter broadcast latency to
//! the actors, and the CPU each kind of process used. A plot of both rates against the
//! number of actors is written beside the table.
//!
//! With `acting_only` the learner makes no updates (the policy stays its initial one and
//! nothing holds the actors back) and every action comes from the policy: it measures
//! what the actors and env servers can do alone, for instance against `--envs`.

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, ensure};
use recall_lab::plot::{Scaling, ScalingPoint};
use recall_node::{Connection, Mode, RunContext, StopSignal};
use recall_proto::{Metric, MetricBody};
use zenoh::Wait;

use super::bench_net::{ChildProcess, Usage, free_endpoint, spawn_logged, usage};

/// One case of the sweep.
struct Case<'a> {
    algo: &'a str,
    actors: usize,
    envs: usize,
}

/// What the window of one case measured.
struct Measured {
    steps_per_sec: f64,
    updates_per_sec: f64,
    /// Batches drawn per transition stored, in the window.
    held_ratio: f64,
    learner_waiting: f64,
    /// Median and largest of the actors' reported broadcast latencies, in ms.
    broadcast_ms: Option<(f64, f64)>,
    /// Cores used by the learner, the actors, the env server, the replay server, the router.
    cores: [f64; 5],
}

pub struct Sweep<'a> {
    pub task: &'a str,
    pub algos: &'a [String],
    pub actors: &'a [usize],
    pub envs: &'a [usize],
    pub seconds: f64,
    pub plot: &'a Path,
    pub acting_only: bool,
    /// `replay.samples_per_insert`: below 1 the learner owes less than an update a step,
    /// so the actors, not the learner, limit the run.
    pub samples_per_insert: f64,
}

pub fn scaling(sweep: &Sweep<'_>) -> anyhow::Result<()> {
    ensure!(sweep.seconds > 0.0, "--seconds must be positive");
    println!(
        "| algorithm | actors × envs | env steps/s | updates/s | ratio held | learner waiting | broadcast to actors (median, max) | cores: learner, actors, env, replay, router | limited by |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    let mut points = Vec::new();
    for algo in sweep.algos {
        for &envs in sweep.envs {
            for &actors in sweep.actors {
                let case = Case { algo, actors, envs };
                let logs = tempfile::tempdir().context("a directory for the processes' logs")?;
                let measured = match measure(sweep, &case, logs.path()) {
                    Ok(measured) => measured,
                    Err(error) => {
                        let kept = logs.keep();
                        return Err(error.context(format!("the processes' logs: {}", kept.display())));
                    }
                };
                print_row(&case, &measured, sweep.acting_only);
                points.push(ScalingPoint {
                    case: format!("{}, {envs} env{} per actor", label(algo), if envs == 1 { "" } else { "s" }),
                    actors,
                    steps_per_sec: measured.steps_per_sec,
                    updates_per_sec: measured.updates_per_sec,
                });
            }
        }
    }
    let title = format!(
        "Distributed runs on {} against the number of actors (replay.samples_per_insert = {})",
        sweep.task, sweep.samples_per_insert
    );
    let written = Scaling::new(&points, title).save(sweep.plot)?;
    let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    println!("\nwrote {}", names.join(" and "));
    Ok(())
}

fn label(algo: &str) -> &str {
    match algo {
        "lstm-td3" => "LSTM-TD3(5)",
        "td3" => "TD3",
        other => other,
    }
}

fn print_row(case: &Case<'_>, m: &Measured, acting_only: bool) {
    let broadcast = m.broadcast_ms.map_or("n/a".into(), |(median, max)| format!("{median:.1} ms, {max:.1} ms"));
    let total: f64 = m.cores.iter().sum();
    let limit = if acting_only {
        format!("acting alone: {:.0} steps/s per core", m.steps_per_sec / total)
    } else if total > 1.8 {
        "the cores: both are busy".into()
    } else if m.learner_waiting < 0.1 {
        "the learner: it never waits for data".into()
    } else {
        "the actors: the learner waits for data".into()
    };
    let [learner, actors, env, replay, router] = m.cores;
    let learning = if acting_only {
        "none | n/a | n/a | n/a".to_string()
    } else {
        format!("{:.1} | {:.2} | {:.0}% | {broadcast}", m.updates_per_sec, m.held_ratio, 100.0 * m.learner_waiting)
    };
    println!(
        "| {} | {} × {} | {:.0} | {learning} | {learner:.2}, {actors:.2}, {env:.2}, {replay:.2}, {router:.2} (total {total:.2}) | {limit} |",
        label(case.algo),
        case.actors,
        case.envs,
        m.steps_per_sec,
    );
}

/// A child `recall` process whose warnings and errors go to `logs/<name>.log`.
fn spawn(args: &[String], logs: &Path, name: &str) -> anyhow::Result<ChildProcess> {
    spawn_logged(args, &logs.join(format!("{name}.log")))
}

fn measure(sweep: &Sweep<'_>, case: &Case<'_>, logs: &Path) -> anyhow::Result<Measured> {
    let endpoint = free_endpoint()?;
    let run = format!("bench-scaling-{}-{}x{}", case.algo, case.actors, case.envs);
    let mut sets = vec![
        format!("task=\"{}\"", sweep.task),
        format!("algo.name=\"{}\"", case.algo),
        "algo.history_length=5".into(),
        "train.schedule=\"async\"".into(),
        "train.total_steps=100000000".into(),
        format!("train.start_steps={}", if sweep.acting_only { 0 } else { 1000 }),
        format!("train.update_after={}", if sweep.acting_only { 1_000_000_000 } else { 1000 }),
        "train.checkpoint_every=0".into(),
        format!("node.envs_per_actor={}", case.envs),
        format!("replay.samples_per_insert={}", sweep.samples_per_insert),
    ];
    sets.iter_mut().for_each(|set| *set = format!("--set={set}"));
    let role = |name: &[&str], extra: &[String]| {
        let mut args: Vec<String> = name.iter().map(|s| s.to_string()).collect();
        args.extend(["--run".into(), run.clone(), "--connect".into(), endpoint.clone()]);
        args.extend(sets.iter().cloned());
        args.extend(extra.iter().cloned());
        args
    };
    let router = spawn(&["router".into(), "--listen".into(), endpoint.clone()], logs, "router")?;
    std::thread::sleep(Duration::from_millis(500));
    let connection = Connection { mode: Some(Mode::Client), connect: vec![endpoint.clone()], ..Connection::default() };
    let config = super::bench_net::config(sweep.task, &[])?;
    let context = RunContext::new(connection.open(Mode::Client)?, &run, config, StopSignal::default())?;
    let seen: Arc<Mutex<Vec<(Instant, MetricBody)>>> = Arc::default();
    let _metrics = {
        let seen = seen.clone();
        context
            .session
            .declare_subscriber(context.keys.all_metrics())
            .callback(move |sample| {
                if let Ok(metric) = Metric::from_json(&sample.payload().to_bytes()) {
                    seen.lock().expect("never poisoned").push((Instant::now(), metric.body));
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?
    };
    let instances = (case.actors * case.envs).to_string();
    let runs_dir = logs.join("runs").display().to_string();
    let env = spawn(&role(&["env", "serve"], &["--instances".into(), instances]), logs, "env")?;
    let replay = spawn(&role(&["replay"], &[]), logs, "replay")?;
    let learner = spawn(&role(&["learner"], &["--runs-dir".into(), runs_dir]), logs, "learner")?;
    let actors: Vec<ChildProcess> = (0..case.actors)
        .map(|i| spawn(&role(&["actor"], &["--index".into(), i.to_string()]), logs, &format!("actor{i}")))
        .collect::<anyhow::Result<_>>()?;
    // The steady state: the learner has been updating (or, acting only, every actor
    // acting) for a few seconds.
    let deadline = Instant::now() + Duration::from_secs(180);
    let steady = || {
        let seen = seen.lock().expect("never poisoned");
        if sweep.acting_only {
            seen.iter().filter(|(_, m)| matches!(m, MetricBody::Actor { steps, .. } if *steps > 0)).count()
                >= case.actors
        } else {
            seen.iter().any(|(_, m)| matches!(m, MetricBody::Learner { updates, .. } if *updates > 0))
        }
    };
    while !steady() {
        ensure!(Instant::now() < deadline, "no steady state within 180 s");
        for (name, process) in [("learner", &learner), ("replay", &replay), ("env", &env)] {
            let exited = std::fs::metadata(format!("/proc/{}", process.0.id())).is_err();
            ensure!(!exited, "the {name} exited");
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    std::thread::sleep(Duration::from_secs(3));
    let groups: [Vec<u32>; 5] = [
        vec![learner.0.id()],
        actors.iter().map(|a| a.0.id()).collect(),
        vec![env.0.id()],
        vec![replay.0.id()],
        vec![router.0.id()],
    ];
    let cpu =
        |pids: &[u32]| -> anyhow::Result<f64> { pids.iter().map(|&pid| usage(pid).map(|u: Usage| u.cpu_secs)).sum() };
    let before: Vec<f64> = groups.iter().map(|g| cpu(g)).collect::<anyhow::Result<_>>()?;
    let (from, skip) = (Instant::now(), seen.lock().expect("never poisoned").len());
    std::thread::sleep(Duration::from_secs_f64(sweep.seconds));
    let window = from.elapsed().as_secs_f64();
    let after: Vec<f64> = groups.iter().map(|g| cpu(g)).collect::<anyhow::Result<_>>()?;
    let in_window: Vec<(Instant, MetricBody)> = seen.lock().expect("never poisoned")[skip..].to_vec();
    drop((actors, learner, replay, env));
    context.session.close().wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    drop(router);
    let mut cores = [0.0; 5];
    for (i, core) in cores.iter_mut().enumerate() {
        *core = (after[i] - before[i]) / window;
    }
    summarise(&in_window, cores)
}

/// The rates between the first and last report of a kind in the window.
fn rate(reports: &[(Instant, f64)]) -> Option<f64> {
    let (first, last) = (reports.first()?, reports.last()?);
    let seconds = last.0.duration_since(first.0).as_secs_f64();
    (seconds > 0.5).then(|| (last.1 - first.1) / seconds)
}

fn summarise(window: &[(Instant, MetricBody)], cores: [f64; 5]) -> anyhow::Result<Measured> {
    let mut inserted = Vec::new();
    let mut updates = Vec::new();
    let (mut waits, mut latencies) = (Vec::new(), Vec::new());
    for (at, body) in window {
        match body {
            MetricBody::Replay { inserted: n, .. } => inserted.push((*at, *n as f64)),
            MetricBody::Learner { updates: n, wait_share, .. } => {
                updates.push((*at, *n as f64));
                waits.push(*wait_share);
            }
            MetricBody::Actor { params_latency_ms, .. } if *params_latency_ms > 0.0 => {
                latencies.push(*params_latency_ms)
            }
            _ => {}
        }
    }
    let steps_per_sec = rate(&inserted).context("too few replay metrics in the window: make --seconds longer")?;
    let updates_per_sec = rate(&updates).unwrap_or(0.0);
    latencies.sort_by(f64::total_cmp);
    let broadcast_ms =
        (!latencies.is_empty()).then(|| (latencies[latencies.len() / 2], latencies[latencies.len() - 1]));
    Ok(Measured {
        steps_per_sec,
        updates_per_sec,
        // In the window, not since the start: the start steps and the tolerance the
        // learner lags by weigh on the whole run's ratio for a long time.
        held_ratio: updates_per_sec / steps_per_sec,
        learner_waiting: waits.iter().sum::<f64>() / waits.len().max(1) as f64,
        broadcast_ms,
        cores,
    })
}
