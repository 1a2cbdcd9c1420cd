//! The observation, reward and termination PyBullet's walkers share (`WalkerBase` and
//! `WalkerBaseBulletEnv` in `pybullet_envs`), over a robot built by a task file.
//!
//! Observation (clipped to ±5):
//!
//! | entries | meaning |
//! | --- | --- |
//! | 0 | torso height minus its height at reset |
//! | 1, 2 | sin and cos of the heading to the target (1 km ahead on x), relative to the yaw |
//! | 3, 4, 5 | 0.3 × torso velocity, rotated by −yaw (the velocity entries) |
//! | 6, 7 | roll and pitch of the torso |
//! | 8 .. 8 + 2n | per joint: position scaled to ±1 between its limits, 0.1 × joint speed |
//! | then | 1.0 per watched part touching the ground after the step before, else 0.0 |
//!
//! PyBullet reads the contacts after it has observed and judged a step, so the
//! observation's contacts, and HalfCheetah's alive bonus that reads them, are one step
//! old (none at reset); ours are too.
//!
//! Reward per step: alive bonus (+1 while the walker's posture rule holds, else −1),
//! progress (the change of the potential `−distance to target / control dt`, the distance
//! from PyBullet's `body_xyz`: see [`TrackedPoint`]), electricity
//! cost `−2 · mean|a · speed| − 0.1 · mean a²` (speed as observed), and `−0.1` per joint
//! within 1% of a limit. An alive bonus of −1 terminates the episode, except for
//! HalfCheetah, whose episodes run to the time limit (PyBullet's `HalfCheetahBulletEnv`
//! overrides `_isDone` to `False`). Torque on joint `i` is `power × coefficient_i × a_i`,
//! `a` clipped to ±1.
//!
//! Each step also reports the distance travelled along x since reset (the mean of the
//! links' centres of mass), which the return alone does not show: standing still for
//! 1 000 steps earns about as much alive bonus as walking.
//!
//! Reset perturbs every joint uniformly by ±0.1 from its build pose, which may leave it
//! past a limit, as in PyBullet.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{ColliderHandle, RigidBodyHandle, Vector};

use super::physics::{Robot, roll_pitch_yaw};
use crate::env::{ActionBounds, Env, EnvError, Step, TaskSpec, check_sizes};

pub const MAX_EPISODE_STEPS: usize = 1000;
/// PyBullet's stadium scene: `timestep=0.0165/4, frame_skip=4`.
pub const CONTROL_DT: f32 = 0.0165;
pub const SUB_STEPS: usize = 4;
/// Where the walkers walk to, as PyBullet's `walk_target_x` ("kilometer away").
pub const TARGET_X: f32 = 1e3;
pub const ELECTRICITY_COST: f64 = -2.0;
pub const STALL_TORQUE_COST: f64 = -0.1;
pub const JOINTS_AT_LIMIT_COST: f64 = -0.1;
/// Observation entries of the torso velocity.
pub const VELOCITY_ENTRIES: [usize; 3] = [3, 4, 5];

/// A walker's physics world and the bodies the observation reads.
pub struct WalkerBody {
    pub robot: Robot,
    pub torso: RigidBodyHandle,
    /// Every link; the mean of their centres of mass is where the robot is, for the
    /// distance a step reports.
    pub parts: Vec<RigidBodyHandle>,
    /// PyBullet's `parts`, whose mean x and y are its `body_xyz`: the potential and the
    /// heading to the target are measured from there.
    pub tracked: Vec<TrackedPoint>,
    /// The geoms whose ground contact is observed, in PyBullet's `foot_list` order.
    pub feet: Vec<ColliderHandle>,
}

/// A point of PyBullet's `parts`, whose mean x and y make the position PyBullet rewards
/// progress of (`body_xyz`). Those are all the links of PyBullet's MJCF import, not only
/// the massive ones: each link's centre of mass, the massless link Bullet adds at every
/// joint, the three massless links of a planar root (slide x, slide z, hinge y), which sit
/// at the root's pivot, and the floor, which never moves. The Hopper's and Walker2D's pivot
/// is at the origin, 1.25 m below the torso, so leaning back moves three of their eleven
/// or seventeen points forward (by 1.25 m × sin of the lean) and earns progress: PyBullet's
/// randomly driven Hopper earns 2.0 progress a step, most of it so.
#[derive(Debug, Clone, Copy)]
pub struct TrackedPoint {
    /// The body the point is fixed to; `None` for the floor.
    body: Option<RigidBodyHandle>,
    /// Where, in the body's frame (or the world's).
    local: Vector,
}

impl TrackedPoint {
    /// PyBullet's `floor` part, at the origin.
    pub const FLOOR: Self = Self { body: None, local: Vector::ZERO };

    /// The point of `body` that is at `world` in the build pose.
    pub fn on(robot: &Robot, body: RigidBodyHandle, world: [f32; 3]) -> Self {
        let local = robot.body(body).position().inverse().transform_point(Vector::from(world));
        Self { body: Some(body), local }
    }

    /// The centre of mass of `body`.
    pub fn centre_of(robot: &Robot, body: RigidBodyHandle) -> Self {
        Self { body: Some(body), local: robot.body(body).mass_properties().local_mprops.local_com }
    }

    /// A jointed link: the massless link Bullet adds at its joint (`joint_at`, in the build
    /// pose), then the link's centre of mass.
    pub fn jointed(robot: &Robot, body: RigidBodyHandle, joint_at: [f32; 3]) -> [Self; 2] {
        [Self::on(robot, body, joint_at), Self::centre_of(robot, body)]
    }

    /// A planar root's three massless links at its pivot (`pivot`, in the build pose),
    /// then the torso's centre of mass.
    pub fn planar_root(robot: &Robot, torso: RigidBodyHandle, pivot: [f32; 3]) -> [Self; 4] {
        let at_pivot = Self::on(robot, torso, pivot);
        [at_pivot, at_pivot, at_pivot, Self::centre_of(robot, torso)]
    }

    /// Where PyBullet reports the point after a step (see [`Robot::reported_pose`]).
    fn position(&self, robot: &Robot) -> Vector {
        match self.body {
            Some(body) => robot.reported_pose(body).transform_point(self.local),
            None => self.local,
        }
    }
}

/// The state the alive rule looks at.
pub struct Posture<'a> {
    /// Torso height (m).
    pub z: f32,
    pub pitch: f32,
    /// Ground contact (1.0 or 0.0) of each watched part.
    pub contacts: &'a [f32],
}

/// What makes one walker differ from another.
pub struct WalkerDescription {
    pub name: &'static str,
    pub build: fn() -> WalkerBody,
    /// PyBullet's `power`, multiplied by each joint's `power_coef`.
    pub power: f32,
    pub power_coefs: &'static [f32],
    /// PyBullet's `alive_bonus > 0`.
    pub alive: fn(&Posture) -> bool,
    /// Whether a failed `alive` rule ends the episode (PyBullet's `_isDone`); otherwise
    /// the walker only pays −1 per step down and the episode runs to the time limit.
    pub ends_when_down: bool,
}

/// A PyBullet-style walker task.
pub struct Walker {
    spec: TaskSpec,
    description: &'static WalkerDescription,
    /// The running episode; `None` before reset and after the episode ended.
    body: Option<WalkerBody>,
    /// Torso height at reset: entry 0 is measured from it.
    initial_z: f32,
    /// The mean x of the links' centres of mass at reset: the step's `distance` is
    /// measured from it.
    initial_x: f32,
    potential: f64,
    elapsed: usize,
    /// Torques of the current step, kept to avoid allocating per step.
    efforts: Vec<f32>,
    /// Unclipped scaled joint positions and speeds of the last observation.
    positions: Vec<f32>,
    speeds: Vec<f32>,
    contacts: Vec<f32>,
    /// The terms of the last step's reward.
    terms: RewardTerms,
}

/// The terms of a step's reward, as PyBullet's `env.rewards` lists them (its electricity
/// cost is our `electricity` plus `stall`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RewardTerms {
    /// +1 while the walker is up, −1 once it is down.
    pub alive: f64,
    /// The potential's change: about the speed toward the target.
    pub progress: f64,
    /// `ELECTRICITY_COST` × the mean |action × joint speed|.
    pub electricity: f64,
    /// `STALL_TORQUE_COST` × the mean squared action.
    pub stall: f64,
    /// `JOINTS_AT_LIMIT_COST` × the joints within 1% of a limit.
    pub joints_at_limit: f64,
}

impl RewardTerms {
    pub fn total(&self) -> f64 {
        self.alive + self.progress + self.electricity + self.stall + self.joints_at_limit
    }

    fn divided_by(self, n: f64) -> Self {
        self.combine(self, |term, _| term / n)
    }

    fn combine(self, other: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        Self {
            alive: f(self.alive, other.alive),
            progress: f(self.progress, other.progress),
            electricity: f(self.electricity, other.electricity),
            stall: f(self.stall, other.stall),
            joints_at_limit: f(self.joints_at_limit, other.joints_at_limit),
        }
    }
}

/// Where the walker stands. All but `centre_x` are where PyBullet reports them, from its
/// links' poses at the start of the last sub-step (`Robot::reported_pose`).
struct Placement {
    /// PyBullet's `body_xyz` x and y, for the potential and the heading.
    x: f32,
    y: f32,
    /// The mean x of the links' centres of mass, where they are, for the distance.
    centre_x: f32,
    /// The torso's centre of mass's height, and the torso's roll, pitch and yaw.
    z: f32,
    rpy: [f32; 3],
}

impl Walker {
    pub fn new(description: &'static WalkerDescription, max_episode_steps: usize) -> Self {
        let joints = description.power_coefs.len();
        let feet = (description.build)().feet.len();
        let spec = TaskSpec {
            name: description.name.into(),
            obs_dim: 8 + 2 * joints + feet,
            act_dim: joints,
            action_bounds: ActionBounds::symmetric(joints, 1.0),
            velocity_entries: VELOCITY_ENTRIES.to_vec(),
            max_episode_steps,
        };
        Self {
            spec,
            description,
            body: None,
            initial_z: 0.0,
            initial_x: 0.0,
            potential: 0.0,
            elapsed: 0,
            efforts: vec![0.0; joints],
            positions: vec![0.0; joints],
            speeds: vec![0.0; joints],
            contacts: vec![0.0; feet],
            terms: RewardTerms::default(),
        }
    }

    /// The terms of the last step's reward.
    pub fn reward_terms(&self) -> RewardTerms {
        self.terms
    }

    /// Starts an episode with each joint moved by `offsets` (rad) from the model's pose, at
    /// rest, as PyBullet's reset does with offsets drawn from ±0.1 (`reset` draws them from
    /// its seed). As in PyBullet, a joint may start past a limit (HalfCheetah's front
    /// foot, whose range excludes its build pose, and Ant's ankles); it stays there until
    /// pushed back in (see `vendor/README.md`). Panics unless `offsets` has one entry per
    /// joint.
    pub fn reset_to_pose(&mut self, offsets: &[f32], obs: &mut [f32]) -> Result<(), EnvError> {
        assert_eq!(offsets.len(), self.spec.act_dim, "one offset per joint");
        check_sizes(&self.spec, None, obs)?;
        let mut body = (self.description.build)();
        for (i, offset) in offsets.iter().enumerate() {
            let (position, _) = body.robot.joint_state(i);
            body.robot.reset_joint(i, position + offset);
        }
        self.initial_z = body.robot.body(body.torso).center_of_mass().z;
        self.body = Some(body);
        self.contacts.fill(0.0);
        let at = self.observe(obs);
        self.potential = Self::potential(&at);
        self.initial_x = at.centre_x;
        self.elapsed = 0;
        Ok(())
    }

    fn place(body: &WalkerBody) -> Placement {
        let tracked = body.tracked.iter().map(|point| point.position(&body.robot)).sum::<Vector>();
        let centres = body.parts.iter().map(|&part| body.robot.body(part).center_of_mass().x).sum::<f32>();
        let mean = tracked / body.tracked.len() as f32;
        let torso = body.robot.reported_pose(body.torso);
        let torso_centre = body.robot.body(body.torso).mass_properties().local_mprops.local_com;
        Placement {
            x: mean.x,
            y: mean.y,
            centre_x: centres / body.parts.len() as f32,
            z: torso.transform_point(torso_centre).z,
            rpy: roll_pitch_yaw(&torso.rotation),
        }
    }

    /// PyBullet's `calc_potential`: minus the distance to the target per control step.
    fn potential(at: &Placement) -> f64 {
        -f64::from((TARGET_X - at.x).hypot(at.y)) / f64::from(CONTROL_DT)
    }

    /// Reads the feet's ground contacts into `contacts`. As PyBullet's `step` does this
    /// after it has observed and judged the pose, the observation and `alive` of a step
    /// see the contacts of the step before (none at reset).
    fn read_contacts(&mut self) {
        let body = self.body.as_ref().expect("contacts read during an episode");
        for (contact, &foot) in self.contacts.iter_mut().zip(&body.feet) {
            *contact = if body.robot.touches_ground(foot) { 1.0 } else { 0.0 };
        }
    }

    /// Reads the joints into the task's buffers and writes the observation.
    fn observe(&mut self, obs: &mut [f32]) -> Placement {
        let body = self.body.as_ref().expect("observed during an episode");
        let at = Self::place(body);
        let [roll, pitch, yaw] = at.rpy;
        let heading = (-at.y).atan2(TARGET_X - at.x) - yaw;
        let v = body.robot.body(body.torso).linvel();
        let (c, s) = (yaw.cos(), yaw.sin());
        let head = [at.z - self.initial_z, heading.sin(), heading.cos()];
        obs[..3].copy_from_slice(&head);
        obs[3..8].copy_from_slice(&[0.3 * (c * v.x + s * v.y), 0.3 * (c * v.y - s * v.x), 0.3 * v.z, roll, pitch]);
        for (i, joint) in body.robot.joints.iter().enumerate() {
            let (position, speed) = body.robot.joint_state(i);
            let [low, high] = joint.limits.expect("walker joints are limited");
            self.positions[i] = 2.0 * (position - 0.5 * (low + high)) / (high - low);
            self.speeds[i] = 0.1 * speed;
            obs[8 + 2 * i] = self.positions[i];
            obs[9 + 2 * i] = self.speeds[i];
        }
        obs[8 + 2 * self.positions.len()..].copy_from_slice(&self.contacts);
        for o in obs.iter_mut() {
            *o = o.clamp(-5.0, 5.0);
        }
        at
    }
}

impl Env for Walker {
    fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let offsets: Vec<f32> = (0..self.spec.act_dim).map(|_| rng.random_range(-0.1..0.1)).collect();
        self.reset_to_pose(&offsets, obs)
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvError> {
        check_sizes(&self.spec, Some(action), obs)?;
        let body = self.body.as_mut().ok_or_else(|| EnvError::NotRunning { task: self.spec.name.clone() })?;
        let power = self.description.power;
        for ((effort, &a), &coef) in self.efforts.iter_mut().zip(action).zip(self.description.power_coefs) {
            *effort = power * coef * a.clamp(-1.0, 1.0);
        }
        let failed = body.robot.step(&self.efforts).err();
        let at = if failed.is_none() { Some(self.observe(obs)) } else { None };
        let at = match (at, failed) {
            (Some(at), None) if obs.iter().all(|o| o.is_finite()) => at,
            (_, failed) => {
                self.body = None;
                let what = failed.unwrap_or("observation");
                return Err(EnvError::NonFiniteState { task: self.spec.name.clone(), what });
            }
        };
        let alive = (self.description.alive)(&Posture { z: at.z, pitch: at.rpy[1], contacts: &self.contacts });
        self.read_contacts();
        let potential = Self::potential(&at);
        let progress = potential - self.potential;
        self.potential = potential;
        let n = action.len() as f64;
        let (mut effort_cost, mut stall_cost) = (0.0, 0.0);
        for (&a, &speed) in action.iter().zip(&self.speeds) {
            let a = f64::from(a.clamp(-1.0, 1.0));
            effort_cost += (a * f64::from(speed)).abs() / n;
            stall_cost += a * a / n;
        }
        let at_limit = self.positions.iter().filter(|p| p.abs() > 0.99).count() as f64;
        self.terms = RewardTerms {
            alive: if alive { 1.0 } else { -1.0 },
            progress,
            electricity: ELECTRICITY_COST * effort_cost,
            stall: STALL_TORQUE_COST * stall_cost,
            joints_at_limit: JOINTS_AT_LIMIT_COST * at_limit,
        };
        let reward = self.terms.total();
        self.elapsed += 1;
        let terminated = !alive && self.description.ends_when_down;
        let truncated = !terminated && self.elapsed >= self.spec.max_episode_steps;
        if terminated || truncated {
            self.body = None;
        }
        Ok(Step { reward, terminated, truncated, distance: Some(at.centre_x - self.initial_x) })
    }
}

/// Return and length of one episode of `action(t)` from `seed` (for the tests and the
/// `physics_reference` bench; a failing step is a bug there).
pub fn episode(env: &mut Walker, seed: u64, mut action: impl FnMut(usize) -> Vec<f32>) -> (f64, usize) {
    let mut obs = vec![0.0f32; env.spec().obs_dim];
    env.reset(seed, &mut obs).expect("a walker resets");
    let mut ret = 0.0;
    for t in 0..env.spec().max_episode_steps {
        let step = env.step(&action(t), &mut obs).expect("a walker steps");
        ret += step.reward;
        if step.done() {
            return (ret, t + 1);
        }
    }
    unreachable!("the time limit ends every episode")
}

/// What uniform random actions earn: the means over episodes of the return and length,
/// and every reward term's mean per step.
#[derive(Debug, Clone, Copy)]
pub struct RandomEpisodes {
    pub mean_return: f64,
    pub mean_length: f64,
    pub terms_per_step: RewardTerms,
}

/// Uniform random actions over `episodes` episodes (seeds 0, 1, …; the actions from
/// ChaCha8 seed 7).
pub fn random_episodes(description: &'static WalkerDescription, episodes: u64) -> RandomEpisodes {
    let act_dim = description.power_coefs.len();
    let mut env = Walker::new(description, MAX_EPISODE_STEPS);
    let mut obs = vec![0.0f32; env.spec().obs_dim];
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut total, mut steps) = (0.0, 0usize);
    let mut terms = RewardTerms::default();
    for seed in 0..episodes {
        // Each episode draws a whole time limit of actions, whenever it ends.
        let actions: Vec<f32> = (0..MAX_EPISODE_STEPS * act_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        env.reset(seed, &mut obs).expect("a walker resets");
        let mut ret = 0.0;
        for t in 0..MAX_EPISODE_STEPS {
            let step = env.step(&actions[t * act_dim..(t + 1) * act_dim], &mut obs).expect("a walker steps");
            ret += step.reward;
            terms = terms.combine(env.reward_terms(), |sum, term| sum + term);
            steps += 1;
            if step.done() {
                break;
            }
        }
        total += ret;
    }
    RandomEpisodes {
        mean_return: total / episodes as f64,
        mean_length: steps as f64 / episodes as f64,
        terms_per_step: terms.divided_by(steps as f64),
    }
}

/// Checks every walker relies on, run by each task's tests.
#[cfg(test)]
pub mod checks {
    pub use super::random_episodes;
    use super::*;

    /// The observed contacts are those read after the step before, as PyBullet's.
    pub fn contacts_are_observed_a_step_late(description: &'static WalkerDescription) {
        let mut env = Walker::new(description, MAX_EPISODE_STEPS);
        let mut obs = vec![0.0f32; env.spec().obs_dim];
        env.reset(0, &mut obs).unwrap();
        let feet = env.contacts.len();
        let contacts = env.spec().obs_dim - feet..;
        assert!(obs[contacts.clone()].iter().all(|&c| c == 0.0), "no contact is observed at reset");
        let mut before = vec![0.0; feet];
        let mut touched = false;
        for t in 0..60 {
            let step = env.step(&vec![0.0; env.spec().act_dim], &mut obs).unwrap();
            assert_eq!(obs[contacts.clone()], before[..], "step {t}: the observation shows the step before's contacts");
            before.copy_from_slice(&env.contacts);
            touched |= before.contains(&1.0);
            if step.done() {
                break;
            }
        }
        assert!(touched, "the walker touches the ground within 60 steps");
    }

    pub fn rollout(env: &mut Walker, seed: u64, action: impl Fn(usize) -> Vec<f32>) -> (Vec<u32>, f64, usize) {
        let mut obs = vec![0.0f32; env.spec().obs_dim];
        env.reset(seed, &mut obs).unwrap();
        let mut trace: Vec<u32> = obs.iter().map(|o| o.to_bits()).collect();
        let mut ret = 0.0;
        for t in 0..env.spec().max_episode_steps {
            let step = env.step(&action(t), &mut obs).unwrap();
            trace.extend(obs.iter().map(|o| o.to_bits()));
            ret += step.reward;
            if step.done() {
                return (trace, ret, t + 1);
            }
        }
        unreachable!("the time limit ends every episode")
    }

    pub fn sizes(description: &'static WalkerDescription, obs_dim: usize, act_dim: usize) {
        let env = Walker::new(description, MAX_EPISODE_STEPS);
        let spec = env.spec();
        assert_eq!((spec.obs_dim, spec.act_dim, spec.max_episode_steps), (obs_dim, act_dim, 1000));
        assert_eq!(spec.velocity_entries, vec![3, 4, 5]);
        assert_eq!(spec.action_bounds, ActionBounds::symmetric(act_dim, 1.0));
    }

    /// The walker tracks as many points as PyBullet has `parts` (`len(robot.parts)` in
    /// pybullet 3.2.7), the floor last.
    pub fn tracks_pybullets_parts(description: &'static WalkerDescription, pybullet: usize) {
        let body = (description.build)();
        assert_eq!(body.tracked.len(), pybullet, "{} tracks the wrong number of points", description.name);
        assert!(body.tracked.last().is_some_and(|point| point.body.is_none()), "the floor is tracked");
    }

    /// The robot's total mass is PyBullet's for the same task (`getDynamicsInfo` summed
    /// over the links, as `benches/pybullet_reference.py` prints it), within 0.1%.
    pub fn total_mass_is_pybullets(description: &'static WalkerDescription, pybullet: f32) {
        let body = (description.build)();
        let mass: f32 = body.parts.iter().map(|&p| body.robot.body(p).mass()).sum();
        assert!(
            (mass - pybullet).abs() < 1e-3 * pybullet,
            "{} weighs {mass} kg, PyBullet's {pybullet}",
            description.name
        );
    }

    pub fn determinism(description: &'static WalkerDescription) {
        let act_dim = description.power_coefs.len();
        let policy = |t: usize| (0..act_dim).map(|i| ((t * (i + 1)) as f32 * 0.37).sin()).collect();
        let mut env = Walker::new(description, 200);
        let first = rollout(&mut env, 11, policy);
        let second = rollout(&mut Walker::new(description, 200), 11, policy);
        assert_eq!(first, second, "same seed and actions must give bitwise-identical observations");
        assert_eq!(rollout(&mut env, 11, policy), first, "resetting the same env again changes nothing");
    }

    /// Runs 300 steps of `policy` (resetting whenever an episode ends) and asserts the
    /// joints stayed within their limits, up to `slack` past them in scaled position (a
    /// joint that reset left past a limit: up to `slack` past where it started), and the
    /// observation's invariants held.
    pub fn limits_hold(description: &'static WalkerDescription, slack: f32, policy: impl Fn(usize) -> Vec<f32>) {
        let mut env = Walker::new(description, MAX_EPISODE_STEPS);
        let mut obs = vec![0.0f32; env.spec().obs_dim];
        env.reset(3, &mut obs).unwrap();
        let bounds = |env: &Walker| env.positions.iter().map(|p| p.abs().max(1.0) + slack).collect::<Vec<_>>();
        let mut bound = bounds(&env);
        for t in 0..300 {
            let step = env.step(&policy(t), &mut obs).unwrap();
            for (i, (p, b)) in env.positions.iter().zip(&bound).enumerate() {
                assert!(p.abs() <= *b, "joint {i} at {p} (scaled), beyond {b} at step {t}");
            }
            assert!(obs.iter().all(|o| o.abs() <= 5.0));
            assert!((obs[1].powi(2) + obs[2].powi(2) - 1.0).abs() < 1e-3, "heading is a sin/cos pair");
            if step.done() {
                env.reset(t as u64, &mut obs).unwrap();
                bound = bounds(&env);
            }
        }
    }

    /// The progress reward and the reported distance of one zero-torque step after
    /// shoving the robot along x at `speed` m/s (negative: backwards), from its build pose.
    pub fn progress_after_shove(description: &'static WalkerDescription, speed: f32) -> (f64, f32) {
        let mut env = Walker::new(description, MAX_EPISODE_STEPS);
        let mut obs = vec![0.0f32; env.spec().obs_dim];
        env.reset_to_pose(&vec![0.0; env.spec().act_dim], &mut obs).unwrap();
        env.body.as_mut().expect("running").robot.shove(speed);
        let start = env.potential;
        let step = env.step(&vec![0.0; description.power_coefs.len()], &mut obs).unwrap();
        (env.potential - start, step.distance.expect("walkers report their distance"))
    }

    /// Moving forward earns progress of about the speed per step (potential is distance
    /// over the control step), moving backward loses it. A shove moves every tracked point
    /// but the floor, and PyBullet reports a link where it was at the start of the last
    /// sub-step (`Robot::reported_pose`), so the first step's progress times the control
    /// step is about the distance reported times the share of PyBullet's points that
    /// move, times 3 of the 4 sub-steps, with the same sign (within 10%: the Ant's torso,
    /// its multibody's base, is reported where it is, so its progress is 8% more).
    pub fn forward_beats_backward(description: &'static WalkerDescription) {
        let ((forward, ahead), (backward, behind)) =
            (progress_after_shove(description, 1.0), progress_after_shove(description, -1.0));
        let points = (description.build)().tracked.len() as f64;
        for (progress, distance) in [(forward, ahead), (backward, behind)] {
            let expected = 0.75 * f64::from(distance) * (points - 1.0) / points;
            let moved = progress * f64::from(CONTROL_DT);
            assert!(
                (moved - expected).abs() < 0.1 * expected.abs(),
                "progress × dt {moved}, 3/4 of distance × moving share {expected}"
            );
        }
        assert!(forward > 0.5 && backward < -0.5, "progress forward {forward}, backward {backward}");
    }
}
