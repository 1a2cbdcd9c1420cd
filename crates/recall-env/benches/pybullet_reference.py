"""PyBullet's own figures that Recall's rapier3d tasks are checked against: the tests of
`crates/recall-env/src/tasks/` and the tables of docs/results.md and docs/benchmarks.md
quote what this prints (pybullet 3.2.7). Run in the venv of pybullet_env_steps.py:

    target/pybullet-venv/bin/python crates/recall-env/benches/pybullet_reference.py

It prints, per task:
- the pendulums' largest energy change with no push (the cart at rest at the centre, the
  hinges at 0.15 rad, or 0.1 and -0.1 rad, for 20 or 15 control steps of 0.0165 s);
- each walker's total mass (`getDynamicsInfo` over its links);
- the mean return and length of 10 episodes of uniform random actions (seeds 0-9), and
  each term of `env.rewards` (alive, progress, electricity, joints at limit) per step;
- how many parts `robot.parts` has: the points whose mean is `body_xyz`;
- the largest scaled joint position under full bang-bang torque, 300 steps from seed 3;
- how long zero action keeps each walker up (seeds 0-4), and HalfCheetah's return with
  zero action (seeds 0-2);
- how much of its kinetic energy InvertedPendulum's pole keeps over 30 steps spinning
  at 5 rad/s in zero gravity, with Bullet's link damping and without;
- how far InvertedPendulum's cart, pushed with full force from the centre, goes past the
  end of its rail, and where it is after 40 steps;
- Hopper's foot contact: whether a foot held still 5, 6, 7 and 15 mm above the ground
  counts as touching it, and where the normal force sits just after a limp drop lands;
- how far a weightless Hopper's centre of mass sinks over 4 steps of full thigh torque
  (the drift toward its planar root's pivot);
- the share of steps on which each HalfCheetah part touches the ground under random
  actions (3 episodes);
- every link's mass, principal moments of inertia and centre of mass in world
  coordinates just after a reset (`getDynamicsInfo`, `getLinkState`): the tasks' inertias
  copy the moments;
- HalfCheetah's back foot driven into its lower limit, and HalfCheetah dropped with zero
  action: how far above where it is the torso is reported after each of 3 steps.
"""
import gym.envs.registration as registration
import numpy as np


class _OldRegistry(dict):
    """pybullet_envs registers through `registry.env_specs`, which gym 0.26 no longer has."""

    @property
    def env_specs(self):
        return self


registration.registry = _OldRegistry(registration.registry)

import pybullet_envs.gym_locomotion_envs as locomotion  # noqa: E402
import pybullet_envs.gym_pendulum_envs as pendulums  # noqa: E402

GRAVITY = 9.8
WALKERS = {
    "Hopper": (locomotion.HopperBulletEnv, 20),
    "Walker2D": (locomotion.Walker2DBulletEnv, 20),
    "HalfCheetah": (locomotion.HalfCheetahBulletEnv, 10),
    "Ant": (locomotion.AntBulletEnv, 10),
}


def mechanical_energy(client, body, gravity=GRAVITY):
    """Kinetic plus potential energy of every link with a mass (the rail has none)."""
    energy = 0.0
    for link in range(client.getNumJoints(body)):
        mass, _, inertia = client.getDynamicsInfo(body, link)[:3]
        if mass == 0:
            continue
        state = client.getLinkState(body, link, computeLinkVelocity=1)
        position, orientation, v, w = state[0], state[1], np.array(state[6]), np.array(state[7])
        rotation = np.array(client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        world_inertia = rotation @ np.diag(inertia) @ rotation.T
        energy += 0.5 * mass * v.dot(v) + 0.5 * w.dot(world_inertia @ w) + mass * gravity * position[2]
    return energy


def energy_drift(env_class, hinge_angles, steps):
    env = env_class()
    env.reset()
    robot = env.robot
    joints = [robot.slider, robot.j1] + ([robot.j2] if hasattr(robot, "j2") else [])
    joints[0].reset_current_position(0, 0)
    for joint, angle in zip(joints[1:], hinge_angles):
        joint.reset_current_position(angle, 0)
    body = robot.slider.bodies[robot.slider.bodyIndex]
    start = mechanical_energy(env._p, body)
    largest = 0.0
    for _ in range(steps):
        for joint in joints:
            joint.set_motor_torque(0)
        env._p.stepSimulation()
        largest = max(largest, abs(mechanical_energy(env._p, body) - start))
    return largest


def total_mass(env):
    client = env._p
    return sum(
        client.getDynamicsInfo(body, link)[0]
        for body in range(client.getNumBodies())
        for link in range(-1, client.getNumJoints(body))
    )


def print_inertias(name, env):
    client = env._p
    for body in range(client.getNumBodies()):
        for link in range(-1, client.getNumJoints(body)):
            mass, _, moments = client.getDynamicsInfo(body, link)[:3]
            if mass == 0:
                continue
            if link == -1:
                link_name, centre = client.getBodyInfo(body)[0].decode(), client.getBasePositionAndOrientation(body)[0]
            else:
                link_name, centre = client.getJointInfo(body, link)[12].decode(), client.getLinkState(body, link)[0]
            print(
                f"  {name} {link_name}: mass {mass:.4f} kg, moments {', '.join(f'{m:.5g}' for m in moments)} kg m^2, "
                f"centre of mass at {', '.join(f'{c:.3f}' for c in centre)}"
            )


def random_episodes(env, episodes=10):
    """Mean return and length, and the mean per step of `env.rewards`' first four terms."""
    rng = np.random.default_rng(7)
    returns, lengths, terms = [], [], np.zeros(4)
    for seed in range(episodes):
        env.seed(seed)
        env.reset()
        ret, length = 0.0, 0
        for length in range(1, 1001):
            _, reward, done, _ = env.step(rng.uniform(-1, 1, env.action_space.shape[0]))
            ret += reward
            terms += np.array(env.rewards[:4])
            if done:
                break
        returns.append(ret)
        lengths.append(length)
    return np.mean(returns), np.mean(lengths), terms / np.sum(lengths)


def spin_down(link_damping):
    """The share of kinetic energy InvertedPendulum keeps from its first step to its 31st,
    its pole spinning at 5 rad/s in zero gravity; without `link_damping`, with Bullet's
    link damping set to zero."""
    env = pendulums.InvertedPendulumBulletEnv()
    env.reset()
    client, robot = env._p, env.robot
    client.setGravity(0, 0, 0)
    body = robot.slider.bodies[robot.slider.bodyIndex]
    if not link_damping:
        client.changeDynamics(body, -1, linearDamping=0, angularDamping=0)
    robot.slider.reset_current_position(0, 0)
    robot.j1.reset_current_position(0, 5.0)
    energies = []
    for _ in range(31):
        robot.slider.set_motor_torque(0)
        robot.j1.set_motor_torque(0)
        client.stepSimulation()
        energies.append(mechanical_energy(client, body, gravity=0.0))
    return energies[30] / energies[0]


def cart_push(steps=40):
    """InvertedPendulum's cart pushed with full force from the centre (the pole upright,
    both at rest): its furthest position, and its position and speed after `steps` steps."""
    env = pendulums.InvertedPendulumBulletEnv()
    env.seed(0)
    env.reset()
    env.robot.slider.reset_current_position(0, 0)
    env.robot.j1.reset_current_position(0, 0)
    furthest = 0.0
    for _ in range(steps):
        env.step([1.0])
        furthest = max(furthest, env.robot.slider.current_position()[0])
    return furthest, env.robot.slider.current_position()


def bang_bang_overshoot(env, period):
    env.seed(3)
    env.reset()
    n = env.action_space.shape[0]
    largest = 0.0
    for t in range(300):
        _, _, done, _ = env.step(np.full(n, 1.0 if (t // period) % 2 == 0 else -1.0))
        scaled = [joint.current_relative_position()[0] for joint in env.robot.ordered_joints]
        largest = max(largest, np.abs(scaled).max())
        if done:
            env.reset()
    return largest


def limp_return(env, seed):
    env.seed(seed)
    env.reset()
    return sum(env.step(np.zeros(env.action_space.shape[0]))[1] for _ in range(1000))


def limp_length(env, seed):
    env.seed(seed)
    env.reset()
    for length in range(1, 1001):
        if env.step(np.zeros(env.action_space.shape[0]))[2]:
            return length
    return 1000


def zero_pose_hopper(gravity=GRAVITY):
    env = locomotion.HopperBulletEnv()
    env.seed(0)
    env.reset()
    env._p.setGravity(0, 0, -gravity)
    for joint in env.robot.ordered_joints:
        joint.reset_current_position(0, 0)
    return env


def foot_touches_at(gap):
    """Whether the Hopper's foot, held still `gap` above the ground, is in contact."""
    env = zero_pose_hopper(gravity=0.0)
    env._p.resetJointState(1, 1, -(0.04 - gap), 0)  # the root's slide z: the foot is 0.04 m up
    env.step(np.zeros(3))
    env.step(np.zeros(3))
    return bool(env.robot.feet_contact[0])


def foot_link(env):
    """The Hopper's foot as PyBullet's body and link indices."""
    foot = env.robot.parts["foot"]
    return foot.bodies[foot.bodyIndex], foot.bodyPartIndex


def landing_forces():
    """Contact points (x along the foot, normal force, slip: the foot's speed along x at
    the point) in the first steps after a limp Hopper dropped from the zero pose lands,
    and the foot's velocity after each."""
    env = zero_pose_hopper()
    body, link = foot_link(env)
    sub_steps = env._p.getPhysicsEngineParameters()["numSubSteps"]
    steps = []
    for t in range(1, 10):
        env.step(np.zeros(3))
        points = env._p.getContactPoints(bodyA=body, linkIndexA=link)
        if points:
            state = env._p.getLinkState(body, link, computeLinkVelocity=1)
            centre, (vx, _, vz), (_, wy, _) = state[0], state[6], state[7]
            # PyBullet divides the last sub-step's impulse by the whole control step.
            forces = ", ".join(
                f"x {p[5][0]:.2f} m {p[9] * sub_steps:.1f} N slip {vx + wy * (p[5][2] - centre[2]):+.3f} m/s"
                for p in points
            )
            steps.append(f"step {t}: {forces}; foot vx {vx:+.3f} vz {vz:+.3f} m/s, wy {wy:+.3f} rad/s")
    return steps


def weightless_sink():
    """How far a weightless Hopper's centre of mass sinks over 4 steps of full thigh torque."""
    env = zero_pose_hopper(gravity=0.0)
    client = env._p

    def centre_z():
        masses, heights = [], []
        for link in range(client.getNumJoints(1)):
            mass = client.getDynamicsInfo(1, link)[0]
            if mass > 0:
                masses.append(mass)
                heights.append(client.getLinkState(1, link)[0][2])
        return np.dot(masses, heights) / np.sum(masses)

    start = centre_z()
    sinks = []
    for _ in range(4):
        env.step(np.array([-1.0, 0.0, 0.0]))
        sinks.append(start - centre_z())
    return sinks


def random_contact_shares(episodes=3):
    env = locomotion.HalfCheetahBulletEnv()
    rng = np.random.default_rng(7)
    total, steps = np.zeros(len(env.robot.foot_list)), 0
    for seed in range(episodes):
        env.seed(seed)
        env.reset()
        for _ in range(1000):
            env.step(rng.uniform(-1, 1, 6))
            total += env.robot.feet_contact
            steps += 1
    return dict(zip(env.robot.foot_list, total / steps))


def toe_rebound(lifts=(0.0, 0.01, 0.03, 0.06)):
    """For a limp Hopper dropped from its zero pose raised by each lift, the toe's speed
    out of the ground after the sub-step it lands in, as a share of its depth per sub-step."""
    shares = []
    for lift in lifts:
        env = zero_pose_hopper()
        client = env._p
        client.resetJointState(1, 1, lift, 0)  # the root's slide z
        sub_step = env.scene.timestep
        client.setPhysicsEngineParameter(fixedTimeStep=sub_step, numSubSteps=1)
        body, link = foot_link(env)
        for _ in range(100):
            client.stepSimulation()
            points = client.getContactPoints(bodyA=body, linkIndexA=link)
            if len(points) == 2:
                state = client.getLinkState(body, link, computeLinkVelocity=1)
                centre_x, (_, _, vz), (_, wy, _) = state[0][0], state[6], state[7]
                toe = max(points, key=lambda p: p[5][0])
                toe_speed = vz - wy * (toe[5][0] - centre_x)
                shares.append(toe_speed / (-toe[8] / sub_step))
                break
    return shares


def limit_arrival(steps=3):
    """How far HalfCheetah's back foot, started 0.05 rad inside its lower limit and driven
    toward it with full torque, is past the limit after each step (rad)."""
    env = locomotion.HalfCheetahBulletEnv()
    env.seed(0)
    env.reset()
    for joint in env.robot.ordered_joints:
        joint.reset_current_position(0, 0)
    foot = env.robot.ordered_joints[2]
    foot.reset_current_position(foot.lowerLimit + 0.05, 0)
    action = np.zeros(6)
    action[2] = -1.0
    past = []
    for _ in range(steps):
        env.step(action)
        past.append(foot.lowerLimit - foot.current_position()[0])
    return past


def reported_frame_lag(steps=3):
    """HalfCheetah from its model pose (every joint at zero) dropped with zero action: how
    far above where it is the torso's centre of mass is reported after each step (mm).
    getLinkState without computeForwardKinematics, as the tasks read it, returns the frame
    Bullet cached before the last sub-step; beside it, the downward speed times a sub-step."""
    env = locomotion.HalfCheetahBulletEnv()
    env.seed(0)
    env.reset()
    for joint in env.robot.ordered_joints:
        joint.reset_current_position(0, 0)
    client, torso = env._p, env.robot.parts["torso"]
    body, link = torso.bodies[torso.bodyIndex], torso.bodyPartIndex
    lags = []
    for _ in range(steps):
        env.step(np.zeros(6))
        reported = client.getLinkState(body, link)[0][2]
        current = client.getLinkState(body, link, computeLinkVelocity=1, computeForwardKinematics=1)
        lags.append((1000 * (reported - current[0][2]), -1000 * current[6][2] * env.scene.timestep))
    return lags


def main():
    for name, env_class, angles, steps in [
        ("InvertedPendulum", pendulums.InvertedPendulumBulletEnv, [0.15], 20),
        ("InvertedDoublePendulum", pendulums.InvertedDoublePendulumBulletEnv, [0.1, -0.1], 15),
    ]:
        print(f"{name}: largest energy change over {steps} steps {energy_drift(env_class, angles, steps):.4f} J")
        env = env_class()
        env.reset()
        print_inertias(name, env)
    print(
        f"InvertedPendulum spinning at 5 rad/s without gravity keeps {spin_down(True):.3f} of its kinetic "
        f"energy over 30 steps, {spin_down(False):.3f} with the link damping set to zero"
    )
    furthest, (position, speed) = cart_push()
    print(
        f"InvertedPendulum: cart pushed with full force from the centre: furthest {furthest:.4f} m; "
        f"after 40 steps {position:.3f} m at {speed:+.2f} m/s"
    )
    for name, (env_class, period) in WALKERS.items():
        env = env_class()
        env.reset()
        ret, length, terms = random_episodes(env)
        print(
            f"{name}: total mass {total_mass(env):.3f} kg; {len(env.robot.parts)} parts; "
            f"random return {ret:.1f}, length {length:.1f}; random reward terms per step: alive {terms[0]:.3f}, "
            f"progress {terms[1]:.3f}, electricity {terms[2]:.3f}, joints at limit {terms[3]:.3f}; "
            f"bang-bang largest scaled joint position {bang_bang_overshoot(env, period):.3f}; "
            f"zero-action lengths {[limp_length(env, seed) for seed in range(5)]}"
        )
        env.reset()
        print_inertias(name, env)
    env = locomotion.HalfCheetahBulletEnv()
    print("HalfCheetah: zero-action returns", [round(limp_return(env, seed), 1) for seed in range(3)])
    shares = ", ".join(f"{part} {share:.2f}" for part, share in random_contact_shares().items())
    print(f"HalfCheetah: share of random steps each part touches the ground: {shares}")
    print("Hopper: foot held still above the ground touches it at", {g: foot_touches_at(g) for g in (0.005, 0.006, 0.007, 0.015)})
    print("Hopper: limp landing, contact points and normal forces:", "; ".join(landing_forces()))
    sinks = ", ".join(f"{1000 * s:.1f}" for s in weightless_sink())
    print(f"Hopper: weightless, full thigh torque: the centre of mass sinks {sinks} mm over 4 steps")
    rebounds = ", ".join(f"{share:.3f}" for share in toe_rebound())
    print(f"Hopper: a landing toe's speed out of the ground, per its depth per sub-step, from 4 drop heights: {rebounds}")
    arrival = ", ".join(f"{past:.4f}" for past in limit_arrival())
    print(f"HalfCheetah: back foot driven into its lower limit, past it after steps 1-3: {arrival} rad")
    lags = ", ".join(f"{lag:.2f} ({fall:.2f})" for lag, fall in reported_frame_lag())
    print(
        "HalfCheetah: dropped with zero action, the torso reported above where it is after steps 1-3 "
        f"(its downward speed times a sub-step): {lags} mm"
    )


if __name__ == "__main__":
    main()
