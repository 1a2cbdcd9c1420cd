//! Walker2D, after PyBullet's `Walker2DBulletEnv-v0`: a planar biped free in the x-z
//! plane, torso plus two legs (thigh, leg, foot) with PyBullet's `walker2d.xml` geometry
//! (capsules, density 1000, world coordinates as the file's `coordinate="global"`); the
//! two legs share the plane and, as in PyBullet (`conaffinity="0"`), pass through each
//! other. Joint axes `(0, −1, 0)`, thigh and leg −150°..0°, foot ±45°. Torque =
//! 0.40 × coefficient × a, coefficients 100 except 30 on the feet. Alive while the torso
//! is above 0.8 m and its pitch within ±1 rad. Observation 22 = 8 + 6 × 2 + 2 (right and
//! left foot contact); see [`super::locomotion`].

use super::hopper::{LEG_INERTIA, THIGH_INERTIA, TORSO_INERTIA};
use super::locomotion::{CONTROL_DT, Posture, SUB_STEPS, TrackedPoint, Walker, WalkerBody, WalkerDescription};
use super::physics::{Inertia, JointKind, Robot, capsule};

/// Solver iterations per physics step: one, as PyBullet's own sub-steps (limits tested).
pub const SOLVER_ITERATIONS: usize = 1;
const THIGH_LIMITS: [f32; 2] = [-150f32.to_radians(), 0.0];
const FOOT_LIMITS: [f32; 2] = [-45f32.to_radians(), 45f32.to_radians()];
const AXIS: [f32; 3] = [0.0, -1.0, 0.0];
/// PyBullet's moments of inertia (kg·m², `getDynamicsInfo`) of a foot about its centroid;
/// the torso, thighs and legs are the Hopper's.
const FOOT_INERTIA: Inertia = Inertia::at_centroid([0.021112, 0.052779, 0.052779]);

pub const DESCRIPTION: WalkerDescription = WalkerDescription {
    name: "Walker2D",
    build,
    power: 0.40,
    power_coefs: &[100.0, 100.0, 30.0, 100.0, 100.0, 30.0],
    alive: |p: &Posture| p.z > 0.8 && p.pitch.abs() < 1.0,
    ends_when_down: true,
};

/// The physics world of the walker, standing as built (feet 4 cm above the ground).
pub fn build() -> WalkerBody {
    let mut robot = Robot::new(CONTROL_DT, SUB_STEPS, SOLVER_ITERATIONS);
    robot.add_ground();
    let torso = robot.add_body([0.0; 3], 1000.0, &[capsule([0.0, 0.0, 1.45], [0.0, 0.0, 1.05], 0.05)], TORSO_INERTIA);
    robot.add_planar_root(torso.body, [0.0; 3]);
    let mut parts = vec![torso.body];
    // PyBullet's parts: the planar root's pivot is at the origin, 1.25 m below the torso.
    let mut tracked = TrackedPoint::planar_root(&robot, torso.body, [0.0; 3]).to_vec();
    let mut feet = Vec::with_capacity(2);
    for _ in ["right", "left"] {
        let thigh =
            robot.add_body([0.0; 3], 1000.0, &[capsule([0.0, 0.0, 1.05], [0.0, 0.0, 0.6], 0.05)], THIGH_INERTIA);
        let leg = robot.add_body([0.0; 3], 1000.0, &[capsule([0.0, 0.0, 0.6], [0.0, 0.0, 0.1], 0.04)], LEG_INERTIA);
        let foot = robot.add_body([0.0; 3], 1000.0, &[capsule([0.0, 0.0, 0.1], [0.2, 0.0, 0.1], 0.06)], FOOT_INERTIA);
        robot.add_joint(JointKind::Hinge, torso.body, thigh.body, [0.0, 0.0, 1.05], AXIS, Some(THIGH_LIMITS));
        robot.add_joint(JointKind::Hinge, thigh.body, leg.body, [0.0, 0.0, 0.6], AXIS, Some(THIGH_LIMITS));
        robot.add_joint(JointKind::Hinge, leg.body, foot.body, [0.0, 0.0, 0.1], AXIS, Some(FOOT_LIMITS));
        parts.extend([thigh.body, leg.body, foot.body]);
        tracked.extend(TrackedPoint::jointed(&robot, thigh.body, [0.0, 0.0, 1.05]));
        tracked.extend(TrackedPoint::jointed(&robot, leg.body, [0.0, 0.0, 0.6]));
        tracked.extend(TrackedPoint::jointed(&robot, foot.body, [0.0, 0.0, 0.1]));
        feet.push(foot.collider);
    }
    robot.remove_joint_damping();
    tracked.push(TrackedPoint::FLOOR);
    WalkerBody { robot, torso: torso.body, parts, tracked, feet }
}

/// The Walker2D task with its time limit.
pub fn walker2d(max_episode_steps: usize) -> Walker {
    Walker::new(&DESCRIPTION, max_episode_steps)
}

#[cfg(test)]
mod tests {
    use super::super::locomotion::checks;
    use super::*;

    #[test]
    fn it_tracks_pybullets_parts() {
        // The root's three, torso, six per leg, floor.
        checks::tracks_pybullets_parts(&DESCRIPTION, 17);
    }

    #[test]
    fn the_total_mass_is_pybullets() {
        // torso 3.67, thighs 4.06, legs 2.78, feet 3.17.
        checks::total_mass_is_pybullets(&DESCRIPTION, 23.677);
    }

    #[test]
    fn sizes_bounds_and_velocity_entries_match_pybullet() {
        checks::sizes(&DESCRIPTION, 22, 6);
    }

    #[test]
    fn the_same_seed_and_actions_give_bitwise_identical_trajectories() {
        checks::determinism(&DESCRIPTION);
    }

    #[test]
    fn with_zero_torque_the_walker_falls_and_the_episode_ends() {
        let mut env = walker2d(1000);
        let (_, _, steps) = checks::rollout(&mut env, 0, |_| vec![0.0; 6]);
        assert!(steps < 1000, "a limp walker must fall below 0.8 m or tip past 1 rad, took {steps} steps");
    }

    #[test]
    fn joint_limits_hold_under_full_torque() {
        // PyBullet's walker reaches 1.10 in scaled position under this policy; ours 1.08
        // (`benches/physics_reference.rs` prints both; see the hopper's test).
        checks::limits_hold(&DESCRIPTION, 0.15, |t| vec![if (t / 20) % 2 == 0 { 1.0 } else { -1.0 }; 6]);
    }

    #[test]
    fn moving_forward_earns_progress_and_moving_backward_loses_it() {
        checks::forward_beats_backward(&DESCRIPTION);
    }

    #[test]
    fn random_actions_earn_a_return_in_the_documented_range() {
        // Random torques topple the walker within about fifteen steps: PyBullet's does in
        // 14.0 on average, for a return of 16.7 (10 episodes, pybullet 3.2.7), ours in 14.8,
        // for 17.0 (`benches/physics_reference.rs`). Documented ranges for the mean of 10
        // episodes: return [5, 40], length [7, 28] steps.
        let random = checks::random_episodes(&DESCRIPTION, 10);
        let (ret, length) = (random.mean_return, random.mean_length);
        assert!((5.0..40.0).contains(&ret), "average random return {ret} over episodes of {length} steps");
        assert!((7.0..28.0).contains(&length), "random episodes last {length} steps on average");
    }
}
