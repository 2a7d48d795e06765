"""Design gradients of the total cost through the twin (paper section V, Figure 3).

For controls fixed at ``u*`` (``envelope``) or the closed-loop policy
``u_t = u*_t + K_t (x_t - x*_t)`` (``closed-loop``), the gradient of
``J(theta) = sum_t l(x_t, u_t) + l_f(x_H)`` with ``x_{t+1} = f(x_t, u_t; theta)``
is computed two ways:

``autograd``
    reverse-mode autodiff through the twin's sequential torch rollout: the
    obvious implementation, kept as the oracle.
``adjoint`` (default)
    the same chain rule organized as a costate recursion. All Jacobians
    ``f_x, f_u, f_theta`` and cost gradients at every time step come from one
    vectorized autodiff call on the twin's step (forward mode through the system's
    traced kernels, with the design as an input; torch reverse mode for a system
    that cannot be traced); the recursion

        lambda_H = d l_f / dx (x_H)
        lambda_t = l_x + K_t^T l_u + (f_x + f_u K_t)^T lambda_{t+1}     (K = 0: envelope)
        dJ/dtheta = sum_t f_theta(t)^T lambda_{t+1}

    runs in NumPy.  At the nominal design the closed-loop trajectory equals the
    nominal one, so both modes linearize about ``(x*_t, u*_t)``.

Both return ``J`` and ``dJ/dphi`` for a batch of free-parameter vectors ``phi``
``(N, k)`` mapped to designs by a :class:`~train.constraints.DesignSpace`.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import torch

from pendular_envs import Design, Twin
from pendular_envs.kernels import bind, kernels

from .constraints import DesignSpace

DTYPE = torch.float64


def rollout_states(twin: Twin, controls: np.ndarray, design: Design) -> np.ndarray:
    """Open-loop states ``(N, H+1, nx)`` of ``controls (N, H, nu)`` (same physics as the twin).

    Runs the system's traced kernels (the same bits as ``system.step``): on Python floats
    row by row for a few rows (a NumPy step of one row costs as much as 30 float steps),
    on NumPy arrays for many.
    """
    system = twin.system
    n, h, _ = controls.shape
    out = np.empty((n, h + 1, system.nx))
    out[:, 0] = system.start
    if n <= FLOAT_ROWS_MAX:
        floats = kernels(system, "math")
        for i in range(n):
            row = SimpleNamespace(**{f: float(np.broadcast_to(getattr(design, f), (n,))[i]) for f in design.names()})
            b = bind(system, floats, row)
            x = tuple(system.start)
            states = [x]
            for u in controls[i].tolist():
                x = b.step(x, tuple(u), b.h)
                states.append(x)
            out[i] = states
        return out
    b = bind(system, kernels(system, "numpy"), design)
    xa = tuple(np.full(n, v) for v in system.start)
    for t in range(h):
        xa = b.step(xa, tuple(controls[:, t, j] for j in range(system.nu)), b.h)
        out[:, t + 1] = np.stack(np.broadcast_arrays(*xa), -1)
    return out


#: rollout_states runs up to this many rows on Python floats
FLOAT_ROWS_MAX = 16


def _design_rows(space: DesignSpace, phi: torch.Tensor) -> tuple[Design, torch.Tensor]:
    design = space.to_design(phi)
    theta = torch.stack([getattr(design, n) for n in design.names()], dim=-1)  # (N, p)
    return design, theta


def autograd(
    twin: Twin, space: DesignSpace, phi: np.ndarray, controls: np.ndarray, gains: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Oracle: autodiff through the sequential torch rollout."""
    p = torch.tensor(phi, dtype=DTYPE, requires_grad=True)
    design = space.to_design(p)
    system = twin.system
    d = twin.resolve_design(design)
    u_nom = torch.as_tensor(controls, dtype=DTYPE)
    if gains is not None:
        with torch.no_grad():
            nominal = torch.as_tensor(rollout_states(twin, controls, space.numpy_design(phi)), dtype=DTYPE)
        k_gain = torch.as_tensor(gains, dtype=DTYPE)
    x = tuple(torch.full((phi.shape[0],), v, dtype=DTYPE) for v in system.start)
    total: Any = 0.0
    for t in range(controls.shape[1]):
        u = u_nom[:, t, :]
        if gains is not None:
            dx = torch.stack(x, -1) - nominal[:, t, :]
            u = u + (k_gain[:, t] @ dx.unsqueeze(-1)).squeeze(-1)
        uc = u.unbind(-1)
        total = total + system.stage_cost(x, uc)
        x = system.step(x, uc, d)
    total = total + system.final_cost(x)
    (grad,) = torch.autograd.grad(total.sum(), p)
    return total.detach().numpy(), grad.numpy()


def _jacobians_forward(kern: Any, z: np.ndarray, x_final: np.ndarray, nx: int, nu: int) -> tuple[np.ndarray, ...]:
    """Forward-mode AD through the system's traced kernels (design as an input).

    ``z (M, nx+nu+p)`` rows ``[x, u, theta]``; returns ``jac (M, nx, nx+nu+p)``, the stage
    cost's gradient ``(M, nx+nu+p)``, its values ``(M,)``, and the final cost's gradient
    ``(N, nx)`` and values ``(N,)`` at ``x_final (N, nx)``.
    """
    m, d = z.shape
    cols = np.ascontiguousarray(z.T)
    eye = np.eye(d)
    seeds = tuple(eye[k].reshape(d, 1) for k in range(d))
    with np.errstate(all="ignore"):
        _, stage, dnext, dstage = kern.step_cost_jvp_design(
            tuple(cols[:nx]), tuple(cols[nx : nx + nu]), tuple(cols[nx + nu :]), seeds
        )
        # final_jvp takes the x and u seeds; its tangents keep all d directions
        final, dfinal = kern.final_jvp(tuple(np.ascontiguousarray(x_final.T)), seeds[: nx + nu])
    jac = np.stack([np.broadcast_to(di, (d, m)).T for di in dnext], axis=1)  # (M, nx, d)
    lgrad = np.broadcast_to(dstage, (d, m)).T
    lam = np.broadcast_to(dfinal, (d, x_final.shape[0]))[:nx].T.copy()
    return jac, lgrad, np.broadcast_to(stage, (m,)), lam, np.broadcast_to(final, (x_final.shape[0],))


def _jacobians_autograd(
    system: Any, design_cls: Any, names: tuple[str, ...], z: np.ndarray, x_final: np.ndarray
) -> tuple[np.ndarray, ...]:
    """:func:`_jacobians_forward` by torch reverse mode through the generic functions."""
    nx, nu = system.nx, system.nu
    # One vectorized reverse pass for all Jacobians: replicate the inputs nx times
    # and pull back the identity, row i giving d f_i / d (x, u, theta).
    zr = torch.as_tensor(z, dtype=DTYPE).expand(nx, -1, -1).clone().requires_grad_(True)
    xs = zr[..., :nx].unbind(-1)
    us = zr[..., nx : nx + nu].unbind(-1)
    design = design_cls(**{k: zr[..., nx + nu + i] for i, k in enumerate(names)})
    nxt = system.step(xs, us, design)
    out = torch.stack(torch.broadcast_tensors(*nxt), -1)  # (nx, M, nx)
    sel = torch.eye(nx, dtype=DTYPE)[:, None, :].expand_as(out)
    (jac,) = torch.autograd.grad(out, zr, grad_outputs=sel)
    zs = torch.as_tensor(z, dtype=DTYPE).requires_grad_(True)
    stage = system.stage_cost(zs[..., :nx].unbind(-1), zs[..., nx : nx + nu].unbind(-1))
    (lgrad,) = torch.autograd.grad(stage.sum(), zs)
    xf = torch.as_tensor(x_final, dtype=DTYPE).requires_grad_(True)
    final = system.final_cost(xf.unbind(-1))
    (lam,) = torch.autograd.grad(final.sum(), xf)
    return (
        np.transpose(jac.numpy(), (1, 0, 2)),
        lgrad.numpy(),
        stage.detach().numpy(),
        lam.numpy(),
        final.detach().numpy(),
    )


def adjoint(
    twin: Twin, space: DesignSpace, phi: np.ndarray, controls: np.ndarray, gains: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``J (N,)`` and ``dJ/dphi (N, k)`` by the costate recursion (see module docstring)."""
    system = twin.system
    nx, nu = system.nx, system.nu
    n, h, _ = controls.shape
    fdesign = space.numpy_design(phi)
    states = rollout_states(twin, controls, fdesign)
    names = fdesign.names()
    p_dim = len(names)
    theta_np = np.stack([np.broadcast_to(getattr(fdesign, k), (n,)) for k in names], -1)  # (N, p)

    z = np.concatenate(
        [states[:, :-1], controls, np.broadcast_to(theta_np[:, None, :], (n, h, p_dim))], axis=-1
    ).reshape(n * h, nx + nu + p_dim)
    kern = kernels(system, "numpy")
    if kern is not None and kern.fields == tuple(names):
        jac, lgrad, stage_cost, lam, final_cost = _jacobians_forward(kern, z, states[:, -1], nx, nu)
    else:
        jac, lgrad, stage_cost, lam, final_cost = _jacobians_autograd(system, type(fdesign), names, z, states[:, -1])
    lgrad = lgrad.reshape(n, h, -1)
    jac = jac.reshape(n, h, nx, nx + nu + p_dim)
    fx, fu, fth = jac[..., :nx], jac[..., nx : nx + nu], jac[..., nx + nu :]
    lx, lu = lgrad[..., :nx], lgrad[..., nx : nx + nu]
    cost = final_cost + stage_cost.reshape(n, h).sum(-1)

    grad_theta = np.zeros((n, p_dim))
    for t in range(h - 1, -1, -1):
        grad_theta += np.einsum("ni,nip->np", lam, fth[:, t])
        a = fx[:, t]
        gx = lx[:, t]
        if gains is not None:
            k_t = gains[:, t]  # (N, nu, nx)
            a = a + fu[:, t] @ k_t
            gx = gx + np.einsum("nj,nji->ni", lu[:, t], k_t)
        lam = gx + np.einsum("nij,ni->nj", a, lam)

    # chain rule through the design space: dJ/dphi = (dtheta/dphi)^T dJ/dtheta
    p = torch.tensor(phi, dtype=DTYPE, requires_grad=True)
    _, theta = _design_rows(space, p)
    (grad_phi,) = torch.autograd.grad(theta, p, grad_outputs=torch.as_tensor(grad_theta, dtype=DTYPE))
    return cost, grad_phi.numpy()
