"""An independent model of any robot: its equations of motion derived from the body tree.

Nothing here uses :mod:`pendular_envs.physics`' manipulator equations.  From the
robot's kinematic tree (bodies, joints, masses, inertias about the centres of
mass; :mod:`pendular_envs.bodies`) it builds the Lagrangian ``L = T - V`` in
torch (float64) and takes the Euler-Lagrange equations numerically with
autograd::

    d/dt dL/dq' - dL/dq = Q,   Q = B u - D q'
    M(q) = d^2 T / dq'^2,      M q'' = dL/dq - (d^2 L / dq' dq) q' + Q

with ``T = sum_b m_b |c_b'|^2 / 2 + w_b^T I_b w_b / 2`` (``c_b`` the centre of
mass in the world, ``w_b`` the body's angular velocity in its own frame, from
``R_b^T R_b'``) and ``V = -sum_b m_b g . c_b``.
"""

from __future__ import annotations

import torch

from pendular_envs.bodies import BodyTree

DTYPE = torch.float64


def rotation(axis: tuple[float, float, float], angle: torch.Tensor) -> torch.Tensor:
    """Rotation by ``angle`` (...,) about the unit ``axis`` (Rodrigues' formula): (..., 3, 3)."""
    k = torch.tensor(
        [[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]],
        dtype=DTYPE,
    )
    a = angle[..., None, None]
    return torch.eye(3, dtype=DTYPE) + torch.sin(a) * k + (1.0 - torch.cos(a)) * (k @ k)


def poses(tree: BodyTree, q: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Every body's orientation ``R_b`` (..., 3, 3) and centre of mass ``c_b`` (..., 3) in the world."""
    frames: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
    rotations, centres = [], []
    eye, origin = torch.eye(3, dtype=DTYPE), torch.zeros(3, dtype=DTYPE)
    for i, body in enumerate(tree.bodies):
        r_parent, p_parent = frames[body.parent] if body.parent is not None else (eye, origin)
        p = p_parent + r_parent @ torch.tensor(body.pos, dtype=DTYPE)
        if body.joint.kind == "hinge":
            r = r_parent @ rotation(body.joint.axis, q[..., i])
        else:
            r = r_parent + 0.0 * q[..., i, None, None]
            p = p + (r_parent @ torch.tensor(body.joint.axis, dtype=DTYPE)) * q[..., i, None]
        frames[body.name] = (r, p)
        rotations.append(r)
        centres.append(p + r @ torch.tensor(body.com, dtype=DTYPE))
    return rotations, centres


def inertia_tensor(values: tuple[float, ...]) -> torch.Tensor:
    ixx, iyy, izz, ixy, ixz, iyz = values
    return torch.tensor([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=DTYPE)


def directional(outputs: torch.Tensor, q: torch.Tensor, dq: torch.Tensor) -> torch.Tensor:
    """``(d outputs / dq) dq'`` per sample, still differentiable in ``q`` and ``dq'``.

    Reverse mode twice (the transpose of a transpose): ``g(w) = J^T w`` is linear in a
    dummy ``w``, so ``J dq' = d (g(w) . dq') / dw``.
    """
    w = torch.zeros_like(outputs, requires_grad=True)
    (jt_w,) = torch.autograd.grad((outputs * w).sum(), q, create_graph=True)
    (j_dq,) = torch.autograd.grad((jt_w * dq).sum(), w, create_graph=True)
    return j_dq


def kinetic(tree: BodyTree, q: torch.Tensor, dq: torch.Tensor) -> torch.Tensor:
    """``T(q, q')`` (...); ``q`` must require grad (the velocities are derivatives of the poses)."""
    rotations, centres = poses(tree, q)
    total = torch.zeros(q.shape[:-1], dtype=DTYPE)
    for body, r, c in zip(tree.bodies, rotations, centres):
        dr = directional(r, q, dq)
        dc = directional(c, q, dq)
        omega_hat = r.transpose(-1, -2) @ dr  # skew-symmetric: the body-frame angular velocity
        omega = torch.stack([omega_hat[..., 2, 1], omega_hat[..., 0, 2], omega_hat[..., 1, 0]], dim=-1)
        spin = (omega * (omega @ inertia_tensor(body.inertia))).sum(-1)
        total = total + 0.5 * body.mass * (dc * dc).sum(-1) + 0.5 * spin
    return total


def potential(tree: BodyTree, q: torch.Tensor) -> torch.Tensor:
    """``V(q)`` (...)."""
    _, centres = poses(tree, q)
    g = torch.tensor(tree.gravity, dtype=DTYPE)
    return -sum(body.mass * (c @ g) for body, c in zip(tree.bodies, centres))


def energy(tree: BodyTree, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Kinetic and potential energy ``(T, V)`` at states ``x = (q, q')`` (..., 2n), each (...)."""
    n = len(tree.bodies)
    q = x[..., :n].detach().clone().requires_grad_(True)
    with torch.enable_grad():
        return kinetic(tree, q, x[..., n:].detach()).detach(), potential(tree, q).detach()


def xdot(tree: BodyTree, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """``(q', q'')`` from the Euler-Lagrange equations: ``x`` (..., 2n), ``u`` (..., nu) -> (..., 2n).

    The samples of the batch are independent, so gradients of their sum are per-sample gradients.
    """
    n = len(tree.bodies)
    joints = tree.joint_names
    damping = torch.tensor([b.joint.damping for b in tree.bodies], dtype=DTYPE)
    inputs = torch.zeros(n, len(tree.actuated), dtype=DTYPE)  # B: control k drives its joint
    for k, name in enumerate(tree.actuated):
        inputs[joints.index(name), k] = 1.0
    q = x[..., :n].detach().clone().requires_grad_(True)
    dq = x[..., n:].detach().clone().requires_grad_(True)
    lagrangian = (kinetic(tree, q, dq) - potential(tree, q)).sum()
    dl_dq, momentum = torch.autograd.grad(lagrangian, (q, dq), create_graph=True)
    rows_m, rows_mixed = [], []
    for j in range(n):  # row j of M = d(dL/dq'_j)/dq' and of d(dL/dq'_j)/dq
        d_dq, d_q = torch.autograd.grad(momentum[..., j].sum(), (dq, q), retain_graph=True, allow_unused=True)
        rows_m.append(d_dq)
        rows_mixed.append(torch.zeros_like(q) if d_q is None else d_q)
    mass_matrix = torch.stack(rows_m, dim=-2).detach()
    mixed = torch.stack(rows_mixed, dim=-2).detach()
    v = dq.detach()
    force = u @ inputs.T - damping * v
    rhs = dl_dq.detach() - (mixed @ v[..., None])[..., 0] + force
    ddq = torch.linalg.solve(mass_matrix, rhs[..., None])[..., 0]
    return torch.cat([v, ddq], dim=-1)
