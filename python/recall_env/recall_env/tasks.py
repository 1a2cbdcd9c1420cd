"""What the server hosts: a task with a spec, `reset(seed) -> obs` and
`step(action) -> (obs, reward, terminated, truncated)`, from Gymnasium or from a user's
class (the shape of a robot driver), and the instance around it that keeps the time
limit, applies the sensor model and turns every failure into a reason for the actor.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import codec
from .recall_rng import pendulum_start
from .sensor import Sensor, Stage
from .sensor import name as sensor_name


@dataclass
class TaskSpec:
    """What an actor needs to act: sizes, bounds, time limit (sent in `ClaimReply`)."""

    name: str
    obs_dim: int
    act_dim: int
    action_low: Sequence[float]
    action_high: Sequence[float]
    max_episode_steps: int
    velocity_entries: Sequence[int] = field(default_factory=list)


class GymnasiumTask:
    """A Gymnasium environment by id. With `recall_seeding` (Pendulum-v1 only), a reset
    starts from the state Recall's own Pendulum starts from for the same seed."""

    def __init__(self, env_id: str, recall_seeding: bool = False, velocity_entries: Sequence[int] = ()):
        import gymnasium
        from gymnasium.spaces import Box

        self.env = gymnasium.make(env_id)
        if recall_seeding and env_id != "Pendulum-v1":
            raise ValueError("--recall-seeding knows Recall's reset rule for Pendulum-v1 only")
        self.recall_seeding = recall_seeding
        observation, action = self.env.observation_space, self.env.action_space
        if not isinstance(action, Box) or not isinstance(observation, Box):
            raise ValueError(f"{env_id}: Recall acts in continuous spaces; observation and action must be Box spaces")
        limit = self.env.spec.max_episode_steps if self.env.spec else None
        if not limit:
            raise ValueError(f"{env_id} has no time limit (max_episode_steps); Recall needs one")
        self.action_shape = action.shape
        self.spec = TaskSpec(
            name=env_id,
            obs_dim=int(np.prod(observation.shape)),
            act_dim=int(np.prod(action.shape)),
            action_low=np.asarray(action.low, dtype=np.float32).reshape(-1).tolist(),
            action_high=np.asarray(action.high, dtype=np.float32).reshape(-1).tolist(),
            max_episode_steps=int(limit),
            velocity_entries=list(velocity_entries),
        )

    def reset(self, seed: int):
        obs, _ = self.env.reset(seed=seed)
        if self.recall_seeding:
            self.env.unwrapped.state = np.array(pendulum_start(seed))
            obs = self.env.unwrapped._get_obs()
        return obs

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, _ = self.env.step(action.reshape(self.action_shape))
        return obs, reward, terminated, truncated


class ClassTask:
    """A user's class `module:Class`, built with no arguments. It names its spec in
    attributes: `obs_dim`, `act_dim`, `action_low`, `action_high`, `max_episode_steps`,
    and optionally `name` and `velocity_entries`."""

    def __init__(self, path: str, velocity_entries: Sequence[int] | None = None):
        module_name, _, class_name = path.partition(":")
        if not class_name:
            raise ValueError(f"--class `{path}` must look like module:Class")
        self.env = getattr(importlib.import_module(module_name), class_name)()
        missing = [
            a
            for a in ("obs_dim", "act_dim", "action_low", "action_high", "max_episode_steps")
            if not hasattr(self.env, a)
        ]
        if missing:
            raise ValueError(f"{path} does not name its spec: no attribute {', '.join(missing)}")
        entries = velocity_entries if velocity_entries is not None else getattr(self.env, "velocity_entries", [])
        self.spec = TaskSpec(
            name=str(getattr(self.env, "name", class_name)),
            obs_dim=int(self.env.obs_dim),
            act_dim=int(self.env.act_dim),
            action_low=np.asarray(self.env.action_low, dtype=np.float32).reshape(-1).tolist(),
            action_high=np.asarray(self.env.action_high, dtype=np.float32).reshape(-1).tolist(),
            max_episode_steps=int(self.env.max_episode_steps),
            velocity_entries=list(entries),
        )
        if len(self.spec.action_low) != self.spec.act_dim or len(self.spec.action_high) != self.spec.act_dim:
            raise ValueError(f"{path}: action_low and action_high must have act_dim = {self.spec.act_dim} entries")

    def reset(self, seed: int):
        return self.env.reset(seed)

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated = self.env.step(action)[:4]
        return obs, reward, terminated, truncated


class Instance:
    """One hosted copy of a task behind the sensor model, as the protocol sees it:
    every command gets an `Observed` or a `Failed` with the reason, never an exception."""

    def __init__(self, task, stages: Sequence[Stage]):
        self.task = task
        spec = task.spec
        self.sensor = Sensor(stages, spec.obs_dim, spec.velocity_entries)
        name = spec.name if not stages else f"{spec.name}/{sensor_name(stages)}"
        self.spec = codec.TaskSpecMsg(
            name, self.sensor.obs_dim, spec.act_dim, spec.action_low, spec.action_high, spec.max_episode_steps
        )
        self.elapsed: int | None = None  # steps of the running episode; None when none runs

    def _observation(self, raw) -> np.ndarray:
        obs = np.asarray(raw, dtype=np.float32).reshape(-1)
        if obs.size != self.task.spec.obs_dim:
            raise RuntimeError(f"the task wrote {obs.size} observation entries, its spec says {self.task.spec.obs_dim}")
        if not np.all(np.isfinite(obs)):
            raise RuntimeError(
                f"the simulator of `{self.spec.name}` produced a non-finite observation; the episode cannot go on"
            )
        return self.sensor(obs)

    def reset(self, seed: int) -> codec.Observed | codec.Failed:
        self.elapsed = None
        try:
            raw = self.task.reset(seed)
            self.sensor.reset(seed)
            obs = self._observation(raw)
        except Exception as error:  # the env's own failure, reported to the actor
            return codec.Failed(f"reset failed: {error}")
        self.elapsed = 0
        return codec.Observed(obs, 0.0)

    def step(self, action: np.ndarray) -> codec.Observed | codec.Failed:
        if self.elapsed is None:
            return codec.Failed(f"step called on `{self.spec.name}` before reset or after the episode ended")
        if action.size != self.spec.act_dim:
            return codec.Failed(
                f"action has {action.size} entries, the task `{self.spec.name}` takes {self.spec.act_dim}"
            )
        try:
            raw, reward, terminated, truncated = self.task.step(action.astype(np.float32))
            reward = float(reward)
            if not np.isfinite(reward):
                raise RuntimeError(
                    f"the simulator of `{self.spec.name}` produced a non-finite reward; the episode cannot go on"
                )
            obs = self._observation(raw)
        except Exception as error:
            self.elapsed = None
            return codec.Failed(str(error))
        self.elapsed += 1
        truncated = bool(truncated) or self.elapsed >= self.spec.max_episode_steps
        if terminated or truncated:
            self.elapsed = None
        return codec.Observed(obs, reward, bool(terminated), truncated)
