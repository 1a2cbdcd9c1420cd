"""PyBullet's energy drift on its two pendulums, the reference for the energy tests of
`inverted_pendulum.rs` and `inverted_double_pendulum.rs` (docs/benchmarks.md).

The same experiment as those tests: the cart at rest at the centre, the hinges at 0.15 rad
(InvertedPendulum) or 0.1 and -0.1 rad (InvertedDoublePendulum), no push, 20 (15) control
steps of PyBullet's own 0.0165 s; prints the largest change of kinetic plus potential
energy over those steps. Run in the venv of pybullet_env_steps.py:

    target/pybullet-venv/bin/python crates/recall-env/benches/pybullet_energy_drift.py
"""
import gym.envs.registration as registration
import numpy as np


class _OldRegistry(dict):
    """pybullet_envs registers through `registry.env_specs`, which gym 0.26 no longer has."""

    @property
    def env_specs(self):
        return self


registration.registry = _OldRegistry(registration.registry)

import pybullet_envs.gym_pendulum_envs as pendulums  # noqa: E402

GRAVITY = 9.8


def mechanical_energy(client, body):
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
        energy += 0.5 * mass * v.dot(v) + 0.5 * w.dot(world_inertia @ w) + mass * GRAVITY * position[2]
    return energy


def drift(env_class, hinge_angles, steps):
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


def main():
    for name, env_class, angles, steps in [
        ("InvertedPendulum", pendulums.InvertedPendulumBulletEnv, [0.15], 20),
        ("InvertedDoublePendulum", pendulums.InvertedDoublePendulumBulletEnv, [0.1, -0.1], 15),
    ]:
        print(f"{name:<24} largest energy change over {steps} steps: {drift(env_class, angles, steps):.4f} J")


if __name__ == "__main__":
    main()
