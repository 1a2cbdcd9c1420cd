//! InvertedDoublePendulum, after PyBullet's `InvertedDoublePendulumBulletEnv-v0`: a cart
//! on a slider (±1 m) pushed by `200 × a` newtons, two 0.6 m poles on free hinges, no
//! ground; one physics step of 0.0165 s per control step, gravity 9.8.
//!
//! Observation, in PyBullet's order: `[x, ẋ, p_x, cos θ, sin θ, θ̇, cos γ, sin γ, γ̇]`,
//! where `p_x` is the x of the second pole's centre, θ the first hinge and γ the second
//! (relative to the first pole). The velocity entries are 1, 5 and 8 (`p_x` is a position).
//!
//! Reward `10 − 0.01 p_x² − (p_z + 0.3 − 2)²` with `p_z` the height of the second pole's
//! centre (upright: 9.36 per step); the episode terminates once `p_z + 0.3 ≤ 1`. Reset
//! draws both hinge angles uniformly from ±0.1 rad. Geometry as PyBullet's
//! `inverted_double_pendulum.xml`: cart capsule radius 0.1, half-length 0.1 along x;
//! poles capsules of radius 0.045; density 1000.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::RigidBodyHandle;

use super::physics::{Inertia, JointKind, Robot, capsule};
use crate::env::{ActionBounds, Env, EnvError, Step, TaskSpec, check_sizes};

pub const MAX_EPISODE_STEPS: usize = 1000;
pub const CONTROL_DT: f32 = 0.0165;
/// Solver iterations (rapier's sub-steps) per physics step: with the bodies' velocities
/// read after the step, one keeps the energy error nearest PyBullet's own (within 30%;
/// `benches/physics_reference.rs`, docs/benchmarks.md).
pub const SOLVER_ITERATIONS: usize = 1;
/// Newtons per unit action (PyBullet's `set_motor_torque(200 * a)` on the slider).
pub const FORCE: f32 = 200.0;
pub const ALIVE_BONUS: f64 = 10.0;
/// PyBullet's moments of inertia (kg·m², `getDynamicsInfo`) of the cart and of each pole,
/// about their centroids; see [`Inertia`].
const CART_INERTIA: Inertia = Inertia::at_centroid([0.069813, 0.17453, 0.17453]);
const POLE_INERTIA: Inertia = Inertia::at_centroid([0.21756, 0.21756, 0.020224]);
const SLIDER: usize = 0;
const HINGE: usize = 1;
const HINGE2: usize = 2;

/// The physics world (joints: slider, hinge, hinge2) and the second pole's body.
pub fn build() -> (Robot, RigidBodyHandle) {
    let mut robot = Robot::new(CONTROL_DT, 1, SOLVER_ITERATIONS);
    let anchor = robot.add_anchor();
    let cart = robot.add_body([0.0; 3], 1000.0, &[capsule([-0.1, 0.0, 0.0], [0.1, 0.0, 0.0], 0.1)], CART_INERTIA);
    let pole = robot.add_body([0.0; 3], 1000.0, &[capsule([0.0; 3], [0.0, 0.0, 0.6], 0.045)], POLE_INERTIA);
    let pole2 = robot.add_body([0.0, 0.0, 0.6], 1000.0, &[capsule([0.0; 3], [0.0, 0.0, 0.6], 0.045)], POLE_INERTIA);
    robot.add_joint(JointKind::Slider, anchor, cart.body, [0.0; 3], [1.0, 0.0, 0.0], Some([-1.0, 1.0]));
    robot.add_joint(JointKind::Hinge, cart.body, pole.body, [0.0; 3], [0.0, 1.0, 0.0], None);
    robot.add_joint(JointKind::Hinge, pole.body, pole2.body, [0.0, 0.0, 0.6], [0.0, 1.0, 0.0], None);
    robot.remove_joint_damping();
    (robot, pole2.body)
}

/// The task's metadata.
pub fn spec(max_episode_steps: usize) -> TaskSpec {
    TaskSpec {
        name: "InvertedDoublePendulum".into(),
        obs_dim: 9,
        act_dim: 1,
        action_bounds: ActionBounds::symmetric(1, 1.0),
        velocity_entries: vec![1, 5, 8],
        max_episode_steps,
    }
}

pub struct InvertedDoublePendulum {
    spec: TaskSpec,
    /// The running episode's world and second pole; `None` outside an episode.
    robot: Option<(Robot, RigidBodyHandle)>,
    elapsed: usize,
}

impl InvertedDoublePendulum {
    pub fn new(max_episode_steps: usize) -> Self {
        Self { spec: spec(max_episode_steps), robot: None, elapsed: 0 }
    }

    /// Writes the observation and returns the second pole's centre `(p_x, p_z)`.
    fn observe(robot: &Robot, pole2: RigidBodyHandle, obs: &mut [f32]) -> (f32, f32) {
        let (x, vx) = robot.joint_state(SLIDER);
        let (theta, theta_dot) = robot.joint_state(HINGE);
        let (gamma, gamma_dot) = robot.joint_state(HINGE2);
        let centre = robot.body(pole2).center_of_mass();
        obs.copy_from_slice(&[
            x,
            vx,
            centre.x,
            theta.cos(),
            theta.sin(),
            theta_dot,
            gamma.cos(),
            gamma.sin(),
            gamma_dot,
        ]);
        (centre.x, centre.z)
    }
}

impl Default for InvertedDoublePendulum {
    fn default() -> Self {
        Self::new(MAX_EPISODE_STEPS)
    }
}

/// PyBullet's reward terms for the second pole's centre at `(p_x, p_z)`, and whether the
/// tip has fallen (PyBullet's `pos_y + 0.3 <= 1`).
pub fn reward_and_fallen(px: f32, pz: f32) -> (f64, bool) {
    let (px, pz) = (f64::from(px), f64::from(pz));
    let distance_penalty = 0.01 * px * px + (pz + 0.3 - 2.0).powi(2);
    (ALIVE_BONUS - distance_penalty, pz + 0.3 <= 1.0)
}

impl Env for InvertedDoublePendulum {
    fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        check_sizes(&self.spec, None, obs)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut robot, pole2) = build();
        robot.reset_joint(HINGE, rng.random_range(-0.1..0.1));
        robot.reset_joint(HINGE2, rng.random_range(-0.1..0.1));
        Self::observe(&robot, pole2, obs);
        self.robot = Some((robot, pole2));
        self.elapsed = 0;
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvError> {
        check_sizes(&self.spec, Some(action), obs)?;
        let task = &self.spec.name;
        let (robot, pole2) = self.robot.as_mut().ok_or_else(|| EnvError::NotRunning { task: task.clone() })?;
        let force = FORCE * action[0].clamp(-1.0, 1.0);
        let fail = |what| EnvError::NonFiniteState { task: task.clone(), what };
        robot.step(&[force, 0.0, 0.0]).map_err(fail)?;
        let (px, pz) = Self::observe(robot, *pole2, obs);
        if !obs.iter().all(|o| o.is_finite()) {
            self.robot = None;
            return Err(fail("observation"));
        }
        self.elapsed += 1;
        let (reward, terminated) = reward_and_fallen(px, pz);
        let truncated = !terminated && self.elapsed >= self.spec.max_episode_steps;
        if terminated || truncated {
            self.robot = None;
        }
        Ok(Step { reward, terminated, truncated, distance: None })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seed: u64, actions: impl Fn(usize) -> f32) -> (Vec<u32>, f64, usize) {
        let mut env = InvertedDoublePendulum::default();
        let mut obs = [0.0f32; 9];
        env.reset(seed, &mut obs).unwrap();
        let mut trace = obs.map(f32::to_bits).to_vec();
        let mut ret = 0.0;
        for t in 0..MAX_EPISODE_STEPS {
            let step = env.step(&[actions(t)], &mut obs).unwrap();
            trace.extend(obs.map(f32::to_bits));
            ret += step.reward;
            if step.done() {
                return (trace, ret, t + 1);
            }
        }
        unreachable!("the time limit ends every episode")
    }

    #[test]
    fn sizes_bounds_and_velocity_entries_match_pybullet() {
        let env = InvertedDoublePendulum::default();
        let spec = env.spec();
        assert_eq!((spec.obs_dim, spec.act_dim, spec.max_episode_steps), (9, 1, 1000));
        assert_eq!(spec.velocity_entries, vec![1, 5, 8]);
        assert_eq!(spec.action_bounds, ActionBounds::symmetric(1, 1.0));
    }

    #[test]
    fn the_start_is_upright_with_pybullets_layout() {
        let mut env = InvertedDoublePendulum::default();
        let mut obs = [0.0f32; 9];
        env.reset(3, &mut obs).unwrap();
        assert_eq!((obs[0], obs[1], obs[5], obs[8]), (0.0, 0.0, 0.0, 0.0));
        assert!(obs[3] > 0.99 && obs[6] > 0.99, "both hinges start within 0.1 rad: {obs:?}");
        assert!(obs[2].abs() < 0.15, "the second pole's centre starts near x = 0");
        // Upright the reward is 10 - (0.9 + 0.3 - 2)^2 = 9.36, PyBullet's per-step maximum.
        let (reward, fallen) = reward_and_fallen(0.0, 0.9);
        assert!((reward - 9.36).abs() < 1e-6 && !fallen);
        assert!(reward_and_fallen(0.0, 0.7).1, "p_z + 0.3 <= 1 ends the episode");
    }

    #[test]
    fn the_same_seed_and_actions_give_bitwise_identical_trajectories() {
        let actions = |t: usize| ((t as f32) * 0.3).cos();
        assert_eq!(run(9, actions), run(9, actions));
    }

    #[test]
    fn a_passive_double_pendulum_falls_and_terminates() {
        let (_, ret, steps) = run(4, |_| 0.0);
        assert!(steps < 200, "a passive double pendulum must fall within 200 steps, took {steps}");
        assert!(ret > 0.0 && ret < 9.36 * steps as f64);
    }

    /// With no push, energy stays within 1% of `m g l` of a pole over 15 steps. It changes
    /// by up to 0.60% (Bullet's link damping included); PyBullet's own double pendulum by 0.73%
    /// (`benches/pybullet_reference.py`).
    #[test]
    fn a_passive_double_pendulum_conserves_energy_over_a_short_horizon() {
        let (mut robot, _) = build();
        robot.reset_joint(HINGE, 0.1);
        robot.reset_joint(HINGE2, -0.1);
        let scale = 4.2 * 9.8 * 0.6;
        let drift = robot.largest_energy_change(15);
        assert!(drift < 0.01 * scale, "energy drifted by {drift} J");
    }

    #[test]
    fn random_actions_earn_a_return_in_the_documented_range() {
        // Uniform random pushes topple the poles in a few dozen steps: PyBullet's random
        // policy scores a few hundred. We assert the average over 10 episodes is in [50, 1000].
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut total = 0.0;
        for seed in 0..10 {
            let pushes: Vec<f32> = (0..MAX_EPISODE_STEPS).map(|_| rng.random_range(-1.0..1.0)).collect();
            total += run(seed, |t| pushes[t]).1;
        }
        let average = total / 10.0;
        assert!((50.0..1000.0).contains(&average), "average random return {average}");
    }
}
