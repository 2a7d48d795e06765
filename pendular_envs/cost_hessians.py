"""Constant cost Hessians read from the traced costs (the structure of a quadratic cost).

:func:`constant_cost_hessians`: when the traced stage and final costs are polynomials of degree
at most 2 in the state and control (the paper's), their constant Hessians by second-order
forward-mode AD over the tape's nodes; :func:`bounded_cost_hessians` does the same for such a
cost plus the state bounds' penalty (a constant part and a diagonal that depends on which
components are past their bounds).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .ir import Const
from .physics import bound_penalty_curvature
from .tape import DESIGN, STATE, Symbol, Tape, TraceError


def constant_cost_hessians(system: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """The Hessians of ``l(x, u)`` (``(nx+nu, nx+nu)``, order ``x`` then ``u``) and of
    ``l_f(x)`` (``(nx, nx)``) when they are constant, else ``None``.

    Constant means structurally: the traced costs are polynomials of degree at most 2 in
    the state and control (``+``, ``-``, ``*``, division by constants; no ``sin``/``cos``
    of them, no design).  Their Hessians are then obtained by second-order forward-mode
    AD over the trace (each value carries its gradient and Hessian through the chain
    rule), evaluated at the origin.  ``None`` also for a system that cannot be traced.
    """
    try:
        nx, nu = system.robot.nx, system.robot.nu
        tape = Tape()
        x = tuple(tape.input(f"x{i}", STATE) for i in range(nx))
        u = tuple(tape.input(f"u{j}", STATE) for j in range(nu))
        stage = system.stage_cost(x, u)
        final = system.final_cost(x)
    except (TraceError, TypeError, AttributeError, ValueError):
        return None
    n = nx + nu
    values: dict[str, tuple[float, np.ndarray, np.ndarray, float]] = {}  # value, gradient, Hessian, degree
    for k, var in enumerate((*x, *u)):
        values[var.name] = (0.0, np.eye(n)[k], np.zeros((n, n)), 1.0)
    zero_g, zero_h = np.zeros(n), np.zeros((n, n))

    def get(arg: Any) -> tuple[float, np.ndarray, np.ndarray, float]:
        if isinstance(arg, Const):
            return (float(arg.value), zero_g, zero_h, 0.0)
        return values[arg.name]

    for ln in tape.needed([stage, final]):
        if ln.level == DESIGN:
            return None  # the cost depends on the design
        a = get(ln.args[0])
        b = get(ln.args[1]) if len(ln.args) > 1 else a
        (va, ga, ha, da), (vb, gb, hb, db) = a, b
        if ln.op == "+":
            out = (va + vb, ga + gb, ha + hb, max(da, db))
        elif ln.op == "-":
            out = (va - vb, ga - gb, ha - hb, max(da, db))
        elif ln.op == "*":
            cross = np.outer(ga, gb)
            out = (va * vb, ga * vb + va * gb, ha * vb + va * hb + cross + cross.T, da + db)
        elif ln.op == "/":
            v = va / vb
            g = (ga - v * gb) / vb
            cross = np.outer(gb, g)
            out = (v, g, (ha - v * hb - cross - cross.T) / vb, da if db == 0 else math.inf)
        elif ln.op == "neg":
            out = (-va, -ga, -ha, da)
        else:  # sin, cos, ramp of the state or control: not a polynomial
            return None
        values[ln.name] = out
    hessians = []
    for var, size in ((stage, n), (final, nx)):
        if not isinstance(var, Symbol):
            hessians.append(np.zeros((size, size)))
            continue
        _, _, h, degree = values[var.name]
        if degree > 2:
            return None
        hessians.append(h[:size, :size].copy())
    return hessians[0], hessians[1]


@dataclass(frozen=True)
class BoundedCostHessians:
    """The cost Hessians of a system whose cost is a quadratic (constant Hessians) plus its
    state bounds' penalty (:attr:`~pendular_envs.systems.System.state_bounds`): the constant
    part, plus at each state the penalty's diagonal (:meth:`diagonal`), separable, so no
    cross terms."""

    lzz: np.ndarray
    """The quadratic part's stage-cost Hessian ``(nx+nu, nx+nu)``, order ``x`` then ``u``."""
    lfxx: np.ndarray
    """The quadratic part's final-cost Hessian ``(nx, nx)``."""
    bounds: tuple[tuple[int, float, float], ...]
    """The penalty's own bounds, ``(index, low, high)``: the margin inside the state bounds."""
    weight: float
    """The penalty's weight (:attr:`~pendular_envs.systems.System.bound_weight`)."""

    def diagonal(self, states: np.ndarray) -> np.ndarray:
        """The penalty's Hessian diagonal ``(..., nx)`` at ``states (..., nx)``, the same for
        the stage and the final cost (:func:`~pendular_envs.physics.bound_penalty_curvature`)."""
        return bound_penalty_curvature(states, self.bounds, self.weight)


def bounded_cost_hessians(system: Any) -> BoundedCostHessians | None:
    """The Hessians of a :class:`~pendular_envs.systems.System` with state bounds whose cost
    without their penalty has constant Hessians (:func:`constant_cost_hessians`), else ``None``
    (no bounds, another cost, or a subclass with costs of its own)."""
    from .systems import System

    cls = type(system)
    if not (isinstance(system, System) and system.state_bounds):
        return None
    if cls.stage_cost is not System.stage_cost or cls.final_cost is not System.final_cost:
        return None  # not known to be ``cost + bound_penalty``
    hessians = constant_cost_hessians(dataclasses.replace(system, state_bounds=()))
    if hessians is None:
        return None
    return BoundedCostHessians(hessians[0], hessians[1], system.penalty_bounds, system.bound_weight)
