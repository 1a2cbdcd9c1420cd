//! Environment steps per second for every registered task under uniform random actions,
//! single thread, resetting whenever an episode ends. Run with
//! `cargo bench -p recall-env --bench env_steps [-- TASK ...]`; prints the median of five
//! runs. `pybullet_env_steps.py` next to this file measures PyBullet's tasks the same way.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recall_env::{build, known_tasks};

/// The system allocator, counting allocations so the table can show them per step.
struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: every call is passed on unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

const STEPS: usize = 20_000;
const RUNS: usize = 5;

/// Steps per second over one run, and allocations per step (resets not counted).
fn steps_per_second(name: &str, seed: u64) -> (f64, f64) {
    let mut env = build(&name.parse().expect("a registered task"));
    let spec = env.spec().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut obs = vec![0.0f32; spec.obs_dim];
    let mut action = vec![0.0f32; spec.act_dim];
    let mut episode = seed * 1_000_000;
    env.reset(episode, &mut obs).expect("reset");
    let mut step_allocations = 0;
    let start = Instant::now();
    for _ in 0..STEPS {
        for (a, (lo, hi)) in action.iter_mut().zip(spec.action_bounds.low.iter().zip(&spec.action_bounds.high)) {
            *a = rng.random_range(*lo..*hi);
        }
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let outcome = env.step(&action, &mut obs).expect("step");
        step_allocations += ALLOCATIONS.load(Ordering::Relaxed) - before;
        if outcome.done() {
            episode += 1;
            env.reset(episode, &mut obs).expect("reset");
        }
    }
    (STEPS as f64 / start.elapsed().as_secs_f64(), step_allocations as f64 / STEPS as f64)
}

fn main() {
    // `cargo bench` passes `--bench`; any other argument names a task to measure.
    let only: Vec<String> = std::env::args().skip(1).filter(|arg| !arg.starts_with("--")).collect();
    println!("{:<24} {:>16} {:>18}", "task", "steps/s (median)", "allocations/step");
    for entry in known_tasks().iter().filter(|entry| only.is_empty() || only.iter().any(|name| name == entry.name)) {
        let runs: Vec<(f64, f64)> = (0..RUNS as u64).map(|seed| steps_per_second(entry.name, seed)).collect();
        let mut rates: Vec<f64> = runs.iter().map(|run| run.0).collect();
        rates.sort_by(f64::total_cmp);
        let allocations = runs.iter().map(|run| run.1).sum::<f64>() / RUNS as f64;
        println!("{:<24} {:>16.0} {:>18.1}", entry.name, rates[RUNS / 2], allocations);
    }
}
