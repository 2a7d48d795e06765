"""A feedback policy's closed-loop rollout at another design: the iLQR's warm start across designs.

The rollout itself is the model's (:func:`pendular_envs.model.rollouts.closed_loop`: compiled
where it can, else the NumPy array reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pendular_envs.model.rollouts import closed_loop


@dataclass
class PolicyRollout:
    """One closed-loop rollout of a feedback policy (see :func:`policy_rollout`)."""

    #: total cost (``inf`` where the rollout diverged)
    cost: float
    #: visited states ``(H+1, nx)`` and applied controls ``(H, nu)``
    states: np.ndarray
    controls: np.ndarray


def policy_rollout(
    system: Any, design: Any, controls: np.ndarray, states: np.ndarray, gains: np.ndarray, x0: Any = None
) -> PolicyRollout:
    """Roll the policy ``u_t = controls_t + gains_t (x_t - states_t)`` out on ``system`` at ``design``.

    ``design``: an object with the design's fields as floats; ``controls (H, nu)``, ``states
    (H+1, nx)``, ``gains (H, nu, nx)``: an iLQR solution and its feedback gains, typically at a
    neighbouring design or start state; ``x0``: the start (default ``system.start``).  The
    visited controls warm-start a solve at the new design from the old solution's *basin*: where
    the open-loop controls replayed at another design drift away (a swing-up is chaotic), the
    feedback keeps the motion near the old trajectory.  No control bounds are applied (a planner
    clips its initial guess itself).  The iLQR's forward pass with step size 0 (the model's
    :func:`pendular_envs.model.rollouts.closed_loop`: compiled where it can); a diverged rollout
    costs ``inf`` with ``nan`` states and controls.
    """
    controls = np.asarray(controls, dtype=np.float64)
    states = np.asarray(states, dtype=np.float64)
    horizon, nu = controls.shape
    nx = states.shape[-1]
    start = np.asarray(system.start if x0 is None else x0, dtype=np.float64).reshape(1, nx)
    k = np.zeros((1, horizon, nu, nx + 1))
    k[0, ..., :nx] = np.asarray(gains, dtype=np.float64)[..., :nx]
    r = closed_loop(system, design, start, controls[None], k, states[None], np.zeros((1, 1)))
    if not math.isfinite(r.costs[0, 0]):
        return PolicyRollout(math.inf, np.full(states.shape, np.nan), np.full(controls.shape, np.nan))
    return PolicyRollout(float(r.costs[0, 0]), r.states[0, 0], r.controls[0, 0])
