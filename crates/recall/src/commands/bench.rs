//! `recall bench learner`: updates per second of the learner at HalfCheetah's sizes
//! (observation 26, action 6, batch 100, the paper's network sizes), for LSTM-TD3 with
//! l = 0, 1, 3, 5 and for TD3, on 1 and 2 threads, with the share of time spent in
//! forward passes, backward passes and the optimiser.
//!
//! The threads are `train.threads`: with 2 the two critics run side by side, each matrix
//! product on one thread. Each case runs in a child process of its own (`--case`,
//! `--threads`), so one case's threads and caches do not colour the next.
//!
//! `--layout reference` gives the LSTM-TD3 cases the layer sizes the paper's reference code
//! runs (CFE [128, 128], PI [128], critics without past actions in their history) instead of
//! Recall's defaults; `crates/recall/benches/torch_learner.py` is the PyTorch twin of both.

use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recall_algo::{Agent, Batch};
use recall_config::{Algorithm, RunConfig};
use recall_env::ActionBounds;
use serde::{Deserialize, Serialize};

const OBS: usize = 26;
const ACT: usize = 6;

/// The cases measured, by name: the algorithm and its history length.
const CASES: &[(&str, Algorithm, usize)] = &[
    ("LSTM-TD3(5)", Algorithm::LstmTd3, 5),
    ("LSTM-TD3(3)", Algorithm::LstmTd3, 3),
    ("LSTM-TD3(1)", Algorithm::LstmTd3, 1),
    ("LSTM-TD3(0)", Algorithm::LstmTd3, 0),
    ("TD3 [256, 256]", Algorithm::Td3, 0),
];

/// The LSTM-TD3 network sizes a case runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Layout {
    /// Recall's defaults (configs/defaults.toml): CFE [128], PI [128, 128], critics' history
    /// with past actions.
    #[default]
    Recall,
    /// The reference code's sizes: CFE [128, 128], PI [128], critics' history without past
    /// actions (the actor's keeps them).
    Reference,
}

impl Layout {
    /// The name `--layout` takes.
    fn name(self) -> &'static str {
        match self {
            Layout::Recall => "recall",
            Layout::Reference => "reference",
        }
    }

    /// Sets the layout's network sizes in `config` (an LSTM-TD3 config; the MLP baselines
    /// have no such branches).
    fn apply(self, config: &mut RunConfig) {
        if self == Layout::Reference && config.algo.name == Algorithm::LstmTd3 {
            config.network.current = vec![128, 128];
            config.network.integrate = vec![128];
            config.algo.critic_past_actions = Some(false);
        }
    }
}

/// What a child process measured.
#[derive(Debug, Serialize, Deserialize)]
struct Measured {
    updates_per_sec: f64,
    forward: f64,
    backward: f64,
    optimiser: f64,
}

/// Runs every case on 1 and 2 threads and prints a Markdown table.
pub fn learner(seconds: f64, layout: Layout) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("finding the recall binary")?;
    if layout != Layout::Recall {
        println!("Layout: {} (LSTM-TD3 cases)\n", layout.name());
    }
    println!("| case | threads | updates/s | forward | backward | optimiser |");
    println!("| --- | --- | --- | --- | --- | --- |");
    for (name, _, _) in CASES {
        for threads in [1, 2] {
            let out = Command::new(&exe)
                .args(["bench", "learner", "--case", name, "--seconds", &seconds.to_string()])
                .args(["--threads", &threads.to_string(), "--layout", layout.name()])
                .output()
                .context("running a benchmark case")?;
            if !out.status.success() {
                bail!("case {name} failed: {}", String::from_utf8_lossy(&out.stderr));
            }
            let m: Measured = serde_json::from_slice(&out.stdout).context("reading a case's result")?;
            let pct = |x: f64| format!("{:.0}%", 100.0 * x);
            println!(
                "| {name} | {threads} | {:.1} | {} | {} | {} |",
                m.updates_per_sec,
                pct(m.forward),
                pct(m.backward),
                pct(m.optimiser)
            );
        }
    }
    Ok(())
}

/// Measures one case in this process and prints its result as JSON.
pub fn learner_case(case: &str, seconds: f64, threads: usize, layout: Layout) -> anyhow::Result<()> {
    let Some(&(_, algo, history_length)) = CASES.iter().find(|(name, _, _)| *name == case) else {
        let known: Vec<&str> = CASES.iter().map(|c| c.0).collect();
        bail!("unknown benchmark case `{case}`; known: {}", known.join(", "));
    };
    let mut config = RunConfig::default();
    config.algo.name = algo;
    config.algo.history_length = history_length;
    config.train.threads = threads;
    layout.apply(&mut config);
    let mut agent = Agent::new(&config, OBS, ACT, &ActionBounds::symmetric(ACT, 1.0))?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let batches: Vec<Batch> =
        (0..8).map(|_| full_history_batch(&mut rng, config.algo.batch_size, history_length)).collect();
    for batch in &batches[..4] {
        agent.update(batch)?;
    }
    let before = agent.phase_times();
    let (start, mut updates) = (Instant::now(), 0usize);
    while start.elapsed() < Duration::from_secs_f64(seconds) {
        agent.update(&batches[updates % batches.len()])?;
        updates += 1;
    }
    let wall = start.elapsed().as_secs_f64();
    let after = agent.phase_times();
    let share = |a: Duration, b: Duration| (a - b).as_secs_f64() / wall;
    let measured = Measured {
        updates_per_sec: updates as f64 / wall,
        forward: share(after.forward, before.forward),
        backward: share(after.backward, before.backward),
        optimiser: share(after.optimiser, before.optimiser),
    };
    println!("{}", serde_json::to_string(&measured)?);
    Ok(())
}

/// A batch of random values whose histories are all full, the worst case for the memory.
fn full_history_batch(rng: &mut ChaCha8Rng, batch_size: usize, history_length: usize) -> Batch {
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
