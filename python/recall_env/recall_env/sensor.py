"""The POMDP sensor models, applied by the server as `recall env serve` applies them:
between the simulator and the actor, so the observation an actor receives is already
corrupted (crates/recall-env/src/sensor.rs).

`MDP`, `POMDP-RV` (drop the velocity entries), `POMDP-FLK(p)` (blank the observation with
probability p, default 0.2), `POMDP-RN(sigma)` (add N(0, sigma), default 0.1),
`POMDP-RSM(p)` (zero each entry with probability p, default 0.1), joined with `+` and
applied left to right. The randomness is seeded by each reset's seed, mixed as Recall
mixes it, but drawn from numpy's generator: the same distributions as Recall's sensor
models, not the same draws.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_STAGE = re.compile(r"^\s*(?:POMDP-)?(RV|FLK|RN|RSM)\s*(?:\(\s*(?:(p|sigma)\s*=\s*)?([^)]*?)\s*\))?\s*$", re.IGNORECASE)
_DEFAULTS = {"FLK": ("p", 0.2), "RN": ("sigma", 0.1), "RSM": ("p", 0.1)}


@dataclass(frozen=True)
class Stage:
    kind: str  # RV, FLK, RN or RSM
    value: float | None = None

    def __str__(self) -> str:
        return f"POMDP-{self.kind}" + ("" if self.value is None else f"({self.value:g})")


def parse(text: str) -> list[Stage]:
    """The stages of a sensor model name such as `POMDP-RV+POMDP-FLK(0.2)`."""
    if text.strip().upper() == "MDP":
        return []
    stages = []
    for part in text.split("+"):
        match = _STAGE.match(part)
        if not match:
            raise ValueError(
                f"unknown sensor model `{part}`; known: MDP, POMDP-RV, POMDP-FLK(p), POMDP-RN(sigma), POMDP-RSM(p), joined with `+`"
            )
        kind, name, value = match.group(1).upper(), match.group(2), match.group(3)
        if kind == "RV":
            if value is not None:
                raise ValueError("`POMDP-RV` takes no parameter")
            stages.append(Stage("RV"))
            continue
        expected, default = _DEFAULTS[kind]
        if name is not None and name.lower() != expected:
            raise ValueError(f"`POMDP-{kind}` takes one number {expected}, got `{part}`")
        number = default if value is None else float(value)
        if (expected == "p" and not 0.0 <= number <= 1.0) or number < 0.0:
            raise ValueError(f"`POMDP-{kind}`: {expected} = {number} is out of range")
        stages.append(Stage(kind, number))
    return stages


def name(stages: Sequence[Stage]) -> str:
    return "+".join(map(str, stages)) if stages else "MDP"


def _stream_seed(seed: int) -> int:
    """Recall's `sensor_stream_seed`: keeps the sensor's stream apart from the task's."""
    return ((seed * 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF) ^ 0x5E450A5E5E450A5E


class Sensor:
    """Corrupts each observation of one instance; `reset(seed)` at every episode start."""

    def __init__(self, stages: Sequence[Stage], obs_dim: int, velocity_entries: Sequence[int]):
        self.stages = list(stages)
        if any(s.kind == "RV" for s in self.stages) and not velocity_entries:
            raise ValueError("POMDP-RV needs the task's velocity entries (`velocity_entries`, or --velocity-entries)")
        self.kept = [i for i in range(obs_dim) if i not in set(velocity_entries)]
        self.obs_dim = len(self.kept) if any(s.kind == "RV" for s in self.stages) else obs_dim
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(_stream_seed(seed))

    def __call__(self, raw: np.ndarray) -> np.ndarray:
        obs = np.array(raw, dtype=np.float32).reshape(-1)
        removed = False
        for stage in self.stages:
            if stage.kind == "RV":
                if not removed:
                    obs, removed = obs[self.kept], True
            elif stage.kind == "FLK":
                if self.rng.random() < stage.value:
                    obs[:] = 0.0
            elif stage.kind == "RN":
                obs += (stage.value * self.rng.standard_normal(obs.size)).astype(np.float32)
            elif stage.kind == "RSM":
                obs[self.rng.random(obs.size) < stage.value] = 0.0
        return obs
