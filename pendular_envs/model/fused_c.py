"""C source of the fused iLQR solve (:mod:`pendular.agents.ilqr_fused`): the solver loop of
:func:`pendular.agents.ilqr_solver.solve` as one C function over the generated kernels.

The translation unit holds, in this order, the system's closed-loop rollout and line search
(:func:`.rollout_c.rollout_c_source`), its linearization (:func:`.linearize_c.jvp_c_source`),
the generic Riccati pass (:data:`.backward_c.BACKWARD_C`) and :data:`DRIVER`, which calls
them: the same C functions the Python loop calls through ctypes, so every derivative, gain,
rollout and accepted step has the bits of the Python loop's, and the loop's own arithmetic (the
convergence test, the regularization schedule, the pruning of the race, the best start) is
written here operation for operation as there.
"""

from __future__ import annotations

from pendular_envs.ckernels import PRELUDE
from pendular_envs.kernels import StepCode

from .backward_c import BACKWARD_C
from .linearize_c import jvp_c_source
from .rollout_c import FAST_FLAGS, rollout_c_source

#: indices into the driver's ``settings`` array
SETTINGS = (
    "tolerance",
    "accept_ratio",
    "reg_init",
    "reg_min",
    "reg_max",
    "reg_factor",
    "prune_catch_up",
    "prune_margin",
)

#: the generated kernels that only the driver calls (made static in the unit)
INTERNAL = ("rollouts", "line_search", "linearize", "backward", "pump")

#: codes of the starts in the driver's ``kind`` array: controls given, or made in the call
START_KINDS = {"given": 0, "lqr": 1, "pump+": 2, "pump-": 3}

#: the driver: ``solve`` (see :func:`fused_c_source`); NX, NU, NH come from the rollout's source
DRIVER = r"""
#include <stdlib.h>

#define NA (NX + 1)
#define NZ (NX + NU)

/* np.maximum / np.minimum of two numbers that are not NaN */
static inline double fmax2(double a, double b) { return a > b ? a : b; }
static inline double fmin2(double a, double b) { return a < b ? a : b; }

/* Tassa et al. 2012, Sec. II-F, as ilqr_backward.increase_regularization / decrease_regularization */
static void increase_reg(double *mu, double *delta, const double *set) {
    *delta = fmax2(set[5], *delta * set[5]);
    *mu = fmax2(set[3], *mu * *delta);
}
static void decrease_reg(double *mu, double *delta, const double *set) {
    *delta = fmin2(1.0 / set[5], *delta / set[5]);
    const double v = *mu * *delta;
    *mu = v >= set[3] ? v : 0.0;
}

/* The controls of a time-varying LQR stabilizer about (target, u = 0) from start x (the
   planner's _lqr_start): the linearization at the target spread over the horizon, the Riccati
   pass without regularization, the closed-loop rollout clipped to clip (or not: NULL). */
/* The cost Hessians at the states xs (n_states, NX) (bounded_hessians in ilqr.py): the constant
   lzz (NZ, NZ) per step into lzz_t (n_states - 1, NZ, NZ), lfxx (NX, NX) into lfxx_t at the last
   state, plus the state bounds' penalty curvature (physics.bound_penalty_curvature: 2 weight per
   end a component is strictly beyond) on the diagonal; nb bounds (index, lo, hi) rows. */
static void bounded_hessians(int n_states, const double *xs, const double *lzz, const double *lfxx, int nb,
                             const double *bounds, double weight, double *lzz_t, double *lfxx_t) {
    for (int t = 0; t < n_states; t++) {
        double *h = t < n_states - 1 ? lzz_t + (long)t * NZ * NZ : lfxx_t;
        const int n = t < n_states - 1 ? NZ : NX;
        memcpy(h, t < n_states - 1 ? lzz : lfxx, sizeof(double) * n * n);
        double diag[NX];
        for (int i = 0; i < NX; i++) diag[i] = 0.0;
        for (int k = 0; k < nb; k++) {
            const int i = (int)bounds[3 * k];
            const double lo = bounds[3 * k + 1], hi = bounds[3 * k + 2], x = xs[(long)t * NX + i];
            if (isfinite(hi)) diag[i] += x - hi > 0.0 ? 2.0 * weight : 0.0;
            if (isfinite(lo)) diag[i] += lo - x > 0.0 ? 2.0 * weight : 0.0;
        }
        for (int i = 0; i < NX; i++) h[i * n + i] += diag[i];
    }
}

static void lqr_start(int H, const double *x, const double *target, const double *hl, const double *hr,
                      const double *lzz, const double *lfxx, int nb, const double *bounds, double weight,
                      const double *clip_lo, const double *clip_hi, double *fz, double *lz, double *lzz_t,
                      double *G, double *xbar, double *ubar, double *xs, double *out_controls) {
    double pair[2 * NX], u0[NU], fz1[NX * NZ], lz1[NZ], st1[1], lfx1[NX], fin1[1];
    for (int i = 0; i < NX; i++) pair[i] = pair[NX + i] = target[i];
    for (int j = 0; j < NU; j++) u0[j] = 0.0;
    linearize(1, 1, pair, u0, hl, 0, fz1, lz1, st1, lfx1, fin1);
    for (int t = 0; t < H; t++) {
        memcpy(fz + (long)t * NX * NZ, fz1, sizeof fz1);
        memcpy(lz + (long)t * NZ, lz1, sizeof lz1);
    }
    double mu0 = 0.0, d1, d2, lfxx1[NX * NX];
    signed char ok;
    if (nb) {  /* the Hessians at the target, spread over the horizon like the derivatives */
        bounded_hessians(2, pair, lzz, lfxx, nb, bounds, weight, lzz_t, lfxx1);
        for (int t = 1; t < H; t++) memcpy(lzz_t + (long)t * NZ * NZ, lzz_t, sizeof(double) * NZ * NZ);
        backward(1, H, NX, NU, fz, lz, lzz_t, 1, lfx1, lfxx1, &mu0, NULL, NULL, G, &d1, &d2, &ok);
    } else {
        backward(1, H, NX, NU, fz, lz, lzz, 0, lfx1, lfxx, &mu0, NULL, NULL, G, &d1, &d2, &ok);
    }
    for (int t = 0; t <= H; t++) memcpy(xbar + (long)t * NX, target, sizeof(double) * NX);
    memset(ubar, 0, sizeof(double) * H * NU);
    const double one = 1.0;
    double c;
    rollouts(1, 1, H, x, ubar, G, xbar, hr, clip_lo, clip_hi, &one, &c, xs, out_controls);
}

/* The whole multi-start solve of ilqr_solver.solve: B problems x S starts = M members, member
   m = b S + s.  In: x0 (M, NX), h_lin (row b at h_lin + b h_lin_stride: the linearization's
   hoisted design), h_roll (M, NH) (the rollouts'), lzz (NZ, NZ) and lfxx (NX, NX) (constant
   cost Hessians, plus the penalty curvature of nb state bounds (index, lo, hi) of weight),
   target (NX), lim (2 M NU: each member's lo, then each member's hi) or NULL, clip (2 B NU: each
   problem's lo, then hi: the LQR start's box) or NULL, steps (A), settings (SETTINGS of
   ilqr_fused_c.py), kind (S: START_KINDS of ilqr_fused_c.py; the LQR and pumping starts are made
   here), he (B, NE) (the energy's hoisted design), push (B, NU), pump
   (kick steps, energy stride, gain), controls (M, H, NU) the given starts.  Out: controls,
   states (M, H+1, NX), cost, gains (M, H, NU, NA), mu, iterations, converged (M), history
   (M, max_iter + 1) with hist_len (M), winner (B, the member).  Returns 0, or -1 where memory
   ran out. */
int solve(int B, int S, int H, int max_iter, int prune, const double *x0, const double *h_lin, int h_lin_stride,
          const double *h_roll, const double *lzz, const double *lfxx, int nb, const double *bounds, double weight,
          const double *target, const double *lim, const double *clip, int A, const double *steps,
          const double *set, const signed char *kind, const double *he, const double *push,
          const double *pump_set, double *controls, double *states, double *cost, double *gains, double *mu,
          long long *iterations, signed char *converged, double *history, long long *hist_len,
          long long *winner) {
    const int M = B * S;
    const long nxs = (long)(H + 1) * NX, nus = (long)H * NU, ngs = (long)H * NU * NA;
    const double tol = set[0], accept_ratio = set[1];
    const double *lo = lim ? lim : NULL, *hi = lim ? lim + (long)M * NU : NULL;
    double *fz = malloc(sizeof(double) * ((long)H * NX * NZ + (long)H * NZ * (NZ + 1) + H + 2 * nus + ngs + 3 * nxs
                                          + nus));
    double *delta = malloc(sizeof(double) * 3 * (M + B));
    signed char *flags = malloc((size_t)2 * M + 1);
    double *xbar0 = calloc((size_t)M * nxs + 1, sizeof(double));
    if (!fz || !delta || !flags || !xbar0) {
        free(fz); free(delta); free(flags); free(xbar0);
        return -1;
    }
    double *lz = fz + (long)H * NX * NZ, *lzz_t = lz + (long)H * NZ, *stage = lzz_t + (long)H * NZ * NZ;
    double *lo_t = stage + H, *hi_t = lo_t + nus;
    double *G = hi_t + nus, *ls_states = G + ngs, *xbar = ls_states + nxs, *xs = xbar + nxs, *ls_controls = xs + nxs;
    double *previous = delta + M, *ones = previous + M, *best = ones + M;
    signed char *active = flags, *was = flags + M;
    double lfx[NX], lfxx_t[NX * NX], fin;

    for (int m = 0; m < M; m++) {
        const int s = m % S, b = m / S;
#if HAS_PUMP
        if (kind[s] == 2 || kind[s] == 3) {  /* pumping.pumping_controls, zero-filled first */
            memset(controls + m * nus, 0, sizeof(double) * nus);
            pump(1, H, x0 + (long)m * NX, h_roll + (long)m * NH, he + (long)b * NE, target, push + (long)b * NU,
                 kind[s] == 2 ? 1.0 : -1.0, (int)pump_set[0], (int)pump_set[1], pump_set[2], controls + m * nus);
        }
#else
        (void)he; (void)push; (void)pump_set;
#endif
        if (kind[s] == 1) {
            lqr_start(H, x0 + (long)m * NX, target, h_lin + (long)b * h_lin_stride, h_roll + (long)m * NH, lzz,
                      lfxx, nb, bounds, weight, clip ? clip + (long)b * NU : NULL,
                      clip ? clip + ((long)B + b) * NU : NULL, fz, lz, lzz_t, G, xbar,
                      ls_controls, xs, controls + m * nus);
        }
        if (lim) {  /* np.clip(controls0, lo, hi) */
            double *u = controls + m * nus;
            const double *lm = lo + (long)m * NU, *hm = hi + (long)m * NU;
            for (long e = 0; e < nus; e++) {
                const int j = (int)(e % NU);
                u[e] = fmin2(fmax2(u[e], lm[j]), hm[j]);
            }
        }
        ones[m] = 1.0;
    }
    /* the starts' rollouts (zero gains about zero states: the controls as they are) */
    memset(gains, 0, sizeof(double) * M * ngs);
    rollouts(M, 1, H, x0, controls, gains, xbar0, h_roll, lo, hi, ones, cost, states, controls);
    for (int m = 0; m < M; m++) {
        history[(long)m * (max_iter + 1)] = cost[m];
        hist_len[m] = 1;
        mu[m] = set[2];
        delta[m] = 1.0;
        iterations[m] = 0;
        converged[m] = 0;
        active[m] = isfinite(cost[m]) ? 1 : 0;
    }
    for (;;) {
        int any = 0;
        for (int m = 0; m < M; m++) {
            active[m] = active[m] && iterations[m] < max_iter;
            was[m] = active[m];
            any |= active[m];
            previous[m] = cost[m];
        }
        if (!any) break;
        for (int m = 0; m < M; m++) {
            if (!was[m]) continue;
            double *xm = states + m * nxs, *um = controls + m * nus;
            iterations[m] += 1;
            linearize(1, H, xm, um, h_lin + (long)(m / S) * h_lin_stride, 0, fz, lz, stage, lfx, &fin);
            if (lim)
                for (long e = 0; e < nus; e++) {
                    const int j = (int)(e % NU);
                    lo_t[e] = lo[(long)m * NU + j] - um[e];
                    hi_t[e] = hi[(long)m * NU + j] - um[e];
                }
            double d1, d2;
            signed char ok;
            if (nb) bounded_hessians(H + 1, xm, lzz, lfxx, nb, bounds, weight, lzz_t, lfxx_t);
            backward(1, H, NX, NU, fz, lz, nb ? lzz_t : lzz, nb != 0, lfx, nb ? lfxx_t : lfxx, mu + m,
                     lim ? lo_t : NULL, lim ? hi_t : NULL, G, &d1, &d2, &ok);
            if (!ok) {  /* Q_uu not positive definite, or overflow: raise mu */
                increase_reg(mu + m, delta + m, set);
                continue;
            }
            memcpy(gains + m * ngs, G, sizeof(double) * ngs);
            const double expected = -(d1 + 0.5 * d2);
            const double scale = fmax2(fabs(cost[m]), 1e-12);
            const int small = expected <= tol * scale;
            if (expected <= 1e-14 * scale) {  /* the model predicts (almost) nothing more */
                converged[m] = 1;
                active[m] = 0;
                continue;
            }
            const long long row = m;
            signed char acc;
            double new_cost;
            line_search(1, &row, H, x0, controls, gains, states, h_roll, lo, hi, A, steps, cost, &d1, &d2,
                        accept_ratio, &acc, &new_cost, ls_states, ls_controls);
            int flat = small;
            if (acc) {
                const double rel = (cost[m] - new_cost) / fmax2(fabs(cost[m]), 1e-12);
                memcpy(xm, ls_states, sizeof(double) * nxs);
                memcpy(um, ls_controls, sizeof(double) * nus);
                cost[m] = new_cost;
                decrease_reg(mu + m, delta + m, set);
                flat = small && rel <= tol;
            }
            if (flat) {
                converged[m] = 1;
                active[m] = 0;
            } else if (!acc) {
                increase_reg(mu + m, delta + m, set);
            }
        }
        for (int m = 0; m < M; m++)
            if (was[m]) history[(long)m * (max_iter + 1) + hist_len[m]++] = cost[m];
        if (prune && S > 1) {
            /* the race: stop a start above a converged one of its problem that cannot catch up
               soon or is within prune_margin of it */
            for (int b = 0; b < B; b++) {
                best[b] = INFINITY;
                for (int s = 0; s < S; s++)
                    if (converged[b * S + s] && cost[b * S + s] < best[b]) best[b] = cost[b * S + s];
            }
            for (int m = 0; m < M; m++) {
                if (!active[m]) continue;
                const double bc = best[m / S], gap = cost[m] - bc;
                const int same = gap <= set[7] * fabs(bc);
                const int hopeless = gap > set[6] * (previous[m] - cost[m]);
                if (gap >= 0 && (same || hopeless)) active[m] = 0;
            }
        }
        for (int m = 0; m < M; m++)  /* mu beyond its bound: give up on that member */
            if (was[m] && mu[m] > set[4]) active[m] = 0;
    }
    /* the best start per problem: the lowest cost, costs within tol of it equal, then a
       converged start, then the earlier one */
    for (int b = 0; b < B; b++) {
        double lowest = INFINITY;
        for (int s = 0; s < S; s++) {
            const double c = cost[b * S + s];
            const double v = isfinite(c) ? c : INFINITY;
            if (v < lowest) lowest = v;
        }
        const double thr = tol * fmax2(fabs(lowest), 1e-12);
        int first_equal = -1, first_converged = -1;
        for (int s = 0; s < S; s++) {
            const double c = cost[b * S + s];
            const double v = isfinite(c) ? c : INFINITY;
            if (v - lowest <= thr || v == lowest) {
                if (first_equal < 0) first_equal = s;
                if (converged[b * S + s] && first_converged < 0) first_converged = s;
            }
        }
        winner[b] = (long long)b * S + (first_converged >= 0 ? first_converged : first_equal);
    }
    free(fz); free(delta); free(flags); free(xbar0);
    return 0;
}
"""


def fused_c_source(code: StepCode, pump: str | None = None, n_energy: int = 0) -> str:
    """The translation unit of ``solve``: the rollouts, the linearization and the Riccati pass of
    the system, and its pumping rollout (``pump``: :func:`.pump_c.pump_c_source`'s, whose
    energy carries ``n_energy`` hoisted values; ``None``: a system without pumping starts), each
    generator's own source (the shared prelude once), and :data:`DRIVER`."""
    rollouts = rollout_c_source(code)
    assert rollouts.startswith(PRELUDE), "a generated source starts with the shared prelude"
    parts = [PRELUDE + FAST_FLAGS + rollouts[len(PRELUDE) :]]
    for source in (jvp_c_source(code), pump):
        if source is not None:
            assert source.startswith(PRELUDE), "a generated source starts with the shared prelude"
            parts.append(source[len(PRELUDE) :])
    defines = [f"#define HAS_PUMP {int(pump is not None)}", f"#define NE {max(n_energy, 1)}"]
    unit = "\n".join([*parts, BACKWARD_C, *defines, DRIVER])
    # the kernels internal to the unit: the compiler specializes them to the driver's calls
    # (nx, nu and m = 1 known: the Riccati pass's loops unrolled); no operation changes
    for name in INTERNAL if pump is not None else INTERNAL[:-1]:
        assert unit.count(f"\nvoid {name}(") == 1, name
        unit = unit.replace(f"\nvoid {name}(", f"\nstatic void {name}(")
    return unit


__all__ = ["DRIVER", "SETTINGS", "START_KINDS", "fused_c_source"]
