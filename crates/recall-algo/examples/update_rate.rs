//! Updates per second of LSTM-TD3(5) and TD3 with the paper's network sizes at HalfCheetah's
//! sizes (observation 26, action 6) and batch 100, on random batches whose histories are full.
//!
//! `RAYON_NUM_THREADS=1 cargo run -p recall-algo --release --example update_rate` measures one
//! thread, the figure the benchmark targets quote (LSTM-TD3(5) >= 21/s, TD3 >= 210/s).

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recall_algo::{Agent, Batch};
use recall_config::{Algorithm, RunConfig};
use recall_env::ActionBounds;

const OBS: usize = 26;
const ACT: usize = 6;

fn random_batch(rng: &mut ChaCha8Rng, batch_size: usize, history_length: usize) -> Batch {
    let mut batch = Batch::new(batch_size, history_length, OBS, ACT);
    for buf in [
        &mut batch.obs,
        &mut batch.act,
        &mut batch.rew,
        &mut batch.next_obs,
        &mut batch.hist_obs,
        &mut batch.hist_act,
        &mut batch.next_hist_obs,
        &mut batch.next_hist_act,
    ] {
        buf.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
    }
    batch.hist_len.fill(history_length as u32);
    batch.next_hist_len.fill(history_length as u32);
    batch
}

fn measure(name: &str, algo: Algorithm, history_length: usize, updates: usize) {
    let mut config = RunConfig::default();
    config.algo.name = algo;
    config.algo.history_length = history_length;
    let mut agent = Agent::new(&config, OBS, ACT, &ActionBounds::symmetric(ACT, 1.0)).expect("agent");
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let batches: Vec<Batch> = (0..8).map(|_| random_batch(&mut rng, config.algo.batch_size, history_length)).collect();
    for batch in batches.iter().take(4) {
        agent.update(batch).expect("warm-up update");
    }
    let (start, cpu_start) = (Instant::now(), process_cpu_seconds());
    for k in 0..updates {
        agent.update(&batches[k % batches.len()]).expect("update");
    }
    let wall = updates as f64 / start.elapsed().as_secs_f64();
    let cpu = cpu_start.zip(process_cpu_seconds()).map(|(a, b)| updates as f64 / (b - a));
    let cpu = cpu.map_or(String::new(), |c| format!(", {c:.1} per CPU-second"));
    println!(
        "{name}: {wall:.1} updates/s{cpu} ({updates} updates, batch {}, obs {OBS}, act {ACT})",
        config.algo.batch_size
    );
}

/// CPU time of this process (user + system) from `/proc/self/stat`, so a figure taken while
/// other jobs share the machine can be read per CPU-second; `None` off Linux.
fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// `update_rate [lstm-td3|td3]`: both when no argument is given.
fn main() {
    let which = std::env::args().nth(1);
    if which.as_deref().is_none_or(|w| w == "lstm-td3") {
        measure("LSTM-TD3(5)", Algorithm::LstmTd3, 5, 100);
    }
    if which.as_deref().is_none_or(|w| w == "td3") {
        measure("TD3 [256, 256]", Algorithm::Td3, 0, 1000);
    }
}
