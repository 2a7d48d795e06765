"""The iLQR's closed-loop rollout on Python floats: one generated loop per system.

A float rollout of the iLQR's forward pass evaluates, for ``t < H``::

    u_tj = clip(ff_tj + sum_i K_tji (x_ti - xbar_ti))      (terms added in i order)
    x_{t+1}, l_t = step_cost(x_t, u_t)

and returns ``J = sum_t l_t + l_f(x_H)`` with the visited states and controls.  Calling
the traced ``step_cost`` once per step costs a Python call and tuple packing per step;
:func:`rollout_source` instead writes the whole loop around the system's traced step
(:class:`pendular_envs.kernels.StepCode`), compiled once per system through
:meth:`pendular_envs.kernels.Kernels.template`.  :func:`generic_rollout` is the same
loop over a system's generic functions, for systems that cannot be traced; both perform
the same operations in the same order as the NumPy rollouts of :mod:`.ilqr_linesearch`, so all
return the same bits.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pendular_envs.ckernels import pointers
from pendular_envs.kernels import Kernels, StepCode, bind, kernels, reuse_names

from .ilqr_problem import per_row


@dataclass
class Rollouts:
    """Closed-loop rollouts of ``m`` members at ``A`` step sizes each."""

    #: total cost ``(m, A)`` (``inf`` where a rollout diverged)
    costs: np.ndarray
    #: visited states ``(m, A, H+1, nx)`` and applied controls ``(m, A, H, nu)``
    states: np.ndarray
    controls: np.ndarray


#: ``rollout(x, ff, gains, xbar, h, lo, hi) -> (J, states, controls)``, the states and controls
#: flat, step after step (``[x_00, x_01, ..., x_10, ...]``): one flat list of floats becomes an
#: array row 4x faster than a list of tuples
Rollout = Callable[..., tuple[float, list[Any], list[Any]]]


def _tup(names: list[str]) -> str:
    return "(" + ", ".join(names) + ("," if names else "") + ")"


def rollout_source(code: StepCode) -> str:
    """Source of ``closed_loop_rollout(x, ff, gains, xbar, h, lo, hi)`` around one system's traced step.

    ``x``: the start state (a tuple); ``ff[t][j]``: the feedforward controls; ``gains[t][j][i]``:
    the feedback gains ``K_tji``; ``xbar[t][i]``: the nominal states; ``h``: the hoisted design
    tuple; ``lo``/``hi``: ``None`` or per-control bounds.
    """
    nx, nu = code.nx, code.nu
    xs = _tup([f"x{i}" for i in range(nx)])
    us = _tup([f"u{j}" for j in range(nu)])
    # sin/cos bound as defaults: local names in the loop (a global lookup per call cost 6 % of
    # an acrobot rollout, 16 calls per RK4 step)
    lines = ["def closed_loop_rollout(x, ff, gains, xbar, h, lo, hi, sin=sin, cos=cos):", f"    {xs} = x"]
    if code.carried:
        lines.append(f"    {_tup(list(code.carried))} = h")
    lines += ["    states = list(x)", "    controls = []", "    total = 0.0", "    for t in range(len(ff)):"]
    lines.append(f"        {_tup([f'xb{i}' for i in range(nx)])} = xbar[t]")
    lines.append("        k = gains[t]")
    lines.append("        f = ff[t]")
    for j in range(nu):
        lines.append(f"        {_tup([f'k{j}_{i}' for i in range(nx)])} = k[{j}]")
        lines.append(f"        u{j} = f[{j}]")
        lines += [f"        u{j} = u{j} + k{j}_{i} * (x{i} - xb{i})" for i in range(nx)]
        lines.append("        if lo is not None:")
        lines.append(f"            u{j} = min(max(u{j}, lo[{j}]), hi[{j}])")
    step = reuse_names(code.body, (code.stage, *code.next_state), indent="        ")
    lines += step.lines
    lines.append(f"        total += {step.python(code.stage)}")
    lines.append(f"        controls += {us}")
    lines.append(f"        {xs} = {_tup([step.python(e) for e in code.next_state])}")
    lines.append(f"        states += {xs}")
    final = reuse_names(code.final_body, (code.final,))
    lines += final.lines + [f"    total += {final.python(code.final)}", "    return total, states, controls"]
    return "\n".join(lines + [""])


def rollout_c_source(code: StepCode) -> str:
    """C source of the same closed-loop rollout (:func:`rollout_source`, operation for operation:
    the same bits) and of a whole backtracking line search, batched over members and step sizes.

    Arrays are C-contiguous float64, member-major: ``start (m, nx)``, ``ubar (m, H, nu)``,
    ``gains (m, H, nu, nx+1)`` (``[K | k]``), ``xbar (m, H+1, nx)``, ``h (m, len(carried))`` (the
    hoisted design of each member), ``lo``/``hi`` ``(m, nu)`` (each member's box) or ``NULL``.  A rollout diverged where
    Python would raise (a division by zero, ``sin`` of an infinity: the C library's division-by-zero
    and invalid flags) or its cost is not finite.

    * ``rollouts(m, A, H, start, ubar, gains, xbar, h, lo, hi, alphas (m, A), costs (m, A),
      states (m, A, H+1, nx), controls (m, A, H, nu))``: ``costs`` ``inf`` and zero states and
      controls where diverged (as :meth:`.ilqr_linesearch.ForwardPass.rollouts_float`);
    * ``line_search(n, rows (n,) int64, H, start, ubar, gains, xbar, h, lo, hi, A, steps (A,),
      cost (m,), d1 (n,), d2 (n,), accept_ratio, accepted (n,) int8, out_cost (n,),
      out_states (n, H+1, nx), out_controls (n, H, nu))``: for member ``rows[j]`` the first step
      size whose rollout lowers the cost by at least ``accept_ratio`` times the expected reduction
      ``-(alpha d1 + alpha^2 d2 / 2)`` (:meth:`.ilqr_linesearch.ForwardPass.line_search`'s test);
      ``out_cost`` ``inf`` and zero states and controls where none does.
    """
    from pendular_envs.ckernels import PRELUDE, c_expression, c_statements

    nx, nu, nh = code.nx, code.nu, len(code.carried)
    a = nx + 1
    lines = [PRELUDE, f"#define NX {nx}", f"#define NU {nu}", f"#define NH {max(nh, 1)}", ""]
    lines.append(
        "static int rollout_one(int H, const double *start, const double *ubar, const double *gains, "
        "const double *xbar, const double *h, const double *lo, const double *hi, double alpha, "
        "double *states, double *controls, double *cost) {"
    )
    lines += [f"    const double {name} = h[{c}];" for c, name in enumerate(code.carried)]
    lines += [f"    double x{i} = start[{i}];" for i in range(nx)]
    lines += [f"    states[{i}] = x{i};" for i in range(nx)]
    lines += ["    double total = 0.0;", "    feclearexcept(FE_DIVBYZERO | FE_INVALID);"]
    lines += ["    for (int t = 0; t < H; t++) {", f"        const double *k = gains + t * {nu * a};"]
    lines.append(f"        const double *xb = xbar + t * {nx};")
    for j in range(nu):
        # (ubar + alpha k) first, as the Python rollout's NumPy feedforward, then K (x - xbar) term by term
        lines.append(f"        double u{j} = ubar[t * {nu} + {j}] + k[{j * a + nx}] * alpha;")
        lines += [f"        u{j} = u{j} + k[{j * a + i}] * (x{i} - xb[{i}]);" for i in range(nx)]
        # Python's min(max(u, lo), hi): max keeps u unless lo > u, min keeps it unless hi < it
        lines.append(
            f"        if (lo) {{ u{j} = lo[{j}] > u{j} ? lo[{j}] : u{j}; u{j} = hi[{j}] < u{j} ? hi[{j}] : u{j}; }}"
        )
    lines += [f"        {st}" for st in c_statements(code.body)]
    lines.append(f"        total += {c_expression(code.stage)};")
    lines += [f"        controls[t * {nu} + {j}] = u{j};" for j in range(nu)]
    lines += [f"        const double next{i} = {c_expression(e)};" for i, e in enumerate(code.next_state)]
    lines += [f"        x{i} = next{i}; states[(t + 1) * {nx} + {i}] = x{i};" for i in range(nx)]
    lines.append("    }")
    lines += ["    {"] + [f"        {st}" for st in c_statements(code.final_body)]
    lines += [f"        total += {c_expression(code.final)};", "    }", "    *cost = total;"]
    lines += ["    int raised = fetestexcept(FE_DIVBYZERO | FE_INVALID);", "    feclearexcept(FE_ALL_EXCEPT);"]
    lines += ["    return !raised && isfinite(total);", "}", ""]
    lines.append(
        "void rollouts(int m, int A, int H, const double *start, const double *ubar, const double *gains, "
        "const double *xbar, const double *h, const double *lo, const double *hi, const double *alphas, "
        "double *costs, double *states, double *controls) {"
    )
    lines += [
        "    for (int i = 0; i < m; i++) for (int a = 0; a < A; a++) {",
        "        double *c = costs + i * A + a;",
        f"        double *xs = states + ((long)i * A + a) * (H + 1) * {nx};",
        f"        double *us = controls + ((long)i * A + a) * H * {nu};",
        f"        if (!rollout_one(H, start + i * {nx}, ubar + (long)i * H * {nu}, gains + (long)i * H * {nu * a},"
        f" xbar + (long)i * (H + 1) * {nx}, h + i * {nh}, lo ? lo + i * {nu} : NULL, hi ? hi + i * {nu} : NULL,"
        " alphas[i * A + a], xs, us, c)) {",
        "            *c = INFINITY;  /* as the Python rollouts: no trajectory, zeros */",
        f"            memset(xs, 0, sizeof(double) * (H + 1) * {nx}); memset(us, 0, sizeof(double) * H * {nu});",
        "        }",
        "    }",
        "}",
        "",
    ]
    lines.append(
        "void line_search(int n, const long long *rows, int H, const double *start, const double *ubar, "
        "const double *gains, const double *xbar, const double *h, const double *lo, const double *hi, int A, "
        "const double *steps, const double *cost, const double *d1, const double *d2, double accept_ratio, "
        "signed char *accepted, double *out_cost, double *out_states, double *out_controls) {"
    )
    lines += [
        "    for (int j = 0; j < n; j++) {",
        "        const long long i = rows[j];",
        f"        double *xs = out_states + (long)j * (H + 1) * {nx}, *us = out_controls + (long)j * H * {nu};",
        "        accepted[j] = 0;",
        "        for (int a = 0; a < A; a++) {",
        "            const double alpha = steps[a];",
        "            double total;",
        f"            if (!rollout_one(H, start + i * {nx}, ubar + i * H * {nu}, gains + i * H * {nu * a},"
        f" xbar + i * (H + 1) * {nx}, h + i * {nh}, lo ? lo + i * {nu} : NULL, hi ? hi + i * {nu} : NULL, alpha,"
        " xs, us, &total)) continue;",
        "            const double expected = -(alpha * d1[j] + 0.5 * alpha * alpha * d2[j]);",
        "            const double actual = cost[i] - total;",
        "            if (actual > 0 && actual >= accept_ratio * expected) {",
        "                accepted[j] = 1; out_cost[j] = total; break;",
        "            }",
        "        }",
        "        if (!accepted[j]) {",
        "            out_cost[j] = INFINITY;",
        f"            memset(xs, 0, sizeof(double) * (H + 1) * {nx}); memset(us, 0, sizeof(double) * H * {nu});",
        "        }",
        "    }",
        "}",
        "",
    ]
    return "\n".join(lines)


class CompiledRollouts:
    """The C rollouts and line search of one system (:func:`rollout_c_source`), called with NumPy arrays."""

    def __init__(self, lib: Any) -> None:
        import ctypes

        p, i, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
        self._rollouts = lib.rollouts
        self._rollouts.argtypes = [i, i, i] + [p] * 11
        self._rollouts.restype = None
        self._line_search = lib.line_search
        self._line_search.argtypes = [i, p, i] + [p] * 7 + [i, p, p, p, p, d, p, p, p, p]
        self._line_search.restype = None

    def rollouts(
        self,
        start: np.ndarray,
        ubar: np.ndarray,
        gains: np.ndarray,
        xbar: np.ndarray,
        h: np.ndarray,
        limits: tuple[np.ndarray, np.ndarray] | None,
        alphas: np.ndarray,
    ) -> Rollouts:
        """Rollouts of ``m`` members at ``alphas (m, A)`` (arrays as in :func:`rollout_c_source`;
        ``limits``: one box ``(nu,)`` or one per member ``(m, nu)``)."""
        m, n_alpha = alphas.shape
        horizon, nu = ubar.shape[1], ubar.shape[2]
        nx = start.shape[-1]
        costs = np.empty((m, n_alpha))
        states = np.empty((m, n_alpha, horizon + 1, nx))
        controls = np.empty((m, n_alpha, horizon, nu))
        lo, hi = (None, None) if limits is None else per_row(limits, m)
        keep: list[np.ndarray] = []
        arrays = (start, ubar, gains, xbar, h, lo, hi, alphas, costs, states, controls)
        self._rollouts(m, n_alpha, horizon, *pointers(arrays, keep))
        return Rollouts(costs=costs, states=states, controls=controls)

    def line_search(
        self,
        rows: np.ndarray,
        start: np.ndarray,
        ubar: np.ndarray,
        gains: np.ndarray,
        xbar: np.ndarray,
        h: np.ndarray,
        limits: tuple[np.ndarray, np.ndarray] | None,
        steps: np.ndarray,
        cost: np.ndarray,
        d1: np.ndarray,
        d2: np.ndarray,
        accept_ratio: float,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(accepted, cost, states, controls)`` of the line search of members ``rows``
        (``limits``: one box ``(nu,)`` or one per member of ``start``, ``(m, nu)``)."""
        n = rows.size
        horizon, nu = ubar.shape[1], ubar.shape[2]
        nx = start.shape[-1]
        accepted = np.empty(n, dtype=np.int8)
        out = (np.empty(n), np.empty((n, horizon + 1, nx)), np.empty((n, horizon, nu)))
        lo, hi = (None, None) if limits is None else per_row(limits, start.shape[0])
        keep: list[np.ndarray] = []
        (p_rows,) = pointers((rows.astype(np.int64, copy=False),), keep)
        inputs = pointers((start, ubar, gains, xbar, h, lo, hi), keep)
        (p_steps, *tail) = pointers((steps, cost, d1, d2), keep)
        outputs = pointers((accepted, *out), keep)
        self._line_search(n, p_rows, horizon, *inputs, steps.size, p_steps, *tail, accept_ratio, *outputs)
        return accepted.astype(bool), *out


def compiled_rollouts(kern: Kernels) -> CompiledRollouts | None:
    """The C rollouts of ``kern``'s system, or ``None`` where compiled kernels are off or failed."""
    lib = kern.library("closed_loop_rollout", rollout_c_source)
    if lib is None:
        return None
    hit = getattr(lib, "_pendular_rollouts", None)
    if hit is None:
        hit = lib._pendular_rollouts = CompiledRollouts(lib)
    return hit


def traced_rollout(kern: Kernels) -> Rollout:
    """The compiled :func:`rollout_source` loop of ``kern``'s system (``"math"`` kernels)."""
    return kern.template("closed_loop_rollout", rollout_source)


def generic_rollout(step_cost, final, x0, ff, k_rows, xb, h, lo, hi) -> tuple[float, list[Any], list[Any]]:  # noqa: ANN001
    """The traced rollout's loop over ``step_cost(x, u, h)`` and ``final(x)`` (any system)."""
    x = x0
    xs = list(x)
    us: list[Any] = []
    total = 0.0
    for t in range(len(ff)):
        u_list = []
        for j in range(len(ff[t])):
            v = ff[t][j]
            for kij, xi, xbi in zip(k_rows[t][j], x, xb[t]):
                v = v + kij * (xi - xbi)
            if lo is not None:
                v = min(max(v, lo[j]), hi[j])
            u_list.append(v)
        u = tuple(u_list)
        x, cost_t = step_cost(x, u, h)
        total += cost_t
        xs.extend(x)
        us.extend(u)
    total += final(x)
    return total, xs, us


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
    clips its initial guess itself).  The iLQR's forward pass with step size 0, on Python floats.
    """
    b = bind(system, kernels(system, "math"), design)
    rollout = traced_rollout(b.kernels) if b.kernels is not None else None
    start = tuple(np.asarray(system.start if x0 is None else x0, dtype=np.float64).tolist())
    args = (start, np.asarray(controls).tolist(), np.asarray(gains).tolist(), np.asarray(states).tolist(), b.h)
    try:
        if rollout is not None:
            total, xs, us = rollout(*args, None, None)
        else:
            total, xs, us = generic_rollout(b.step_cost, b.final, *args, None, None)
    except (OverflowError, ValueError, ZeroDivisionError):
        return PolicyRollout(math.inf, np.full(np.shape(states), np.nan), np.full(np.shape(controls), np.nan))
    # the rollouts return flat lists, step after step
    xs_a = np.asarray(xs, dtype=np.float64).reshape(np.shape(states))
    us_a = np.asarray(us, dtype=np.float64).reshape(np.shape(controls))
    finite = math.isfinite(total) and bool(np.all(np.isfinite(xs_a)))
    return PolicyRollout(float(total) if finite else math.inf, xs_a, us_a)
