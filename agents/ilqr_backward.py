"""The iLQR's backward pass: the homogeneous LQ subproblem, the batched Riccati recursion of
Algorithm 1 and the regularization schedule (NumPy, batched over members)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pendular_envs.ckernels import pointers
from pendular_envs.model.backward_c import backward_function

from .ilqr_settings import ILQRSettings


@dataclass
class BackwardPass:
    """Result of :func:`backward` for ``m`` members."""

    #: ``[K | k]`` per member and step, ``(m, T, nu, nx+1)``
    gains: np.ndarray
    #: ``sum_t Q_u' k`` and ``sum_t k' Q_uu k`` per member: the expected reduction of a step
    #: ``alpha`` is ``-(alpha d1 + alpha^2 d2 / 2)``
    d1: np.ndarray
    d2: np.ndarray
    #: all finite and ``Q_uu + mu I`` positive definite, per member
    ok: np.ndarray


class Workspace:
    """Buffers of the LQ subproblem and the Riccati pass for one shape, reused by every pass of
    that shape (a solve's iterations, as long as its number of active members stays), with their
    per-step views made once: at 1-3 members, allocating the arrays and making the views cost
    a quarter of a pass.  Holds no result: :func:`backward` returns copies."""

    def __init__(
        self, horizon: int, m: int, nx: int, nu: int, fa: np.ndarray | None = None, la: np.ndarray | None = None
    ) -> None:
        a = nx + 1
        big_n = a + nu
        self.shape = (horizon, m, nx, nu)
        #: ``fa``, ``la`` of :func:`augment` (given: another's, used as they are); ``fa``'s
        #: constant entries are set here once
        if fa is None:
            fa = np.zeros((horizon, m, a, big_n))
            fa[..., nx, nx] = 1.0
        self.fa = fa
        self.la = np.zeros((horizon, m, big_n, big_n)) if la is None else la
        #: the constant stage-cost Hessian ``la`` holds (``None``: none yet, or per step)
        self.hessian: np.ndarray | None = None
        self.qall = np.empty((horizon, m, big_n, big_n))
        self.mm = np.zeros((horizon, m, big_n, a))
        self.mm[:, :, :a, :a] = np.eye(a)
        self.am = np.empty((horizon, m, big_n, big_n))
        self.amq = np.empty((horizon, m, big_n, big_n))
        self.den = np.empty((horizon, m, nu, nu))
        # per-step views
        self.q_t = list(self.qall)
        self.g_t = list(self.mm[:, :, a:, :])
        self.m_t = list(self.mm)
        self.fa_t = list(self.fa)
        self.la_t = list(self.la)
        self.qua_t = list(self.qall[:, :, a:, :a])
        self.quu_t = list(self.qall[:, :, a:, a:])
        self.am_t = list(self.am)
        self.amT_t = list(self.am.transpose(0, 1, 3, 2))
        self.amq_t = list(self.amq)
        self.den_t = list(self.den)


class Workspaces:
    """The :class:`Workspace` of each shape met lately (a planner's solves meet a few: 1-3
    members of one horizon), the oldest dropped beyond ``keep`` shapes; a workspace of more
    than ``retain_elements`` elements per buffer is held only until another shape is asked for
    (a big batch's buffers are not kept alive between solves)."""

    def __init__(self, keep: int = 4, retain_elements: int = 20_000) -> None:
        self._by_shape: dict[tuple[int, int, int, int], Workspace] = {}
        self._keep = keep
        self._retain = retain_elements

    def get(self, horizon: int, m: int, nx: int, nu: int) -> Workspace:
        key = (horizon, m, nx, nu)
        ws = self._by_shape.get(key)
        if ws is None:
            for k in [k for k, w in self._by_shape.items() if w.qall.size > self._retain]:
                del self._by_shape[k]
            while len(self._by_shape) >= self._keep:
                self._by_shape.pop(next(iter(self._by_shape)))
            ws = self._by_shape[key] = Workspace(horizon, m, nx, nu)
        return ws


def augment(
    d: dict[str, np.ndarray], workspaces: Workspaces | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Homogeneous matrices of the LQ subproblem in the variable order ``z = [dx, 1, du]``.

    Time-major: ``fa (T, m, nx+1, N)`` maps ``z`` to ``[dx', 1]``; ``la (T, m, N, N)``
    holds the stage cost's expansion ``z' la z / 2``; ``p (m, nx+1, nx+1)`` the final cost's.
    With ``workspaces``, ``fa`` and ``la`` are the buffers of that shape's :class:`Workspace`
    (overwritten by the next call of the same shape).
    """
    fz = np.swapaxes(d["fz"], 0, 1)
    lz = np.swapaxes(d["lz"], 0, 1)
    lzz = np.swapaxes(d["lzz"], 0, 1)
    horizon, m, nx, n = fz.shape
    nu = n - nx
    a = nx + 1
    big_n = n + 1
    constant = one_hessian(lzz)
    ws = None if workspaces is None else workspaces.get(horizon, m, nx, nu)
    if ws is None:
        fa = np.zeros((horizon, m, a, big_n))
        fa[..., nx, nx] = 1.0
        la = np.empty((horizon, m, big_n, big_n))
        fill_hessian = True
    else:
        fa, la = ws.fa, ws.la
        # one Hessian for every step and member, the one the buffer holds: nothing to fill
        fill_hessian = not (constant and ws.hessian is not None and np.array_equal(ws.hessian, lzz[0, 0]))
        ws.hessian = lzz[0, 0].copy() if constant else None
    fa[..., :nx, :nx] = fz[..., :nx]
    fa[..., :nx, a:] = fz[..., nx:]
    if fill_hessian and constant:
        # one Hessian for every step and member (the paper's costs): fill by broadcasting
        la[...] = augment_hessian(lzz[0, 0], nx, a)
    elif fill_hessian:
        la[...] = 0.0
        la[..., :nx, :nx] = lzz[..., :nx, :nx]
        la[..., :nx, a:] = lzz[..., :nx, nx:]
        la[..., a:, :nx] = lzz[..., nx:, :nx]
        la[..., a:, a:] = lzz[..., nx:, nx:]
    la[..., :nx, nx] = lz[..., :nx]
    la[..., nx, :nx] = lz[..., :nx]
    la[..., a:, nx] = lz[..., nx:]
    la[..., nx, a:] = lz[..., nx:]
    p = np.zeros((m, a, a))
    p[:, :nx, :nx] = d["lf_xx"]
    p[:, :nx, nx] = d["lf_x"]
    p[:, nx, :nx] = d["lf_x"]
    return fa, la, p


def one_hessian(lzz: np.ndarray) -> bool:
    """Whether the stage-cost Hessians ``lzz`` (members and steps first, in either order) are one
    matrix broadcast over both (the paper's constant costs): a view with zero strides there."""
    return lzz.ndim == 4 and lzz.strides[:2] == (0, 0)


def augment_hessian(lzz: np.ndarray, nx: int, a: int) -> np.ndarray:
    """``lzz (n, n)`` in the homogeneous order ``[dx, 1, du]`` (zero row/column for the 1)."""
    n = lzz.shape[-1]
    out = np.zeros((n + 1, n + 1))
    out[:nx, :nx] = lzz[:nx, :nx]
    out[:nx, a:] = lzz[:nx, nx:]
    out[a:, :nx] = lzz[nx:, :nx]
    out[a:, a:] = lzz[nx:, nx:]
    return out


def backward(
    fa: np.ndarray,
    la: np.ndarray,
    p: np.ndarray,
    mu: np.ndarray,
    nx: int,
    nu: int,
    lo: np.ndarray | None,
    hi: np.ndarray | None,
    workspaces: Workspaces | None = None,
) -> BackwardPass:
    """Backward Riccati pass of Algorithm 1, batched over members, homogeneous form.

    With ``z = [dx, 1, du]``, ``Q_t = la_t + fa_t' P_{t+1} fa_t`` holds Q_xx, Q_x, Q_u,
    Q_uu, Q_ux at once; the policy ``du = K dx + k`` is ``G = [K | k] =
    -(Q_uu + mu I)^-1 [Q_ux | Q_u]`` (box limits, ``lo``/``hi`` of shape ``(m, T, nu)``
    relative to the current controls: ``k`` clamped and the rows of ``K`` of clamped
    controls zeroed, the exact box-QP solution for ``nu = 1``), and ``P_t = M' Q_t M``
    with ``M = [[I], [G]]`` is the value of that policy (Algorithm 1's V_x, V_xx).
    ``P_t`` is never formed: ``Q_{t-1} = A' Q_t A + la_{t-1}`` with ``A = M fa_{t-1}``
    (three small matmuls per step instead of four).
    Returns ``gains (m, T, nu, nx+1)``, ``d1 = sum Q_u' k``, ``d2 = sum k' Q_uu k`` and
    ``ok`` (all finite and ``Q_uu + mu I`` positive definite).  ``workspaces``: the buffers
    to compute in (those :func:`augment` filled, if it was given them).
    """
    horizon, m = fa.shape[:2]
    ws = None if workspaces is None else workspaces.get(horizon, m, nx, nu)
    if ws is None or ws.fa is not fa or ws.la is not la:
        ws = Workspace(horizon, m, nx, nu, fa, la)  # for this pass alone
    a = nx + 1
    qall = ws.qall
    gains = ws.mm[:, :, a:, :]  # a view: writing the gains fills M = [[I], [G]]
    mu3 = mu.reshape(m, 1, 1)
    neg_mu = -mu3
    eye_u = np.eye(nu)
    if lo is not None:
        assert hi is not None
        lo = np.swapaxes(lo, 0, 1)
        hi = np.swapaxes(hi, 0, 1)
    with np.errstate(all="ignore"):
        last = horizon - 1
        np.matmul(np.matmul(fa[last].transpose(0, 2, 1), p), fa[last], out=qall[last])
        qall[last] += la[last]
        # per-step views made once (indexing in the loop costs as much as the arithmetic)
        q_t, g_t, m_t, fa_t, la_t = ws.q_t, ws.g_t, ws.m_t, ws.fa_t, ws.la_t
        qua_t, quu_t, am_t, amT_t, amq_t, den_t = ws.qua_t, ws.quu_t, ws.am_t, ws.amT_t, ws.amq_t, ws.den_t
        for t in range(last, -1, -1):
            q = q_t[t]
            g = g_t[t]
            if nu == 1:
                np.divide(qua_t[t], np.subtract(neg_mu, quu_t[t], out=den_t[t]), out=g)
            else:
                try:
                    g[...] = -np.linalg.solve(q[:, a:, a:] + mu3 * eye_u, q[:, a:, :a])
                except np.linalg.LinAlgError:
                    _solve_each(q[:, a:, a:] + mu3 * eye_u, q[:, a:, :a], g)
            if lo is not None and hi is not None:
                k = g[:, :, nx]
                kc = np.clip(k, lo[t], hi[t])
                g[:, :, :nx] *= (kc == k)[:, :, None]
                g[:, :, nx] = kc
            if t:
                am = np.matmul(m_t[t], fa_t[t - 1], out=am_t[t])
                out = q_t[t - 1]
                np.matmul(np.matmul(amT_t[t], q, out=amq_t[t]), am, out=out)
                out += la_t[t - 1]
        k = gains[..., nx]  # (T, m, nu)
        qu = qall[:, :, a:, nx]
        quu = qall[:, :, a:, a:]
        d1 = np.einsum("tmi,tmi->m", qu, k)
        d2 = np.einsum("tmi,tmij,tmj->m", k, quu, k)
        quu_reg = quu + mu3 * eye_u
        if nu == 1:
            pd = (quu_reg[..., 0, 0] > 0).all(axis=0)
        else:
            pd = (np.linalg.eigvalsh(quu_reg) > 0).all(axis=(0, 2))
        out = np.ascontiguousarray(np.swapaxes(gains, 0, 1))
        ok = pd & np.isfinite(out).all(axis=(1, 2, 3)) & np.isfinite(d1) & np.isfinite(d2)
    return BackwardPass(gains=out, d1=d1, d2=d2, ok=ok)


def backward_c(
    d: dict[str, np.ndarray], mu: np.ndarray, nx: int, nu: int, lo: np.ndarray | None, hi: np.ndarray | None
) -> BackwardPass | None:
    """:func:`augment` and :func:`backward` in one compiled call, from the derivatives ``d`` of
    :func:`augment` (member-major) directly: the same recursion, to rounding (the products are
    summed in another order); ``ok`` as there (positive definiteness of ``Q_uu + mu I`` tested
    by the closed form for one control, by Cholesky for more).  ``None`` where compiled kernels are
    off or the compilation failed (then :func:`backward` serves)."""
    fn = backward_function()
    if fn is None:
        return None
    fz = d["fz"]
    m, horizon = fz.shape[:2]
    lzz = d["lzz"]
    per_step = not one_hessian(lzz)
    gains = np.empty((m, horizon, nu, nx + 1))
    d1, d2 = np.empty(m), np.empty(m)
    ok = np.empty(m, dtype=np.int8)
    keep: list[np.ndarray] = []
    lfxx = d["lf_xx"]
    if lfxx.shape != (m, nx, nx):
        lfxx = np.broadcast_to(lfxx, (m, nx, nx))
    inputs = pointers((fz, d["lz"], lzz if per_step else lzz[0, 0]), keep)
    rest = pointers((d["lf_x"], lfxx, mu, lo, hi, gains, d1, d2, ok), keep)
    fn(m, horizon, nx, nu, *inputs, int(per_step), *rest)
    return BackwardPass(gains=gains, d1=d1, d2=d2, ok=ok.astype(bool))


def riccati(
    d: dict[str, np.ndarray],
    mu: np.ndarray,
    nx: int,
    nu: int,
    lo: np.ndarray | None,
    hi: np.ndarray | None,
    workspaces: Workspaces | None = None,
) -> BackwardPass:
    """The backward pass of the derivatives ``d`` (see :func:`augment`): compiled
    (:func:`backward_c`) where compiled kernels are on, else :func:`augment` and :func:`backward`."""
    bw = backward_c(d, mu, nx, nu, lo, hi)
    if bw is None:
        fa, la, p_final = augment(d, workspaces)
        bw = backward(fa, la, p_final, mu, nx, nu, lo, hi, workspaces)
    return bw


def increase_regularization(mu: np.ndarray, delta: np.ndarray, idx: np.ndarray, s: ILQRSettings) -> None:
    # Tassa et al. 2012, Sec. II-F: a growing factor, mu at least reg_min
    if idx.size == 0:
        return
    delta[idx] = np.maximum(s.reg_factor, delta[idx] * s.reg_factor)
    mu[idx] = np.maximum(s.reg_min, mu[idx] * delta[idx])


def decrease_regularization(mu: np.ndarray, delta: np.ndarray, idx: np.ndarray, s: ILQRSettings) -> None:
    if idx.size == 0:
        return
    delta[idx] = np.minimum(1.0 / s.reg_factor, delta[idx] / s.reg_factor)
    new = mu[idx] * delta[idx]
    mu[idx] = np.where(new >= s.reg_min, new, 0.0)


__all__ = [
    "BackwardPass",
    "Workspace",
    "Workspaces",
    "augment",
    "augment_hessian",
    "backward",
    "backward_c",
    "decrease_regularization",
    "increase_regularization",
    "riccati",
]


def _solve_each(quu: np.ndarray, qua: np.ndarray, out: np.ndarray) -> None:
    """``out[i] = -quu[i]^-1 qua[i]`` member by member, NaN where ``quu[i]`` is singular or not
    finite (a diverged rollout; with one control the division gives NaN by itself): ``ok``
    then rejects that member alone, whose regularization grows."""
    for i in range(quu.shape[0]):
        try:
            out[i] = -np.linalg.solve(quu[i], qua[i])
        except np.linalg.LinAlgError:
            out[i] = np.nan
