"""What every planner shares: the env's twin, named results, the SB3 predictor protocol."""

from __future__ import annotations

import copy
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import pendular_envs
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
    return pendular_envs.unwrap(env, "a planner")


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

    def bind(self, env: gym.Env | PendularEnv) -> Planner:
        """This planner, with its settings, acting in ``env`` instead of its own env.

        :meth:`predict` reads the time step (``elapsed_steps``) and the design from the env
        the planner holds, so it must be the env that is being stepped; ``bind`` returns a
        copy on ``env`` with a fresh episode (settings and random generator shared).
        :func:`agents.evaluate` binds a planner to its evaluation env by itself.
        """
        new = copy.copy(self)
        new.env = env
        new.base_env = unwrap(env)
        new._new_episode()
        return new

    def _new_episode(self) -> None:
        """Forget the state of the episode in progress (subclasses keep their own)."""
        self._at_zero: np.ndarray | None = None

    def _check_stepping(self, t: int, x: np.ndarray, new_episode: bool) -> None:
        """Warn once if predict() is asked again at step 0 of this planner's env, without a
        new episode, for another state: the env being stepped is then not this one."""
        last = getattr(self, "_at_zero", None)
        if t == 0 and not new_episode and last is not None and not np.array_equal(last, x):
            if not getattr(self, "_warned_stepping", False):
                self._warned_stepping = True
                warnings.warn(
                    f"{type(self).__name__}.predict() was called at step 0 of its env again, for another state "
                    "and without episode_start: the env being stepped is not the planner's own, so it cannot "
                    "know the time step. Build the planner on the env you step, or use planner.bind(env) "
                    "(or pass episode_start=True when each call starts a new episode).",
                    RuntimeWarning,
                    stacklevel=3,
                )
        self._at_zero = x.copy() if t == 0 else None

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
