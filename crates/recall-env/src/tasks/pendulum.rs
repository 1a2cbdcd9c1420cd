//! The classic Pendulum swing-up, identical to Gymnasium's `Pendulum-v1`: the same
//! constants, semi-implicit Euler step, speed and torque clipping, reward computed
//! from the state before the step, start distribution and 200-step time limit.
//! Observation: `[cos θ, sin θ, θ̇]`; the velocity entry is 2.

use std::f64::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::env::{ActionBounds, Env, EnvError, Step, TaskSpec, check_sizes};

/// Gravity, as in Pendulum-v1's default `g = 10.0`.
pub const GRAVITY: f64 = 10.0;
pub const MASS: f64 = 1.0;
pub const LENGTH: f64 = 1.0;
pub const DT: f64 = 0.05;
pub const MAX_SPEED: f64 = 8.0;
pub const MAX_TORQUE: f64 = 2.0;
pub const MAX_EPISODE_STEPS: usize = 200;

/// Pendulum-v1 with its time limit.
pub struct Pendulum {
    spec: TaskSpec,
    /// Angle θ (0 = upright) and angular speed θ̇.
    state: Option<(f64, f64)>,
    elapsed: usize,
}

impl Pendulum {
    pub fn new(max_episode_steps: usize) -> Self {
        let spec = TaskSpec {
            name: "Pendulum".into(),
            obs_dim: 3,
            act_dim: 1,
            action_bounds: ActionBounds::symmetric(1, MAX_TORQUE as f32),
            velocity_entries: vec![2],
            max_episode_steps,
        };
        Self { spec, state: None, elapsed: 0 }
    }

    /// Sets the physical state directly (for tests that follow a known trajectory).
    pub fn set_state(&mut self, theta: f64, theta_dot: f64) {
        self.state = Some((theta, theta_dot));
        self.elapsed = 0;
    }

    fn observe((theta, theta_dot): (f64, f64), obs: &mut [f32]) {
        obs[0] = theta.cos() as f32;
        obs[1] = theta.sin() as f32;
        obs[2] = theta_dot as f32;
    }
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new(MAX_EPISODE_STEPS)
    }
}

/// Wraps an angle into `[-π, π)`, as Gymnasium's `angle_normalize`.
pub fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

/// One step of Pendulum-v1's dynamics: returns the new state and the reward, which is
/// computed from the state before the step and the clipped torque.
pub fn dynamics((theta, theta_dot): (f64, f64), torque: f64) -> ((f64, f64), f64) {
    let u = torque.clamp(-MAX_TORQUE, MAX_TORQUE);
    let cost = angle_normalize(theta).powi(2) + 0.1 * theta_dot.powi(2) + 0.001 * u.powi(2);
    let new_theta_dot = (theta_dot
        + (3.0 * GRAVITY / (2.0 * LENGTH) * theta.sin() + 3.0 / (MASS * LENGTH.powi(2)) * u) * DT)
        .clamp(-MAX_SPEED, MAX_SPEED);
    let new_theta = theta + new_theta_dot * DT;
    ((new_theta, new_theta_dot), -cost)
}

impl Env for Pendulum {
    fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        check_sizes(&self.spec, None, obs)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let state = (rng.random_range(-PI..PI), rng.random_range(-1.0..1.0));
        self.set_state(state.0, state.1);
        Self::observe(state, obs);
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvError> {
        check_sizes(&self.spec, Some(action), obs)?;
        let state = self.state.ok_or_else(|| EnvError::NotRunning { task: self.spec.name.clone() })?;
        let (next, reward) = dynamics(state, action[0] as f64);
        if !(next.0.is_finite() && next.1.is_finite()) {
            return Err(EnvError::NonFiniteState { task: self.spec.name.clone(), what: "state" });
        }
        self.elapsed += 1;
        let truncated = self.elapsed >= self.spec.max_episode_steps;
        self.state = if truncated { None } else { Some(next) };
        Self::observe(next, obs);
        Ok(Step { reward, terminated: false, truncated, distance: None })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pendulum-v1's equations written out independently of [`dynamics`], step by step.
    fn gymnasium_step(th: f64, thdot: f64, u: f64) -> (f64, f64, f64) {
        let u = u.clamp(-2.0, 2.0);
        let norm = ((th + PI) % (2.0 * PI) + 2.0 * PI) % (2.0 * PI) - PI;
        let costs = norm * norm + 0.1 * thdot * thdot + 0.001 * u * u;
        let mut newthdot = thdot + (3.0 * 10.0 / 2.0 * th.sin() + 3.0 * u) * 0.05;
        newthdot = newthdot.clamp(-8.0, 8.0);
        (th + newthdot * 0.05, newthdot, -costs)
    }

    #[test]
    fn every_step_matches_the_gymnasium_equations() {
        let mut env = Pendulum::default();
        let mut obs = [0.0f32; 3];
        env.reset(7, &mut obs).unwrap();
        let (mut th, mut thdot) = env.state.unwrap();
        assert!((-PI..PI).contains(&th) && (-1.0..1.0).contains(&thdot), "start state outside Pendulum-v1's range");
        // Actions beyond the torque limit exercise the clipping; the swing exercises the speed clip.
        let actions = (0..200).map(|i| 3.0 * ((i as f32) * 0.37).sin()).collect::<Vec<_>>();
        for (i, &u) in actions.iter().enumerate() {
            let step = env.step(&[u], &mut obs).unwrap();
            let (nth, nthdot, r) = gymnasium_step(th, thdot, u as f64);
            (th, thdot) = (nth, nthdot);
            assert!((step.reward - r).abs() < 1e-12, "reward differs at step {i}");
            assert!((obs[0] as f64 - th.cos()).abs() < 1e-6);
            assert!((obs[1] as f64 - th.sin()).abs() < 1e-6);
            assert!((obs[2] as f64 - thdot).abs() < 1e-5);
            assert!(!step.terminated);
            assert_eq!(step.truncated, i == 199, "the time limit is 200 steps");
        }
        assert!(env.step(&[0.0], &mut obs).is_err(), "stepping after the time limit must be refused");
    }

    #[test]
    fn speed_is_clipped_and_reward_uses_the_state_before_the_step() {
        let ((_, thdot), reward) = dynamics((PI / 2.0, 7.9), 2.0);
        assert_eq!(thdot, MAX_SPEED);
        let expected = -((PI / 2.0).powi(2) + 0.1 * 7.9f64.powi(2) + 0.001 * 4.0);
        assert!((reward - expected).abs() < 1e-12);
        // The upright, still pendulum with no torque has zero cost and stays put.
        assert_eq!(dynamics((0.0, 0.0), 0.0), ((0.0, 0.0), -0.0));
    }

    #[test]
    fn the_same_seed_starts_in_the_same_state() {
        let (mut a, mut b) = (Pendulum::default(), Pendulum::default());
        let (mut oa, mut ob) = ([0.0f32; 3], [0.0f32; 3]);
        a.reset(3, &mut oa).unwrap();
        b.reset(3, &mut ob).unwrap();
        assert_eq!(oa, ob);
        b.reset(4, &mut ob).unwrap();
        assert_ne!(oa, ob);
    }

    #[test]
    fn bad_actions_are_refused_and_change_nothing() {
        let mut env = Pendulum::default();
        let mut obs = [0.0f32; 3];
        env.reset(1, &mut obs).unwrap();
        let before = env.state;
        assert!(matches!(env.step(&[f32::NAN], &mut obs), Err(EnvError::NonFiniteAction { index: 0, .. })));
        assert!(matches!(env.step(&[0.0, 1.0], &mut obs), Err(EnvError::ActionSize { expected: 1, got: 2, .. })));
        assert_eq!(env.state, before);
    }
}
