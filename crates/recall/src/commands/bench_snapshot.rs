//! `recall bench snapshot`: a replay snapshot of a full store of HalfCheetah transitions,
//! written the way the replay server writes one (a piece per round, between inserts and
//! sample requests), then loaded back. Prints the longest and median pause a round spends
//! on the snapshot, the write and load rates, and the bytes per transition.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Context;
use indicatif::ProgressBar;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recall_env::build;
use recall_node::replay::snapshot::{self, Header, Identity, SnapshotWriter};
use recall_node::replay::{SNAPSHOT_PIECE_SLOTS, ServerState};
use recall_replay::{Batch, EpisodeStore, SlotCopier, Transition};

use crate::progress_bar::progress_bar;

/// Transitions inserted and batches sampled per round, as a busy replay server does.
const INSERTS_PER_ROUND: usize = 50;
const EPISODE_STEPS: usize = 1000;

pub fn run(transitions: usize, dir: Option<&Path>) -> anyhow::Result<()> {
    let task = "HalfCheetah".parse().expect("a task name");
    let spec = build(&task).spec().clone();
    let (o, a) = (spec.obs_dim, spec.act_dim);
    let temporary =
        tempfile::tempdir_in(dir.unwrap_or(&std::env::temp_dir())).context("a directory for the snapshot")?;
    let dir = temporary.path();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut store = EpisodeStore::new(transitions, o, a)?;
    let bar = bar(transitions as u64, "filling the store");
    let mut next = 0u64;
    for _ in 0..transitions {
        insert(&mut store, &mut rng, next, o, a)?;
        next += 1;
        if next.is_multiple_of(10_000) {
            bar.set_position(next);
        }
    }
    bar.finish_and_clear();

    let identity = Identity { run: "bench".into(), task: task.to_string(), seed: 0, capacity: transitions as u64 };
    let started = Instant::now();
    let (head, mut copier) = SlotCopier::start(&store);
    let header = Header { identity: identity.clone(), journal: 0, state: ServerState::default(), store: head };
    let writer = SnapshotWriter::start(dir, &header)?;
    let mut batch = Batch::new(100, 5, o, a);
    let mut pauses = Vec::new();
    while !copier.done() {
        let pause = Instant::now();
        if let Some(piece) = copier.next_piece(&store, SNAPSHOT_PIECE_SLOTS) {
            writer.send(piece);
        }
        pauses.push(pause.elapsed());
        for _ in 0..INSERTS_PER_ROUND {
            let pause = Instant::now();
            while copier.must_copy_before_insert(&store) {
                writer.send(copier.next_piece(&store, SNAPSHOT_PIECE_SLOTS).expect("a slot to copy"));
            }
            let copied_ahead = pause.elapsed();
            if copied_ahead > Duration::from_micros(50) {
                pauses.push(copied_ahead);
            }
            insert(&mut store, &mut rng, next, o, a)?;
            next += 1;
        }
        store.sample(&mut rng, 5, &mut batch)?;
    }
    let copied = started.elapsed();
    let bytes = writer.finish().join().map_err(|_| anyhow::anyhow!("the snapshot thread panicked"))??;
    let written = started.elapsed();

    let path = dir.join(snapshot::FILE_NAME);
    let loading = Instant::now();
    let (_, loaded) = snapshot::load(&path, &identity).map_err(anyhow::Error::new)?;
    let load_secs = loading.elapsed().as_secs_f64();
    anyhow::ensure!(loaded.len() == transitions, "the loaded store holds {} transitions", loaded.len());

    pauses.sort_unstable();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let mb = bytes as f64 / 1e6;
    println!(
        "| transitions | bytes per transition | snapshot | longest pause | median pause | rounds | copied in | written in (rate) | loaded in (rate) |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    println!(
        "| {transitions} | {:.0} | {mb:.0} MB | {:.1} ms | {:.2} ms | {} | {:.2} s | {:.2} s ({:.0} MB/s) | {load_secs:.2} s ({:.0} MB/s) |",
        bytes as f64 / transitions as f64,
        ms(*pauses.last().unwrap_or(&Duration::ZERO)),
        ms(pauses[pauses.len() / 2]),
        pauses.len(),
        copied.as_secs_f64(),
        written.as_secs_f64(),
        mb / written.as_secs_f64(),
        mb / load_secs,
    );
    Ok(())
}

/// One transition of an episode of `EPISODE_STEPS`, with values drawn at random.
fn insert(store: &mut EpisodeStore, rng: &mut ChaCha8Rng, n: u64, o: usize, a: usize) -> anyhow::Result<()> {
    let obs: Vec<f32> = (0..o).map(|_| rng.random_range(-1.0..1.0)).collect();
    let act: Vec<f32> = (0..a).map(|_| rng.random_range(-1.0..1.0)).collect();
    let next_obs: Vec<f32> = (0..o).map(|_| rng.random_range(-1.0..1.0)).collect();
    let last = (n as usize + 1).is_multiple_of(EPISODE_STEPS);
    let transition = Transition {
        obs: &obs,
        act: &act,
        reward: rng.random(),
        next_obs: &next_obs,
        terminated: false,
        truncated: last,
    };
    store.insert(n / EPISODE_STEPS as u64, &transition)?;
    Ok(())
}

fn bar(len: u64, message: &'static str) -> ProgressBar {
    let bar = progress_bar(len, "{pos}/{len} {msg}");
    bar.set_message(message);
    bar
}
