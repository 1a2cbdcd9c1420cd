//! A task's dynamics signature: what a fixed open-loop rollout earns and observes. Every
//! run records it (`task_signature` in `config.json`), so a grid kept from one session to
//! the next can tell a run made on other dynamics (a changed model, reward or sensor
//! model) from one made on today's. Signatures are compared with a tolerance: the same
//! dynamics on another CPU can differ in the last bits (glibc picks FMA or plain `sin`,
//! `exp`… at run time), and a chaotic rollout can grow such differences, so a difference
//! is reported, not taken as proof.

use crate::env::EnvError;
use crate::registry::{TaskId, build};

/// Steps of the rollout. Enough for a push to reach contacts and, on the pendulums, a fall
/// and a reset.
const ROLLOUT_STEPS: usize = 60;

/// What each step adds to the signature, in order.
const PER_STEP: [&str; 5] = ["reward", "terminated", "truncated", "observation norm", "weighted observation sum"];

/// Two entries agree when they differ by at most this share of the larger of them, or by
/// this much where both are below 1.
const TOLERANCE: f64 = 1e-4;

/// For each step of a rollout from a fixed reset seed under a fixed sweep of actions
/// across the bounds, the values [`PER_STEP`] names. The weighted sum, Σ (i + 1)·oᵢ, sees
/// what the norm cannot, such as a sign or two entries swapped. An episode that ends is
/// followed by a reset with the next seed.
pub fn dynamics_signature(task: &TaskId) -> Result<Vec<f64>, EnvError> {
    let mut env = build(task);
    let spec = env.spec().clone();
    let mut obs = vec![0.0; spec.obs_dim];
    let mut action = vec![0.0; spec.act_dim];
    let mut episode = 0;
    env.reset(episode, &mut obs)?;
    let mut signature = Vec::with_capacity(PER_STEP.len() * ROLLOUT_STEPS);
    for t in 0..ROLLOUT_STEPS {
        for (j, a) in action.iter_mut().enumerate() {
            let (low, high) = (spec.action_bounds.low[j], spec.action_bounds.high[j]);
            let sweep = (0.7 * t as f32 + 1.9 * j as f32).sin();
            *a = 0.5 * (low + high) + 0.5 * (high - low) * sweep;
        }
        let step = env.step(&action, &mut obs)?;
        let norm = obs.iter().map(|&o| f64::from(o).powi(2)).sum::<f64>().sqrt();
        let weighted: f64 = obs.iter().enumerate().map(|(i, &o)| (i + 1) as f64 * f64::from(o)).sum();
        let flag = |on: bool| if on { 1.0 } else { 0.0 };
        signature.extend([step.reward, flag(step.terminated), flag(step.truncated), norm, weighted]);
        if step.terminated || step.truncated {
            episode += 1;
            env.reset(episode, &mut obs)?;
        }
    }
    Ok(signature)
}

/// Where a recorded signature and the current one part, in words; `None` when they agree
/// to within [`TOLERANCE`].
pub fn signature_difference(recorded: &[f64], current: &[f64]) -> Option<String> {
    if recorded.len() != current.len() {
        return Some(format!("{} entries recorded, {} now", recorded.len(), current.len()));
    }
    let (entry, (was, now)) = recorded
        .iter()
        .zip(current)
        .enumerate()
        .find(|(_, (x, y))| (*x - *y).abs() > TOLERANCE * x.abs().max(y.abs()).max(1.0))?;
    let (step, value) = (entry / PER_STEP.len() + 1, PER_STEP[entry % PER_STEP.len()]);
    Some(format!("step {step}'s {value} was {was}, is {now}"))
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
        assert_eq!(pendulum.len(), PER_STEP.len() * ROLLOUT_STEPS);
        assert!(pendulum.chunks(PER_STEP.len()).any(|step| step[1] == 1.0), "the rollout sees the pole fall");
        assert_eq!(signature_difference(&pendulum, &signature("InvertedPendulum")), None);
        for other in ["InvertedPendulum/POMDP-RN(0.1)", "InvertedPendulum/POMDP-FLK(0.2)", "InvertedDoublePendulum"] {
            assert!(signature_difference(&pendulum, &signature(other)).is_some(), "{other}");
        }
        let limited = signature_difference(&signature("Pendulum"), &signature("Pendulum(max_steps=10)")).unwrap();
        assert!(limited.starts_with("step 10's truncated was 0, is 1"), "{limited}");
    }

    #[test]
    fn entries_agree_to_one_part_in_ten_thousand_or_to_1e_4_below_1() {
        let recorded = [250.0, 0.5, 1e-9];
        assert_eq!(signature_difference(&recorded, &[250.0 * (1.0 + 0.9e-4), 0.5 + 0.9e-4, 0.0]), None);
        let far = signature_difference(&recorded, &[250.0 * (1.0 + 1.1e-4), 0.5, 1e-9]).unwrap();
        assert!(far.starts_with("step 1's reward was 250, is 250.02"), "{far}");
        let small = signature_difference(&recorded, &[250.0, 0.5 + 1.1e-4, 1e-9]).unwrap();
        assert!(small.starts_with("step 1's terminated"), "{small}");
        assert_eq!(signature_difference(&recorded, &recorded[..2]).unwrap(), "3 entries recorded, 2 now");
    }
}
