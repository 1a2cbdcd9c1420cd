//! Hopper, after PyBullet's `HopperBulletEnv-v0`: a planar one-legged robot (torso,
//! thigh, leg, foot) free in the x-z plane, with PyBullet's `hopper.xml` geometry
//! (capsules, density 1000, positions in world coordinates as the file's
//! `coordinate="global"`), joint axes `(0, −1, 0)` and limits thigh and leg −150°..0°,
//! foot ±45°. Torque = 0.75 × 100 × a on each joint. Alive (and not terminated) while
//! the torso is above 0.8 m and its pitch within ±1 rad. Observation 15 = 8 + 3 × 2 + 1
//! (the foot's ground contact); see [`super::locomotion`].

use super::locomotion::{CONTROL_DT, Posture, SUB_STEPS, TrackedPoint, Walker, WalkerBody, WalkerDescription};
use super::physics::{Inertia, JointKind, Robot, capsule};

/// Solver iterations per physics step: one, as PyBullet's own sub-steps (limits tested).
pub const SOLVER_ITERATIONS: usize = 1;
const THIGH_LIMITS: [f32; 2] = [-150f32.to_radians(), 0.0];
const FOOT_LIMITS: [f32; 2] = [-45f32.to_radians(), 45f32.to_radians()];
const AXIS: [f32; 3] = [0.0, -1.0, 0.0];
/// PyBullet's moments of inertia (kg·m², `getDynamicsInfo`) about each link's centroid;
/// see [`Inertia`].
pub const TORSO_INERTIA: Inertia = Inertia::at_centroid([0.11264, 0.11264, 0.019792]);
pub const THIGH_INERTIA: Inertia = Inertia::at_centroid([0.14517, 0.14517, 0.021913]);
pub const LEG_INERTIA: Inertia = Inertia::at_centroid([0.1069, 0.1069, 0.011867]);
const FOOT_INERTIA: Inertia = Inertia::at_centroid([0.035437, 0.17191, 0.17191]);

pub const DESCRIPTION: WalkerDescription = WalkerDescription {
    name: "Hopper",
    build,
    power: 0.75,
    power_coefs: &[100.0, 100.0, 100.0],
    alive: |p: &Posture| p.z > 0.8 && p.pitch.abs() < 1.0,
    ends_when_down: true,
};

/// The physics world of the hopper, standing as built (foot 4 cm above the ground).
pub fn build() -> WalkerBody {
    let mut robot = Robot::new(CONTROL_DT, SUB_STEPS, SOLVER_ITERATIONS);
    robot.add_ground();
    let torso = robot.add_body([0.0; 3], 1000.0, &[capsule([0.0, 0.0, 1.45], [0.0, 0.0, 1.05], 0.05)], TORSO_INERTIA);
    let thigh = robot.add_body([0.0; 3], 1000.0, &[capsule([0.0, 0.0, 1.05], [0.0, 0.0, 0.6], 0.05)], THIGH_INERTIA);
    let leg = robot.add_body([0.0; 3], 1000.0, &[capsule([0.0, 0.0, 0.6], [0.0, 0.0, 0.1], 0.04)], LEG_INERTIA);
    let foot = robot.add_body([0.0; 3], 1000.0, &[capsule([-0.13, 0.0, 0.1], [0.26, 0.0, 0.1], 0.06)], FOOT_INERTIA);
    robot.add_planar_root(torso.body, [0.0; 3]);
    robot.add_joint(JointKind::Hinge, torso.body, thigh.body, [0.0, 0.0, 1.05], AXIS, Some(THIGH_LIMITS));
    robot.add_joint(JointKind::Hinge, thigh.body, leg.body, [0.0, 0.0, 0.6], AXIS, Some(THIGH_LIMITS));
    robot.add_joint(JointKind::Hinge, leg.body, foot.body, [0.0, 0.0, 0.1], AXIS, Some(FOOT_LIMITS));
    robot.remove_joint_damping();
    // PyBullet's parts: the planar root's pivot is at the origin, 1.25 m below the torso.
    let mut tracked = TrackedPoint::planar_root(&robot, torso.body, [0.0; 3]).to_vec();
    tracked.extend(TrackedPoint::jointed(&robot, thigh.body, [0.0, 0.0, 1.05]));
    tracked.extend(TrackedPoint::jointed(&robot, leg.body, [0.0, 0.0, 0.6]));
    tracked.extend(TrackedPoint::jointed(&robot, foot.body, [0.0, 0.0, 0.1]));
    tracked.push(TrackedPoint::FLOOR);
    WalkerBody {
        robot,
        torso: torso.body,
        tracked,
        parts: vec![torso.body, thigh.body, leg.body, foot.body],
        feet: vec![foot.collider],
    }
}

/// The Hopper task with its time limit.
pub fn hopper(max_episode_steps: usize) -> Walker {
    Walker::new(&DESCRIPTION, max_episode_steps)
}

#[cfg(test)]
mod tests {
    use super::super::locomotion::checks;
    use super::*;
    use crate::env::Env;
    use rapier3d::prelude::Vector;

    #[test]
    fn it_tracks_pybullets_parts() {
        // PyBullet's link0_2, torso, link0_3, link0_4, link0_6, thigh, link0_8, leg, link0_10, foot, floor.
        checks::tracks_pybullets_parts(&DESCRIPTION, 11);
    }

    #[test]
    fn the_total_mass_is_pybullets() {
        // torso 3.67, thigh 4.06, leg 2.78, foot 5.32.
        checks::total_mass_is_pybullets(&DESCRIPTION, 15.820);
    }

    #[test]
    fn sizes_bounds_and_velocity_entries_match_pybullet() {
        checks::sizes(&DESCRIPTION, 15, 3);
    }

    #[test]
    fn the_same_seed_and_actions_give_bitwise_identical_trajectories() {
        checks::determinism(&DESCRIPTION);
    }

    #[test]
    fn with_zero_torque_the_hopper_falls_and_the_episode_ends() {
        let mut env = hopper(1000);
        let (_, _, steps) = checks::rollout(&mut env, 0, |_| vec![0.0; 3]);
        assert!(steps < 300, "a limp hopper must fall below 0.8 m or tip past 1 rad, took {steps} steps");
    }

    #[test]
    fn contacts_are_observed_a_step_late_as_pybullets() {
        checks::contacts_are_observed_a_step_late(&DESCRIPTION);
    }

    #[test]
    fn the_foot_touches_the_ground_within_pybullets_reach() {
        // PyBullet counts a contact within the foot's contact breaking threshold: held
        // still at 6 mm above the ground it touches, at 7 mm it does not (pybullet 3.2.7;
        // 0.02 × the foot's motion disc of 0.327 m = 6.5 mm). rapier's own contacts reach
        // 20 mm.
        for (gap, touches) in [(0.005, true), (0.006, true), (0.007, false), (0.015, false)] {
            let mut body = build();
            body.robot.world.gravity = Vector::ZERO;
            body.robot.lower_root(0.04 - gap);
            body.robot.step(&[0.0; 3]).unwrap();
            assert_eq!(body.robot.touches_ground(body.feet[0]), touches, "foot {gap} m above the ground");
        }
    }

    #[test]
    fn the_foot_lands_and_the_contact_is_observed() {
        let mut env = hopper(1000);
        let mut obs = [0.0f32; 15];
        env.reset(0, &mut obs).unwrap();
        assert_eq!(obs[14], 0.0, "the foot starts 4 cm above the ground");
        let mut touched = false;
        for _ in 0..20 {
            env.step(&[0.0; 3], &mut obs).unwrap();
            touched |= obs[14] == 1.0;
        }
        assert!(touched, "the foot must touch the ground within 20 steps");
    }

    #[test]
    fn a_landing_foot_grips_bounces_and_rests_on_its_heel_as_pybullets() {
        // A limp Hopper dropped from its zero pose lands flat at step 6. PyBullet's heel
        // touches first and grips, the toe hits a sub-step later and is pushed out: after
        // step 6 the foot moves at vx −0.102, vz +0.341 m/s, then it rests on its heel
        // alone with 56.7, 57.6 and 57.9 N at steps 7–9 (pybullet_reference.py). Before
        // Bullet's manifold and push-out, ours stopped dead on both ends, and its foot slid
        // on the ground: friction on a planar robot's feet did nothing (vendor/README.md).
        let mut body = build();
        let (foot, foot_geom) = (body.parts[3], body.feet[0]);
        for _ in 0..6 {
            body.robot.step(&[0.0; 3]).unwrap();
        }
        let v = body.robot.body(foot).linvel();
        assert!((v.x + 0.102).abs() < 0.01 && (v.z - 0.341).abs() < 0.02, "foot at {v:?} m/s after landing");
        for (step, pybullet) in [(7, 56.7), (8, 57.6), (9, 57.9)] {
            body.robot.step(&[0.0; 3]).unwrap();
            let contacts = body.robot.ground_contacts(foot_geom);
            let &[(point, force)] = contacts.as_slice() else {
                panic!("step {step}: the foot touches at {contacts:?}, PyBullet's with its heel alone")
            };
            assert!(point.x < -0.12 && (force - pybullet).abs() < 3.0, "step {step}: {force} N at x {}", point.x);
        }
    }

    #[test]
    fn joint_limits_hold_under_full_torque() {
        // PyBullet's hopper reaches 1.13 in scaled position under this policy; ours 1.07
        // (`benches/physics_reference.rs` prints both): the same limit rule (see
        // `vendor/README.md`) and the same 5 iterations.
        checks::limits_hold(&DESCRIPTION, 0.15, |t| vec![if (t / 20) % 2 == 0 { 1.0 } else { -1.0 }; 3]);
    }

    /// Hopper from its zero pose, with `efforts` (N·m) on the joints for `steps` control
    /// steps; gravity off if `weightless`.
    fn pushed(efforts: [f32; 3], steps: usize, weightless: bool) -> WalkerBody {
        let mut body = build();
        if weightless {
            body.robot.world.gravity = Vector::ZERO;
        }
        for _ in 0..steps {
            body.robot.step(&efforts).unwrap();
        }
        body
    }

    #[test]
    fn a_joint_pushed_into_its_limit_stays_there() {
        // The leg starts straight, at its upper limit of 0, and full torque pushes it
        // further. PyBullet's stays at 0 with no speed (pybullet_td3.py's trajectories). A
        // limit that only acts once passed let it through by 0.012 rad within a step and
        // kicked it back at 2.9 rad/s.
        for steps in 1..=3 {
            let (position, speed) = pushed([0.0, 75.0, 0.0], steps, false).robot.joint_state(1);
            assert!(position.abs() < 1e-3 && speed.abs() < 0.05, "step {steps}: leg at {position} rad, {speed} rad/s");
        }
    }

    #[test]
    fn a_falling_hopper_reports_the_speed_it_has_after_the_step() {
        // In the air for the first steps, the torso falls at g t, as PyBullet's observes
        // (0.3 × 0.162 m/s after one step). rapier leaves the bodies' velocities one
        // sub-step behind unless refreshed: 0.121 m/s.
        let body = pushed([0.0; 3], 1, false);
        let fall = -body.robot.body(body.torso).linvel().z;
        let expected = 9.8 * CONTROL_DT;
        assert!((fall - expected).abs() < 0.01 * expected, "falling at {fall} m/s after one step, g t = {expected}");
    }

    #[test]
    fn a_turning_torso_drifts_toward_its_pivot_as_pybullets() {
        // Without gravity or contact, full thigh torque the other way turns the torso, and
        // the centre of mass should stay put. PyBullet's planar root pivots 1.25 m below
        // the torso and integrates the joint coordinates, so its centre of mass sinks by
        // 0.5, 5.1, 17.2 and 36.7 mm over the first four steps (pybullet 3.2.7, `pybullet_reference.py`). Ours pivots
        // at the same place and sinks 42 mm; pivoting at the torso's centre, it rose 0.3 mm.
        let centre_z = |body: &WalkerBody| {
            let (mass, moment) = body
                .parts
                .iter()
                .map(|&part| body.robot.body(part))
                .fold((0.0, 0.0), |(m, mz), b| (m + b.mass(), mz + b.mass() * b.center_of_mass().z));
            moment / mass
        };
        let start = centre_z(&pushed([0.0; 3], 0, true));
        let sunk = start - centre_z(&pushed([-75.0, 0.0, 0.0], 4, true));
        assert!((0.025..0.05).contains(&sunk), "the centre of mass sank {sunk} m in four steps; PyBullet's 0.0367");
    }

    #[test]
    fn moving_forward_earns_progress_and_moving_backward_loses_it() {
        checks::forward_beats_backward(&DESCRIPTION);
    }

    #[test]
    fn random_actions_earn_a_return_in_the_documented_range() {
        // Random torques topple the hopper within about fifteen steps: PyBullet's does in
        // 9.5 on average, for a return of 19.6 (10 episodes, pybullet 3.2.7), ours in 14.9,
        // for 21.5 (`benches/physics_reference.rs`). Most of that return is progress earned
        // by leaning back (see `TrackedPoint`). Documented ranges for the mean of 10
        // episodes: return [5, 40], length [5, 20] steps.
        let random = checks::random_episodes(&DESCRIPTION, 10);
        let (ret, length) = (random.mean_return, random.mean_length);
        assert!((5.0..40.0).contains(&ret), "average random return {ret} over episodes of {length} steps");
        assert!((5.0..20.0).contains(&length), "random episodes last {length} steps on average");
    }
}
