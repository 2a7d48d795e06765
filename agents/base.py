"""What every planner shares: the env's twin, named results, the SB3 predictor protocol."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from pendular_envs import PendularEnv, Twin


@dataclass
class PlanResult:
    """Outcome of a planner's ``plan()``.

    Arrays are float64 NumPy with batch dimensions first when the call was batched:
    ``states (..., H+1, nx)``, ``controls (..., H, nu)``, ``cost (...)``.
    ``cost_history[i]`` is the cost after iteration ``i`` (index 0: the initial guess).
    """

    states: np.ndarray
    controls: np.ndarray
    cost: Any
    cost_history: list[Any]
    iterations: Any
    converged: Any
    wall_time: float
    info: dict[str, Any] = field(default_factory=dict)


def unwrap(env: gym.Env | PendularEnv) -> PendularEnv:
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, PendularEnv):
        raise ValueError(f"planners need an env of this package (pendular_envs.PendularEnv), got {type(base).__name__}")
    return base


class Planner:
    """Base class: holds the env and its twin, implements ``predict``.

    ``predict(observation, state=None, episode_start=None, deterministic=True)``
    follows stable-baselines3's predictor protocol and returns ``(action, state)``.
    Subclasses implement :meth:`plan` and :meth:`_act`.
    """

    def __init__(self, env: gym.Env | PendularEnv) -> None:
        self.env = env
        self.base_env = unwrap(env)

    @property
    def twin(self) -> Twin:
        return self.base_env.twin

    def plan(self, x0: Any = None, design: Any = None, init: Any = None) -> PlanResult:
        raise NotImplementedError

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        raise NotImplementedError


class Timer:
    def __enter__(self) -> Timer:
        self.start = time.perf_counter()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.elapsed = time.perf_counter() - self.start
