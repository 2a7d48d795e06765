"""Linearizations of a system along trajectories: one API for the iLQR and the design gradients.

:func:`linearize` returns the Jacobians of the step ``f(x, u; design)`` and the gradients of
the stage and final costs at every time step of every member, in one vectorized call:

* ``method="forward"`` (default): forward-mode AD through the system's traced kernels
  (:mod:`pendular_envs.kernels`), all directions on one leading axis; the design is hoisted
  (derivatives along ``x`` and ``u``) or, with ``with_design=True``, an input too
  (derivatives along ``x``, ``u`` and the design fields, for design gradients);
* ``method="autograd"``: torch reverse mode through the system's generic functions, the
  inputs replicated ``nx`` times so that one backward pass returns every Jacobian row.

Both give the same derivatives to rounding (tests hold them to 1e-12); forward mode is several
times faster at these sizes.  A system that cannot be traced (or a design without the traced
fields) is linearized by autograd whatever ``method`` says.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from pendular_envs.ckernels import PRELUDE, c_expression, c_statements, pointers
from pendular_envs.ir import Assign
from pendular_envs.kernels import DesignValues, Kernels, StepCode, kernels

DTYPE = torch.float64
METHODS = ("forward", "autograd")

#: elements of one forward-mode derivative call's tangent arrays (directions x members x steps)
JVP_BLOCK_ELEMENTS = 40_000

_SEEDS: dict[tuple[int, int], tuple[np.ndarray, ...]] = {}


@dataclass
class Linearization:
    """Derivatives along ``m`` trajectories of ``T`` steps; ``d = nx + nu`` directions (``x``,
    then ``u``), plus the design fields in their declared order with ``with_design``."""

    #: Jacobians of the next state ``(m, T, nx, d)``
    fz: np.ndarray
    #: gradients of the stage cost ``(m, T, d)``
    lz: np.ndarray
    #: gradient of the final cost at the last state ``(m, nx)``
    lf_x: np.ndarray
    #: stage costs ``(m, T)`` and final costs ``(m,)``
    stage: np.ndarray
    final: np.ndarray


def linearize(
    system: Any,
    states: np.ndarray,
    controls: np.ndarray,
    design: Any,
    *,
    with_design: bool = False,
    method: str = "forward",
) -> Linearization:
    """Linearize ``system`` along ``states (m, T+1, nx)`` and ``controls (m, T, nu)``.

    ``design``: an object with the design's fields, each a float or an array of shape ``(m,)``
    (one value per member).  With ``with_design`` the derivatives include the design fields.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    m = controls.shape[0]
    kern = kernels(system, "numpy") if method == "forward" else None
    names = tuple(system.robot.design_cls.names()) if with_design else ()
    if kern is not None and with_design and kern.fields == names:
        return _forward_with_design(kern, states, controls, _design_columns(design, names, m))
    if kern is not None and not with_design:
        h = kern.try_hoist(_as_rows(design, m))
        if h is not None:
            fn = _c_linearize(kern)
            if fn is not None:
                return _forward_c(fn, h, states, controls)
            return _forward(kern, h, states, controls)
    if with_design:
        return _autograd_with_design(system, names, states, controls, _design_columns(design, names, m))
    return _autograd(system, states, controls, _torch_rows(design, m))


def _fields_of(design: Any) -> dict[str, Any] | None:
    """The fields of a design dataclass or of :class:`DesignValues` (``None``: another model's design)."""
    names = getattr(design, "names", None)
    if callable(names):
        return {k: getattr(design, k) for k in names()}
    return None


def _as_rows(design: Any, m: int) -> Any:
    """The design with per-member arrays as ``(m, 1)`` columns (broadcast over time steps)."""
    fields = _fields_of(design)
    if fields is None:
        return design
    return DesignValues({k: v.reshape(m, 1) if isinstance(v, np.ndarray) else v for k, v in fields.items()})


def _torch_rows(design: Any, m: int) -> Any:
    """The design with per-member arrays as torch tensors ``(1, m, 1)``."""
    fields = _fields_of(design)
    if fields is None:
        return design
    out = {}
    for k, v in fields.items():
        out[k] = torch.from_numpy(np.ascontiguousarray(v)).view(1, -1, 1) if isinstance(v, np.ndarray) else v
    return DesignValues(out)


def _design_columns(design: Any, names: tuple[str, ...], m: int) -> np.ndarray:
    """The design fields as a matrix ``(m, p)``."""
    return np.stack([np.broadcast_to(np.asarray(getattr(design, k), dtype=np.float64), (m,)) for k in names], -1)


def _seeds(n: int, trailing: int) -> tuple[np.ndarray, ...]:
    key = (n, trailing)
    hit = _SEEDS.get(key)
    if hit is None:
        eye = np.eye(n)
        hit = _SEEDS[key] = tuple(eye[k].reshape((n,) + (1,) * trailing) for k in range(n))
    return hit


def _member_rows(v: Any, m: int, a: int, b: int) -> Any:
    """Rows ``a:b`` of a per-member value of ``m`` members (a float or a broadcast row: itself)."""
    if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == m:
        return v[a:b]
    return v


def _forward(kern: Kernels, h: tuple[Any, ...], states: np.ndarray, controls: np.ndarray) -> Linearization:
    """Forward mode through the traced kernels (design hoisted), all steps and members at once."""
    m, horizon, nu = controls.shape
    nx = states.shape[-1]
    n = nx + nu
    seeds = _seeds(n, 2)
    z = np.concatenate([states[:, :-1], controls], axis=-1).transpose(2, 0, 1).copy()  # (n, m, T)
    xh = np.ascontiguousarray(states[:, -1].T)  # (nx, m)
    fz = np.empty((m, horizon, nx, n))
    lz = np.empty((m, horizon, n))
    stage = np.empty((m, horizon))
    # blocks of members: the tangents (n, members, T) of a block stay in cache (one call
    # for 1536 acrobot members cost 1.5x per member what blocks of ~160 do)
    block = max(1, JVP_BLOCK_ELEMENTS // (n * horizon))
    with np.errstate(all="ignore"):
        for a in range(0, m, block):
            b = min(m, a + block)
            hb = h if (a, b) == (0, m) else tuple(_member_rows(v, m, a, b) for v in h)
            _, cost, dnext, dstage = kern.step_cost_jvp(tuple(z[:nx, a:b]), tuple(z[nx:, a:b]), hb, seeds)
            full = (n, b - a, horizon)
            for i, d in enumerate(dnext):
                fz[a:b, :, i, :] = np.broadcast_to(d, full).transpose(1, 2, 0)
            lz[a:b] = np.broadcast_to(dstage, full).transpose(1, 2, 0)
            stage[a:b] = cost
        final, dfinal = kern.final_jvp(tuple(xh), tuple(e[..., 0] for e in seeds))
    return Linearization(
        fz=fz,
        lz=lz,
        lf_x=np.broadcast_to(dfinal, (n, m))[:nx].T,
        stage=stage,
        final=np.broadcast_to(final, (m,)),
    )


def _values_and_tangents(statements: tuple[Assign, ...], tangents: frozenset[str]) -> tuple[list[Assign], list[Assign]]:
    """``statements`` of a traced JVP split into those of values and those of tangents (in order:
    a value never reads a tangent, so the values can all come first)."""
    values: list[Assign] = []
    derivatives: list[Assign] = []
    for statement in statements:
        (derivatives if statement.target in tangents else values).append(statement)
    return values, derivatives


def _per_direction(statements: list[Assign], seeds: frozenset[str]) -> list[str]:
    """Tangent ``statements`` as C scalars of one direction ``k`` (the seeds indexed ``[k]``)."""
    return [f"const double {st.target} = {c_expression(st.value, seeds)};" for st in statements]


def jvp_c_source(code: StepCode) -> str:
    """C source of ``linearize(m, T, states, controls, h, h_stride, fz, lz, stage, lfx, final)``:
    :meth:`~pendular_envs.kernels.Kernels.step_cost_jvp` at every step of every member and
    ``final_jvp`` at each last state, the traced statements operation for operation (the bits of
    the NumPy kernels, whose ``sin``/``cos`` agree with the C library's).

    The values are computed once per step, then the tangents in one loop over the ``nx + nu``
    directions, each a scalar: the same operations per direction as the NumPy kernels' arrays of
    all directions at once.  Measured against one loop over the directions per tangent (gcc unrolls
    and vectorizes each of thousands of them): sources 25-30 % shorter, first plan (compile) 2.2x
    faster for the Furuta and the 3-link chain, warm solves 19 % (Furuta) and 1.5x (7-link chain)
    faster, the same J.

    Arrays are C-contiguous float64: ``states (m, T+1, nx)``, ``controls (m, T, nu)``, ``h`` the
    hoisted design (row ``i`` at ``h + i h_stride``: ``h_stride = 0`` for one design); out
    ``fz (m, T, nx, nx+nu)``, ``lz (m, T, nx+nu)``, ``stage (m, T)``, ``lfx (m, nx)``, ``final (m,)``.
    """
    nx, nu = code.nx, code.nu
    nd = nx + nu
    names = [f"dx{i}" for i in range(nx)] + [f"du{j}" for j in range(nu)]
    seeds = frozenset(names)
    out = [PRELUDE, f"#define ND {nd}", ""]
    for i, name in enumerate(names):
        out.append(f"static const double {name}[ND] = {{{', '.join('1.0' if k == i else '0.0' for k in range(nd))}}};")
    out.append(
        "void linearize(int m, int T, const double *states, const double *controls, const double *h, int h_stride, "
        "double *fz, double *lz, double *stage, double *lfx, double *final) {"
    )
    out += ["    for (int i = 0; i < m; i++) {", "        const double *hi = h + (long)i * h_stride;"]
    out += [f"        const double {name} = hi[{c}];" for c, name in enumerate(code.carried)]
    out += ["        for (int t = 0; t < T; t++) {", "            const long p = (long)i * T + t;"]
    out.append(f"            const double *s = states + ((long)i * (T + 1) + t) * {nx}, *c = controls + p * {nu};")
    out += [f"            const double x{i} = s[{i}];" for i in range(nx)]
    out += [f"            const double u{j} = c[{j}];" for j in range(nu)]
    values, derivatives = _values_and_tangents(code.jvp_body, code.tangents)
    out += [f"            {st}" for st in c_statements(values)]
    out.append("            for (int k = 0; k < ND; k++) {")
    out += [f"                {st}" for st in _per_direction(derivatives, seeds)]
    out += [
        f"                fz[(p * {nx} + {r}) * ND + k] = {c_expression(e, seeds)};"
        for r, e in enumerate(code.jvp_next_state)
    ]
    out += [f"                lz[p * ND + k] = {c_expression(code.jvp_stage, seeds)};", "            }"]
    out += [f"            stage[p] = {c_expression(code.stage)};", "        }", "        {"]
    out.append(f"            const double *s = states + ((long)i * (T + 1) + T) * {nx};")
    out += [f"            const double x{i} = s[{i}];" for i in range(nx)]
    values, derivatives = _values_and_tangents(code.final_jvp_body, code.tangents)
    out += [f"            {st}" for st in c_statements(values)]
    out.append(f"            final[i] = {c_expression(code.final)};")
    out.append(f"            for (int k = 0; k < {nx}; k++) {{")
    out += [f"                {st}" for st in _per_direction(derivatives, seeds)]
    out.append(f"                lfx[(long)i * {nx} + k] = {c_expression(code.final_jvp, seeds)};")
    out += ["            }", "        }", "    }", "}", ""]
    return "\n".join(out)


_C_LINEARIZE: dict[int, Any] = {}


def _c_linearize(kern: Kernels) -> Any:
    """The compiled :func:`jvp_c_source` of ``kern``'s system (``None``: compiled kernels off)."""
    lib = kern.library("linearize", jvp_c_source)
    if lib is None:
        return None
    fn = _C_LINEARIZE.get(id(lib))
    if fn is None:
        p, i = ctypes.c_void_p, ctypes.c_int
        fn = lib.linearize
        fn.argtypes = [i, i, p, p, p, i, p, p, p, p, p]
        fn.restype = None
        _C_LINEARIZE[id(lib)] = fn
    return fn


def c_hoist(kern: Kernels, design: Any, m: int) -> tuple[np.ndarray, int] | None:
    """The hoisted design of ``m`` members as :func:`linearize`'s compiled path passes it
    (:func:`hoisted_rows`), or ``None`` where ``design`` lacks the traced fields."""
    h = kern.try_hoist(_as_rows(design, m))
    return None if h is None else hoisted_rows(h, m)


def hoisted_rows(h: tuple[Any, ...], m: int) -> tuple[np.ndarray, int]:
    """The hoisted design ``h`` of ``m`` members as the C linearization reads it: ``(values,
    0)`` for one design of every member, else ``(rows (m, len(h)), len(h))`` (at least one column)."""
    if all(not isinstance(v, np.ndarray) or v.size == 1 for v in h):
        return np.array([float(v) for v in h] or [0.0]), 0  # one design for every member
    hm = np.empty((m, max(len(h), 1)))
    for c, v in enumerate(h):
        hm[:, c] = np.reshape(v, -1) if isinstance(v, np.ndarray) else v
    return hm, hm.shape[1]


def _forward_c(fn: Any, h: tuple[Any, ...], states: np.ndarray, controls: np.ndarray) -> Linearization:
    """:func:`_forward` in one compiled call (``fn``: :func:`_c_linearize`'s)."""
    m, horizon, nu = controls.shape
    nx = states.shape[-1]
    n = nx + nu
    hm, stride = hoisted_rows(h, m)
    fz = np.empty((m, horizon, nx, n))
    lz = np.empty((m, horizon, n))
    stage = np.empty((m, horizon))
    lfx = np.empty((m, nx))
    final = np.empty(m)
    keep: list[np.ndarray] = []
    inputs = pointers((states, controls, hm), keep)
    fn(m, horizon, *inputs, stride, *pointers((fz, lz, stage, lfx, final), keep))
    return Linearization(fz=fz, lz=lz, lf_x=lfx, stage=stage, final=final)


def _rows_with_design(states: np.ndarray, controls: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rows ``[x, u, theta]`` of every step of every member, ``(m T, nx + nu + p)``."""
    m, horizon, _ = controls.shape
    p = theta.shape[-1]
    z = np.concatenate([states[:, :-1], controls, np.broadcast_to(theta[:, None, :], (m, horizon, p))], axis=-1)
    return z.reshape(m * horizon, -1)


def _forward_with_design(kern: Kernels, states: np.ndarray, controls: np.ndarray, theta: np.ndarray) -> Linearization:
    """Forward mode through the traced kernels with the design as an input."""
    m, horizon, nu = controls.shape
    nx = states.shape[-1]
    z = _rows_with_design(states, controls, theta)
    rows, d = z.shape
    cols = np.ascontiguousarray(z.T)
    seeds = _seeds(d, 1)
    x_final = states[:, -1]
    with np.errstate(all="ignore"):
        _, stage, dnext, dstage = kern.step_cost_jvp_design(
            tuple(cols[:nx]), tuple(cols[nx : nx + nu]), tuple(cols[nx + nu :]), seeds
        )
        # final_jvp takes the x and u seeds; its tangents keep all d directions
        final, dfinal = kern.final_jvp(tuple(np.ascontiguousarray(x_final.T)), seeds[: nx + nu])
    jac = np.stack([np.broadcast_to(di, (d, rows)).T for di in dnext], axis=1)  # (rows, nx, d)
    return Linearization(
        fz=jac.reshape(m, horizon, nx, d),
        lz=np.broadcast_to(dstage, (d, rows)).T.reshape(m, horizon, d),
        lf_x=np.broadcast_to(dfinal, (d, m))[:nx].T.copy(),
        stage=np.broadcast_to(stage, (rows,)).reshape(m, horizon),
        final=np.broadcast_to(final, (m,)),
    )


def tsum(v: Any) -> Any:
    return v.sum() if isinstance(v, torch.Tensor) else torch.tensor(float(v), dtype=DTYPE)


def _autograd(system: Any, states: np.ndarray, controls: np.ndarray, design: Any) -> Linearization:
    """Reverse mode (torch) through the system's generic functions (design fixed)."""
    m, horizon, nu = controls.shape
    nx = states.shape[-1]
    n = nx + nu
    z = torch.from_numpy(np.concatenate([states[:, :-1], controls], axis=-1))  # (m, T, n)
    xh = torch.from_numpy(np.ascontiguousarray(states[:, -1]))  # (m, nx)
    # replicate the inputs nx times: replica i carries the output weight e_i, so one
    # reverse pass returns row i of the Jacobian in replica i.  Component-major
    # layout (n, nx, m, T): every component is a contiguous tensor (strided views
    # made torch's sin/cos over 10x slower at large batches)
    zf = z.permute(2, 0, 1).unsqueeze(1).expand(n, nx, m, horizon).clone().requires_grad_(True)
    zc = z.permute(2, 0, 1).clone().requires_grad_(True)
    xf = xh.t().clone().requires_grad_(True)
    comps = zf.unbind(0)
    nxt = system.step(comps[:nx], comps[nx:], design)
    cz = zc.unbind(0)
    stage = system.stage_cost(cz[:nx], cz[nx:])
    final = system.final_cost(xf.unbind(0))
    total = sum(nxt[i][i].sum() for i in range(nx)) + tsum(stage) + tsum(final)
    jf, gz, gf = torch.autograd.grad(total, (zf, zc, xf), allow_unused=True, materialize_grads=True)
    return Linearization(
        fz=jf.permute(2, 3, 1, 0).numpy(),
        lz=gz.permute(1, 2, 0).numpy(),
        lf_x=gf.t().numpy(),
        stage=np.broadcast_to(torch.as_tensor(stage).detach().numpy(), (m, horizon)),
        final=np.broadcast_to(torch.as_tensor(final).detach().numpy(), (m,)),
    )


def _autograd_with_design(
    system: Any, names: tuple[str, ...], states: np.ndarray, controls: np.ndarray, theta: np.ndarray
) -> Linearization:
    """Reverse mode (torch) with the design as an input."""
    m, horizon, nu = controls.shape
    nx = states.shape[-1]
    z = _rows_with_design(states, controls, theta)
    x_final = states[:, -1]
    # One vectorized reverse pass for all Jacobians: replicate the inputs nx times
    # and pull back the identity, row i giving d f_i / d (x, u, theta).
    zr = torch.as_tensor(z, dtype=DTYPE).expand(nx, -1, -1).clone().requires_grad_(True)
    xs = zr[..., :nx].unbind(-1)
    us = zr[..., nx : nx + nu].unbind(-1)
    design = DesignValues({k: zr[..., nx + nu + i] for i, k in enumerate(names)})
    nxt = system.step(xs, us, design)
    out = torch.stack(torch.broadcast_tensors(*nxt), -1)  # (nx, M, nx)
    sel = torch.eye(nx, dtype=DTYPE)[:, None, :].expand_as(out)
    # the sum, not ``grad_outputs=sel``: a tensor ``grad_outputs`` imports sympy on first use
    (jac,) = torch.autograd.grad((out * sel).sum(), zr)
    zs = torch.as_tensor(z, dtype=DTYPE).requires_grad_(True)
    stage = system.stage_cost(zs[..., :nx].unbind(-1), zs[..., nx : nx + nu].unbind(-1))
    (lgrad,) = torch.autograd.grad(stage.sum(), zs)
    xf = torch.as_tensor(x_final, dtype=DTYPE).requires_grad_(True)
    final = system.final_cost(xf.unbind(-1))
    (lam,) = torch.autograd.grad(final.sum(), xf)
    d = z.shape[1]
    return Linearization(
        fz=np.transpose(jac.numpy(), (1, 0, 2)).reshape(m, horizon, nx, d),
        lz=lgrad.numpy().reshape(m, horizon, d),
        lf_x=lam.numpy(),
        stage=stage.detach().numpy().reshape(m, horizon),
        final=final.detach().numpy(),
    )


__all__ = ["JVP_BLOCK_ELEMENTS", "METHODS", "Linearization", "c_hoist", "hoisted_rows", "linearize"]
