//! Environment steps per second for every registered task under uniform random actions,
//! single thread, resetting whenever an episode ends. Run with
//! `cargo bench -p recall-env --bench env_steps`; prints the median of five runs.
//!
//! PyBullet on the reference machine, same control and physics steps (4 sub-steps):
//! HopperBulletEnv-v0 1 540 steps/s, HalfCheetahBulletEnv-v0 1 127 steps/s.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recall_env::{build, known_tasks};

const STEPS: usize = 20_000;
const RUNS: usize = 5;

fn steps_per_second(name: &str, seed: u64) -> f64 {
    let mut env = build(&name.parse().expect("a registered task"));
    let spec = env.spec().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut obs = vec![0.0f32; spec.obs_dim];
    let mut action = vec![0.0f32; spec.act_dim];
    let mut episode = seed * 1_000_000;
    env.reset(episode, &mut obs).expect("reset");
    let start = Instant::now();
    for _ in 0..STEPS {
        for (a, (lo, hi)) in action.iter_mut().zip(spec.action_bounds.low.iter().zip(&spec.action_bounds.high)) {
            *a = rng.random_range(*lo..*hi);
        }
        if env.step(&action, &mut obs).expect("step").done() {
            episode += 1;
            env.reset(episode, &mut obs).expect("reset");
        }
    }
    STEPS as f64 / start.elapsed().as_secs_f64()
}

fn main() {
    println!("{:<24} {:>14}", "task", "steps/s (median)");
    for entry in known_tasks() {
        let mut runs: Vec<f64> = (0..RUNS as u64).map(|seed| steps_per_second(entry.name, seed)).collect();
        runs.sort_by(f64::total_cmp);
        println!("{:<24} {:>14.0}", entry.name, runs[RUNS / 2]);
    }
}
