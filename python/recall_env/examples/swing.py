"""A class in the shape of a robot driver, for `python -m recall_env serve --class
swing:Swing`: a pendulum simulated here in numpy, where a driver would command a motor
and read its encoder. It has Pendulum's sizes, so a run whose `task` is Pendulum trains on it."""

import numpy as np


class Swing:
    name = "Swing"
    obs_dim = 3  # cos θ, sin θ, θ̇
    act_dim = 1  # motor torque
    action_low, action_high = [-2.0], [2.0]
    max_episode_steps = 200  # the server truncates the episode here
    velocity_entries = [2]  # what POMDP-RV removes

    def reset(self, seed):
        # A driver would move the arm to a start pose; here it is drawn from the seed.
        rng = np.random.default_rng(seed)
        self.theta, self.speed = rng.uniform(-np.pi, np.pi), rng.uniform(-1.0, 1.0)
        return self.observe()

    def step(self, action):
        # A driver would send the torque, wait one control period (50 ms) and read back.
        torque = float(np.clip(action[0], -2.0, 2.0))
        angle = (self.theta + np.pi) % (2 * np.pi) - np.pi
        reward = -(angle**2 + 0.1 * self.speed**2 + 0.001 * torque**2)
        self.speed = float(np.clip(self.speed + (15.0 * np.sin(self.theta) + 3.0 * torque) * 0.05, -8.0, 8.0))
        self.theta += self.speed * 0.05
        return self.observe(), reward, False, False

    def observe(self):
        return np.array([np.cos(self.theta), np.sin(self.theta), self.speed], dtype=np.float32)
