//! Sampling speed of a full replay store at the paper's sizes: 10^6 transitions of Ant
//! (observation 28, action 8) in 1000-step episodes, batches of 100, history lengths 5, 0 and 1.
//! Throughput is reported per batch, so criterion's `elem/s` reads as batches per second. The
//! target is at least 20 000 batches/s on one core for `l = 5`.
//!
//! Run with `cargo bench -p recall-replay --bench sample -- --quick`.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recall_replay::{Batch, EpisodeStore, Transition};

const CAPACITY: usize = 1_000_000;
const OBS: usize = 28;
const ACT: usize = 8;
const EPISODE: usize = 1000;
const BATCH: usize = 100;

/// A store filled to capacity with random 1000-step episodes, each ending at the time limit.
fn full_store() -> EpisodeStore {
    let mut store = EpisodeStore::new(CAPACITY, OBS, ACT).expect("valid store sizes");
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut random = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect() };
    for episode in 0..(CAPACITY / EPISODE) as u64 {
        let mut obs = random(OBS);
        for t in 0..EPISODE {
            let (act, next_obs) = (random(ACT), random(OBS));
            let transition = Transition {
                obs: &obs,
                act: &act,
                reward: act[0],
                next_obs: &next_obs,
                terminated: false,
                truncated: t + 1 == EPISODE,
            };
            store.insert(episode, &transition).expect("finite, well-sized transition");
            obs = next_obs;
        }
    }
    store
}

fn sample(c: &mut Criterion) {
    let store = full_store();
    eprintln!(
        "replay store: {} transitions, {} bytes per transition, {:.1} MiB in all",
        store.len(),
        store.memory_bytes() / store.capacity(),
        store.memory_bytes() as f64 / (1024.0 * 1024.0)
    );
    let mut group = c.benchmark_group("sample");
    group.throughput(Throughput::Elements(1));
    for l in [5, 0, 1] {
        let mut batch = Batch::new(BATCH, l, OBS, ACT);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        group.bench_function(BenchmarkId::new(format!("batch{BATCH}"), format!("l{l}")), |b| {
            b.iter(|| {
                store.sample(&mut rng, l, &mut batch).expect("batch built from the store's sizes");
                black_box(&batch);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, sample);
criterion_main!(benches);
