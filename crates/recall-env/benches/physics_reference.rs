//! Recall's side of `pybullet_reference.py`: the figures of the rapier3d tasks that the
//! tests and docs compare with PyBullet's, measured the same way. Run with
//! `cargo bench -p recall-env --bench physics_reference`. It prints:
//! - the pendulums' largest energy change with no push (the hinges at 0.15 rad, or 0.1 and
//!   −0.1 rad, for 20 or 15 control steps), for 1 to 4 solver iterations, in joules and as
//!   a share of the energy tests' scale (`m g l` of a pole);
//! - how far InvertedPendulum's cart, pushed with full force from the centre, goes past
//!   the end of its rail, and where it is after 40 steps;
//! - each walker's total mass;
//! - the mean return and length of 10 episodes of uniform random actions (seeds 0–9),
//!   and each reward term's mean per step over them (electricity with stall, as PyBullet's
//!   `env.rewards` has it);
//! - the largest scaled joint position under full bang-bang torque, 300 steps from seed 3;
//! - how long zero action keeps each walker up (seeds 0–4), and HalfCheetah's return with
//!   zero action (seeds 0–2);
//! - a limp Hopper dropped from its zero pose: where its foot touches the ground, with
//!   what normal force and at what slip (the foot's speed along x there), and the foot's
//!   velocity, after each step from the landing on;
//! - how far HalfCheetah's back foot, started 0.05 rad inside its lower limit and driven
//!   toward it with full torque, is past the limit after each of 3 steps;
//! - HalfCheetah dropped from its model pose with zero action: how far above where it is
//!   the torso's centre of mass is reported after each of 3 steps (PyBullet reports a
//!   link where it was at the start of the last sub-step, `Robot::reported_pose`), beside
//!   its downward speed times one sub-step.

use recall_env::Env;
use recall_env::tasks::locomotion::{MAX_EPISODE_STEPS, Walker, WalkerDescription, episode, random_episodes};
use recall_env::tasks::physics::Robot;
use recall_env::tasks::{ant, half_cheetah, hopper, inverted_double_pendulum, inverted_pendulum, walker2d};

/// A passive pendulum's set-up, as its energy test makes it.
struct DriftCase {
    name: &'static str,
    build: fn() -> Robot,
    hinge_angles: &'static [f32],
    steps: usize,
    /// The test's energy scale, `m g l` of a pole (J).
    scale: f64,
}

fn pendulum_drifts() {
    let cases = [
        DriftCase {
            name: "InvertedPendulum",
            build: inverted_pendulum::build,
            hinge_angles: &[0.15],
            steps: 20,
            scale: 5.0 * 9.8 * 0.3,
        },
        DriftCase {
            name: "InvertedDoublePendulum",
            build: || inverted_double_pendulum::build().0,
            hinge_angles: &[0.1, -0.1],
            steps: 15,
            scale: 4.2 * 9.8 * 0.6,
        },
    ];
    for DriftCase { name, build, hinge_angles: angles, steps, scale } in cases {
        let drifts: Vec<String> = (1..=4)
            .map(|iterations| {
                let mut robot = build();
                robot.world.integration_parameters.num_solver_iterations = iterations;
                for (i, angle) in angles.iter().enumerate() {
                    robot.reset_joint(i + 1, *angle);
                }
                let drift = robot.largest_energy_change(steps);
                format!("{iterations}: {drift:.4} J ({:.2}%)", 100.0 * drift / scale)
            })
            .collect();
        println!("{name}: largest energy change over {steps} steps by solver iterations {}", drifts.join(", "));
    }
}

/// The largest scaled joint position (observation entries 8, 10, …) under full torque
/// that flips sign every `period` steps.
fn bang_bang_overshoot(description: &'static WalkerDescription, period: usize) -> f32 {
    let joints = description.power_coefs.len();
    let mut env = Walker::new(description, MAX_EPISODE_STEPS);
    let mut obs = vec![0.0f32; env.spec().obs_dim];
    env.reset(3, &mut obs).expect("reset");
    let mut largest: f32 = 0.0;
    for t in 0..300 {
        let push = if (t / period).is_multiple_of(2) { 1.0 } else { -1.0 };
        let step = env.step(&vec![push; joints], &mut obs).expect("a step");
        largest = (0..joints).map(|j| obs[8 + 2 * j].abs()).fold(largest, f32::max);
        if step.done() {
            env.reset(t as u64, &mut obs).expect("reset");
        }
    }
    largest
}

fn cart_push() {
    let mut robot = inverted_pendulum::build();
    let slider = 0;
    let mut furthest = 0.0f32;
    for _ in 0..40 {
        robot.step(&[inverted_pendulum::FORCE, 0.0]).expect("a finite state");
        furthest = furthest.max(robot.joint_state(slider).0);
    }
    let (position, speed) = robot.joint_state(slider);
    println!(
        "InvertedPendulum: cart pushed with full force from the centre: furthest {furthest:.4} m; \
         after 40 steps {position:.3} m at {speed:+.2} m/s"
    );
}

fn walkers() {
    let walkers: [(&'static WalkerDescription, usize); 4] = [
        (&hopper::DESCRIPTION, 20),
        (&walker2d::DESCRIPTION, 20),
        (&half_cheetah::DESCRIPTION, 10),
        (&ant::DESCRIPTION, 10),
    ];
    for (description, period) in walkers {
        let body = (description.build)();
        let mass: f32 = body.parts.iter().map(|&part| body.robot.body(part).mass()).sum();
        let random = random_episodes(description, 10);
        let terms = random.terms_per_step;
        let zeros = vec![0.0; description.power_coefs.len()];
        let mut env = Walker::new(description, MAX_EPISODE_STEPS);
        let limp: Vec<usize> = (0..5).map(|seed| episode(&mut env, seed, |_| zeros.clone()).1).collect();
        println!(
            "{}: total mass {mass:.3} kg; random return {:.1}, length {:.1}; random reward terms per step: \
             alive {:.3}, progress {:.3}, electricity {:.3}, joints at limit {:.3}; bang-bang largest scaled \
             joint position {:.3}; zero-action lengths {limp:?}",
            description.name,
            random.mean_return,
            random.mean_length,
            terms.alive,
            terms.progress,
            terms.electricity + terms.stall,
            terms.joints_at_limit,
            bang_bang_overshoot(description, period),
        );
    }
    let zeros = vec![0.0; 6];
    let mut env = half_cheetah::half_cheetah(MAX_EPISODE_STEPS);
    let returns: Vec<String> =
        (0..3).map(|seed| format!("{:.1}", episode(&mut env, seed, |_| zeros.clone()).0)).collect();
    println!("HalfCheetah: zero-action returns [{}]", returns.join(", "));
}

fn hopper_landing() {
    let mut body = hopper::build();
    let (foot, foot_geom) = (body.parts[3], body.feet[0]);
    let mut steps = Vec::new();
    for t in 1..10 {
        body.robot.step(&[0.0; 3]).expect("a finite state");
        let contacts = body.robot.ground_contacts(foot_geom);
        if contacts.is_empty() {
            continue;
        }
        let foot = body.robot.body(foot);
        let forces: Vec<String> = contacts
            .iter()
            .map(|(point, force)| {
                format!("x {:.2} m {force:.1} N slip {:+.3} m/s", point.x, foot.velocity_at_point(*point).x)
            })
            .collect();
        let (v, w) = (foot.linvel(), foot.angvel());
        steps.push(format!(
            "step {t}: {}; foot vx {:+.3} vz {:+.3} m/s, wy {:+.3} rad/s",
            forces.join(", "),
            v.x,
            v.z,
            w.y
        ));
    }
    println!("Hopper: limp landing, contact points and normal forces: {}", steps.join("; "));
}

fn limit_arrival() {
    let description = &half_cheetah::DESCRIPTION;
    let mut body = (description.build)();
    let foot = 2;
    let [lower, _] = body.robot.joints[foot].limits.expect("a limited back foot");
    body.robot.reset_joint(foot, lower + 0.05);
    let mut efforts = vec![0.0; description.power_coefs.len()];
    efforts[foot] = -description.power * description.power_coefs[foot];
    let past: Vec<String> = (0..3)
        .map(|_| {
            body.robot.step(&efforts).expect("a finite state");
            format!("{:.4}", lower - body.robot.joint_state(foot).0)
        })
        .collect();
    println!("HalfCheetah: back foot driven into its lower limit, past it after steps 1-3: {} rad", past.join(", "));
}

fn reported_frame_lag() {
    let description = &half_cheetah::DESCRIPTION;
    let mut body = (description.build)();
    let sub_step = body.robot.world.integration_parameters.dt;
    let centre = body.robot.body(body.torso).mass_properties().local_mprops.local_com;
    let efforts = vec![0.0; description.power_coefs.len()];
    let lags: Vec<String> = (0..3)
        .map(|_| {
            body.robot.step(&efforts).expect("a finite state");
            let reported = body.robot.reported_pose(body.torso).transform_point(centre).z;
            let torso = body.robot.body(body.torso);
            let lag = reported - torso.center_of_mass().z;
            format!("{:.2} ({:.2})", 1000.0 * lag, -1000.0 * torso.linvel().z * sub_step)
        })
        .collect();
    println!(
        "HalfCheetah: dropped with zero action, the torso reported above where it is after steps 1-3 \
         (its downward speed times a sub-step): {} mm",
        lags.join(", ")
    );
}

fn main() {
    pendulum_drifts();
    cart_push();
    walkers();
    hopper_landing();
    limit_arrival();
    reported_frame_lag();
}
