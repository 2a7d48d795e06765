"""The probes of the design box that a run's methods share: the space-filling screen (the
``global`` method's starts, ``newton``'s warning) and the final grid check (``check_global``)."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from .environment import make_controller
from .records import CodesignResult

if TYPE_CHECKING:
    from .problem import CoDesign


def screen(cd: CoDesign, n: int) -> dict[str, Any]:
    """J* at ``n`` space-filling designs, one batched cold solve (the controller's multi-start)."""
    rng = np.random.default_rng(np.random.SeedSequence([cd.config.seed, 104729]))
    free = cd.space.space_filling(n, rng)
    t0 = time.perf_counter()
    s = cd.solve(free, None, 0)
    cost = np.where(np.isfinite(s.cost), s.cost, np.inf)
    return {
        "free": free.tolist(),
        "cost": [float(v) if np.isfinite(v) else None for v in cost],
        "controls": s.controls.tolist(),
        "solve_time": time.perf_counter() - t0,
    }


def global_check(cd: CoDesign, result: CodesignResult) -> dict[str, Any]:
    """J* on a grid of the feasible set (iLQR, batched), versus the gradient method's J*."""
    space = cd.space
    if space.dim > 2:
        raise ValueError(f"check_global needs 1 or 2 free parameters, this design space has {space.dim}")
    points = cd.config.grid_points if space.dim == 1 else min(cd.config.grid_points, 21)
    grid = space.grid(points)
    designs = cd.designs(grid)
    batch = space.numpy_design(grid)
    controller = make_controller("ilqr", cd.env, cd.config.controller_kwargs if cd.config.controller == "ilqr" else {})
    t0 = time.perf_counter()
    res = controller.plan(design=batch)
    costs = np.asarray(res.cost, dtype=np.float64).reshape(-1)
    best = int(np.nanargmin(costs))
    final = result.final_cost
    return {
        "grid_free": grid.tolist(),
        "grid_cost": costs.tolist(),
        "best_grid_free": grid[best].tolist(),
        "best_grid_design": designs[best].to_dict(),
        "best_grid_cost": float(costs[best]),
        "final_cost": final,
        "gap": None if final is None else float(final - costs[best]),
        "relative_gap": None if final is None else float((final - costs[best]) / abs(costs[best])),
        "solve_time": time.perf_counter() - t0,
    }
