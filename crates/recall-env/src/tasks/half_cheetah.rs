//! HalfCheetah, after PyBullet's `HalfCheetahBulletEnv-v0`: a planar two-legged runner
//! free in the x-z plane, torso at 0.7 m, back and front thigh, shin and foot on hinges
//! about +y. Geometry, joint ranges and masses follow PyBullet's `mjcf/half_cheetah.xml`
//! (capsules of radius 0.046), as PyBullet loads it: density 1000 (its importer ignores
//! the file's `settotalmass="14"`) except the two feet, whose `<inertial mass="10"/>` it
//! keeps, 38.19 kg in all; the front leg's ranges are that file's (fthigh −1.5..0.8, fshin
//! −1.2..1.1, ffoot −3.1..−0.3), not MuJoCo's. The front foot's range excludes its build
//! pose, so, as in PyBullet, it starts about 0.3 rad past its upper limit and stays there
//! until pushed back in. Inertias are PyBullet's:
//! its importer puts each body's mass at the body's origin (the joint; the torso's at its
//! centre), not at the capsule, and takes the moments from a bounding box. Torque = 0.9 × coefficient × a with
//! PyBullet's coefficients 120, 90, 60, 140, 60, 30 (bthigh, bshin, bfoot, fthigh, fshin,
//! ffoot); the XML's joint springs and damping are not simulated, as in PyBullet.
//! Ground contact is observed for ffoot, fshin, fthigh, bfoot, bshin, bthigh (PyBullet's
//! `foot_list`); while the pitch is outside ±1 rad or a thigh or shin touches the ground
//! the alive bonus is −1 instead of +1, but, as in PyBullet (whose `HalfCheetahBulletEnv`
//! never reports `done`), the episode goes on to the time limit. Observation
//! 26 = 8 + 6 × 2 + 6; see [`super::locomotion`].

use std::f32::consts::PI;

use super::locomotion::{CONTROL_DT, Posture, SUB_STEPS, TrackedPoint, Walker, WalkerBody, WalkerDescription};
use super::physics::{BodyPart, Inertia, JointKind, Robot, capsule};

/// PyBullet's density for geoms without a mass of their own (kg/m³).
const DENSITY: f32 = 1000.0;
/// The feet's `<inertial mass="10"/>` in PyBullet's file (kg).
const FOOT_MASS: f32 = 10.0;

/// Solver iterations per physics step: one, as PyBullet's own sub-steps; the limits then
/// overshoot about as much as PyBullet's (see `joint_limits_hold_under_full_torque`).
pub const SOLVER_ITERATIONS: usize = 1;
/// As PyBullet reports it for `HalfCheetahBulletEnv-v0` (`getDynamicsInfo`, pybullet 3.2.7):
/// torso 9.457, bthigh 2.336, bshin 2.402, bfoot 10, fthigh 2.176, fshin 1.817, ffoot 10.
pub const TOTAL_MASS: f32 = 38.188;
const RADIUS: f32 = 0.046;
const AXIS: [f32; 3] = [0.0, 1.0, 0.0];

pub const DESCRIPTION: WalkerDescription = WalkerDescription {
    name: "HalfCheetah",
    build,
    power: 0.9,
    power_coefs: &[120.0, 90.0, 60.0, 140.0, 60.0, 30.0],
    // Contacts in foot_list order: ffoot, fshin, fthigh, bfoot, bshin, bthigh.
    alive: |p: &Posture| p.pitch.abs() < 1.0 && [1, 2, 4, 5].iter().all(|&i| p.contacts[i] == 0.0),
    // PyBullet's `HalfCheetahBulletEnv._isDone` is `False`: a cheetah down pays −1 a step.
    ends_when_down: false,
};

/// A limb segment: body origin (world, at its joint), geom centre relative to it, the
/// geom's tilt about y (MuJoCo `axisangle="0 1 0 tilt"`), half-length, joint range,
/// PyBullet's moments of inertia about the joint (kg·m², `getDynamicsInfo`; PyBullet puts
/// the segment's mass at its joint, see [`Inertia`]), and its mass where the file gives
/// one (else [`DENSITY`]).
struct Segment {
    origin: [f32; 3],
    centre: [f32; 3],
    tilt: f32,
    half_length: f32,
    range: [f32; 2],
    moments: [f32; 3],
    mass: Option<f32>,
}

/// In joint (action) order: bthigh, bshin, bfoot, fthigh, fshin, ffoot.
const SEGMENTS: [Segment; 6] = [
    Segment {
        origin: [-0.5, 0.0, 0.7],
        centre: [0.1, 0.0, -0.13],
        tilt: -3.8,
        half_length: 0.145,
        range: [-0.52, 1.05],
        moments: [0.026653, 0.043289, 0.019931],
        mass: None,
    },
    Segment {
        origin: [-0.34, 0.0, 0.45],
        centre: [-0.14, 0.0, -0.07],
        tilt: -2.03,
        half_length: 0.15,
        range: [-0.785, 0.785],
        moments: [0.014835, 0.043925, 0.032479],
        mass: None,
    },
    Segment {
        origin: [-0.62, 0.0, 0.31],
        centre: [0.03, 0.0, -0.097],
        tilt: -0.27,
        half_length: 0.094,
        range: [-0.4, 0.785],
        moments: [0.079277, 0.09446, 0.02929],
        mass: Some(FOOT_MASS),
    },
    Segment {
        origin: [0.5, 0.0, 0.7],
        centre: [-0.07, 0.0, -0.12],
        tilt: 0.52,
        half_length: 0.133,
        range: [-1.5, 0.8],
        moments: [0.024567, 0.035076, 0.013579],
        mass: None,
    },
    Segment {
        origin: [0.36, 0.0, 0.46],
        centre: [0.065, 0.0, -0.09],
        tilt: -0.6,
        half_length: 0.106,
        range: [-1.2, 1.1],
        moments: [0.015169, 0.023169, 0.010563],
        mass: None,
    },
    Segment {
        origin: [0.49, 0.0, 0.28],
        centre: [0.045, 0.0, -0.07],
        tilt: -0.6,
        half_length: 0.07,
        range: [-3.1, -0.3],
        moments: [0.056433, 0.085062, 0.042736],
        mass: Some(FOOT_MASS),
    },
];
const TORSO: [f32; 3] = [0.0, 0.0, 0.7];
const HEAD: Segment = Segment {
    origin: TORSO,
    centre: [0.6, 0.0, 0.1],
    tilt: 0.87,
    half_length: 0.15,
    range: [0.0, 0.0],
    moments: [0.0; 3],
    mass: None,
};
/// PyBullet's torso (with the head): moments about the torso's origin, its mass there.
const TORSO_INERTIA: Inertia = Inertia { moments: [0.11851, 1.5646, 1.4928], centre: Some([0.0; 3]) };

fn geom(segment: &Segment) -> rapier3d::prelude::ColliderBuilder {
    let [x, y, z] = segment.centre;
    let (dx, dz) = (segment.half_length * segment.tilt.sin(), segment.half_length * segment.tilt.cos());
    capsule([x - dx, y, z - dz], [x + dx, y, z + dz], RADIUS)
}

fn capsule_volume(half_length: f32) -> f32 {
    PI * RADIUS * RADIUS * 2.0 * half_length + 4.0 / 3.0 * PI * RADIUS.powi(3)
}

/// The physics world of the cheetah, as built (feet a few centimetres above the ground).
pub fn build() -> WalkerBody {
    let mut robot = Robot::new(CONTROL_DT, SUB_STEPS, SOLVER_ITERATIONS);
    robot.add_ground();
    let torso = robot.add_body(
        TORSO,
        DENSITY,
        &[capsule([-0.5, 0.0, 0.0], [0.5, 0.0, 0.0], RADIUS), geom(&HEAD)],
        TORSO_INERTIA,
    );
    robot.add_planar_root(torso.body, TORSO);
    let mut parts: Vec<BodyPart> = Vec::with_capacity(6);
    // PyBullet's parts: the planar root's pivot is the torso's centre.
    let mut tracked = TrackedPoint::planar_root(&robot, torso.body, TORSO).to_vec();
    for (i, segment) in SEGMENTS.iter().enumerate() {
        let density = segment.mass.map_or(DENSITY, |mass| mass / capsule_volume(segment.half_length));
        let inertia = Inertia { moments: segment.moments, centre: Some([0.0; 3]) };
        let part = robot.add_body(segment.origin, density, &[geom(segment)], inertia);
        // Each leg is a chain hanging from the torso: thighs at 0 and 3.
        let parent = if i % 3 == 0 { torso.body } else { parts[i - 1].body };
        robot.add_joint(JointKind::Hinge, parent, part.body, segment.origin, AXIS, Some(segment.range));
        tracked.extend(TrackedPoint::jointed(&robot, part.body, segment.origin));
        parts.push(part);
    }
    tracked.push(TrackedPoint::FLOOR);
    robot.remove_joint_damping();
    let feet = [5, 4, 3, 2, 1, 0].map(|i| parts[i].collider).to_vec();
    let mut bodies = vec![torso.body];
    bodies.extend(parts.iter().map(|p| p.body));
    WalkerBody { robot, torso: torso.body, parts: bodies, tracked, feet }
}

/// The HalfCheetah task with its time limit.
pub fn half_cheetah(max_episode_steps: usize) -> Walker {
    Walker::new(&DESCRIPTION, max_episode_steps)
}

#[cfg(test)]
mod tests {
    use super::super::locomotion::{MAX_EPISODE_STEPS, checks};
    use super::*;

    #[test]
    fn contacts_are_observed_a_step_late_as_pybullets() {
        checks::contacts_are_observed_a_step_late(&DESCRIPTION);
    }

    #[test]
    fn sizes_bounds_and_velocity_entries_match_pybullet() {
        checks::sizes(&DESCRIPTION, 26, 6);
    }

    #[test]
    fn it_tracks_pybullets_parts() {
        // The root's three, torso, two per leg segment, floor.
        checks::tracks_pybullets_parts(&DESCRIPTION, 17);
    }

    #[test]
    fn the_total_mass_is_pybullets() {
        checks::total_mass_is_pybullets(&DESCRIPTION, TOTAL_MASS);
    }

    #[test]
    fn the_same_seed_and_actions_give_bitwise_identical_trajectories() {
        checks::determinism(&DESCRIPTION);
    }

    #[test]
    fn with_zero_torque_the_cheetah_drops_to_its_knees_and_the_episode_runs_to_the_limit() {
        // Limp, the cheetah sinks until a shin touches the ground: from then on each step
        // pays −1 instead of +1, but the episode only ends at the time limit. PyBullet's
        // limp cheetah is down for 978–980 of its 1 000 steps and returns −1 355 to −1 358
        // (seeds 0–2, pybullet 3.2.7). Ours returns −1 265 to −1 359 (seeds 0–2,
        // `benches/physics_reference.rs`): some seeds kneel a few dozen steps later. Seed 0
        // must land within 10% of PyBullet's.
        let mut env = half_cheetah(MAX_EPISODE_STEPS);
        let (_, ret, steps) = checks::rollout(&mut env, 0, |_| vec![0.0; 6]);
        assert_eq!(steps, MAX_EPISODE_STEPS, "HalfCheetah never ends an episode early");
        assert!((-1490.0..-1220.0).contains(&ret), "a limp cheetah returned {ret}, PyBullet's about −1 356");
    }

    #[test]
    fn joint_limits_hold_under_full_torque() {
        // PyBullet's cheetah reaches 1.25 in scaled position under this policy; ours 1.23
        // (`benches/physics_reference.rs` prints both).
        checks::limits_hold(&DESCRIPTION, 0.3, |t| vec![if (t / 10) % 2 == 0 { 1.0 } else { -1.0 }; 6]);
    }

    #[test]
    fn moving_forward_earns_progress_and_moving_backward_loses_it() {
        checks::forward_beats_backward(&DESCRIPTION);
    }

    #[test]
    fn random_actions_earn_a_return_in_the_documented_range() {
        // PyBullet's random HalfCheetah runs its 1 000 steps mostly on its knees, for
        // returns of −1 474 to −1 106 (mean −1 286 over 10 episodes, pybullet 3.2.7); ours
        // about the same (mean −1 242, `benches/physics_reference.rs`). Documented range
        // for the mean over 5 episodes: [−2 000, −500].
        let random = checks::random_episodes(&DESCRIPTION, 5);
        let (ret, length) = (random.mean_return, random.mean_length);
        assert!((-2000.0..-500.0).contains(&ret), "average random return {ret} over episodes of {length} steps");
    }
}
