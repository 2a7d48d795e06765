"""The iLQR's closed-loop rollout on Python floats: one generated loop per system.

A float rollout of the iLQR's forward pass evaluates, for ``t < H``::

    u_tj = clip(ff_tj + sum_i K_tji (x_ti - xbar_ti))      (terms added in i order)
    x_{t+1}, l_t = step_cost(x_t, u_t)

and returns ``J = sum_t l_t + l_f(x_H)`` with the visited states and controls.  Calling
the traced ``step_cost`` once per step costs a Python call and tuple packing per step;
:func:`rollout_source` instead writes the whole loop around the system's traced step
(:class:`pendular_envs.kernels.StepCode`), compiled once per system through
:meth:`pendular_envs.kernels.Kernels.template`.  It performs the same operations in the same
order as the model's NumPy array rollouts (:func:`pendular_envs.model.rollouts.array_rollouts`,
which also serve systems that cannot be traced) and its C rollouts, so all return the same bits.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pendular_envs.kernels import Kernels, StepCode, reuse_names
from pendular_envs.model.rollouts import closed_loop
from pendular_envs.pyprint import tup

#: ``rollout(x, ff, gains, xbar, h, lo, hi) -> (J, states, controls)``, the states and controls
#: flat, step after step (``[x_00, x_01, ..., x_10, ...]``): one flat list of floats becomes an
#: array row 4x faster than a list of tuples
Rollout = Callable[..., tuple[float, list[Any], list[Any]]]


def rollout_source(code: StepCode) -> str:
    """Source of ``closed_loop_rollout(x, ff, gains, xbar, h, lo, hi)`` around one system's traced step.

    ``x``: the start state (a tuple); ``ff[t][j]``: the feedforward controls; ``gains[t][j][i]``:
    the feedback gains ``K_tji``; ``xbar[t][i]``: the nominal states; ``h``: the hoisted design
    tuple; ``lo``/``hi``: ``None`` or per-control bounds.
    """
    nx, nu = code.nx, code.nu
    xs = tup([f"x{i}" for i in range(nx)])
    us = tup([f"u{j}" for j in range(nu)])
    # sin/cos bound as defaults: local names in the loop (a global lookup per call cost 6 % of
    # an acrobot rollout, 16 calls per RK4 step)
    lines = ["def closed_loop_rollout(x, ff, gains, xbar, h, lo, hi, sin=sin, cos=cos):", f"    {xs} = x"]
    if code.carried:
        lines.append(f"    {tup(list(code.carried))} = h")
    lines += ["    states = list(x)", "    controls = []", "    total = 0.0", "    for t in range(len(ff)):"]
    lines.append(f"        {tup([f'xb{i}' for i in range(nx)])} = xbar[t]")
    lines.append("        k = gains[t]")
    lines.append("        f = ff[t]")
    for j in range(nu):
        lines.append(f"        {tup([f'k{j}_{i}' for i in range(nx)])} = k[{j}]")
        lines.append(f"        u{j} = f[{j}]")
        lines += [f"        u{j} = u{j} + k{j}_{i} * (x{i} - xb{i})" for i in range(nx)]
        lines.append("        if lo is not None:")
        lines.append(f"            u{j} = min(max(u{j}, lo[{j}]), hi[{j}])")
    step = reuse_names(code.body, (code.stage, *code.next_state), indent="        ")
    lines += step.lines
    lines.append(f"        total += {step.python(code.stage)}")
    lines.append(f"        controls += {us}")
    lines.append(f"        {xs} = {tup([step.python(e) for e in code.next_state])}")
    lines.append(f"        states += {xs}")
    final = reuse_names(code.final_body, (code.final,))
    lines += final.lines + [f"    total += {final.python(code.final)}", "    return total, states, controls"]
    return "\n".join(lines + [""])


def traced_rollout(kern: Kernels) -> Rollout:
    """The compiled :func:`rollout_source` loop of ``kern``'s system (``"math"`` kernels)."""
    return kern.template("closed_loop_rollout", rollout_source)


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
