"""PyBullet's steps per second for the tasks Recall rebuilds on rapier3d: the reference
column of `cargo bench -p recall-env --bench env_steps` (docs/benchmarks.md).

The same measurement as env_steps.rs: uniform random actions, one thread, reset whenever
an episode ends, the median of five runs of 20 000 steps. PyBullet's own time steps:
0.0165 s per control step, with 4 physics sub-steps for the walkers and one for the
pendulums.

    python3 -m venv target/pybullet-venv
    target/pybullet-venv/bin/pip install pybullet==3.2.7 gym==0.26.2 numpy
    target/pybullet-venv/bin/python crates/recall-env/benches/pybullet_env_steps.py [TASK ...]
"""
import sys
import time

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

TASKS = {
    "InvertedPendulum": pendulums.InvertedPendulumBulletEnv,
    "InvertedDoublePendulum": pendulums.InvertedDoublePendulumBulletEnv,
    "Hopper": locomotion.HopperBulletEnv,
    "HalfCheetah": locomotion.HalfCheetahBulletEnv,
    "Walker2D": locomotion.Walker2DBulletEnv,
    "Ant": locomotion.AntBulletEnv,
}
STEPS = 20_000
RUNS = 5


def steps_per_second(env, seed):
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    env.reset()
    start = time.perf_counter()
    for _ in range(STEPS):
        _, _, done, _ = env.step(rng.uniform(low, high))
        if done:
            env.reset()
    return STEPS / (time.perf_counter() - start)


def main():
    print(f"{'task':<24} {'steps/s (median)':>16}")
    for name in sys.argv[1:] or TASKS:
        env = TASKS[name]()
        env.seed(0)
        runs = sorted(steps_per_second(env, seed) for seed in range(RUNS))
        print(f"{name:<24} {runs[RUNS // 2]:>16.0f}", flush=True)
        env.close()


if __name__ == "__main__":
    main()
