//! A task's dynamics signature: what a fixed open-loop rollout earns and observes. Every
//! run records it (`task_signature` in `config.json`), so a grid kept from one session to
//! the next can tell a run made on other dynamics (a changed model, reward or sensor
//! model) from one made on today's. Signatures are compared with a tolerance: the same
//! dynamics on another CPU can differ in the last bits (glibc picks FMA or plain `sin`,
//! `exp`… at run time).

use crate::env::EnvError;
use crate::registry::{TaskId, build};

/// Steps of the rollout. Enough for a push to reach contacts and, on the pendulums, a fall
/// and a reset.
const ROLLOUT_STEPS: usize = 60;

/// Two signatures agree when every entry does to this share of its size (at least 1).
const TOLERANCE: f64 = 1e-4;

/// For each step of a rollout from reset seed 0 under a fixed sweep of actions across the
/// bounds: the reward, then the observation's Euclidean norm. An episode that ends is
/// followed by the next reset seed.
pub fn dynamics_signature(task: &TaskId) -> Result<Vec<f64>, EnvError> {
    let mut env = build(task);
    let spec = env.spec().clone();
    let mut obs = vec![0.0; spec.obs_dim];
    let mut action = vec![0.0; spec.act_dim];
    let mut episode = 0;
    env.reset(episode, &mut obs)?;
    let mut signature = Vec::with_capacity(2 * ROLLOUT_STEPS);
    for t in 0..ROLLOUT_STEPS {
        for (j, a) in action.iter_mut().enumerate() {
            let (low, high) = (spec.action_bounds.low[j], spec.action_bounds.high[j]);
            let sweep = (0.7 * t as f32 + 1.9 * j as f32).sin();
            *a = 0.5 * (low + high) + 0.5 * (high - low) * sweep;
        }
        let step = env.step(&action, &mut obs)?;
        signature.push(step.reward);
        signature.push(obs.iter().map(|&o| f64::from(o).powi(2)).sum::<f64>().sqrt());
        if step.terminated || step.truncated {
            episode += 1;
            env.reset(episode, &mut obs)?;
        }
    }
    Ok(signature)
}

/// Whether two signatures come from the same dynamics.
pub fn signatures_agree(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= TOLERANCE * x.abs().max(y.abs()).max(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signature(task: &str) -> Vec<f64> {
        dynamics_signature(&task.parse().unwrap()).unwrap()
    }

    #[test]
    fn a_signature_repeats_and_tells_tasks_and_sensor_models_apart() {
        let pendulum = signature("InvertedPendulum");
        assert_eq!(pendulum.len(), 2 * ROLLOUT_STEPS);
        assert!(signatures_agree(&pendulum, &signature("InvertedPendulum")));
        assert!(!signatures_agree(&pendulum, &signature("InvertedPendulum/POMDP-RN(0.1)")));
        assert!(!signatures_agree(&pendulum, &signature("InvertedPendulum/POMDP-FLK(0.2)")));
        assert!(!signatures_agree(&signature("Pendulum"), &signature("Pendulum(max_steps=10)")));
    }

    #[test]
    fn signatures_agree_within_the_last_bits_only() {
        let a = [1.0, -250.0, 1e-9];
        assert!(signatures_agree(&a, &[1.0 + 1e-12, -250.0 * (1.0 + 1e-9), 0.0]));
        assert!(!signatures_agree(&a, &[1.001, -250.0, 1e-9]));
        assert!(!signatures_agree(&a, &a[..2]));
    }
}
