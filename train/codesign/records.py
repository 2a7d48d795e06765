"""The named results and states of a co-design run: one batched control solve (:class:`Solve`),
one trust-region search (:class:`LocalSearch`, checkpointed as plain values) and the run's
outcome (:class:`CodesignResult`, ``result.json``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from pendular_envs import Design

from .. import newton
from ..constraints import DesignSpace

if TYPE_CHECKING:
    from .settings import CodesignConfig


@dataclass
class Solve:
    """One batched control solve and its design gradient."""

    cost: np.ndarray  # (N,)
    grad: np.ndarray  # (N, k)
    controls: np.ndarray  # (N, H, nu)
    states: np.ndarray  # (N, H+1, nx)
    solver_iterations: list[int]
    converged: list[bool]
    solve_time: float
    grad_time: float
    designs: list[Design]
    gains: np.ndarray | None = None


@dataclass
class LocalSearch:
    """State of one trust-region Newton search (checkpointed as plain floats, lists, tensors)."""

    phi: list[float]
    """Current (accepted) free parameters."""
    cost: float
    """Re-solved J* there."""
    grad: list[float]
    """Envelope gradient dJ*/dphi there."""
    controls: np.ndarray
    """Optimal controls there (H, nu)."""
    states: np.ndarray | None = None
    """Their states (H+1, nx) and the iLQR's feedback gains (H, nu, nx): every solve near
    ``phi`` is warm-started from this policy rolled out at its design (closed loop)."""
    gains: np.ndarray | None = None
    radius: float = newton.RADIUS_INIT
    """Trust radius in scaled coordinates."""
    hessian: list[list[float]] | None = None
    """The model's d^2 J*/dz^2 at ``phi`` (kept across rejected steps of a fresh model)."""
    hessian_source: str | None = None
    """How ``hessian`` was obtained: ``"envelope differences"`` (forward differences of the
    envelope gradient, one solve per free coordinate), ``"secant"`` (an SR1 update from the
    gradients at the last two accepted designs: no solve) or ``"J* differences"``."""
    hessian_known: list[bool] | None = None
    """The coordinates whose rows and columns of ``hessian`` were computed (the others were
    held at a bound then)."""
    solves: int = 0
    """Control solves spent by this search."""
    basin_checked: bool = False
    """Whether a cold solve has checked the current design's control basin."""
    differences: bool = False
    """Whether the model (gradient and Hessian) comes from central differences of re-solved J*
    instead of the envelope gradient: switched on after two rejected steps in a row of a fresh
    model, or when re-solved J* does not confirm a bound the envelope gradient holds. Where the
    control problem is stiff (a light, short pendulum) J* is accurate to rounding while the
    envelope gradient is not (controls 5e-9 apart that agree in J* to 1e-15 gave dJ*/dl = -0.91
    and +0.09), and only the differences then point downhill."""
    rejections: int = 0
    """Rejected steps in a row."""
    bounds_verified: bool = False
    """Whether re-solved J* has confirmed the bounds that the envelope gradient holds at ``phi``."""
    done: bool = False
    stop_reason: str | None = None

    @classmethod
    def at(cls, phi: np.ndarray, s: Solve, row: int, solves: int) -> LocalSearch:
        return cls(
            phi.tolist(),
            float(s.cost[row]),
            s.grad[row].tolist(),
            s.controls[row].copy(),
            states=s.states[row].copy(),
            gains=None if s.gains is None else s.gains[row].copy(),
            solves=solves,
        )

    def adopt(self, phi: np.ndarray, s: Solve, radius: float) -> None:
        """Move to ``phi`` with the solve's J*, gradient and controls (a new model is needed)."""
        self.phi = [float(v) for v in phi]
        self.cost = float(s.cost[0])
        self.grad = s.grad[0].tolist()
        self.controls = s.controls[0].copy()
        self.states = s.states[0].copy()
        self.gains = None if s.gains is None else s.gains[0].copy()
        self.radius = radius
        self.hessian = self.hessian_known = None
        self.hessian_source = "adopted"  # not None: the next model comes from differences
        self.basin_checked = False
        self.bounds_verified = False
        self.rejections = 0

    def to_state(self) -> dict[str, Any]:
        """Plain values only (JSON in the checkpoint; floats round-trip exactly)."""
        state = dataclasses.asdict(self)
        for name in ("controls", "states", "gains"):
            value = getattr(self, name)
            state[name] = None if value is None else value.tolist()
        return state

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> LocalSearch:
        values = dict(state)
        for name in ("controls", "states", "gains"):
            if values.get(name) is not None:
                values[name] = np.asarray(values[name], dtype=np.float64)
        return cls(**values)


@dataclass
class CodesignResult:
    """Outcome of a co-design run (``result.json`` holds everything but the arrays)."""

    config: CodesignConfig
    env_id: str
    starts: list[dict[str, Any]]
    best_start: int
    stop_reason: str
    wall_time: float
    history: list[dict[str, Any]]
    final_controls: np.ndarray
    final_states: np.ndarray
    space: DesignSpace
    global_check: dict[str, Any] | None = None
    control_solves: int | None = None
    """Control solves of the run (every start, the screen's designs included)."""
    screen: dict[str, Any] | None = None
    """The space-filling screen's best design and whether it beats the result."""
    sweep: dict[str, Any] | None = None
    """The axis sweep (``sweep_points``): designs tried, the best found, restarts, per round."""
    warnings: list[str] = field(default_factory=list)

    @property
    def best(self) -> dict[str, Any]:
        return self.starts[self.best_start]

    @property
    def initial_cost(self) -> float:
        return self.starts[0]["initial_cost"]

    @property
    def final_cost(self) -> float:
        return self.best["final_cost"]

    @property
    def final_design(self) -> dict[str, float]:
        return self.best["final_design"]

    def costs(self, start: int = 0) -> list[float | None]:
        return [h["cost"] for h in self.history if h["start"] == start]

    def to_dict(self) -> dict[str, Any]:
        finals = [s["final_cost"] for s in self.starts if s["final_cost"] is not None]
        out = {
            "env": self.env_id,
            "initial_design": self.starts[0]["initial_design"],
            "initial_cost": self.initial_cost,
            "final_design": self.final_design,
            "final_cost": self.final_cost,
            "best_iteration": self.best["best_iteration"],
            "best_cost": self.best["best_cost"],
            "active_bounds": self.best["active_bounds"],
            "constraint_residual": self.best["constraint_residual"],
            "best_start": self.best_start,
            "stop_reason": self.stop_reason,
            "wall_time": self.wall_time,
            "design_space": self.space.to_dict(),
            "starts": self.starts,
            "final_cost_spread": {
                "min": float(np.min(finals)) if finals else None,
                "max": float(np.max(finals)) if finals else None,
                "mean": float(np.mean(finals)) if finals else None,
                "std": float(np.std(finals)) if finals else None,
            },
            "final_controls": self.final_controls.tolist(),
        }
        if self.global_check is not None:
            out["global_check"] = self.global_check
        out["method"] = self.config.method
        if self.config.method != "paper":
            out["certificate"] = self.best["certificate"]
            out["control_solves"] = self.control_solves
        if self.screen is not None:
            out["screen"] = self.screen
        if self.sweep is not None:
            out["sweep"] = self.sweep
        out["warnings"] = list(self.warnings)
        return out
