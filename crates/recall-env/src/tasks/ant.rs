//! Ant, after PyBullet's `AntBulletEnv-v0`: a quadruped free in 3D (no root joint, so
//! rapier gives the torso a free 6-DoF root), with PyBullet's `mjcf/ant.xml` morphology:
//! a torso sphere of radius 0.25 at 0.75 m and four legs on the diagonals, each an
//! auxiliary capsule fixed to the torso, a hip link on a hinge about +z (±40°) and a foot
//! link on an ankle hinge across the leg (30°..100° on the front-left and back-right legs,
//! −100°..−30° on the others), all capsules of radius 0.08. PyBullet's MJCF importer
//! ignores the file's `density="5.0"` and uses 1000 kg/m³ (about 182 kg in total), and
//! ignores the actuators' `gear="150"`: every joint gets `power_coef` 100, so torque =
//! 2.5 × 100 × a. The file's joint damping and armature are not simulated, as for the other
//! walkers. Joints in the file's (action) order: hip_1, ankle_1, hip_2, ankle_2, hip_3,
//! ankle_3, hip_4, ankle_4. Ground contact is observed for the four foot links in PyBullet's
//! `foot_list` order (front-left, front-right, back-left, back-right). Alive (and not
//! terminated) while the torso centre is above 0.26 m, PyBullet's `z > 0.26` ("0.25 is
//! central sphere rad, die if it scrapes the ground"). Observation 28 = 8 + 8 × 2 + 4; see
//! [`super::locomotion`].
//!
//! Differences from PyBullet: the fixed auxiliary capsules are geoms of the torso body
//! rather than separate links (their inertias summed into the torso's; for progress and
//! heading their centres are tracked as PyBullet's links are); the legs do not
//! collide with each other. At reset the ankles start at their 30° limit (PyBullet starts
//! them near 0°, outside their range, and lets the limit push them in).

use super::locomotion::{CONTROL_DT, Posture, SUB_STEPS, TrackedPoint, Walker, WalkerBody, WalkerDescription};
use super::physics::{Inertia, JointKind, Robot, capsule};

/// Solver iterations per physics step: one, as PyBullet's own sub-steps (limits tested).
pub const SOLVER_ITERATIONS: usize = 1;
const DENSITY: f32 = 1000.0;
const TORSO_Z: f32 = 0.75;
const RADIUS: f32 = 0.08;
const HIP_LIMITS: [f32; 2] = [-40f32.to_radians(), 40f32.to_radians()];
const ANKLE_RANGE: [f32; 2] = [30f32.to_radians(), 100f32.to_radians()];
/// PyBullet's moments of inertia (kg·m², `getDynamicsInfo`), see [`Inertia`]. The torso is
/// PyBullet's sphere (1.6362 each way) plus its four fixed auxiliary links (0.16394,
/// 0.16394, 0.2527 about their centroids, 7.8316 kg, 0.1 m out along x and y), summed by
/// parallel axes: 1.6362 + 4 × (0.16394 + 7.8316 × 0.01) about x and y, 1.6362 + 4 ×
/// (0.2527 + 7.8316 × 0.02) about z; their products of inertia cancel.
const TORSO_INERTIA: Inertia = Inertia::at_centroid([2.6052, 2.6052, 3.2735]);
const HIP_INERTIA: Inertia = Inertia::at_centroid([0.16394, 0.16394, 0.2527]);
const FOOT_INERTIA: Inertia = Inertia::at_centroid([0.52632, 0.52632, 0.92286]);

pub const DESCRIPTION: WalkerDescription = WalkerDescription {
    name: "Ant",
    build,
    power: 2.5,
    power_coefs: &[100.0; 8],
    alive: |p: &Posture| p.z > 0.26,
    ends_when_down: true,
};

/// One leg: its direction in the x-y plane (`(±1, ±1)`), the ankle's axis and its range.
struct Leg {
    direction: [f32; 2],
    ankle_axis: [f32; 3],
    ankle_limits: [f32; 2],
}

/// In the file's order: front-left, front-right, back-left, back-right.
const LEGS: [Leg; 4] = [
    Leg { direction: [1.0, 1.0], ankle_axis: [-1.0, 1.0, 0.0], ankle_limits: ANKLE_RANGE },
    Leg { direction: [-1.0, 1.0], ankle_axis: [1.0, 1.0, 0.0], ankle_limits: [-ANKLE_RANGE[1], -ANKLE_RANGE[0]] },
    Leg { direction: [-1.0, -1.0], ankle_axis: [-1.0, 1.0, 0.0], ankle_limits: [-ANKLE_RANGE[1], -ANKLE_RANGE[0]] },
    Leg { direction: [1.0, -1.0], ankle_axis: [1.0, 1.0, 0.0], ankle_limits: ANKLE_RANGE },
];

/// The point `steps` × 0.2 m out along `leg` (x and y), at the torso's height.
fn along(leg: &Leg, steps: f32) -> [f32; 3] {
    [0.2 * steps * leg.direction[0], 0.2 * steps * leg.direction[1], 0.0]
}

fn at_torso_height([x, y, z]: [f32; 3]) -> [f32; 3] {
    [x, y, z + TORSO_Z]
}

/// The physics world of the ant as built: legs straight out, feet 0.75 m up.
pub fn build() -> WalkerBody {
    let mut robot = Robot::new(CONTROL_DT, SUB_STEPS, SOLVER_ITERATIONS);
    robot.add_ground();
    let mut torso_geoms = vec![rapier3d::prelude::ColliderBuilder::ball(0.25)];
    torso_geoms.extend(LEGS.iter().map(|leg| capsule([0.0; 3], along(leg, 1.0), RADIUS)));
    let torso = robot.add_body([0.0, 0.0, TORSO_Z], DENSITY, &torso_geoms, TORSO_INERTIA);
    let mut parts = vec![torso.body];
    let mut feet = Vec::with_capacity(4);
    // PyBullet's parts: the torso, and per leg its fixed link (here a geom of the torso),
    // then the hip and foot links with their joints'.
    let mut tracked = vec![TrackedPoint::centre_of(&robot, torso.body)];
    for leg in &LEGS {
        tracked.push(TrackedPoint::on(&robot, torso.body, at_torso_height(along(leg, 0.5))));
        let hip_at = at_torso_height(along(leg, 1.0));
        let hip = robot.add_body(hip_at, DENSITY, &[capsule([0.0; 3], along(leg, 1.0), RADIUS)], HIP_INERTIA);
        robot.add_joint(JointKind::Hinge, torso.body, hip.body, hip_at, [0.0, 0.0, 1.0], Some(HIP_LIMITS));
        let ankle_at = at_torso_height(along(leg, 2.0));
        let foot = robot.add_body(ankle_at, DENSITY, &[capsule([0.0; 3], along(leg, 2.0), RADIUS)], FOOT_INERTIA);
        robot.add_joint(JointKind::Hinge, hip.body, foot.body, ankle_at, leg.ankle_axis, Some(leg.ankle_limits));
        parts.extend([hip.body, foot.body]);
        tracked.extend(TrackedPoint::jointed(&robot, hip.body, hip_at));
        tracked.extend(TrackedPoint::jointed(&robot, foot.body, ankle_at));
        feet.push(foot.collider);
    }
    robot.remove_joint_damping();
    tracked.push(TrackedPoint::FLOOR);
    WalkerBody { robot, torso: torso.body, parts, tracked, feet }
}

/// The Ant task with its time limit.
pub fn ant(max_episode_steps: usize) -> Walker {
    Walker::new(&DESCRIPTION, max_episode_steps)
}

#[cfg(test)]
mod tests {
    use super::super::locomotion::checks;
    use super::*;

    #[test]
    fn it_tracks_pybullets_parts() {
        // Torso, five per leg, floor.
        checks::tracks_pybullets_parts(&DESCRIPTION, 22);
    }

    #[test]
    fn the_total_mass_is_pybullets() {
        // torso 65.45, each leg 7.83 + 7.83 (aux) + 13.52 (foot).
        checks::total_mass_is_pybullets(&DESCRIPTION, 182.176);
    }

    #[test]
    fn sizes_bounds_and_velocity_entries_match_pybullet() {
        checks::sizes(&DESCRIPTION, 28, 8);
    }

    #[test]
    fn the_mass_is_pybullets_at_density_1000() {
        let body = build();
        let mass: f32 = body.parts.iter().map(|&p| body.robot.body(p).mass()).sum();
        // Sphere 4/3 π 0.25³ plus 8 capsules of length 0.283 and 4 of 0.566, radius 0.08.
        let ball = |r: f32| 4.0 / 3.0 * std::f32::consts::PI * r.powi(3);
        let cylinder = |l: f32| std::f32::consts::PI * RADIUS * RADIUS * l;
        let expected = DENSITY * (ball(0.25) + 12.0 * ball(RADIUS) + cylinder(8.0 * 0.2828 + 4.0 * 0.5657));
        assert!((mass - expected).abs() < 1e-3 * expected, "mass {mass}, expected {expected}");
    }

    #[test]
    fn the_same_seed_and_actions_give_bitwise_identical_trajectories() {
        checks::determinism(&DESCRIPTION);
    }

    #[test]
    fn with_zero_torque_the_ant_collapses_as_pybullets() {
        // The ankles start at 0°, past their 30°–100° range (the build pose), and stay
        // there: nothing pushes a joint back from that far past a limit, in PyBullet or here.
        // So the limp ant sinks onto its torso, below the 0.26 m of the alive rule, and the
        // episode ends: after 20 steps for seeds 0–4 in PyBullet (pybullet_reference.py).
        for seed in 0..5 {
            let (_, _, steps) = checks::rollout(&mut ant(1000), seed, |_| vec![0.0; 8]);
            assert!((15..=30).contains(&steps), "seed {seed}: the limp ant lasted {steps} steps, PyBullet's 20");
        }
    }

    #[test]
    fn the_alive_rule_is_pybullets_torso_height() {
        let posture = |z| Posture { z, pitch: 0.0, contacts: &[0.0; 4] };
        assert!((DESCRIPTION.alive)(&posture(0.27)));
        // On its back or belly the sphere's centre is at 0.25 m: terminated.
        assert!(!(DESCRIPTION.alive)(&posture(0.25)));
    }

    #[test]
    fn joint_limits_hold_under_full_torque() {
        // The ankles start past their limits, at about 1.8 in scaled position, and are pushed
        // a little further, to 1.93 in PyBullet and 1.92 here; every joint stays within 0.25
        // of its limit or of where it started.
        checks::limits_hold(&DESCRIPTION, 0.25, |t| vec![if (t / 10) % 2 == 0 { 1.0 } else { -1.0 }; 8]);
    }

    #[test]
    fn moving_forward_earns_progress_and_moving_backward_loses_it() {
        checks::forward_beats_backward(&DESCRIPTION);
    }

    #[test]
    fn random_actions_earn_a_return_in_the_documented_range() {
        // A random ant mostly stays up: +1 alive a step, minus electricity, stall and
        // joints-at-limit costs (the ankles start past their limits), with near-zero
        // progress. Over 10 episodes ours returns 421 in 909 steps, PyBullet's 355 in 741
        // (`benches/physics_reference.rs`, pybullet_reference.py). Documented range for the
        // mean of 3 episodes: [-500, 1000].
        let random = checks::random_episodes(&DESCRIPTION, 3);
        let (ret, length) = (random.mean_return, random.mean_length);
        assert!((-500.0..1000.0).contains(&ret), "average random return {ret} over episodes of {length} steps");
    }
}
