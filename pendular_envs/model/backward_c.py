"""The compiled Riccati pass of the iLQR (C): one member at a time, any ``nx``, ``nu``.

:func:`pendular.agents.ilqr_backward.backward_c` calls it; :func:`pendular.agents.ilqr_backward.backward`
is the NumPy pass (the backend without a compiler), the same recursion to rounding.
"""

from __future__ import annotations

import ctypes
from typing import Any

from pendular_envs import ckernels

#: C source of :func:`pendular.agents.ilqr_backward.backward_c`: the NumPy ``backward``'s
#: recursion for one member at a time, any ``nx``, ``nu`` (``Q_uu + mu I`` inverted in closed
#: form for one control, by Cholesky for more)
BACKWARD_C = r"""
#include <math.h>
#include <string.h>

/* Riccati pass of member-major derivatives (see backward_c in ilqr_backward.py).
   fz (m,T,nx,n), lz (m,T,n), lzz (n,n) if !lzz_per_step else (m,T,n,n), lfx (m,nx),
   lfxx (m,nx,nx), mu (m), lo/hi (m,T,nu) or NULL; out: gains (m,T,nu,nx+1), d1, d2 (m), ok (m). */
void backward(int m, int T, int nx, int nu, const double *fz, const double *lz, const double *lzz,
              int lzz_per_step, const double *lfx, const double *lfxx, const double *mu,
              const double *lo, const double *hi, double *gains, double *d1, double *d2,
              signed char *ok) {
    const int n = nx + nu, a = nx + 1, N = a + nu;
    double P[a * a], W[a * N], Q[N * N], Hm[N * a], L[nu * nu > 0 ? nu * nu : 1];
    for (int i = 0; i < m; i++) {
        const double mui = mu[i];
        double s1 = 0.0, s2 = 0.0;
        int good = 1;
        /* P_T = [[lf_xx, lf_x], [lf_x', 0]] */
        for (int r = 0; r < nx; r++) {
            for (int c = 0; c < nx; c++) P[r * a + c] = lfxx[((long)i * nx + r) * nx + c];
            P[r * a + nx] = P[nx * a + r] = lfx[(long)i * nx + r];
        }
        P[nx * a + nx] = 0.0;
        for (int t = T - 1; t >= 0; t--) {
            const double *f = fz + ((long)i * T + t) * nx * n;  /* (nx, n): [f_x | f_u] */
            const double *g1 = lz + ((long)i * T + t) * n;
            const double *g2 = lzz + (lzz_per_step ? ((long)i * T + t) * n * n : 0);
            double *G = gains + ((long)i * T + t) * nu * a;
            /* fa (a, N) maps z = [dx, 1, du] to [dx', 1]: fa[r][c] for r < nx is f_x / 0 / f_u */
#define FA(r, c) ((r) == nx ? ((c) == nx ? 1.0 : 0.0) \
                            : ((c) < nx ? f[(r) * n + (c)] : ((c) == nx ? 0.0 : f[(r) * n + (c) - 1])))
            /* W = P fa, Q = fa' W + la */
            for (int r = 0; r < a; r++)
                for (int c = 0; c < N; c++) {
                    double acc = 0.0;
                    for (int s = 0; s < a; s++) acc += P[r * a + s] * FA(s, c);
                    W[r * N + c] = acc;
                }
            for (int r = 0; r < N; r++)
                for (int c = 0; c < N; c++) {
                    double acc = 0.0;
                    for (int s = 0; s < a; s++) acc += FA(s, r) * W[s * N + c];
                    /* la in the order [dx, 1, du]: lzz blocks, lz in the row and column of the 1 */
                    const int zr = r < nx ? r : r - 1, zc = c < nx ? c : c - 1;
                    double l;
                    if (r == nx && c == nx) l = 0.0;
                    else if (r == nx) l = g1[zc];
                    else if (c == nx) l = g1[zr];
                    else l = g2[zr * n + zc];
                    Q[r * N + c] = acc + l;
                }
#undef FA
            /* G = [K | k] = -(Q_uu + mu I)^-1 [Q_ux | Q_u] */
            if (nu == 1) {
                const double quu = Q[a * N + a];
                if (!(quu + mui > 0)) good = 0;
                const double den = (-mui) - quu;
                for (int c = 0; c < a; c++) G[c] = Q[a * N + c] / den;
            } else {
                for (int r = 0; r < nu; r++)
                    for (int c = 0; c <= r; c++) {
                        double v = Q[(a + r) * N + a + c] + (r == c ? mui : 0.0);
                        for (int s = 0; s < c; s++) v -= L[r * nu + s] * L[c * nu + s];
                        if (r == c) {
                            if (!(v > 0) || !isfinite(v)) { good = 0; v = NAN; }
                            L[r * nu + r] = sqrt(v);
                        } else {
                            L[r * nu + c] = v / L[c * nu + c];
                        }
                    }
                for (int c = 0; c < a; c++) {  /* solve L L' x = -Q_u(c) column by column */
                    double y[nu];
                    for (int r = 0; r < nu; r++) {
                        double v = -Q[(a + r) * N + c];
                        for (int s = 0; s < r; s++) v -= L[r * nu + s] * y[s];
                        y[r] = v / L[r * nu + r];
                    }
                    for (int r = nu - 1; r >= 0; r--) {
                        double v = y[r];
                        for (int s = r + 1; s < nu; s++) v -= L[s * nu + r] * G[s * a + c];
                        G[r * a + c] = v / L[r * nu + r];
                    }
                }
            }
            if (lo) {  /* k clamped to the box, the rows of K of clamped controls zeroed */
                const double *l = lo + ((long)i * T + t) * nu, *h = hi + ((long)i * T + t) * nu;
                for (int j = 0; j < nu; j++) {
                    const double k = G[j * a + nx];
                    double kc = k < l[j] ? l[j] : k;
                    kc = kc > h[j] ? h[j] : kc;
                    const double keep = kc == k ? 1.0 : 0.0;
                    for (int c = 0; c < nx; c++) G[j * a + c] *= keep;
                    G[j * a + nx] = kc;
                }
            }
            for (int j = 0; j < nu; j++) {
                const double kj = G[j * a + nx];
                s1 += Q[(a + j) * N + nx] * kj;
                double row = 0.0;
                for (int c = 0; c < nu; c++) row += Q[(a + j) * N + a + c] * G[c * a + nx];
                s2 += kj * row;
            }
            /* P_t = M' Q M, M = [[I], [G]]: H = Q M, P = M' H */
            for (int r = 0; r < N; r++)
                for (int c = 0; c < a; c++) {
                    double acc = Q[r * N + c];
                    for (int j = 0; j < nu; j++) acc += Q[r * N + a + j] * G[j * a + c];
                    Hm[r * a + c] = acc;
                }
            for (int r = 0; r < a; r++)
                for (int c = 0; c < a; c++) {
                    double acc = Hm[r * a + c];
                    for (int j = 0; j < nu; j++) acc += G[j * a + r] * Hm[(a + j) * a + c];
                    P[r * a + c] = acc;
                }
        }
        const double *G0 = gains + (long)i * T * nu * a;
        for (long e = 0; e < (long)T * nu * a; e++)
            if (!isfinite(G0[e])) good = 0;
        d1[i] = s1;
        d2[i] = s2;
        ok[i] = good && isfinite(s1) && isfinite(s2);
    }
}
"""


def backward_function() -> Any:
    """The compiled ``backward`` (``None`` where compiled kernels are off or failed), loaded once."""
    p, i = ctypes.c_void_p, ctypes.c_int
    return ckernels.fixed_function(
        BACKWARD_C, "ilqr backward", "backward", [i, i, i, i, p, p, p, i, p, p, p, p, p, p, p, p, p]
    )


__all__ = ["BACKWARD_C", "backward_function"]
