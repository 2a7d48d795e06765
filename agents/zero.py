"""The zero-torque baseline: the cost of doing nothing."""

from __future__ import annotations

from typing import Any

import numpy as np


class ZeroTorque:
    """Applies zero torque at every step (SB3 predictor protocol).

    ``action_dim``: number of torques (both pendular robots have one).
    """

    name = "zero"

    def __init__(self, action_dim: int = 1) -> None:
        if isinstance(action_dim, bool) or not isinstance(action_dim, int) or action_dim < 1:
            raise ValueError(f"action_dim must be a positive integer, got {action_dim!r}")
        self.action_dim = action_dim

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation)
        batch = obs.shape[:1] if obs.ndim == 2 else ()  # a vector env's batch of observations
        return np.zeros((*batch, self.action_dim), dtype=np.float64), state
