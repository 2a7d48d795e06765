"""The co-design run's configuration (:class:`CodesignConfig`, saved as ``config.json``), its
defaults and the bounds on the options that multiply a run's memory."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch

import pendular_envs

from .. import objectives
from ..configargs import check_field_types
from ..constraints import check_preset
from .environment import CONTROLLERS, robot_of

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
#: iLQR iterations between the sweep's race checks (:meth:`train.codesign.axis_sweep.AxisSweep.race`)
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
class RunOptions:
    """The options of every co-design method: the robot, the planner, the design space, the starts."""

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


@dataclass
class PaperOptions:
    """The options of method ``paper`` only (the design optimizer of Algorithm 3)."""

    methods: ClassVar[tuple[str, ...]] = ("paper",)

    lr: float | None = None
    """``paper`` only: learning rate of the design optimizer. Default per robot (``codesign.lr``:
    pendulum 0.03, acrobot 0.01)."""
    optimizer: str = "Adam"
    """``paper`` only: any ``torch.optim`` optimizer class name."""
    optimizer_kwargs: dict[str, Any] = field(default_factory=dict)
    """``paper`` only: extra keyword arguments of the optimizer."""
    grad_tol: float = 1e-6
    """``paper`` only: projected-gradient threshold of the early stop."""


@dataclass
class LocalSearchOptions:
    """The options of methods ``newton`` and ``global`` only (the screen, the basin check, the axis sweep)."""

    methods: ClassVar[tuple[str, ...]] = ("newton", "global")

    screen: int | None = field(default=None, metadata={"off": 0})
    """Designs of a space-filling (shifted Halton) set over the free box whose ``J*`` is solved in
    one batched cold call. ``global``: the extra starts are the best of them (default 32);
    ``newton``: a check that warns when one of them beats the result (default 0: off)."""
    basin_check: bool = True
    """``newton``/``global``: at a converged design, solve the control problem again cold (the
    controller's multi-start); a lower ``J*`` (another control basin) is adopted and the search
    goes on from it (with ``sweep_points`` and one start: as a row of the sweep's batch)."""
    sweep_points: int | None = field(default=None, metadata={"off": 0})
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


#: the option groups of single methods: an option of one of them given to another method is refused
METHOD_OPTIONS: tuple[type, ...] = (PaperOptions, LocalSearchOptions)


@dataclass
class CodesignConfig(LocalSearchOptions, PaperOptions, RunOptions):
    """Everything that defines a co-design run (saved as ``config.json``): the options of every
    method (:class:`RunOptions`) and those of single methods (:data:`METHOD_OPTIONS`), flat, as
    the flags and ``config.json`` spell them."""

    def resolved(self) -> CodesignConfig:
        """Fill per-robot defaults; validate everything (``ValueError`` naming the option)."""
        check_field_types(CodesignConfig, {f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        c = dataclasses.replace(self)
        env_id = pendular_envs.resolve_env_id(c.env)
        robot = robot_of(env_id, c.env_kwargs)
        objectives.resolve(c, robot)  # the objective and its kwargs; its default method
        if c.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {list(CONTROLLERS)}, got {c.controller!r}")
        if c.method is None:
            paper_only = c.lr is not None or c.optimizer != "Adam" or bool(c.optimizer_kwargs)
            c.method = "paper" if paper_only or c.controller == "mppi" else "newton"
        if c.method not in METHODS:
            raise ValueError(f"method must be one of {list(METHODS)}, got {c.method!r}")
        check_method_options(c)
        if c.method != "paper":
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


def check_method_options(c: CodesignConfig) -> None:
    """``ValueError`` naming the first option of :data:`METHOD_OPTIONS` that ``c`` gives (a value
    other than its default, or than its ``off`` value) although ``c.method`` does not read it."""
    for group in METHOD_OPTIONS:
        methods: tuple[str, ...] = group.methods  # type: ignore[attr-defined]
        if c.method in methods:
            continue
        for f in dataclasses.fields(group):
            value = getattr(c, f.name)
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            if value == default or ("off" in f.metadata and value == f.metadata["off"]):
                continue
            names = " and ".join(repr(m) for m in methods)
            raise ValueError(
                f"{f.name} applies to method{'s' if len(methods) > 1 else ''} {names} only, "
                f"got {f.name}={value!r} with method {c.method!r}"
            )
