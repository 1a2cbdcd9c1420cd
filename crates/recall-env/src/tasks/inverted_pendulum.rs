//! InvertedPendulum, after PyBullet's `InvertedPendulumBulletEnv-v0`: a cart on a slider
//! (±1 m) pushed by `100 × a` newtons, a pole on an unlimited hinge (the
//! file's ±90° range is `limited="false"`), no ground. One physics
//! step of 0.0165 s per control step, gravity 9.8. Reward 1 per step; the episode
//! terminates when the pole leans more than 0.2 rad. Reset puts the pole at an angle
//! drawn uniformly from ±0.1 rad.
//!
//! Observation `[x, ẋ, cos θ, sin θ, θ̇]`; the velocity entries are 1 and 4.
//! Geometry as PyBullet's `inverted_pendulum.xml`: the cart a capsule of radius 0.1 and
//! half-length 0.1 along x, the pole a capsule of radius 0.049 from the hinge to
//! `(0.001, 0, 0.6)` (the slight lean breaks the symmetry), density 1000.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::physics::{Inertia, JointKind, Robot, capsule};
use crate::env::{ActionBounds, Env, EnvError, Step, TaskSpec, check_sizes};

pub const MAX_EPISODE_STEPS: usize = 1000;
pub const CONTROL_DT: f32 = 0.0165;
/// Solver iterations (rapier's sub-steps) per physics step: with the bodies' velocities
/// read after the step, one keeps the energy error nearest PyBullet's own (within 30%;
/// `benches/physics_reference.rs`, docs/benchmarks.md).
pub const SOLVER_ITERATIONS: usize = 1;
/// Newtons per unit action (PyBullet's `set_motor_torque(100 * a)` on the slider).
pub const FORCE: f32 = 100.0;
/// The episode ends once `|θ|` exceeds this.
pub const MAX_ANGLE: f32 = 0.2;
/// PyBullet's moments of inertia (kg·m², `getDynamicsInfo`) of the cart and the pole,
/// about their centroids; see [`Inertia`].
const CART_INERTIA: Inertia = Inertia::at_centroid([0.069813, 0.17453, 0.17453]);
const POLE_INERTIA: Inertia = Inertia::at_centroid([0.26639, 0.26654, 0.026651]);
const SLIDER: usize = 0;
const HINGE: usize = 1;

/// The physics world of the task: joint 0 the slider, joint 1 the hinge.
pub fn build() -> Robot {
    let mut robot = Robot::new(CONTROL_DT, 1, SOLVER_ITERATIONS);
    let anchor = robot.add_anchor();
    let cart = robot.add_body([0.0; 3], 1000.0, &[capsule([-0.1, 0.0, 0.0], [0.1, 0.0, 0.0], 0.1)], CART_INERTIA);
    let pole = robot.add_body([0.0; 3], 1000.0, &[capsule([0.0; 3], [0.001, 0.0, 0.6], 0.049)], POLE_INERTIA);
    robot.add_joint(JointKind::Slider, anchor, cart.body, [0.0; 3], [1.0, 0.0, 0.0], Some([-1.0, 1.0]));
    robot.add_joint(JointKind::Hinge, cart.body, pole.body, [0.0; 3], [0.0, 1.0, 0.0], None);
    robot.remove_joint_damping();
    robot
}

/// The task's metadata.
pub fn spec(max_episode_steps: usize) -> TaskSpec {
    TaskSpec {
        name: "InvertedPendulum".into(),
        obs_dim: 5,
        act_dim: 1,
        action_bounds: ActionBounds::symmetric(1, 1.0),
        velocity_entries: vec![1, 4],
        max_episode_steps,
    }
}

pub struct InvertedPendulum {
    spec: TaskSpec,
    /// The running episode's world; `None` before reset and after the episode ended.
    robot: Option<Robot>,
    elapsed: usize,
}

impl InvertedPendulum {
    pub fn new(max_episode_steps: usize) -> Self {
        Self { spec: spec(max_episode_steps), robot: None, elapsed: 0 }
    }

    /// Writes the observation and returns θ.
    fn observe(robot: &Robot, obs: &mut [f32]) -> f32 {
        let (x, vx) = robot.joint_state(SLIDER);
        let (theta, theta_dot) = robot.joint_state(HINGE);
        obs.copy_from_slice(&[x, vx, theta.cos(), theta.sin(), theta_dot]);
        theta
    }
}

impl Default for InvertedPendulum {
    fn default() -> Self {
        Self::new(MAX_EPISODE_STEPS)
    }
}

impl Env for InvertedPendulum {
    fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        check_sizes(&self.spec, None, obs)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut robot = build();
        robot.reset_joint(HINGE, rng.random_range(-0.1..0.1));
        Self::observe(&robot, obs);
        self.robot = Some(robot);
        self.elapsed = 0;
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvError> {
        check_sizes(&self.spec, Some(action), obs)?;
        let task = &self.spec.name;
        let robot = self.robot.as_mut().ok_or_else(|| EnvError::NotRunning { task: task.clone() })?;
        let force = FORCE * action[0].clamp(-1.0, 1.0);
        let fail = |what| EnvError::NonFiniteState { task: task.clone(), what };
        robot.step(&[force, 0.0]).map_err(fail)?;
        let theta = Self::observe(robot, obs);
        if !obs.iter().all(|o| o.is_finite()) {
            self.robot = None;
            return Err(fail("observation"));
        }
        self.elapsed += 1;
        let terminated = theta.abs() > MAX_ANGLE;
        let truncated = !terminated && self.elapsed >= self.spec.max_episode_steps;
        if terminated || truncated {
            self.robot = None;
        }
        Ok(Step { reward: 1.0, terminated, truncated, distance: None })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seed: u64, actions: impl Fn(usize) -> f32) -> (Vec<f32>, usize) {
        let mut env = InvertedPendulum::default();
        let mut obs = [0.0f32; 5];
        env.reset(seed, &mut obs).unwrap();
        let mut trace = obs.to_vec();
        for t in 0..MAX_EPISODE_STEPS {
            let step = env.step(&[actions(t)], &mut obs).unwrap();
            trace.extend_from_slice(&obs);
            assert_eq!(step.reward, 1.0);
            if step.done() {
                return (trace, t + 1);
            }
        }
        unreachable!("the time limit ends every episode")
    }

    #[test]
    fn sizes_bounds_and_velocity_entries_match_pybullet() {
        let env = InvertedPendulum::default();
        let spec = env.spec();
        assert_eq!((spec.obs_dim, spec.act_dim, spec.max_episode_steps), (5, 1, 1000));
        assert_eq!(spec.velocity_entries, vec![1, 4]);
        assert_eq!(spec.action_bounds, ActionBounds::symmetric(1, 1.0));
    }

    #[test]
    fn the_same_seed_and_actions_give_bitwise_identical_trajectories() {
        let actions = |t: usize| ((t as f32) * 0.7).sin();
        let (a, _) = run(5, actions);
        let (b, _) = run(5, actions);
        assert_eq!(
            a.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        assert_ne!(run(6, actions).0[..5], a[..5], "another seed starts elsewhere");
    }

    #[test]
    fn a_passive_pole_falls_and_the_episode_ends_past_the_angle() {
        let mut env = InvertedPendulum::default();
        let mut obs = [0.0f32; 5];
        env.reset(1, &mut obs).unwrap();
        let start = obs[3].atan2(obs[2]);
        assert!(start.abs() <= 0.1, "reset angle {start} outside ±0.1");
        let mut steps = 0;
        loop {
            steps += 1;
            let step = env.step(&[0.0], &mut obs).unwrap();
            if step.terminated {
                assert!(obs[3].atan2(obs[2]).abs() > MAX_ANGLE);
                break;
            }
            assert!(!step.truncated && steps < 200, "an unbalanced pole must fall within 200 steps");
        }
        assert!(env.step(&[0.0], &mut obs).is_err(), "stepping after the end is refused");
    }

    /// With no push, the cart-pole's energy stays within 1% of `m g l` of the pole over 20
    /// steps (0.33 s). It changes by up to 0.71% (Bullet's link damping included);
    /// PyBullet's own cart-pole by 0.55% (`benches/pybullet_reference.py`).
    #[test]
    fn a_passive_cart_pole_conserves_energy_over_a_short_horizon() {
        let mut robot = build();
        robot.reset_joint(HINGE, 0.15);
        let scale = 5.0 * 9.8 * 0.3;
        let drift = robot.largest_energy_change(20);
        assert!(drift < 0.01 * scale, "energy drifted by {drift} J");
        assert!(robot.joint_state(HINGE).0 > 0.2, "the pole should have moved");
    }

    /// In zero gravity a pole spun at 5 rad/s on a free cart loses kinetic energy to
    /// Bullet's link damping as PyBullet's does: from 8.933 J after the first step to
    /// 7.718 J after the 31st, a ratio of 0.864 (pybullet 3.2.7; 0.982 with its damping set
    /// to zero, so most of the loss is the damping).
    #[test]
    fn a_spinning_pole_loses_energy_to_link_damping_as_pybullets() {
        let mut robot = build();
        robot.world.gravity = rapier3d::prelude::Vector::ZERO;
        robot.spin_joint(HINGE, 5.0);
        robot.step(&[0.0, 0.0]).unwrap();
        let start = robot.kinetic_energy();
        assert!((start - 8.933).abs() < 0.05, "kinetic energy {start} J after a step, PyBullet's 8.933");
        for _ in 0..30 {
            robot.step(&[0.0, 0.0]).unwrap();
        }
        let ratio = robot.kinetic_energy() / start;
        assert!((ratio - 0.864).abs() < 0.02, "kept {ratio} of the kinetic energy, PyBullet 0.864");
    }

    #[test]
    fn the_slider_limit_stops_a_full_push_as_pybullets() {
        // PyBullet's cart, pushed with full force from the centre, hits the end of its
        // ±1 m rail at 2.6 m/s, ends that step 1.0331 m out, and is pushed back in:
        // 1.017 m at −0.26 m/s three steps later (pybullet_reference.py).
        let mut robot = build();
        let mut furthest = 0.0f32;
        for t in 1..=200 {
            robot.step(&[FORCE, 0.0]).unwrap();
            let (position, speed) = robot.joint_state(SLIDER);
            furthest = furthest.max(position);
            if t == 37 {
                assert!(
                    (position - 1.017).abs() < 0.002 && (speed + 0.26).abs() < 0.02,
                    "at {position} m, {speed} m/s"
                );
            }
        }
        assert!((furthest - 1.0331).abs() < 0.001, "the cart went {furthest} m out");
    }

    #[test]
    fn balancing_beats_doing_nothing() {
        // A hand-made PD law on the pole angle keeps it up far longer than a passive cart.
        let (_, passive) = run(2, |_| 0.0);
        let mut env = InvertedPendulum::default();
        let mut obs = [0.0f32; 5];
        env.reset(2, &mut obs).unwrap();
        let mut balanced = 0;
        for _ in 0..MAX_EPISODE_STEPS {
            let theta = obs[3].atan2(obs[2]);
            let a = 10.0 * theta + 1.0 * obs[4] + 0.3 * obs[0] + 0.5 * obs[1];
            balanced += 1;
            if env.step(&[a], &mut obs).unwrap().done() {
                break;
            }
        }
        assert!(balanced > 5 * passive, "balanced {balanced} steps, passive {passive}");
    }
}
