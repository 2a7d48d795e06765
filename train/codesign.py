"""Design and control co-optimization: the paper's Algorithm 3.

Each outer iteration solves the control problem for the current design
(warm-started from the previous solution, paper section VI-C), then takes one
optimizer step on the free design parameters through the twin's rollout of the
optimal controls::

    theta_0 = theta_init, u = 0
    repeat:
        u*    = A(u; theta)                       # iLQR or MPPI, warm-started
        J     = J(theta; u*)                       # twin rollout, float64
        theta = project(B(theta, dJ/dtheta))       # Adam (any torch.optim), bounds
        u     = u*

Design gradients (``gradient=``):

``envelope``
    the paper's: controls held fixed at ``u*``; by the envelope theorem this is
    ``dJ*/dtheta`` when ``u*`` is a converged unconstrained optimum.
``closed-loop`` (the default of ``newton``/``global``)
    roll out ``u_t = u*_t + K_t (x_t - x*_t)`` with iLQR's feedback gains, so the
    gradient includes the feedback's response to the design change. At the optimum
    ``dJ/du = 0`` and both equal ``dJ*/dtheta``, but the open-loop costate recursion
    multiplies the unstable linearization over the horizon (pendulum: 2.6e10 at 300
    steps, NaN at 4000) while the feedback stabilizes the closed-loop one (185.53854
    at every horizon from 150 to 4000; central differences of re-solved J*: 185.53860).

A run lives in a directory (``config.json``, ``history.jsonl`` written and
flushed per iteration, ``checkpoint.pt`` replaced atomically per iteration,
``result.json`` and plots at the end) and can be resumed after an interruption
with the same result as an uninterrupted run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import itertools
import json
import math
import os
import platform
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from pendular.agents.ilqr_rollout import policy_rollout
from pendular.agents.ilqr_settings import FAST_STARTS, ROBUST_STARTS

import pendular_envs
from pendular_envs import Design, ckernels
from pendular_envs.kernels import DesignValues

from . import gradients, newton, objectives
from .checkpoint_checks import check_checkpoint
from .configargs import check_field_types
from .constraints import DesignSpace, check_preset, make_design_space
from .jsonio import finite_number, json_default, strict_dumps, write_atomic
from .rundirs import LOCK, locked, prepare_dir

CONTROLLERS = ("ilqr", "mppi")
GRADIENTS = ("envelope", "closed-loop")
GRADIENT_METHODS = ("adjoint", "autograd")
#: iLQR convergence tolerance used by co-design unless ``controller_kwargs`` sets one: at the
#: planner's default (1e-7) dJ/dm at the paper's pendulum is 2e-4 off the re-solved optimum's
#: derivative, at 1e-9 1e-5 off, for about 5 % more solve time.
ILQR_CODESIGN_TOLERANCE = 1e-9
RUN_FILES = ("config.json", "history.jsonl", "result.json", "checkpoint.pt")
METHODS = ("newton", "global", "paper")
#: defaults of the ``newton``/``global`` methods (see CodesignConfig)
NEWTON_TOL = 1e-6
NEWTON_ITERATIONS = 100
GLOBAL_STARTS = 4
GLOBAL_SCREEN = 32
#: default points per free coordinate of the axis sweep (``sweep_points``); measured on
#: bench/codesign_suite.py (see bench/RESULTS.md)
SWEEP_POINTS = 8
#: the sweep's vertex probe covers at most this many free coordinates (2**k designs)
VERTEX_PROBE_MAX_DIM = 6
#: at most this many restarts of the local method from a better point of the sweep
SWEEP_RESTARTS = 8
#: iLQR iterations between the sweep's race checks (:meth:`CoDesign._race`)
RACE_ITERATIONS = 10
#: upper bounds of the options that multiply a run's memory (each row of a batched solve holds
#: its (horizon, ...) arrays; ``iterations`` grow the history kept in the checkpoint), checked by
#: CodesignConfig.resolved before anything is built: a value past them is a mistake, never a
#: run (``sweep_points`` 10**6 grew past 11.6 GB). The horizon's bound is the planners'
#: (pendular.agents.base.MAX_HORIZON).
LIMITS = {
    "iterations": 100_000,
    "starts": 1_000,
    "screen": 10_000,
    "sweep_points": 1_000,
    "grid_points": 1_001,
}


#: the most design-steps (designs x horizon) in one batched control solve of a run: a
#: design-step holds about 1.8 kB of planner arrays (pendulum, iLQR's robust starts: 1008
#: designs x 50 steps and 99 x 1000 steps both measured at +1.84 kB each in peak RSS), so
#: 10**6 is about 1.8 GB on top of the 280 MB a run starts with
MAX_DESIGN_STEPS = 10**6


def check_batch_size(c: CodesignConfig, dim: int, horizon: int) -> None:
    """``ValueError`` naming the largest batched solve of a run of the resolved config ``c``
    (``dim`` free parameters) if it would exceed :data:`MAX_DESIGN_STEPS`: each option is
    bounded alone (``LIMITS``), but their product with the horizon is what is allocated."""
    batches = {"starts": c.starts or 1, "screen": c.screen or 0, "the gradient differences": dim + 1}
    if c.sweep_points:
        vertices = 2**dim if c.sweep_vertices and 2 <= dim <= VERTEX_PROBE_MAX_DIM else 0
        batches["the axis sweep (sweep_points x free parameters + vertices)"] = c.sweep_points * dim + vertices
    if c.check_global:
        batches["check_global's grid"] = c.grid_points if dim == 1 else min(c.grid_points, 21) ** 2
    what, rows = max(batches.items(), key=lambda item: item[1])
    if rows * horizon > MAX_DESIGN_STEPS:
        raise ValueError(
            f"{what} would solve {rows:,} designs x {horizon:,} steps = {rows * horizon:,} design-steps at once; "
            f"at most {MAX_DESIGN_STEPS:,} (train.codesign.MAX_DESIGN_STEPS, about 1.8 kB each): "
            "lower it or the horizon"
        )


@dataclass
class CodesignConfig:
    """Everything that defines a co-design run (saved as ``config.json``)."""

    env: str = "pendulum"
    """The robot: a registered robot's short name or a registered Gymnasium id."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for ``gym.make`` (design, horizon, preset, ...)."""
    controller: str = "ilqr"
    """Control optimizer: ``ilqr`` or ``mppi``."""
    controller_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the controller's constructor. For iLQR, ``tolerance`` defaults to
    :data:`ILQR_CODESIGN_TOLERANCE` here (the envelope gradient is exact only at a converged optimum)."""
    method: str | None = None
    """Design optimizer. ``newton``: bound-constrained trust-region Newton on the re-solved
    ``J*`` (exact envelope gradient, Hessian from warm-started re-solves), stopping on the KKT
    certificate (see :mod:`train.newton`); an accepted step never raises ``J*``. ``global``:
    ``newton`` from the initial design and from the best designs of a space-filling screen,
    returning the best. ``paper``: the paper's Algorithm 3, a fixed number of ``torch.optim``
    steps (Adam with the authors' iterations and lr). Default: ``paper`` when ``lr``, a non-Adam
    ``optimizer`` or ``optimizer_kwargs`` is set or the controller is MPPI (a noisy ``J*``), else
    ``newton``."""
    iterations: int | None = None
    """``paper``: outer iterations; each solves the control problem and logs J, the design is
    updated between consecutive iterations (``iterations - 1`` updates), as in the authors' runs;
    default per robot (its declaration's ``codesign.iterations``: pendulum 30, acrobot 50, the
    authors'). ``newton``/``global``: the cap on trust-region iterations per start (default 100),
    counted afresh for each local run that a ``sweep_points`` restart begins."""
    lr: float | None = None
    """``paper`` only: learning rate of the design optimizer. Default per robot (``codesign.lr``:
    pendulum 0.03, acrobot 0.01)."""
    optimizer: str = "Adam"
    """``paper`` only: any ``torch.optim`` optimizer class name."""
    optimizer_kwargs: dict[str, Any] = field(default_factory=dict)
    """``paper`` only: extra keyword arguments of the optimizer."""
    constraint: str = "default"
    """Constraint preset: one the robot declares (``paper`` for the paper's robots) or ``none``
    (see :mod:`train.constraints`). ``default``: the robot's (its declaration's
    ``codesign.constraint``: ``paper`` for the built-in robots, ``total_length`` for an imported
    robot with two or more length fields)."""
    bounds: dict[str, Any] | None = None
    """Per-parameter ``[low, high]`` overriding the design dataclass defaults."""
    initial_design: dict[str, float] | None = None
    """Initial design fields (default: the env's design)."""
    gradient: str | None = None
    """Design gradient: ``closed-loop`` (iLQR only) or ``envelope``; both are ``dJ*/dtheta`` at a
    converged optimum (envelope theorem), but only the closed-loop adjoint stays well conditioned
    over long horizons (pendulum, horizon 300: 185.53854 against central differences of re-solved
    J* 185.53860, the envelope's open-loop one 2.6e10; bench/gradient_horizons.py). Default:
    ``closed-loop`` for the iLQR's ``newton``/``global``, ``envelope`` for ``paper`` (the paper's
    Algorithm 3, controls held fixed: its reproduced numbers) and for MPPI (no feedback gains)."""
    gradient_method: str = "adjoint"
    """How the gradient is computed: ``adjoint`` (fast costate recursion) or ``autograd``
    (backprop through the sequential rollout); they agree to rounding."""
    seed: int = 0
    """Seed of the controller's noise (MPPI) and of multi-start sampling."""
    starts: int | None = None
    """Number of initial designs (the first is ``initial_design``). ``paper``: the others uniform
    in the free box, co-optimized as one batch; ``newton``: the others from a space-filling set;
    ``global``: the others are the best screened designs (default 4). Default 1."""
    tol: float | None = None
    """``newton``/``global``: the certificate's tolerance (default 1e-6): converged when every
    free parameter's projected gradient in scaled coordinates, relative to ``|J*|``, is at most
    ``tol`` (for a log-scaled parameter: ``|d log J* / d log p| <= tol``). ``paper``: stop early
    when the relative cost change is below ``tol`` and the projected gradient norm below
    ``grad_tol`` (for every start); ``None``: run all iterations."""
    grad_tol: float = 1e-6
    """``paper`` only: projected-gradient threshold of the early stop."""
    screen: int | None = None
    """Designs of a space-filling (shifted Halton) set over the free box whose ``J*`` is solved in
    one batched cold call. ``global``: the extra starts are the best of them (default 32);
    ``newton``: a check that warns when one of them beats the result (default 0: off)."""
    basin_check: bool = True
    """``newton``/``global``: at a converged design, solve the control problem again cold (the
    controller's multi-start); a lower ``J*`` (another control basin) is adopted and the search
    goes on from it (with ``sweep_points`` and one start: as a row of the sweep's batch)."""
    sweep_points: int | None = None
    """``newton``/``global``: the axis sweep, a cheap global check after the local method has
    stopped: along each free coordinate (the others at the result's values) this many points
    spread over its box (log-spaced where the search is), solved in one batched call from the
    controller's starts and the result's policy; each local minimum of a sweep away from the
    result is refined once (the vertex of the parabola through it and its neighbours, warm from
    its solution). A point below the result's ``J*`` by more than ``tol`` (relative) restarts
    the local method from it, warm-started from its solution, and the sweep runs again at the
    new result (at most 8 restarts; each lowers ``J*``). ``0``: off. Default 8."""
    sweep_vertices: bool = True
    """``newton``/``global`` with ``sweep_points`` and 2 to 6 free coordinates: the ``2**k``
    vertices of the free box join the sweep's batch and are raced like its points, so a basin
    several coordinates away at the box's corner (where several bounds are active, as co-design
    optima often are) is seen where no axis through the result reaches it. A vertex restarts the
    local method only in a round where no axis point is better, so the result's ``J*`` is never
    above that of the same run without them. Measured on bench/codesign_suite.py (a space-filling
    probe of the box's interior instead found nothing there: bench/RESULTS.md)."""
    check_global: bool = False
    """Evaluate J* on a grid of the feasible set (1 or 2 free parameters) at the end."""
    grid_points: int = 41
    """Grid points per free parameter for ``check_global``."""
    objective: str = "trajectory"
    """What a design is scored by (lower is better), see :mod:`train.objectives`: ``trajectory``
    (the paper's J*), ``scenarios`` (the mean or a CVaR of J* over start states and mass errors,
    method ``newton``), ``roa`` (minus the upright LQR's region-of-attraction volume, method
    ``global``: a seeded CMA-ES), ``closed-loop`` (the mean executed cost of the plan's feedback
    policy on seeded perturbed systems, methods ``newton`` and ``global``), ``actuators`` (J* plus
    ``mass_weight`` times the total mass, the control limits free with the motors' masses at their
    joints, method ``newton``)."""
    objective_kwargs: dict[str, Any] = field(default_factory=dict)
    """The objective's settings (``scenarios``: ``count``, ``start_noise``, ``mass_error``, ``cvar``,
    ``starts``; ``roa``: ``q``, ``r``, ``optimize_weights``, ``rays``, ...; ``closed-loop``:
    ``rollouts``, ``mass_error``, ``delay``, ``bandwidth``, ``cvar``, ...; ``actuators``: ``limits``,
    ``limit_bounds``, ``mass_weight``, ``pulley_radius``, ``carried_motors``)."""

    def resolved(self) -> CodesignConfig:
        """Fill per-robot defaults; validate everything (``ValueError`` naming the option)."""
        check_field_types(CodesignConfig, {f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        c = dataclasses.replace(self)
        env_id = pendular_envs.resolve_env_id(c.env)
        robot = _robot(env_id, c.env_kwargs)
        objectives.resolve(c, robot)  # the objective and its kwargs; its default method
        if c.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {list(CONTROLLERS)}, got {c.controller!r}")
        if c.method is None:
            paper_only = c.lr is not None or c.optimizer != "Adam" or bool(c.optimizer_kwargs)
            c.method = "paper" if paper_only or c.controller == "mppi" else "newton"
        if c.method not in METHODS:
            raise ValueError(f"method must be one of {list(METHODS)}, got {c.method!r}")
        if c.method != "paper":
            for name, value, unset in (
                ("lr", c.lr, None),
                ("optimizer", c.optimizer, "Adam"),
                ("optimizer_kwargs", c.optimizer_kwargs, {}),
            ):
                if value != unset:
                    raise ValueError(f"{name} applies to method 'paper' only, got {name}={value!r} with {c.method!r}")
            if c.controller != "ilqr":
                raise ValueError(
                    f"method {c.method!r} needs a deterministic control solve: use --controller ilqr "
                    f"(or --method paper for {c.controller})"
                )
            if c.tol is None:
                c.tol = NEWTON_TOL
        if c.starts is None:
            c.starts = GLOBAL_STARTS if c.method == "global" else 1
        if c.screen is None:
            c.screen = GLOBAL_SCREEN if c.method == "global" else 0
        if c.sweep_points is None and c.method != "paper":
            c.sweep_points = SWEEP_POINTS
        if c.iterations is None:
            c.iterations = int(robot.codesign.iterations) if c.method == "paper" else NEWTON_ITERATIONS
        if c.lr is None and c.method == "paper":
            c.lr = robot.codesign.lr
        if isinstance(c.iterations, bool) or not isinstance(c.iterations, int) or c.iterations < 1:
            raise ValueError(f"iterations must be an integer >= 1, got {c.iterations!r}")
        if c.method == "paper":
            if not isinstance(c.lr, (int, float)) or not math.isfinite(c.lr) or c.lr <= 0:
                raise ValueError(f"lr must be a finite number > 0, got {c.lr!r}")
            c.lr = float(c.lr)
        if c.gradient is None:
            c.gradient = "closed-loop" if c.controller == "ilqr" and c.method != "paper" else "envelope"
        if c.gradient not in GRADIENTS:
            raise ValueError(f"gradient must be one of {list(GRADIENTS)}, got {c.gradient!r}")
        if c.gradient_method not in GRADIENT_METHODS:
            raise ValueError(f"gradient_method must be one of {list(GRADIENT_METHODS)}, got {c.gradient_method!r}")
        if c.gradient == "closed-loop" and c.controller != "ilqr":
            raise ValueError("gradient 'closed-loop' needs feedback gains: use --controller ilqr")
        if c.constraint == "default":
            c.constraint = robot.codesign.constraint
        check_preset(robot, c.constraint)
        if not hasattr(torch.optim, c.optimizer) or not isinstance(getattr(torch.optim, c.optimizer), type):
            raise ValueError(f"optimizer must be a torch.optim class name (e.g. Adam, SGD), got {c.optimizer!r}")
        if isinstance(c.starts, bool) or not isinstance(c.starts, int) or c.starts < 1:
            raise ValueError(f"starts must be an integer >= 1, got {c.starts!r}")
        if c.tol is not None and not (
            isinstance(c.tol, (int, float)) and not isinstance(c.tol, bool) and math.isfinite(c.tol) and c.tol > 0
        ):
            raise ValueError(f"tol must be a finite number > 0 or None, got {c.tol!r}")
        if isinstance(c.screen, bool) or not isinstance(c.screen, int) or c.screen < 0:
            raise ValueError(f"screen must be an integer >= 0, got {c.screen!r}")
        if c.method == "global" and c.screen < c.starts - 1:
            raise ValueError(f"method 'global' needs screen >= starts - 1 = {c.starts - 1}, got screen={c.screen}")
        if c.sweep_points is not None and (
            isinstance(c.sweep_points, bool)
            or not isinstance(c.sweep_points, int)
            or not (c.sweep_points == 0 or c.sweep_points >= 3)
        ):
            raise ValueError(f"sweep_points must be 0 (off) or an integer >= 3, got {c.sweep_points!r}")
        if c.method == "paper" and c.sweep_points:
            raise ValueError(f"sweep_points applies to methods 'newton' and 'global' only, got {c.sweep_points!r}")
        if not isinstance(c.sweep_vertices, bool):
            raise ValueError(f"sweep_vertices must be true or false, got {c.sweep_vertices!r}")
        if not isinstance(c.basin_check, bool):
            raise ValueError(f"basin_check must be true or false, got {c.basin_check!r}")
        if not (isinstance(c.grad_tol, (int, float)) and c.grad_tol >= 0):
            raise ValueError(f"grad_tol must be a number >= 0, got {c.grad_tol!r}")
        if isinstance(c.grid_points, bool) or not isinstance(c.grid_points, int) or c.grid_points < 2:
            raise ValueError(f"grid_points must be an integer >= 2, got {c.grid_points!r}")
        if isinstance(c.seed, bool) or not isinstance(c.seed, int):
            raise ValueError(f"seed must be an integer, got {c.seed!r}")
        for name in ("env_kwargs", "controller_kwargs", "optimizer_kwargs"):
            if not isinstance(getattr(c, name), dict):
                raise ValueError(f"{name} must be a JSON object, got {getattr(c, name)!r}")
        if "seed" in c.controller_kwargs:
            raise ValueError("controller_kwargs must not set 'seed': use the run's --seed")
        for name, limit in LIMITS.items():
            value = getattr(c, name)
            if value is not None and value > limit:
                raise ValueError(
                    f"{name} must be at most {limit:,} (the limit of CodesignConfig.{name}), got {value:,}"
                )
        return c

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> CodesignConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown co-design option(s) {sorted(unknown)}; known: {sorted(known)}")
        check_field_types(cls, values)
        return cls(**values)


def _check_optimizer(c: CodesignConfig) -> None:
    """Build the optimizer on a dummy parameter and take one step, so that bad keywords or an
    optimizer that needs a closure (LBFGS) or sparse gradients fail now, not mid-run."""
    p = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    p.grad = torch.ones_like(p)
    try:
        getattr(torch.optim, c.optimizer)([p], lr=c.lr, **c.optimizer_kwargs).step()
    except (TypeError, RuntimeError, ValueError) as exc:
        raise ValueError(
            f"optimizer {c.optimizer} with optimizer_kwargs {c.optimizer_kwargs} cannot take plain gradient "
            f"steps on the design: {exc}"
        ) from None


def _robot(env_id: str, env_kwargs: dict[str, Any]) -> pendular_envs.Robot:
    return pendular_envs.unwrap(make_env(env_id, env_kwargs)).robot


def make_env(env: str, env_kwargs: dict[str, Any] | None = None, **extra: Any) -> gym.Env:
    """``gym.make`` with a short name or id; bad keywords become a ``ValueError``."""
    env_id = pendular_envs.resolve_env_id(env)
    kwargs = dict(env_kwargs or {}, **extra)
    try:
        made = gym.make(env_id, **kwargs)
    except TypeError as exc:
        raise ValueError(f"bad env_kwargs for {env_id}: {exc}") from None
    pendular_envs.unwrap(made, "co-design")
    return made


def make_controller(name: str, env: gym.Env, kwargs: dict[str, Any], seed: int | None = None) -> Any:
    """Build the control optimizer ``name`` for ``env``."""
    from pendular.agents import ILQR, MPPI

    try:
        if name == "ilqr":
            return ILQR(env, **kwargs)
        if name == "mppi":
            return MPPI(env, seed=seed, **kwargs)
    except TypeError as exc:
        raise ValueError(f"bad controller_kwargs for {name}: {exc}") from None
    raise ValueError(f"controller must be one of {list(CONTROLLERS)}, got {name!r}")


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


class CoDesign:
    """A co-design run bound to a config (and optionally a run directory)."""

    def __init__(self, config: CodesignConfig) -> None:
        self.config = config.resolved()
        c = self.config
        ckernels.backend()  # a bad PENDULAR_KERNELS is refused now, before a run directory is written
        self.env_id = pendular_envs.resolve_env_id(c.env)
        self.env = make_env(self.env_id, c.env_kwargs)
        self.base = pendular_envs.unwrap(self.env)
        self.twin = self.base.twin
        design_cls = self.base.robot.design_cls
        self.initial_design = design_cls.coerce(c.initial_design, self.base.design)
        self.space: DesignSpace = make_design_space(design_cls, self.initial_design, c.constraint, c.bounds)
        phi0 = self.space.from_design(self.initial_design)[None, :]
        assert c.starts is not None  # resolved() filled it
        if c.starts > 1 and c.method == "paper":
            rng = np.random.default_rng(np.random.SeedSequence([c.seed, 7919]))
            phi0 = np.concatenate([phi0, self.space.sample(c.starts - 1, rng)], axis=0)
        elif c.starts > 1 and c.method == "newton":
            rng = np.random.default_rng(np.random.SeedSequence([c.seed, 7919]))
            phi0 = np.concatenate([phi0, self.space.space_filling(c.starts - 1, rng)], axis=0)
        #: initial free parameters of the starts (``global``: the first; the others come from the screen)
        self.phi0 = phi0
        self._ilqr: Any = None
        #: whether the converged design's basin check is left to the axis sweep's batch (set by a run)
        self._basin_in_sweep = False
        #: the sweep's planner: the run's, stopping every RACE_ITERATIONS iterations (see _race)
        self._race_planner: Any = None
        #: what every iLQR planner of the run passes through (:meth:`route_planners`)
        self._route: Any = None
        # Validates controller kwargs now, before anything is written.
        self._controller_for(0)
        if c.method == "paper":
            _check_optimizer(c)
        if c.check_global and self.space.dim > 2:
            raise ValueError(
                f"check_global needs 1 or 2 free design parameters; constraint {c.constraint!r} leaves "
                f"{self.space.dim} ({', '.join(self.space.free_names)})"
            )
        check_batch_size(c, self.space.dim, self.base.system.horizon)
        if c.objective in ("scenarios", "closed-loop"):  # their batches are bounded as the others
            settings = objectives.resolve(dataclasses.replace(c), self.base.robot)
            module = objectives.scenarios if c.objective == "scenarios" else objectives.closed_loop
            module.check_size(settings, self.base.system.horizon)

    # ---- pieces ----------------------------------------------------------------------------
    def _controller_for(self, iteration: int) -> Any:
        """The planner of ``iteration``: MPPI seeded per iteration; one iLQR for the whole run.

        iLQR takes no seed here (its random starts are a setting), so every iteration's planner
        would be the same; reusing it keeps its solver buffers between solves (same bits,
        about 8 % of a pendulum run)."""
        if self.config.controller == "ilqr" and self._ilqr is not None:
            return self._ilqr
        seed = int(np.random.SeedSequence([self.config.seed, iteration]).generate_state(1)[0])
        kwargs = dict(self.config.controller_kwargs)
        if self.config.controller == "ilqr":
            kwargs.setdefault("tolerance", ILQR_CODESIGN_TOLERANCE)
            # a missed control optimum misleads the design search: the robust start set; the
            # paper's procedure keeps the fast set, with which its numbers were reproduced
            kwargs.setdefault("starts", FAST_STARTS if self.config.method == "paper" else ROBUST_STARTS)
            self._ilqr = self._routed(make_controller(self.config.controller, self.env, kwargs))
            return self._ilqr
        return make_controller(self.config.controller, self.env, kwargs, seed=seed)

    def route_planners(self, route: Any) -> None:
        """Pass every iLQR planner of this run through ``route`` (planner -> planner), the ones
        made already included: :class:`train.lockstep.Lockstep` runs several co-designs with
        their control solves merged into batched calls this way."""
        self._route = route
        if self._ilqr is not None:
            self._ilqr = route(self._ilqr)
        if self._race_planner is not None:
            self._race_planner = route(self._race_planner)

    def _routed(self, planner: Any) -> Any:
        return planner if self._route is None else self._route(planner)

    def designs(self, phi: np.ndarray) -> list[Design]:
        """Float designs of each row of ``phi (N, k)``."""
        return self.space.designs(phi)

    def solve(
        self,
        phi: np.ndarray,
        warm: np.ndarray | None,
        iteration: int,
        *,
        warm_as_start: bool = False,
        gradient: bool = True,
    ) -> Solve:
        """Solve the control problem at every design of ``phi (N, k)``; gradient of J.

        ``warm (N, H, nu)``: initial controls replacing the controller's own starts, or, with
        ``warm_as_start`` (iLQR), solved as one more start beside them (the best wins).
        ``gradient=False``: J from the planner's own rollout and a NaN gradient (see
        :meth:`with_gradient`)."""
        c = self.config
        n = phi.shape[0]
        starts: dict[str, Any] = {}
        if warm is not None:
            starts = {"warm_start" if warm_as_start else "init": warm}
        designs = self.designs(phi)
        controller = self._controller_for(iteration)
        t0 = time.perf_counter()
        if c.controller == "ilqr" and n > 1:
            res = controller.plan(design=self.space.numpy_design(phi), **starts)
            controls = np.asarray(res.controls).reshape(n, -1, self.twin.nu)
            states = np.asarray(res.states).reshape(n, -1, self.twin.nx)
            gains = np.asarray(res.gains) if getattr(res, "gains", None) is not None else None
            iters = [int(v) for v in np.broadcast_to(res.iterations, (n,))]
            conv = [bool(v) for v in np.broadcast_to(res.converged, (n,))]
            plan_cost = np.asarray(res.cost, dtype=np.float64).reshape(n)
        else:
            parts = [controller.plan(design=designs[i], **{k: v[i] for k, v in starts.items()}) for i in range(n)]
            controls = np.stack([np.asarray(p.controls) for p in parts])
            states = np.stack([np.asarray(p.states) for p in parts])
            gains = (
                np.stack([np.asarray(p.gains) for p in parts]) if getattr(parts[0], "gains", None) is not None else None
            )
            iters = [int(p.iterations) for p in parts]
            conv = [bool(p.converged) for p in parts]
            plan_cost = np.array([float(p.cost) for p in parts])
        solve_time = time.perf_counter() - t0
        nan = np.full(phi.shape, np.nan)
        out = Solve(plan_cost, nan, controls, states, iters, conv, solve_time, 0.0, designs, gains)
        return self.with_gradient(phi, out) if gradient else out

    def with_gradient(self, phi: np.ndarray, s: Solve) -> Solve:
        """``s`` with J and dJ/dphi from the twin's rollout of its controls (:meth:`design_gradient`)."""
        t1 = time.perf_counter()
        cost, grad = self.design_gradient(phi, s.states, s.controls, s.gains)
        return dataclasses.replace(s, cost=cost, grad=grad, grad_time=time.perf_counter() - t1)

    def design_gradient(
        self, phi: np.ndarray, states: np.ndarray, controls: np.ndarray, gains: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``J`` and ``dJ/dphi`` for each row (rows are independent); see :mod:`train.gradients`."""
        if self.config.gradient == "closed-loop" and gains is None:
            raise ValueError("closed-loop gradient needs a controller that returns feedback gains")
        k = gains if self.config.gradient == "closed-loop" else None
        fn = gradients.adjoint if self.config.gradient_method == "adjoint" else gradients.autograd
        return fn(self.twin, self.space, phi, controls, k)

    def projected_gradient(self, phi: np.ndarray, grad: np.ndarray) -> np.ndarray:
        """Zero the components that push against an active bound of the free box."""
        g = grad.copy()
        at_lo = phi <= self.space.free_lower + 1e-12
        at_hi = phi >= self.space.free_upper - 1e-12
        g[at_lo & (g > 0)] = 0.0
        g[at_hi & (g < 0)] = 0.0
        return g

    # ---- the loop --------------------------------------------------------------------------
    def run(
        self,
        out: str | Path | None = None,
        *,
        resume: bool = False,
        progress: bool = True,
        tensorboard: str | Path | None = None,
    ) -> CodesignResult:
        """Run (or resume) the co-design; write the run directory if ``out`` is given.

        The run directory is locked for the duration (a second process trying to run or
        resume in it gets a ``ValueError``); the lock dies with the process, even on SIGKILL.
        ``tensorboard``: a log directory for TensorBoard, written as the iterations finish:
        ``codesign/J``, ``codesign/grad_norm`` (projected) and ``codesign/design/<field>`` per
        iteration (``.../start<k>`` for the other starts of a multi-start run).
        """
        store = RunStore(Path(out)) if out is not None else None
        if store is not None and not resume:
            RunStore.prepare(store.path, force=False)  # never overwrite a run
        with store.locked() if store is not None else contextlib.nullcontext():
            # opened after the run directory is prepared: the log may live inside it
            writer = _tensorboard_writer(tensorboard) if tensorboard is not None else None
            try:
                return self._run(store, resume=resume, progress=progress, writer=writer)
            finally:
                if writer is not None:
                    writer.close()

    def _run(self, store: RunStore | None, *, resume: bool, progress: bool, writer: Any = None) -> CodesignResult:
        objective = objectives.get_objective(self.config.objective)
        if objective.run is not None:
            if resume:
                raise ValueError(f"objective {objective.name!r} runs keep no checkpoint: start the run again")
            settings = objectives.resolve(dataclasses.replace(self.config), self.base.robot)
            return objective.run(self, store, settings, progress=progress)
        if self.config.method == "paper":
            return self._run_paper(store, resume=resume, progress=progress, writer=writer)
        return self._run_newton(store, resume=resume, progress=progress, writer=writer)

    def _checkpoint_to_resume(self, store: RunStore | None) -> tuple[RunStore, Checkpoint | None]:
        """The run directory's checkpoint (``None`` before the first iteration), checked against the config."""
        if store is None:
            raise ValueError("resume needs a run directory")
        ckpt = store.load_checkpoint()
        if ckpt is not None:
            ckpt.check_config(self.config, store.path)
            self.check_checkpoint(ckpt, store.path)
        return store, ckpt

    def check_checkpoint(self, ckpt: Checkpoint, run_dir: Path) -> None:
        """``ValueError`` naming the field where ``ckpt`` cannot continue this run (see
        :mod:`train.checkpoint_checks`: shapes, ranges, bounds, the constraint, the history)."""
        fields = [f.name for f in dataclasses.fields(LocalSearch)]
        check_checkpoint(ckpt, self, run_dir / "checkpoint.pt", fields, SWEEP_RESTARTS)

    def _run_paper(self, store: RunStore | None, *, resume: bool, progress: bool, writer: Any = None) -> CodesignResult:
        c = self.config
        phi = torch.tensor(self.phi0, dtype=torch.float64, requires_grad=True)
        optimizer = getattr(torch.optim, c.optimizer)([phi], lr=c.lr, **c.optimizer_kwargs)
        warm: np.ndarray | None = None
        start_iteration = 0
        history: list[dict[str, Any]] = []
        failures = 0
        if resume:
            store, ckpt = self._checkpoint_to_resume(store)
            if ckpt is not None:
                with torch.no_grad():
                    phi.copy_(ckpt.phi)
                optimizer.load_state_dict(ckpt.optimizer)
                warm = ckpt.warm
                start_iteration = ckpt.next_iteration
                failures = ckpt.failures
            history = store.restore_history(ckpt)
        elif store is not None:
            store.write_config(self)
        assert c.iterations is not None  # resolved() filled it
        bar = _progress(c.iterations, start_iteration, progress, self.env_id)
        stop_reason = "iterations"
        prev_cost: np.ndarray | None = None
        if history:
            prev_cost = np.array([h["cost"] for h in history if h["iteration"] == start_iteration - 1])
        wall0 = time.perf_counter()
        it = start_iteration
        for it in range(start_iteration, c.iterations):
            phi_np = phi.detach().numpy().copy()
            t0 = time.perf_counter()
            # the paper's warm start: the previous design's controls, open loop
            s = self.solve(phi_np, warm if self.base.robot.codesign.warm_start else None, it)
            finite = np.isfinite(s.cost) & np.all(np.isfinite(s.grad), axis=-1)
            designs = s.designs
            pg = self.projected_gradient(phi_np, np.where(np.isfinite(s.grad), s.grad, 0.0))
            lines = []
            for k in range(phi_np.shape[0]):
                lines.append(
                    {
                        "iteration": it,
                        "start": k,
                        "design": designs[k].to_dict(),
                        "free": phi_np[k].tolist(),
                        "cost": float(s.cost[k]) if finite[k] else None,
                        "grad": s.grad[k].tolist() if finite[k] else None,
                        "projected_grad_norm": float(np.linalg.norm(pg[k])),
                        "solver_iterations": s.solver_iterations[k],
                        "solver_converged": s.converged[k],
                        "max_abs_u": float(np.max(np.abs(s.controls[k]))),
                        "solve_time": s.solve_time,
                        "grad_time": s.grad_time,
                        "wall_time": time.perf_counter() - t0,
                        "failed": not bool(finite[k]),
                    }
                )
            history.extend(lines)
            if store is not None:
                store.append_history(lines)
            if writer is not None:
                _log_iteration(writer, lines)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(_postfix(lines[0]))
            failures = failures + 1 if not finite.all() else 0
            if failures >= 3:
                stop_reason = "solver failure (3 consecutive non-finite iterations)"
                break
            if it == c.iterations - 1:
                break
            if c.tol is not None and prev_cost is not None and finite.all():
                rel = np.abs(prev_cost - s.cost) / np.maximum(np.abs(s.cost), 1e-12)
                if np.all(rel < c.tol) and np.all(np.linalg.norm(pg, axis=-1) < c.grad_tol):
                    stop_reason = "converged (tol)"
                    break
            prev_cost = s.cost
            # Failed starts keep their design (zero gradient) instead of taking a NaN step.
            optimizer.zero_grad()
            phi.grad = torch.as_tensor(np.where(finite[:, None], s.grad, 0.0), dtype=torch.float64)
            optimizer.step()
            self.space.project(phi)
            warm = np.where(finite[:, None, None], s.controls, warm if warm is not None else 0.0)
            if store is not None:
                store.save_checkpoint(
                    Checkpoint(
                        next_iteration=it + 1,
                        phi=phi.detach().clone(),
                        optimizer=optimizer.state_dict(),
                        warm=warm,
                        failures=failures,
                        config=c.to_dict(),
                        history=history,
                    )
                )
        if bar is not None:
            bar.close()
        result = self._result(history, stop_reason, time.perf_counter() - wall0, s)
        if store is not None:
            store.write_result(result)
        return result

    # ---- the default: trust-region Newton on J* (train.newton) -----------------------------
    def _run_newton(
        self, store: RunStore | None, *, resume: bool, progress: bool, writer: Any = None
    ) -> CodesignResult:
        c = self.config
        assert c.iterations is not None and c.tol is not None and c.screen is not None
        coords = newton.Coordinates.of_box(self.space.free_lower, self.space.free_upper)
        history: list[dict[str, Any]] = []
        searches: list[LocalSearch] = []
        screen: dict[str, Any] | None = None
        # the axis sweep's rounds and restarts; ``limit``: the iteration cap of the current local run
        sweep: dict[str, Any] = {"rounds": [], "restarts": 0, "limit": c.iterations, "finished": not c.sweep_points}
        start_iteration = 0
        wall0 = time.perf_counter()
        if resume:
            store, ckpt = self._checkpoint_to_resume(store)
            if ckpt is not None:
                if ckpt.search is None:
                    raise ValueError(f"{store.path}: the checkpoint is not one of a {c.method!r} run")
                searches = [LocalSearch.from_state(x) for x in ckpt.search["searches"]]
                screen = ckpt.search["screen"]
                sweep = ckpt.search.get("sweep", sweep)
                start_iteration = ckpt.next_iteration
                wall0 -= float(ckpt.search["wall_time"])
            history = store.restore_history(ckpt)
        elif store is not None:
            store.write_config(self)
        if not searches:
            if c.screen > 0:
                screen = self._screen(c.screen)
            searches = self._initial_searches(screen)
        # with one start the sweep's batch also holds the converged design's basin check
        self._basin_in_sweep = bool(c.sweep_points) and len(searches) == 1
        bar = _progress(sweep["limit"], start_iteration, progress, self.env_id)
        it = start_iteration

        def save() -> None:
            if store is None:
                return
            store.save_checkpoint(
                Checkpoint(
                    next_iteration=it,
                    phi=torch.tensor([x.phi for x in searches], dtype=torch.float64),
                    optimizer={},
                    warm=np.stack([x.controls for x in searches]),
                    failures=0,
                    config=json.loads(json.dumps(c.to_dict(), default=json_default)),
                    history=history,
                    search={
                        "searches": [x.to_state() for x in searches],
                        "screen": screen,
                        "sweep": sweep,
                        "wall_time": time.perf_counter() - wall0,
                    },
                )
            )

        while True:
            while it < sweep["limit"] and not all(x.done for x in searches):
                t0 = time.perf_counter()
                lines = []
                for k, search in enumerate(searches):
                    if not search.done:
                        lines.append(self._newton_iteration(search, k, it, coords, t0))
                history.extend(lines)
                if writer is not None:
                    _log_iteration(writer, lines)
                it += 1
                if store is not None:
                    store.append_history(lines)
                save()
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix_str(_postfix_newton(lines[0]))
            for search in searches:
                if not search.done:
                    search.done = True
                    search.stop_reason = f"iterations (cap {c.iterations} reached; certificate above tol {c.tol:g})"
            best = int(np.argmin([x.cost if math.isfinite(x.cost) else np.inf for x in searches]))
            if sweep["finished"] or not math.isfinite(searches[best].cost):
                break  # (no finite J* to beat: nothing to sweep against)
            record, restart = self._sweep(searches[best], coords, it)
            record["round"] = len(sweep["rounds"])
            sweep["rounds"].append(record)
            if restart is not None and sweep["restarts"] < SWEEP_RESTARTS:
                sweep["restarts"] += 1
                record["restarted"] = True
                searches[best] = restart
                sweep["limit"] = it + c.iterations
                if bar is not None:
                    bar.total = sweep["limit"]
            else:
                sweep["finished"] = True
            save()
            if bar is not None:
                bar.set_postfix_str(_postfix_sweep(record, sweep["restarts"]))
                bar.refresh()
        if bar is not None:
            bar.close()
        result = self._result_newton(history, searches, screen, time.perf_counter() - wall0, coords, sweep)
        if store is not None:
            store.write_result(result)
        return result

    def _race(self, phi: np.ndarray, warm: np.ndarray, target: float) -> Solve:
        """The sweep's batched solve at ``phi (N, k)`` from the controller's starts and ``warm``,
        raced against ``target``: the sweep asks only whether some point gets below it.

        The planner runs :data:`RACE_ITERATIONS` iterations at a time; between the passes a
        design whose best start has not converged goes on from it only if that start could still
        get below ``target``: if it is there already, or ``target`` is at most ``prune_catch_up``
        steps like its last one away (the rule by which the planner itself stops a start against a
        converged sibling, here against the incumbent).  Every cost is that of real controls, so a
        point reported below ``target`` is below it; a design given up on is left at an upper
        bound of its J*.  ``solver_iterations``: iLQR iterations per design, all passes."""
        n = phi.shape[0]
        full = self._controller_for(0)
        if self._race_planner is None:
            kwargs = dict(self.config.controller_kwargs)
            kwargs.setdefault("tolerance", ILQR_CODESIGN_TOLERANCE)
            kwargs.setdefault("starts", ROBUST_STARTS)
            kwargs["max_iterations"] = min(RACE_ITERATIONS, full.settings.max_iterations)
            self._race_planner = self._routed(make_controller("ilqr", self.env, kwargs))
        planner = self._race_planner
        catch_up, cap = full.settings.prune_catch_up, full.settings.max_iterations
        t0 = time.perf_counter()
        horizon, nu, nx = self.base.horizon, self.twin.nu, self.twin.nx
        cost = np.full(n, np.inf)
        controls = np.array(warm, dtype=np.float64)
        states = np.zeros((n, horizon + 1, nx))
        gains = np.zeros((n, horizon, nu, nx))
        iterations = np.zeros(n, dtype=np.int64)
        converged = np.zeros(n, dtype=bool)
        rows = np.arange(n)
        first = True
        while rows.size:
            design = self.space.numpy_design(phi[rows])
            if first:  # the controller's starts and the warm start
                res = planner.plan(design=design, warm_start=warm[rows])
            else:  # each design's best start goes on
                res = planner.plan(design=design, init=controls[rows])
            first = False
            m = rows.size
            new_cost = np.asarray(res.cost, dtype=np.float64).reshape(m)
            lower = ~(new_cost > cost[rows])  # a start going on ends at or below where it began
            upd = rows[lower]
            cost[upd] = new_cost[lower]
            controls[upd] = np.asarray(res.controls).reshape(m, horizon, nu)[lower]
            states[upd] = np.asarray(res.states).reshape(m, horizon + 1, nx)[lower]
            gains[upd] = np.asarray(res.gains).reshape(m, horizon, nu, -1)[lower][..., :nx]
            iterations[rows] += np.asarray(res.iterations).reshape(m)
            converged[rows] = np.asarray(res.converged).reshape(m)
            hist = np.asarray(res.cost_history, dtype=np.float64).reshape(-1, m)
            with np.errstate(invalid="ignore"):  # inf - inf where a start diverged
                last = hist[-2] - hist[-1] if hist.shape[0] > 1 else np.zeros(m)
                hopeful = (cost[rows] < target) | (cost[rows] - target <= catch_up * last)
            go_on = ~converged[rows] & np.isfinite(cost[rows]) & (iterations[rows] < cap) & hopeful
            rows = rows[go_on]
        return Solve(
            cost,
            np.full(phi.shape, np.nan),
            controls,
            states,
            iterations.tolist(),
            converged.tolist(),
            time.perf_counter() - t0,
            0.0,
            self.designs(phi),
            gains,
        )

    def _sweep(
        self, search: LocalSearch, coords: newton.Coordinates, iteration: int
    ) -> tuple[dict[str, Any], LocalSearch | None]:
        """The axis sweep at ``search``'s design: its record and, where a point beats ``J*`` by
        more than ``tol``, the local search to restart from the best such point.

        Along each free coordinate ``sweep_points`` values spread uniformly over its box in the
        search's scaled coordinates (the others held at the search's values), all solved in one
        batched call from the controller's starts and the search's policy rolled out at each
        point (pruned against it; a point the search's design repeats is left out once its basin
        is checked, and the design itself is a row while it is not: its basin check).  A local
        minimum of a sweep's ``J*`` that lies away from the search's design may belong to a basin
        whose minimum falls between two points: one more batched call solves each such minimum's
        parabola vertex (through it and its two neighbours), warm from its solution.  With
        ``sweep_vertices`` the box's vertices are rows of the first batch too; the restart is from
        the best axis point (or vertex of a parabola) below the threshold, else the best vertex."""
        c = self.config
        assert c.sweep_points is not None and c.tol is not None
        t0 = time.perf_counter()
        n, phi = c.sweep_points, np.array(search.phi)
        z, k = coords.to_z(phi), phi.shape[0]
        grids = [np.linspace(coords.z_lower[i], coords.z_upper[i], n) for i in range(k)]

        def same(point: np.ndarray) -> bool:  # the search's design (a bound's value to rounding)
            return bool(np.allclose(point, phi, rtol=1e-12, atol=0.0))

        points, where = [], []
        for i in range(k):
            for j, value in enumerate(grids[i]):
                zz = z.copy()
                zz[i] = value
                point = coords.to_phi(zz)
                if same(point) and search.basin_checked:
                    continue  # its J* is the search's own: basin already checked
                points.append(point)
                where.append((i, j))
        if c.basin_check and not search.basin_checked and not any(same(p) for p in points):
            points.append(phi)
            where.append((-1, -1))
        if c.sweep_vertices and 2 <= k <= VERTEX_PROBE_MAX_DIM:  # the vertex probe: rows (-2, j)
            for j, corner in enumerate(itertools.product((False, True), repeat=k)):
                point = np.where(corner, coords.upper, coords.lower)
                if not (same(point) and search.basin_checked):
                    points.append(point)
                    where.append((-2, j))
        design_row = any(same(p) for p in points)
        batch = np.array(points)
        threshold = search.cost - c.tol * abs(search.cost)
        sol = self._race(batch, self._policy_warm(batch, search), threshold)
        cost = np.where(np.isfinite(sol.cost), sol.cost, np.inf)
        # local minima of each sweep away from the search's design: their parabola vertices
        profile = np.full((k, n), np.nan)
        row_of: dict[tuple[int, int], int] = {}
        for row, (i, j) in enumerate(where):
            if i >= 0:
                profile[i, j], row_of[(i, j)] = cost[row], row
        for i in range(k):
            for j in range(n):
                if np.isnan(profile[i, j]):
                    profile[i, j] = search.cost  # the search's own design
        vertices, parents = [], []
        for i in range(k):
            spacing = (grids[i][-1] - grids[i][0]) / (n - 1)
            for j in newton.sweep_minima(profile[i], grids[i], float(z[i]), spacing):
                v = newton.parabola_vertex(grids[i], profile[i], j)
                if v is None or (i, j) not in row_of:
                    continue
                zz = z.copy()
                zz[i] = v
                vertices.append(coords.to_phi(zz))
                parents.append(row_of[(i, j)])
        refined = None
        if vertices:
            vbatch = np.array(vertices)
            warm = np.stack(
                [
                    self._policy_warm(vbatch[r : r + 1], LocalSearch.at(batch[p], sol, p, 0))[0]
                    for r, p in enumerate(parents)
                ]
            )
            refined = self.solve(vbatch, warm, iteration, gradient=False)
        all_phi = batch if refined is None else np.concatenate([batch, np.array(vertices)])
        all_cost = (
            cost
            if refined is None
            else np.concatenate([cost, np.where(np.isfinite(refined.cost), refined.cost, np.inf)])
        )
        all_controls = sol.controls if refined is None else np.concatenate([sol.controls, refined.controls])
        # the axis rows decide first (the path without the vertex probe, whose J* the result then
        # never exceeds); a vertex restarts the local method only where no axis point is better
        vertex_row = np.array([i == -2 for i, _ in where] + [False] * len(vertices))
        axis_cost = np.where(vertex_row, np.inf, all_cost)
        b = int(np.argmin(axis_cost if axis_cost.min() < threshold else all_cost))
        names = self.space.free_names
        record: dict[str, Any] = {
            "iteration": iteration,
            "design": self.designs(phi[None])[0].to_dict(),
            "cost": search.cost,
            "points_per_axis": n,
            "designs_tried": int(all_phi.shape[0]),
            "refined": len(vertices),
            "box_vertices": int(vertex_row.sum()),
            "from_vertex": bool(vertex_row[b]),
            "basin_check": design_row,
            "axes": {
                names[i]: {
                    "free": [float(coords.to_phi(np.where(np.arange(k) == i, g, z))[i]) for g in grids[i]],
                    "cost": [float(v) if np.isfinite(v) else None for v in profile[i]],
                }
                for i in range(k)
            },
            "best_design": self.designs(all_phi[b : b + 1])[0].to_dict(),
            "best_cost": float(all_cost[b]) if np.isfinite(all_cost[b]) else None,
            "better": False,
            "restarted": False,
            "solve_time": time.perf_counter() - t0,
        }
        record["control_solves"] = int(all_phi.shape[0])
        record["solver_iterations_max"] = int(max(sol.solver_iterations, default=0))
        if not (math.isfinite(search.cost) and all_cost[b] < threshold):
            search.basin_checked |= design_row
            return record, None
        record["better"] = True
        # warm from that point's solution (a re-solve: the gradient and feedback gains there)
        again = self.solve(all_phi[b : b + 1], all_controls[b : b + 1], iteration)
        record["control_solves"] += 1
        if not (np.isfinite(again.cost[0]) and again.cost[0] < threshold and np.all(np.isfinite(again.grad))):
            return record, None
        restart = LocalSearch.at(all_phi[b], again, 0, solves=search.solves + 1)
        restart.basin_checked = b < batch.shape[0]  # solved from the controller's starts
        return record, restart

    def _screen(self, n: int) -> dict[str, Any]:
        """J* at ``n`` space-filling designs, one batched cold solve (the controller's multi-start)."""
        rng = np.random.default_rng(np.random.SeedSequence([self.config.seed, 104729]))
        free = self.space.space_filling(n, rng)
        t0 = time.perf_counter()
        s = self.solve(free, None, 0)
        cost = np.where(np.isfinite(s.cost), s.cost, np.inf)
        return {
            "free": free.tolist(),
            "cost": [float(v) if np.isfinite(v) else None for v in cost],
            "controls": s.controls.tolist(),
            "solve_time": time.perf_counter() - t0,
        }

    def _initial_searches(self, screen: dict[str, Any] | None) -> list[LocalSearch]:
        """Cold solves at the starts: the initial design, then (global) the best screened designs."""
        c = self.config
        assert c.starts is not None
        out = []
        first = self.solve(self.phi0, None, 0)
        for k in range(self.phi0.shape[0]):
            out.append(LocalSearch.at(self.phi0[k], first, k, solves=1))
        if c.method == "global" and screen is not None and c.starts > 1:
            cost = np.array([np.inf if v is None else v for v in screen["cost"]])
            order = [int(i) for i in np.argsort(cost, kind="stable") if np.isfinite(cost[i])][: c.starts - 1]
            free = np.array(screen["free"])[order]
            # warm-started from the screen's own solutions: the same control basins, at the run's tolerance
            again = self.solve(free, np.array(screen["controls"])[order], 0)
            for row in range(len(order)):
                out.append(LocalSearch.at(free[row], again, row, solves=1))
        return out

    def _warm_solve(self, phi: np.ndarray, search: LocalSearch, iteration: int) -> Solve:
        """Control solve at ``phi (k,)`` warm-started from ``search``'s policy (no other starts)."""
        return self.solve(phi[None, :], self._policy_warm(phi[None, :], search), iteration)

    def _policy_warm(self, phi: np.ndarray, search: LocalSearch) -> np.ndarray:
        """Initial controls ``(N, H, nu)`` at each design of ``phi (N, k)``: ``search``'s
        solution rolled out there in closed loop, ``u_t = u*_t + K_t (x_t - x*_t)``.

        Replayed open loop at another design, a swing-up's controls drift off the old motion
        within a few steps (its dynamics are chaotic), and the solve from there can land in
        another local minimum (the pendubot: 1080.1 -> 2059.9 one step away); the feedback keeps
        the motion near the old trajectory, in the old solution's basin.  Open loop where the
        solve gave no gains or the closed-loop rollout diverges."""
        n = phi.shape[0]
        out = np.broadcast_to(search.controls, (n, *search.controls.shape)).copy()
        if search.gains is None or search.states is None:
            return out
        for i, design in enumerate(self.designs(phi)):
            row = DesignValues({f: float(getattr(design, f)) for f in design.names()})
            roll = policy_rollout(self.twin.system, row, search.controls, search.states, search.gains)
            if math.isfinite(roll.cost):
                out[i] = roll.controls
        return out

    def _newton_iteration(self, search: LocalSearch, k: int, it: int, coords: newton.Coordinates, t0: float) -> dict:
        """One trust-region iteration of ``search`` (updated in place); returns its history line."""
        c = self.config
        assert c.tol is not None
        phi = np.array(search.phi)
        if search.differences and search.hessian is None and math.isfinite(search.cost):
            grad, hessian = self._difference_model(phi, search, coords, it)
            search.grad, search.hessian = grad.tolist(), hessian.tolist()
            search.hessian_source, search.hessian_known = "J* differences", [True] * phi.shape[0]
        grad_z = np.array(search.grad) * coords.dphi_dz(phi)
        cert = newton.certificate(phi, grad_z, search.cost, coords)
        design = self.designs(phi[None])[0]
        line: dict[str, Any] = {
            "iteration": it,
            "start": k,
            "design": design.to_dict(),
            "free": phi.tolist(),
            "cost": search.cost,
            "grad": list(search.grad),
            "projected_grad_norm": float(np.linalg.norm(newton.projected_gradient(phi, np.array(search.grad), coords))),
            "certificate": cert,
            "gradient_source": "J* differences" if search.differences else "envelope",
            "active_bounds": self.space.active_bounds(design),
            "radius": search.radius,
            "max_abs_u": float(np.max(np.abs(search.controls))),
            "failed": False,
        }
        if not (np.isfinite(search.cost) and np.all(np.isfinite(grad_z))):
            search.done = True
            search.stop_reason = "solver failure (non-finite J* or gradient at the start)"
            line.update(failed=True, cost=None, grad=None, event="solver failure")
            return self._finish_line(line, search, t0)
        if cert <= c.tol and not search.differences and not search.bounds_verified:
            # a parameter held at a bound is certified by the sign of the envelope gradient, which
            # where the control problem is stiff can be wrong (the double pendulum at m1 = 20:
            # +16878 from one converged solve, -7554 from another with the same J* to 1e-12;
            # re-solved J* falls inwards): re-solved J* one stencil step inwards must not be lower
            search.bounds_verified = True
            inward = self._held_slopes(phi, grad_z, search, coords, it)
            if np.any(inward < -c.tol * abs(search.cost)):
                search.differences = True
                search.hessian = None
                search.radius = newton.RADIUS_INIT
                line["event"] = (
                    "certificate not confirmed: re-solved J* falls inwards from a bound the envelope gradient "
                    "holds; model from differences of re-solved J* from now on"
                )
                return self._finish_line(line, search, t0)
        if cert <= c.tol:
            if c.basin_check and not search.basin_checked and not self._basin_in_sweep:
                # the controller's own starts beside the incumbent: the incumbent converges at
                # once and the starts that cannot beat it are pruned early
                cold = self.solve(phi[None], search.controls[None], it, warm_as_start=True, gradient=False)
                search.solves += 1
                search.basin_checked = True
                if np.isfinite(cold.cost[0]) and cold.cost[0] < search.cost - 1e-9 * abs(search.cost):
                    cold = self.with_gradient(phi[None], cold)
                    line["event"] = f"basin check: a cold solve found J* {cold.cost[0]:.6f}, search goes on"
                    search.adopt(phi, cold, newton.RADIUS_INIT)
                    search.basin_checked = True  # the best of all starts here: checking again repeats it
                    return self._finish_line(line, search, t0)
            search.done = True
            search.stop_reason = "converged"
            line["event"] = "converged"
            return self._finish_line(line, search, t0)
        at_lo, at_hi = newton.active_bounds(phi, grad_z, coords)
        free = ~(at_lo | at_hi)
        if search.hessian is None and search.hessian_source is None and int(free.sum()) == 1:
            # one free parameter: the first model costs no solve, a unit step down the gradient
            # (the trust radius) whose modified secant then gives the curvature exactly for a
            # cubic; differences only if that step fails.  With several, a secant learns one
            # direction per step, and the differences' k solves pay (all-free pendulum 15 vs 39
            # solves, acrobot 115 vs 96 solves but 3.0 vs 8.1 s, measured side by side)
            scale = float(np.max(np.abs(grad_z[free]), initial=0.0))
            search.hessian = (np.eye(phi.shape[0]) * max(scale, 1e-300)).tolist()
            search.hessian_source, search.hessian_known = "scaled identity", free.tolist()
        elif search.hessian is None or not np.all(np.array(search.hessian_known)[free]):
            search.hessian = self._hessian(phi, grad_z, search, coords, it).tolist()
            search.hessian_source, search.hessian_known = "envelope differences", free.tolist()
        line["hessian_source"] = search.hessian_source
        step = newton.trust_region_step(phi, grad_z, np.array(search.hessian), search.radius, coords)
        trial = coords.to_phi(step.z)
        # a step that puts every free parameter on a bound where the model's gradient still
        # pushes outwards is expected to end the search (its certificate is then 0): its trial
        # solve also runs the controller's own starts beside the warm start, and so doubles as
        # the converged design's basin check (the incumbent's start wins unless a lower basin exists)
        model_grad = grad_z + np.array(search.hessian) @ step.s
        ends = bool(free.any()) and c.basin_check
        for i in np.flatnonzero(free):
            ends &= (step.z[i] <= coords.z_lower[i] and model_grad[i] > 0) or (
                step.z[i] >= coords.z_upper[i] and model_grad[i] < 0
            )
        warm = self._policy_warm(trial[None], search)
        sol = self.solve(trial[None], warm, it, warm_as_start=ends)
        search.solves += 1
        cost = float(sol.cost[0])
        finite = bool(np.isfinite(cost) and np.all(np.isfinite(sol.grad)))
        ratio = (search.cost - cost) / step.predicted if finite and step.predicted > 0 else -np.inf
        accepted = finite and cost < search.cost and ratio >= newton.ACCEPT
        size = float(np.max(np.abs(step.s), initial=0.0))
        line.update(trial_free=trial.tolist(), trial_cost=cost if finite else None, ratio=float(ratio))
        line["accepted"] = accepted
        radius = newton.update_radius(search.radius, float(ratio), size)
        if accepted:
            model = (np.array(search.hessian), search.hessian_known)
            old_cost = search.cost
            search.adopt(trial, sol, radius)
            search.basin_checked = ends
            line["event"] = "step accepted" + (" (the trial solve's starts checked the basin)" if ends else "")
            if not search.differences:
                # the next model from this step's change of gradient (quasi-Newton, no solve)
                new_z = coords.to_z(trial)
                new_g = np.array(search.grad) * coords.dphi_dz(trial)
                known = np.array(model[1])
                dz = np.where(known, new_z - coords.to_z(phi), 0.0)
                y = newton.modified_secant(
                    dz, np.where(known, new_g - grad_z, 0.0), old_cost, search.cost, grad_z * known, new_g * known
                )
                search.hessian = newton.sr1_update(model[0], dz, y, known).tolist()
                search.hessian_source, search.hessian_known = "secant", model[1]
        elif search.hessian_source in ("secant", "scaled identity"):
            # the quasi-Newton model failed: a fresh one from differences, at the shrunk radius
            search.radius = radius
            search.hessian = None
            search.hessian_source = "failed"
            line["event"] = "step rejected; fresh model"
            if radius < newton.RADIUS_MIN or size == 0.0:
                search.done = True
                search.stop_reason = (
                    f"stalled (no step lowers J*; trust radius {radius:.3g}, certificate {cert:.3g} > tol {c.tol:g})"
                )
        else:
            search.radius = radius
            search.rejections += 1
            line["event"] = "step rejected"
            if search.rejections >= 2 and not search.differences:
                # the envelope model keeps promising decreases that re-solves do not give
                search.differences = True
                search.hessian = None
                search.radius = newton.RADIUS_INIT
                line["event"] = "step rejected; model from differences of re-solved J* from now on"
            elif radius < newton.RADIUS_MIN or size == 0.0:
                search.done = True
                search.stop_reason = (
                    f"stalled (no step lowers J*; trust radius {radius:.3g}, certificate {cert:.3g} > tol {c.tol:g})"
                )
        return self._finish_line(line, search, t0)

    def _finish_line(self, line: dict[str, Any], search: LocalSearch, t0: float) -> dict[str, Any]:
        line["control_solves"] = search.solves
        line["wall_time"] = time.perf_counter() - t0
        return line

    def _difference_model(
        self, phi: np.ndarray, search: LocalSearch, coords: newton.Coordinates, iteration: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """``dJ*/dphi`` and ``d^2 J*/dz^2`` from re-solved J* on a stencil of step ``DIFF_STEP``.

        Central differences inside the box, second-order one-sided ones at a bound (two batched
        warm-started solves, J only); then the mixed terms from one corner point per pair of the
        coordinates that this gradient leaves free (the step holds the others at their bounds;
        their mixed terms are zero in the model).
        """
        k, h = phi.shape[0], newton.DIFF_STEP
        z = coords.to_z(phi)
        zl, zu = coords.z_lower, coords.z_upper
        central = (z - h >= zl) & (z + h <= zu)
        sign = np.where(central | (z + 2 * h <= zu), 1.0, -1.0)
        eye = np.eye(k) * h

        def resolved(dzs: list[np.ndarray]) -> np.ndarray:
            if not dzs:
                return np.zeros(0)
            stencil = np.array([coords.to_phi(z + dz) for dz in dzs])
            search.solves += len(dzs)
            return self.solve(stencil, self._policy_warm(stencil, search), iteration, gradient=False).cost

        j = resolved(
            [sign[i] * eye[i] for i in range(k)] + [-eye[i] if central[i] else 2 * sign[i] * eye[i] for i in range(k)]
        )
        plus, other = j[:k], j[k:]
        j0 = search.cost
        g = np.empty(k)
        hess = np.zeros((k, k))
        for i in range(k):
            if central[i]:
                g[i] = (plus[i] - other[i]) / (2 * h)
                hess[i, i] = (plus[i] - 2 * j0 + other[i]) / h**2
            else:
                g[i] = sign[i] * (-3 * j0 + 4 * plus[i] - other[i]) / (2 * h)
                hess[i, i] = (j0 - 2 * plus[i] + other[i]) / h**2
        at_lo, at_hi = newton.active_bounds(phi, g, coords)
        free = np.flatnonzero(~(at_lo | at_hi))
        pairs = [(a, b) for n, a in enumerate(free) for b in free[n + 1 :]]
        corners = resolved([sign[a] * eye[a] + sign[b] * eye[b] for a, b in pairs])
        for (a, b), jc in zip(pairs, corners):
            hess[a, b] = hess[b, a] = (jc - plus[a] - plus[b] + j0) / (sign[a] * sign[b] * h**2)
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(hess))):
            grad_z = np.array(search.grad) * coords.dphi_dz(phi)
            return np.array(search.grad), np.diag(np.maximum(np.abs(grad_z), 1e-12 * abs(j0)))
        return g / coords.dphi_dz(phi), hess

    def _held_slopes(
        self, phi: np.ndarray, grad_z: np.ndarray, search: LocalSearch, coords: newton.Coordinates, iteration: int
    ) -> np.ndarray:
        """For each parameter that ``grad_z`` holds at a bound: the slope of re-solved J* going
        inwards, ``(J*(z + h inwards) - J*) / h`` (``DIFF_STEP``, one batched warm solve, J only);
        positive where the bound is held.  Empty when none is held."""
        at_lo, at_hi = newton.active_bounds(phi, grad_z, coords)
        held = np.flatnonzero(at_lo | at_hi)
        if held.size == 0:
            return np.zeros(0)
        z, h = coords.to_z(phi), newton.DIFF_STEP
        points = []
        for i in held:
            dz = np.zeros_like(z)
            dz[i] = h if at_lo[i] else -h
            points.append(coords.to_phi(z + dz))
        stencil = np.array(points)
        search.solves += len(points)
        cost = self.solve(stencil, self._policy_warm(stencil, search), iteration, gradient=False).cost
        return (cost - search.cost) / h

    def _hessian(
        self, phi: np.ndarray, grad_z: np.ndarray, search: LocalSearch, coords: newton.Coordinates, iteration: int
    ) -> np.ndarray:
        """``d^2 J*/dz^2`` by forward differences of the envelope gradient of re-solved controls.

        Only the free coordinates' columns (the step holds the others at their bounds); the
        difference goes inwards at an upper bound.
        """
        k = phi.shape[0]
        z = coords.to_z(phi)
        at_lo, at_hi = newton.active_bounds(phi, grad_z, coords)
        h = np.zeros((k, k))
        for i in np.flatnonzero(~(at_lo | at_hi)):
            step = newton.FD_STEP if z[i] + newton.FD_STEP <= coords.z_upper[i] else -newton.FD_STEP
            zi = z.copy()
            zi[i] += step
            phi_i = coords.to_phi(zi)
            sol = self._warm_solve(phi_i, search, iteration)
            search.solves += 1
            h[:, i] = (sol.grad[0] * coords.dphi_dz(phi_i) - grad_z) / step
        if not np.all(np.isfinite(h)):
            # a failed neighbouring solve: fall back to a gradient step of about one scaled unit
            return np.diag(np.maximum(np.abs(grad_z), 1e-12 * abs(search.cost)))
        return 0.5 * (h + h.T)

    def _result_newton(
        self,
        history: list[dict[str, Any]],
        searches: list[LocalSearch],
        screen: dict[str, Any] | None,
        wall: float,
        coords: newton.Coordinates,
        sweep: dict[str, Any] | None = None,
    ) -> CodesignResult:
        per_start = []
        for k, search in enumerate(searches):
            rows = [h for h in history if h["start"] == k]
            phi = np.array(search.phi)
            design = self.designs(phi[None])[0]
            grad_z = np.array(search.grad) * coords.dphi_dz(phi)
            at_lo, at_hi = newton.active_bounds(phi, grad_z, coords)
            per_start.append(
                {
                    "start": k,
                    "initial_design": rows[0]["design"] if rows else design.to_dict(),
                    "initial_cost": rows[0]["cost"] if rows else search.cost,
                    "final_design": design.to_dict(),
                    "final_cost": search.cost if math.isfinite(search.cost) else None,
                    "best_iteration": rows[-1]["iteration"] if rows else 0,
                    "best_cost": search.cost if math.isfinite(search.cost) else None,
                    "best_design": design.to_dict(),
                    "active_bounds": self.space.active_bounds(design),
                    "constraint_residual": self.space.max_violation(design),
                    "iterations": rows[-1]["iteration"] if rows else 0,
                    "stop_reason": search.stop_reason,
                    "certificate": {
                        "relative_projected_gradient": newton.certificate(phi, grad_z, search.cost, coords),
                        "gradient_source": "J* differences" if search.differences else "envelope",
                        "tol": self.config.tol,
                        "free": list(self.space.free_names),
                        "final_free": search.phi,
                        "gradient": list(search.grad),
                        "projected_gradient_scaled": newton.projected_gradient(phi, grad_z, coords).tolist(),
                        "scaling": ["log" if v else "linear" for v in coords.log],
                        "held_at_lower": [n for n, a in zip(self.space.free_names, at_lo) if a],
                        "held_at_upper": [n for n, a in zip(self.space.free_names, at_hi) if a],
                    },
                    "control_solves": search.solves,
                }
            )
        finals = np.array([np.inf if p["final_cost"] is None else p["final_cost"] for p in per_start])
        best = int(np.argmin(finals))
        search = searches[best]
        phi = np.array(search.phi)
        states = gradients.rollout_states(self.twin, search.controls[None], self.space.numpy_design(phi[None]))[0]
        solves = sum(x.solves for x in searches) + (len(screen["cost"]) if screen is not None else 0)
        rounds = [] if sweep is None else sweep["rounds"]
        solves += sum(r["control_solves"] - (1 if r["restarted"] else 0) for r in rounds)
        result = CodesignResult(
            config=self.config,
            env_id=self.env_id,
            starts=per_start,
            best_start=best,
            stop_reason=search.stop_reason or "",
            wall_time=wall,
            history=history,
            final_controls=search.controls,
            final_states=states,
            space=self.space,
            control_solves=solves,
        )
        if rounds:
            assert sweep is not None
            found = min(rounds, key=lambda r: np.inf if r["best_cost"] is None else r["best_cost"])
            result.sweep = {
                "points_per_axis": self.config.sweep_points,
                "box_vertices": sum(r["box_vertices"] for r in rounds),
                "restarts_from_vertex": sum(r["from_vertex"] and r["restarted"] for r in rounds),
                "rounds": len(rounds),
                "designs_tried": sum(r["designs_tried"] for r in rounds),
                "restarts": sweep["restarts"],
                "best_cost": found["best_cost"],
                "best_design": found["best_design"],
                "control_solves": sum(r["control_solves"] for r in rounds),
                "solve_time": sum(r["solve_time"] for r in rounds),
                "history": rounds,
            }
            if rounds[-1]["better"] and not rounds[-1]["restarted"]:
                result.warnings.append(
                    f"the axis sweep found J* {rounds[-1]['best_cost']:.6f} < the result's {search.cost:.6f} "
                    f"after {sweep['restarts']} restarts (the cap {SWEEP_RESTARTS}); try --method global"
                )
        if screen is not None:
            cost = np.array([np.inf if v is None else v for v in screen["cost"]])
            i = int(np.argmin(cost))
            gap = float(search.cost - cost[i])
            result.screen = {
                "designs": len(cost),
                "best_cost": float(cost[i]),
                "best_design": self.designs(np.array(screen["free"][i : i + 1]))[0].to_dict(),
                "better_than_result": bool(gap > 1e-6 * abs(cost[i])),
                "solve_time": screen["solve_time"],
            }
            if result.screen["better_than_result"]:
                result.warnings.append(
                    f"a screened design has J* {cost[i]:.6f} < the result's {search.cost:.6f}: another basin "
                    f"is better; try --method global"
                )
        return result

    def _result(self, history: list[dict[str, Any]], stop_reason: str, wall: float, last: Solve) -> CodesignResult:
        n = self.phi0.shape[0]
        per_start = []
        for k in range(n):
            rows = [h for h in history if h["start"] == k]
            valid = [h for h in rows if h["cost"] is not None]
            best = min(valid, key=lambda h: h["cost"]) if valid else rows[-1]
            final = rows[-1]
            final_design = type(self.initial_design)(**final["design"])
            per_start.append(
                {
                    "start": k,
                    "initial_design": rows[0]["design"],
                    "initial_cost": rows[0]["cost"],
                    "final_design": final["design"],
                    "final_cost": final["cost"],
                    "best_iteration": best["iteration"],
                    "best_cost": best["cost"],
                    "best_design": best["design"],
                    "active_bounds": self.space.active_bounds(final_design),
                    "constraint_residual": self.space.max_violation(final_design),
                    "iterations": final["iteration"],
                }
            )
        finals = np.array([p["final_cost"] if p["final_cost"] is not None else np.inf for p in per_start])
        best_start = int(np.argmin(finals))
        return CodesignResult(
            config=self.config,
            env_id=self.env_id,
            starts=per_start,
            best_start=best_start,
            stop_reason=stop_reason,
            wall_time=wall,
            history=history,
            final_controls=last.controls[best_start],
            final_states=last.states[best_start],
            space=self.space,
        )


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


def codesign(config: CodesignConfig | None = None, out: str | Path | None = None, **options: Any) -> CodesignResult:
    """Run a co-design from a config (or keyword options); see :class:`CodesignConfig`."""
    if config is None:
        config = CodesignConfig(**options)
    elif options:
        config = dataclasses.replace(config, **options)
    return CoDesign(config).run(out, progress=False)


# ---------------------------------------------------------------------------------------------
# Global check
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# Run directory
# ---------------------------------------------------------------------------------------------
class RunStore:
    """Files of a run directory; every write is atomic or append-and-flush."""

    def __init__(self, path: Path) -> None:
        self.path = path

    LOCK = LOCK

    @staticmethod
    def prepare(path: Path, force: bool) -> None:
        """Refuse an existing non-empty directory unless ``force`` (then clear a co-design run only,
        and not one that a running process holds)."""

        def not_in_use(p: Path) -> None:
            with RunStore(p).locked():  # refuses a directory that a running process holds
                pass

        prepare_dir(path, "codesign", force, before_clear=not_in_use, resumable=True)

    def locked(self) -> contextlib.AbstractContextManager[None]:
        """Hold an exclusive advisory lock on the run directory (released when the process dies)."""
        return locked(self.path, "run directory")

    def write_json(self, name: str, data: Any) -> None:
        write_atomic(self.path / name, strict_dumps(data, indent=2))

    def write_config(self, cd: CoDesign) -> None:
        self.write_json(
            "config.json",
            {
                "config": cd.config.to_dict(),
                "env_id": cd.env_id,
                "system": cd.base.system.to_dict(),
                "initial_design": cd.initial_design.to_dict(),
                "design_space": cd.space.to_dict(),
                "versions": package_versions(),
                "argv": sys.argv,
            },
        )

    def read_config(self) -> CodesignConfig:
        path = self.path / "config.json"
        if not path.exists():
            raise ValueError(f"{self.path} is not a co-design run directory (no config.json)")
        try:
            data = json.loads(path.read_text())
            return CodesignConfig.from_dict(data["config"])
        except (json.JSONDecodeError, KeyError, TypeError, RecursionError) as exc:
            raise ValueError(f"{path} is malformed: {exc}") from None

    def append_history(self, lines: list[dict[str, Any]]) -> None:
        with open(self.path / "history.jsonl", "a") as f:
            for line in lines:
                f.write(strict_dumps(line) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def read_history(self) -> list[dict[str, Any]]:
        path = self.path / "history.jsonl"
        if not path.exists():
            return []
        rows = []
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                break  # a line torn by a kill: everything after it is redone
        return rows

    def restore_history(self, checkpoint: Checkpoint | None) -> list[dict[str, Any]]:
        """Rewrite ``history.jsonl`` to the finished iterations the checkpoint covers, from the
        checkpoint's own copy: a torn, edited or deleted history file cannot leak into the result."""
        rows = [] if checkpoint is None else checkpoint.history
        write_atomic(self.path / "history.jsonl", "".join(strict_dumps(r) + "\n" for r in rows))
        return rows

    def save_checkpoint(self, checkpoint: Checkpoint) -> None:
        # serialized in memory first (a few kB to MB), so that a failed write is one OSError
        # of write_atomic (no torch traceback, no temporary file left)
        buffer = io.BytesIO()
        torch.save(checkpoint.to_state(), buffer)
        write_atomic(self.path / "checkpoint.pt", buffer.getvalue())

    def load_checkpoint(self) -> Checkpoint | None:
        """The run's checkpoint, ``None`` if it was interrupted before the first design update.

        Loaded with ``weights_only=True``: only tensors and plain values, never code. Anything
        else (a crafted pickle, a torn or foreign file) is a one-line ``ValueError``."""
        path = self.path / "checkpoint.pt"
        if not path.exists():
            return None
        try:
            with warnings.catch_warnings():  # torch's warnings about foreign pickles: the error says it
                warnings.simplefilter("ignore")
                state = torch.load(path, weights_only=True)
        except Exception as exc:  # noqa: BLE001 - any reason the bytes are not our checkpoint
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            if "Weights only load failed" in reason:
                reason = "it holds objects other than tensors and plain values, and is not loaded"
            raise ValueError(f"{path} is not a readable co-design checkpoint ({reason[:200]})") from None
        return Checkpoint.from_state(state, path)

    def write_result(self, result: CodesignResult) -> None:
        self.write_json("result.json", result.to_dict())


CHECKPOINT_FORMAT = 1


@dataclass
class Checkpoint:
    """The state of a run after a design update: everything that resuming needs.

    Saved with ``torch.save`` as tensors and plain values only (``to_state``), so that
    ``torch.load(weights_only=True)`` reads it and no file can make the loader run code."""

    next_iteration: int
    """The iteration to run next (all before it are finished and in ``history``)."""
    phi: torch.Tensor
    """Free design parameters ``(N, k)`` after the last update."""
    optimizer: dict[str, Any]
    """``state_dict()`` of the design optimizer."""
    warm: np.ndarray | None
    """Controls ``(N, H, nu)`` that warm-start the next solve."""
    failures: int
    """Consecutive failed iterations so far (three stop the run)."""
    config: dict[str, Any]
    """The resolved :class:`CodesignConfig` the run was started with: resuming compares it with
    ``config.json`` and refuses a changed one."""
    history: list[dict[str, Any]]
    """The history lines of the finished iterations (rebuilds ``history.jsonl``)."""
    search: dict[str, Any] | None = None
    """``newton``/``global`` runs: the searches' states (:meth:`LocalSearch.to_state`), the
    screen and the wall time so far (plain values, saved as JSON); ``None`` for ``paper``."""

    def to_state(self) -> dict[str, Any]:
        return {
            "search": None if self.search is None else json.dumps(self.search, default=json_default),
            "format": CHECKPOINT_FORMAT,
            "next_iteration": self.next_iteration,
            "phi": self.phi,
            "optimizer": self.optimizer,
            "warm": None if self.warm is None else torch.from_numpy(np.array(self.warm, dtype=np.float64)),
            "failures": self.failures,
            "config": json.dumps(self.config, default=json_default),
            "history": json.dumps(self.history, default=json_default),
        }

    @classmethod
    def from_state(cls, state: Any, path: Path) -> Checkpoint:
        def bad(what: str) -> ValueError:
            return ValueError(f"{path} is not a co-design checkpoint of this version ({what}); start a new run")

        if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
            found = state.get("format") if isinstance(state, dict) else type(state).__name__
            raise bad(f"format {found!r}, expected {CHECKPOINT_FORMAT}")
        types = {
            "next_iteration": int,
            "phi": torch.Tensor,
            "optimizer": dict,
            "failures": int,
            "config": str,
            "history": str,
        }
        for key, kind in types.items():
            if not isinstance(state.get(key), kind):
                raise bad(f"{key!r} is {type(state.get(key)).__name__}, expected {kind.__name__}")
        warm = state.get("warm")
        if warm is not None and not isinstance(warm, torch.Tensor):
            raise bad(f"'warm' is {type(warm).__name__}, expected a tensor")
        search = state.get("search")
        if search is not None and not isinstance(search, str):
            raise bad(f"'search' is {type(search).__name__}, expected a JSON string")
        try:
            config, history = json.loads(state["config"]), json.loads(state["history"])
            search = None if search is None else json.loads(search)
        except json.JSONDecodeError as exc:
            raise bad(f"config/history/search is not JSON: {exc.msg}") from None
        return cls(
            next_iteration=state["next_iteration"],
            phi=state["phi"],
            optimizer=state["optimizer"],
            warm=None if warm is None else warm.numpy(),
            failures=state["failures"],
            config=config,
            history=history,
            search=search,
        )

    def check_config(self, config: CodesignConfig, run_dir: Path) -> None:
        """``ValueError`` naming every field in which ``config`` (from ``config.json``) differs from
        the one this checkpoint was written with: resuming must continue the same run."""
        now = json.loads(json.dumps(config.to_dict(), default=json_default))
        newer = sorted(set(now) - set(self.config))
        if newer:
            # not an edit of config.json: the options did not exist when the run started
            raise ValueError(
                f"{run_dir} was started by an older version of pendular-codesign, without the "
                f"option(s) {', '.join(newer)}: its checkpoint cannot continue under this version; "
                "start a new run with --out"
            )
        changed = [
            f"{k} ({self.config.get(k)!r} -> {now.get(k)!r})"
            for k in sorted(set(now) | set(self.config))
            if now.get(k) != self.config.get(k)
        ]
        if changed:
            raise ValueError(
                f"{run_dir / 'config.json'} was changed since the run started: {', '.join(changed)}; "
                "restore it to resume, or start a new run with --out"
            )


def _tensorboard_writer(logdir: str | Path) -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # torch's writer needs the tensorboard package
        raise ValueError('TensorBoard logging needs the tensorboard package: pip install -e ".[tensorboard]"') from None
    return SummaryWriter(str(logdir))


def _log_iteration(writer: Any, lines: list[dict[str, Any]]) -> None:
    """One co-design iteration's J*, projected gradient norm and design, per start."""
    for line in lines:
        suffix = "" if line["start"] == 0 else f"/start{line['start']}"
        step = line["iteration"]
        if line["cost"] is not None:
            writer.add_scalar("codesign/J" + suffix, line["cost"], step)
        writer.add_scalar("codesign/grad_norm" + suffix, line["projected_grad_norm"], step)
        for name, value in line["design"].items():
            writer.add_scalar(f"codesign/design/{name}" + suffix, float(value), step)
    writer.flush()


def resume(
    out: str | Path, progress: bool = True, tensorboard: str | Path | None = None
) -> tuple[CoDesign, CodesignResult]:
    """Continue an interrupted run in ``out`` (same result as an uninterrupted run).

    Refuses (``ValueError``) a run whose ``config.json`` changed since its checkpoint was written,
    and a checkpoint that is not one of this version's, before anything is written."""
    store = RunStore(Path(out))
    cd = CoDesign(store.read_config())
    ckpt = store.load_checkpoint()
    if ckpt is not None:
        ckpt.check_config(cd.config, store.path)
        cd.check_checkpoint(ckpt, store.path)
    if progress:
        print(f"resuming {out} at iteration {0 if ckpt is None else ckpt.next_iteration}", file=sys.stderr)
    return cd, cd.run(out, resume=True, progress=progress, tensorboard=tensorboard)


def package_versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in ("pendular-codesign", "torch", "numpy", "gymnasium", "stable-baselines3", "matplotlib"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def _progress(total: int, initial: int, enabled: bool, label: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=f"co-design {label}", unit="it", dynamic_ncols=True)


def format_number(value: Any, spec: str) -> str:
    """``value`` formatted with ``spec``, or ``none`` where it is not a finite number."""
    return format(value, spec) if finite_number(value) else "none"


def _postfix_newton(line: dict[str, Any]) -> str:
    d = " ".join(f"{k}={v:.4g}" for k, v in line["design"].items())
    active = ",".join(line["active_bounds"]) or "none"
    return (
        f"J*={format_number(line['cost'], '.6f')} {d} kkt={format_number(line['certificate'], '.2e')} "
        f"active={active} solves={line['control_solves']} {line.get('event', '')}"
    )


def _postfix_sweep(record: dict[str, Any], restarts: int) -> str:
    best = format_number(record["best_cost"], ".6f")
    outcome = (
        "restart from it"
        if record["restarted"]
        else "better, restart cap reached"
        if record["better"]
        else "none better"
    )
    return (
        f"sweep {record['round']}: J*={format_number(record['cost'], '.6f')}, {record['designs_tried']} designs, "
        f"best {best}: "
        f"{outcome} (restarts {restarts})"
    )


def _postfix(line: dict[str, Any]) -> str:
    d = " ".join(f"{k}={v:.4g}" for k, v in line["design"].items())
    return f"J={format_number(line['cost'], '.2f')} {d} solver={line['solver_iterations']}it"


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------
def write_figures(cd: CoDesign, result: CodesignResult, out: str | Path, gif: bool = True) -> list[Path]:
    """Cost and design curves, initial/final poses, global check and a GIF of the final design."""
    from . import plots

    out = Path(out)
    robot = cd.base.robot
    label = f"{robot.name}, {cd.config.controller}, {cd.config.constraint} constraint"
    units = plots.design_units(robot.design_cls)
    paths = [
        plots.plot_cost(result.history, out / "cost.png", f"co-design cost ({label})"),
        plots.plot_design(
            result.history, out / "design.png", f"design ({label})", start=result.best_start, units=units
        ),
    ]
    design_cls = robot.design_cls
    init_design = design_cls(**result.starts[0]["initial_design"])
    final_design = design_cls(**result.final_design)
    first = [h for h in result.history if h["start"] == 0 and h["iteration"] == 0][0]
    init = _plan(cd, first)
    end = cd.base.system.horizon * cd.base.dt
    poses = [
        plots.PosePanel("start pose", cd.base.system.start, init_design, time=0.0, cost=0.0),
        plots.PosePanel(
            "initial design, final pose",
            init.states[0][-1],
            init_design,
            end,
            init.controls[0][-1],
            result.initial_cost,
        ),
        plots.PosePanel(
            "co-designed, final pose",
            result.final_states[-1],
            final_design,
            end,
            result.final_controls[-1],
            result.final_cost,
        ),
    ]
    paths.append(plots.plot_poses(robot, poses, cd.base.system.target, out / "poses.png", label))
    if result.global_check is not None:
        paths.append(
            plots.plot_global(result.global_check, result.history, cd.space.free_names, out / "global.png", units)
        )
    if gif:
        try:
            from pendular_envs.rendering import save_gif

            env = make_env(cd.env_id, cd.config.env_kwargs, render_mode="rgb_array")
            env.reset(options={"design": result.final_design})
            frames = [np.asarray(env.render())]
            for u in result.final_controls:
                env.step(u)
                frames.append(np.asarray(env.render()))
            env.close()
            paths.append(save_gif(frames, out / "final.gif", fps=env.metadata["render_fps"]))
        except ImportError as exc:  # rendering is optional (pygame)
            print(f"skipping the GIF: {exc}", file=sys.stderr)
    return paths


def _plan(cd: CoDesign, first: dict[str, Any]) -> Solve:
    """The initial design's solution (recomputed from the saved first solve)."""
    return cd.solve(np.array([first["free"]]), None, 0)
