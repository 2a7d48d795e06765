"""The iLQR's forward passes and line search: closed-loop rollouts of the nonlinear model.

A forward pass of member ``m`` at step size ``alpha`` applies::

    u_t = clip(u_bar_t + alpha k_t + K_t (x_t - x_bar_t))

on the nonlinear model.  Few rollouts run on Python floats (one generated loop per system,
:mod:`.ilqr_rollout`), many run on NumPy arrays over all members and step sizes at once; both
evaluate the same operations in the same order, so they return the same bits, and batched and
individual solves pick the same step sizes.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pendular_envs import ckernels
from pendular_envs.kernels import Kernels, bind
from pendular_envs.model.rollout_c import CompiledRollouts, Rollouts, compiled_rollouts
from pendular_envs.model.rollouts import Limits, array_rollouts, limit_rows

from .ilqr_problem import Members, member_design, numpy_design
from .ilqr_rollout import traced_rollout
from .ilqr_settings import ILQRSettings

#: ``run(alpha) -> (J, states, controls)`` (flat, step after step), or ``None`` where the
#: rollout diverged
FloatRun = Callable[[float], tuple[float, Any, Any] | None]


@dataclass
class LineSearch:
    """The first acceptable step of each of ``n`` candidate members."""

    #: whether a step size was accepted ``(n,)``
    accepted: np.ndarray
    #: its cost ``(n,)`` (``inf`` where none), states ``(n, H+1, nx)`` and controls ``(n, H, nu)``
    cost: np.ndarray
    states: np.ndarray
    controls: np.ndarray


@dataclass
class ForwardPass:
    """Closed-loop rollouts and the line search of one system under one set of settings."""

    #: the model's system (``nx``, ``nu``, and its generic functions where it cannot be traced)
    system: Any
    #: its traced kernels on Python floats and on NumPy arrays (``None``: not traceable)
    math_kernels: Kernels | None
    numpy_kernels: Kernels | None
    #: the planner's settings (``accept_ratio``, ``float_rollouts_max``)
    settings: ILQRSettings
    #: the compiled rollouts and line search of the system (made on first use, and again when an
    #: optimized library has replaced a quick build, :func:`ckernels.swaps`; ``None``: the Python
    #: ones serve, where compiled kernels are off or the system cannot be traced)
    compiled: CompiledRollouts | None = dataclasses.field(default=None, init=False, repr=False)
    _compiled_swaps: int = dataclasses.field(default=-1, init=False, repr=False)

    def _compiled(self, members: Members) -> tuple[CompiledRollouts, np.ndarray] | None:
        """The compiled rollouts and the members' hoisted designs ``(m, len(carried))`` as floats
        (the float kernels' hoist, as the Python-float rollouts use), or ``None``."""
        if self._compiled_swaps != ckernels.swaps():
            self._compiled_swaps = ckernels.swaps()
            if self.math_kernels is not None:
                self.compiled = compiled_rollouts(self.math_kernels)
        if self.compiled is None or members.x0 is None:
            return None
        rows = []
        for i, row in enumerate(members.index.tolist()):
            key = (row, "c hoisted")
            hit = members.per_row.get(key)
            if hit is None or hit[0] is not self.system:
                b = bind(self.system, self.math_kernels, member_design(members, i))
                hit = members.per_row[key] = (self.system, None if b.kernels is None else [float(v) for v in b.h])
            if hit[1] is None:
                return None  # a design without the traced fields: the generic functions serve
            rows.append(hit[1])
        return self.compiled, np.array(rows, dtype=np.float64).reshape(len(rows), -1)

    def line_search(
        self,
        members: Members,
        cand: np.ndarray,
        states: np.ndarray,
        controls: np.ndarray,
        gains: np.ndarray,
        cost: np.ndarray,
        d1: np.ndarray,
        d2: np.ndarray,
        steps: np.ndarray,
        limits: Limits,
    ) -> LineSearch:
        """First acceptable step size of ``steps`` for each candidate member (``limits``: aligned
        with ``members``, the full batch that ``cand`` indexes)."""
        s = self.settings
        compiled = self._compiled(members)
        if compiled is not None:
            # one C call: each candidate's backtracking, the same rollouts and test as below
            c, h = compiled
            assert members.x0 is not None
            acc, c_cost, c_states, c_controls = c.line_search(
                cand, members.x0, controls, gains, states, h, limits, steps, cost, d1, d2, s.accept_ratio
            )
            return LineSearch(accepted=acc, cost=c_cost, states=c_states, controls=c_controls)
        n = cand.size
        horizon = controls.shape[1]
        nx, nu = states.shape[-1], controls.shape[-1]
        out_cost = np.full(n, np.inf)
        out_states = np.zeros((n, horizon + 1, nx))
        out_controls = np.zeros((n, horizon, nu))
        accepted = np.zeros(n, dtype=bool)
        flat_states, flat_controls = out_states.reshape(n, -1), out_controls.reshape(n, -1)  # views
        sub = members.subset(cand)
        sub_limits = limit_rows(limits, cand)

        def acceptable(j: np.ndarray, alpha: np.ndarray, new_cost: np.ndarray) -> np.ndarray:
            exp_red = -(alpha * d1[j] + 0.5 * alpha * alpha * d2[j])
            actual = cost[cand[j]] - new_cost
            return np.isfinite(new_cost) & (actual > 0) & (actual >= s.accept_ratio * exp_red)

        def backtrack(j: int, alphas: list[float]) -> None:
            # sequential backtracking on floats (the arithmetic of acceptable(), on floats)
            m = cand[j]
            run = self.float_rollout(sub, j, states[m], controls[m], gains[m], sub_limits)
            c0, d1j, d2j = float(cost[m]), float(d1[j]), float(d2[j])
            for alpha in alphas:
                r = run(alpha)
                if r is None:
                    continue
                exp_red = -(alpha * d1j + 0.5 * alpha * alpha * d2j)
                actual = c0 - r[0]
                if actual > 0 and actual >= s.accept_ratio * exp_red:
                    accepted[j] = True
                    out_cost[j], flat_states[j], flat_controls[j] = r
                    return

        # few candidates: backtrack on floats (usually one rollout each); many: the full
        # step for all of them as one NumPy rollout, then all other step sizes at once for
        # those it did not suit (on floats again if they are few)
        pending = np.arange(n)
        step_list = steps.tolist()
        for start, stop in ((0, 1), (1, len(step_list))):
            if pending.size == 0 or start >= stop:
                break
            if pending.size <= s.float_rollouts_max:
                for j in pending.tolist():
                    backtrack(j, step_list[start:])
                break
            stage = steps[start:stop]
            rows_m = cand[pending]
            alphas = np.broadcast_to(stage, (pending.size, stage.size))
            r = self.rollouts(
                sub.subset(pending), states[rows_m], controls[rows_m], gains[rows_m], alphas, limit_rows(limits, rows_m)
            )
            ok = acceptable(pending[:, None], alphas, r.costs)
            has = ok.any(axis=1)
            first = np.argmax(ok, axis=1)
            rows = np.flatnonzero(has)
            done = pending[rows]
            accepted[done] = True
            out_cost[done] = r.costs[rows, first[rows]]
            out_states[done] = r.states[rows, first[rows]]
            out_controls[done] = r.controls[rows, first[rows]]
            pending = pending[~has]
        return LineSearch(accepted=accepted, cost=out_cost, states=out_states, controls=out_controls)

    def rollouts(
        self,
        members: Members,
        xbar: np.ndarray,
        ubar: np.ndarray,
        gains: np.ndarray,
        alphas: np.ndarray,
        limits: Limits,
    ) -> Rollouts:
        """Closed-loop rollouts ``u_t = clip(ubar_t + alpha k_t + K_t (x_t - xbar_t))``.

        ``xbar (m, H+1, nx)``, ``ubar (m, H, nu)``, ``gains (m, H, nu, nx+1)`` ([K | k]),
        ``alphas (m, A)``, ``limits`` aligned with ``members``.  Returns ``costs (m, A)``, ``states (m, A, H+1, nx)``,
        ``controls (m, A, H, nu)``; a diverging rollout has cost ``inf``.
        """
        n, n_alpha = alphas.shape
        compiled = self._compiled(members)
        if compiled is not None:
            assert members.x0 is not None
            return compiled[0].rollouts(members.x0, ubar, gains, xbar, compiled[1], limits, alphas)
        if n * n_alpha <= self.settings.float_rollouts_max:
            return self.rollouts_float(members, xbar, ubar, gains, alphas, limits)
        return self.rollouts_numpy(members, xbar, ubar, gains, alphas, limits)

    def rollouts_float(
        self,
        members: Members,
        xbar: np.ndarray,
        ubar: np.ndarray,
        gains: np.ndarray,
        alphas: np.ndarray,
        limits: Limits,
    ) -> Rollouts:
        """:meth:`rollouts` on Python floats, member by member."""
        n, n_alpha = alphas.shape
        horizon, nu = ubar.shape[1], ubar.shape[2]
        nx = xbar.shape[-1]
        costs = np.full((n, n_alpha), np.inf)
        states = np.zeros((n, n_alpha, horizon + 1, nx))
        controls = np.zeros((n, n_alpha, horizon, nu))
        flat_states, flat_controls = states.reshape(n, n_alpha, -1), controls.reshape(n, n_alpha, -1)  # views
        for i in range(n):
            run = self.float_rollout(members, i, xbar[i], ubar[i], gains[i], limits)
            for a in range(n_alpha):
                r = run(float(alphas[i, a]))
                if r is not None:
                    costs[i, a], flat_states[i, a], flat_controls[i, a] = r
        return Rollouts(costs=costs, states=states, controls=controls)

    def float_rollout(
        self, members: Members, i: int, xbar: np.ndarray, ubar: np.ndarray, gains: np.ndarray, limits: Limits
    ) -> FloatRun:
        """``run(alpha) -> (J, states, controls)`` (states and controls flat, step after step)
        or ``None`` (diverged): member ``i``'s
        closed-loop rollout on Python floats, ``u_t = (u_bar_t + alpha k_t) + sum_i
        K_ti (x_ti - x_bar_ti)`` term by term in the order of the NumPy rollouts, so that
        both give the same bits."""
        nx = xbar.shape[-1]
        key = (int(members.index[i]), "float rollout")
        hit = members.per_row.get(key)
        if hit is None or hit[0] is not self.system:
            b = bind(self.system, self.math_kernels, member_design(members, i))
            # the traced rollout: one straight-line loop; a system (or design) the kernels cannot
            # trace rolls out on NumPy arrays through its generic functions
            rollout = traced_rollout(b.kernels) if b.kernels is not None else None
            hit = members.per_row[key] = (self.system, rollout, b.h)
        _, rollout, h = hit
        if rollout is None:
            return self._array_run(h, members, i, xbar, ubar, gains, limits)
        lo: Any = None
        hi: Any = None
        if limits is not None:
            box = limits if limits[0].ndim == 1 else (limits[0][i], limits[1][i])
            lo, hi = box[0].tolist(), box[1].tolist()
        assert members.x0 is not None, "a rollout needs the members' start states"
        x0 = tuple(members.x0[i].tolist())
        k_rows = gains[..., :nx].tolist()
        xb = xbar.tolist()
        feedforward = gains[..., nx]

        def run(alpha: float) -> tuple[float, list[Any], list[Any]] | None:
            ff = (ubar + feedforward * alpha).tolist()
            try:
                total, xs, us = rollout(x0, ff, k_rows, xb, h, lo, hi)
            except (OverflowError, ValueError, ZeroDivisionError):
                return None
            return (total, xs, us) if math.isfinite(total) else None

        return run

    def _array_run(
        self,
        design: Any,
        members: Members,
        i: int,
        xbar: np.ndarray,
        ubar: np.ndarray,
        gains: np.ndarray,
        limits: Limits,
    ) -> FloatRun:
        """:meth:`float_rollout`'s ``run`` on NumPy arrays (the model's array rollouts, one member),
        for a system or design that the kernels cannot trace: the generic functions' operations."""
        assert members.x0 is not None, "a rollout needs the members' start states"
        args = (members.x0[i : i + 1], ubar[None], gains[None], xbar[None])

        def run(alpha: float) -> tuple[float, Any, Any] | None:
            r = array_rollouts(self.system, None, design, *args, np.array([[alpha]]), limits)
            if not math.isfinite(r.costs[0, 0]):
                return None
            return float(r.costs[0, 0]), r.states[0, 0].reshape(-1), r.controls[0, 0].reshape(-1)

        return run

    def rollouts_numpy(
        self,
        members: Members,
        xbar: np.ndarray,
        ubar: np.ndarray,
        gains: np.ndarray,
        alphas: np.ndarray,
        limits: Limits,
    ) -> Rollouts:
        """:meth:`rollouts` as one NumPy loop over all members and step sizes (the model's
        :func:`pendular_envs.model.rollouts.array_rollouts`)."""
        n = alphas.shape[0]
        assert members.x0 is not None, "a rollout needs the members' start states"
        design = numpy_design(members, (n, 1))
        return array_rollouts(self.system, self.numpy_kernels, design, members.x0, ubar, gains, xbar, alphas, limits)


__all__ = ["FloatRun", "ForwardPass", "LineSearch", "Limits"]
