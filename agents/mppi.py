"""Model predictive path integral control (paper section IV-A-2, Algorithm 2).

One MPPI iteration on a control sequence ``u_{0:T-1}`` (``T`` steps, ``nu`` controls)::

    eps^k_t ~ N(0, Sigma),  Sigma = diag(sigma^2)          fresh for every k, t and iteration
    v^k_t   = clip(u_t + eps^k_t)                            (the env clips torques; eps := v - u)
    S_k     = J(v^k) + lambda * sum_t u_t' Sigma^-1 eps^k_t   (Algorithm 2, line 8)
    w_k     = exp(-(S_k - min S) / temperature) / eta        (lines 12-15)
    u_t    += sum_k w_k eps^k_t                              (line 17)

``J`` is the paper's exact cost ``sum_t l(x_t, v_t) + l_f(x_T)`` of the rollout of
``v^k`` on the env's physics.  This is not Algorithm 2 line 8's indexing as printed,
``J_k += l(x_{t+1}, u_{t+1})`` then ``+ l_f(x_{T+1})``: that charges each stage at the
*next* state with the *unperturbed* next control (the same for every sample, so the
samples' control effort would enter their scores only through the lambda term),
charges ``x_{T+1}`` twice and needs an undefined ``u_{T+1}``.  A sample is scored
here by the cost that the planner minimizes, the task's J of its own controls.

All K samples are one batched rollout of the model layer
(:func:`pendular_envs.model.rollouts.open_loop_costs`): one compiled call over the system's
traced step where compiled kernels are on, else the states as tuples of NumPy arrays of shape
``(K, 1)`` pushed through the traced NumPy kernels (the very ``System.step`` that the env and
the torch twin run; the physics is generic over the scalar type), the same bits.  Not torch:
at K ~ 1000 the rollout is bound by per-operation overhead, which is 2-3x lower in NumPy on a
CPU (see ``bench/mppi.py``) and absent in C; nothing here needs gradients.

Temperature.  Algorithm 2 uses ``temperature = lambda``.  The paper's costs are
in the thousands and their spread across samples in the hundreds, so
``lambda = 1`` puts all weight on the single best sample.  With
``temperature="ess"`` (the default) the temperature is ``lambda * s`` with the
scale ``s`` found by bisection so that the weights' effective sample size
``1 / sum_k w_k^2`` equals ``target_ess * K``; ``temperature="fixed"`` is the
paper's ``temperature = lambda``.  The control-cost term keeps ``lambda`` itself
(cost units): it is the information-theoretic prior ``lambda/2 u' Sigma^-1 u``
pulling towards the zero-control base distribution, and scaling it with the
adapted temperature would turn that prior into a penalty far larger than the
task's own control cost.

Non-finite sample costs (a diverging sample) get weight zero; if no sample is
finite the iteration leaves ``u`` unchanged.

Modes.  ``mode="receding"`` (the default) is the paper's MPC: optimize a window
of ``planning_horizon`` controls from the current state for
``iterations_per_step`` iterations, apply the first control, shift the window
left and append the next control of the warm start (zero without one).  The
defaults (window 30, 10 iterations per step with sigma decaying 10 -> 1.3 within
each step, ESS 1% of K) are what meets the quality targets on both robots: the
re-planning from the reached state is feedback, which the unstable acrobot
needs.  ``mode="open-loop"`` iterates on the whole horizon from the start state
(sigma decaying over iterations, warm start) and returns the best sequence it
evaluated: best on the pendulum (J within 0.2% of iLQR), but on the acrobot a
49-step open-loop sequence is too ill-conditioned for isotropic sampling (it
stalls near J = 4700).  :meth:`MPPI.paper` is the paper's setting.

The lambda term uses the base distribution's covariance ``Sigma_0 =
diag(sigma^2)`` (the first iteration's; the paper's Sigma).  Its fixed point
minimizes ``J + lambda/2 sum_t u_t' Sigma_0^-1 u_t``; with the current, decayed
``Sigma_i`` that prior would grow like ``1 / sigma_i^2`` and dominate the
task's own control cost (measured on the pendulum: J 1249 instead of 1209).
With a constant sigma (the paper) the two are the same.

Not repeated from the authors' code: their one noise draw reused at every step,
the missing lambda term, the in-place modification of the caller's warm start,
and the applied control wrapped back into the window's tail by ``np.roll``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from pendular_envs import PendularEnv
from pendular_envs.model.rollouts import open_loop_costs

from .base import Planner, PlanResult

MODES = ("open-loop", "receding")
#: sigma_decay by mode: open loop, per iteration over the whole run; receding, per
#: iteration within each applied step (sigma restarts at ``sigma`` every step)
DEFAULT_SIGMA_DECAY = {"open-loop": 0.98, "receding": 0.8}
TEMPERATURES = ("ess", "fixed")
#: the most samples per iteration: K rollouts of the (window, nx) states are one batch, so K
#: multiplies the memory (10**5 samples of a 30-step acrobot window: about 100 MB per array)
MAX_SAMPLES = 100_000
#: the most sample-steps (K x window) of one batch: 10**8 is 0.8 GB per float64 component
MAX_SAMPLE_STEPS = 10**8


@dataclass
class MPPIResult(PlanResult):
    """Outcome of :meth:`MPPI.plan`.

    ``states (H+1, nx)``, ``controls (H, nu)``: the returned (open-loop) or executed
    (receding) sequence and its states on the twin; ``cost``: its exact paper cost J.
    ``cost_history``: open loop, the nominal sequence's cost before each iteration and
    after the last (index 0: the initial guess); receding, at each applied step the cost of
    the incoming (shifted, warm-started) window from the reached state, before that step's
    iterations (windows shrink at the end of the horizon).  ``best_history``: lowest cost evaluated so far (open loop).
    ``temperatures``, ``ess``: per iteration.  ``sigma``: noise scale per iteration.
    """

    best_history: list[float] | None = None
    temperatures: list[float] | None = None
    ess: list[float] | None = None
    sigma: list[float] | None = None
    mode: str = "open-loop"


@dataclass(frozen=True)
class MPPIWeights:
    """Importance weights of one iteration (Algorithm 2, lines 8 and 12-15)."""

    weights: np.ndarray  # (K,), sums to 1, zero for non-finite samples
    augmented_costs: np.ndarray  # S_k = J_k + lambda sum_t u_t' Sigma^-1 eps_t (K,), inf if non-finite
    temperature: float
    ess: float  # 1 / sum w^2
    finite: int  # number of samples with a finite cost


def control_cost_term(controls: np.ndarray, noise: np.ndarray, sigma: np.ndarray, lam: float) -> np.ndarray:
    """``lambda * sum_t u_t' Sigma^-1 eps^k_t`` for every sample.

    controls ``(T, nu)``, noise ``(T, nu, K)``, sigma ``(nu,)`` (Sigma = diag(sigma^2)) -> ``(K,)``.
    """
    return lam * np.einsum("tj,tjk->k", controls / (sigma * sigma), noise)


def ess_of(shifted: np.ndarray, temperature: float) -> float:
    w = np.exp(-shifted / temperature)
    return float(w.sum() ** 2 / (w * w).sum())


def ess_temperature(shifted: np.ndarray, target: float, iters: int = 40) -> float:
    """Temperature ``tau`` with ``ESS(exp(-shifted / tau)) ~= target`` (bisection in log tau).

    ``shifted``: finite costs minus their minimum (>= 0, at least one zero).  ESS grows
    monotonically with tau from (number of zeros) to len(shifted).
    """
    positive = shifted[shifted > 0]
    if positive.size == 0 or target <= shifted.size - positive.size:
        return 1.0  # all equal (any temperature) or target already met as tau -> 0
    lo = math.log(float(positive.min()) * 1e-3)
    hi = math.log(float(positive.max()) * 1e3)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if ess_of(shifted, math.exp(mid)) < target:
            lo = mid
        else:
            hi = mid
        if hi - lo < 0.02:  # 2% in temperature is plenty
            break
    return math.exp(0.5 * (lo + hi))


def mppi_weights(
    costs: np.ndarray,
    controls: np.ndarray,
    noise: np.ndarray,
    sigma: np.ndarray,
    lam: float,
    temperature: str = "ess",
    target_ess: float = 0.05,
) -> MPPIWeights:
    """Weights of Algorithm 2 (lines 8, 12-15) with the temperature rule of this module.

    costs ``(K,)`` (J of each perturbed rollout, may contain NaN/inf), controls ``(T, nu)``,
    noise ``(T, nu, K)``, sigma ``(nu,)``.  ``temperature="fixed"``: tau = lambda (the paper);
    ``"ess"``: tau = lambda * s with s set so that ESS = target_ess * (number of finite samples).
    """
    augmented = costs + control_cost_term(controls, noise, sigma, lam)
    finite = np.isfinite(augmented)
    n_finite = int(finite.sum())
    k = costs.shape[0]
    if n_finite == 0:
        return MPPIWeights(np.zeros(k), np.full(k, np.inf), float("nan"), 0.0, 0)
    augmented = np.where(finite, augmented, np.inf)
    beta = float(augmented[finite].min())
    shifted = augmented[finite] - beta
    if temperature == "fixed":
        tau = lam
    else:
        tau = lam * ess_temperature(shifted / lam, max(1.0, target_ess * n_finite))
    w = np.zeros(k)
    w[finite] = np.exp(-shifted / tau)
    w /= w.sum()
    return MPPIWeights(w, augmented, float(tau), float(1.0 / (w * w).sum()), n_finite)


def rollout_costs(system: Any, design: Any, x0: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """Exact cost J of every column of ``controls (T, nu, K)`` from ``x0 (nx,)``: ``(K,)``.

    The model's open-loop rollouts (:func:`pendular_envs.model.rollouts.open_loop_costs`: every
    sample in one compiled call, else one NumPy loop over all samples); the window's last state
    pays the final cost.  Diverging samples come out ``inf`` and get weight zero.
    """
    k = controls.shape[-1]
    ubar = np.ascontiguousarray(np.moveaxis(controls, 2, 0), dtype=np.float64)  # (K, T, nu)
    start = np.broadcast_to(np.asarray(x0, dtype=np.float64), (k, system.nx))
    return open_loop_costs(system, design, start, ubar)


@dataclass(frozen=True)
class MPPISettings:
    """Settings of :class:`MPPI` (every keyword of its constructor; see its docstring)."""

    #: K, samples per iteration
    num_samples: int = 1000
    #: seed of the agent's own ``numpy.random.Generator`` (re-seeded by ``reset(seed)``)
    seed: int | None = 0
    #: ``"receding"`` (the paper's MPC) or ``"open-loop"`` (iterate on the whole horizon)
    mode: str = "receding"
    #: open loop: number of iterations (an upper bound with ``tol``)
    iterations: int = 250
    #: initial noise standard deviation per control (scalar or ``(nu,)``)
    sigma: Any = 10.0
    #: sigma at iteration i is ``max(sigma_min, sigma * sigma_decay**i)``; ``None``: 0.98 open
    #: loop (over iterations), 0.8 receding (over the iterations of each step)
    sigma_decay: float | None = None
    sigma_min: float = 0.3
    #: the paper's lambda (cost units), in the control-cost term and the temperature
    lambda_: float = 1.0
    #: ``"ess"`` (adaptive) or ``"fixed"`` (tau = lambda, the paper)
    temperature: str = "ess"
    #: with ``"ess"``: the weights' effective sample size as a fraction of K
    target_ess: float = 0.01
    #: receding: the window length (``None``: the whole remaining horizon)
    planning_horizon: int | None = 30
    #: receding: iterations on the window before each applied control
    iterations_per_step: int = 10
    #: open loop: iterations of each re-plan in ``predict``
    replan_iterations: int = 10
    #: clip sampled controls to the env's control limits
    clip: bool = True
    #: open loop: converged when the best cost improved by at most ``tol`` (relative) over the
    #: last ``patience`` iterations; ``stop_early`` then stops there
    tol: float = 1e-4
    patience: int = 30
    stop_early: bool = False
    #: open loop: return the lowest-cost sequence evaluated instead of the last iterate
    keep_best: bool = True


class MPPI(Planner):
    """MPPI planner on an env's physics (see the module docstring for the algorithm).

    Parameters
    ----------
    env: a gym env of ``pendular_envs`` (wrappers allowed).
    num_samples: K, samples per iteration.
    seed: seed of the agent's own ``numpy.random.Generator`` (re-seeded by ``reset(seed)``).
    mode: ``"receding"`` (the paper's MPC, default) or ``"open-loop"`` (iterate on the whole horizon).
    iterations: open loop, number of iterations (upper bound with ``tol``).
    sigma: initial noise standard deviation per control [N m] (scalar or ``(nu,)``).
    sigma_decay, sigma_min: sigma at iteration i is ``max(sigma_min, sigma * sigma_decay**i)``
        (open loop: over iterations, default decay 0.98; receding: over the iterations of
        each step, default 0.8).
    lambda_: the paper's lambda (cost units), in the control-cost term and the temperature.
    temperature: ``"ess"`` (adaptive, default) or ``"fixed"`` (tau = lambda, the paper).
    target_ess: with ``"ess"``, the weights' effective sample size as a fraction of K.
    planning_horizon: receding, the window length (None: the whole remaining horizon).
    iterations_per_step: receding, iterations on the window before each applied control.
    replan_iterations: open loop, iterations of each re-plan in :meth:`predict`.
    clip: clip sampled controls to the env's control limits (the env clips actions, so the
        twin's cost is then the env's cost).
    tol, patience: open loop, ``converged`` when the best cost improved by at most ``tol``
        (relative) over the last ``patience`` iterations; ``stop_early`` then stops there.
    keep_best: open loop, return the lowest-cost sequence evaluated (nominal iterates and
        samples) instead of the last iterate.
    """

    def __init__(
        self, env: gym.Env | PendularEnv, num_samples: int = 1000, seed: int | None = 0, **settings: Any
    ) -> None:
        known = [f.name for f in dataclasses.fields(MPPISettings)]
        unknown = set(settings) - set(known)
        if unknown:
            raise ValueError(f"unknown MPPI setting(s) {sorted(unknown)}; known: {known}")
        s = MPPISettings(num_samples=num_samples, seed=seed, **settings)
        super().__init__(env)
        nu = self.base_env.system.nu
        self.num_samples = _positive_int("num_samples", s.num_samples)
        if self.num_samples > MAX_SAMPLES:
            raise ValueError(
                f"num_samples must be at most {MAX_SAMPLES:,} (pendular.agents.mppi.MAX_SAMPLES: "
                f"each iteration rolls out every sample's window at once), got {self.num_samples:,}"
            )
        if s.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {s.mode!r}")
        self.mode = s.mode
        self.iterations = _positive_int("iterations", s.iterations)
        sig = np.broadcast_to(np.asarray(s.sigma, dtype=np.float64), (nu,)).copy()
        if not (np.all(np.isfinite(sig)) and np.all(sig > 0)):
            raise ValueError(f"sigma must be finite and in (0, inf) (scalar or {nu} values), got {s.sigma!r}")
        self.sigma = sig
        decay = DEFAULT_SIGMA_DECAY[s.mode] if s.sigma_decay is None else s.sigma_decay
        self.sigma_decay = _in_range("sigma_decay", decay, 0.0, 1.0, closed_low=False)
        self.sigma_min = _in_range("sigma_min", s.sigma_min, 0.0, math.inf, closed_low=False)
        self.lambda_ = _in_range("lambda_", s.lambda_, 0.0, math.inf, closed_low=False)
        if s.temperature not in TEMPERATURES:
            raise ValueError(f"temperature must be one of {TEMPERATURES}, got {s.temperature!r}")
        self.temperature = s.temperature
        self.target_ess = _in_range("target_ess", s.target_ess, 0.0, 1.0, closed_low=False)
        if s.planning_horizon is not None:
            _positive_int("planning_horizon", s.planning_horizon)
        self.planning_horizon = s.planning_horizon
        window = self.base_env.system.horizon
        if s.mode == "receding" and s.planning_horizon is not None:
            window = min(window, s.planning_horizon)
        if self.num_samples * window > MAX_SAMPLE_STEPS:
            raise ValueError(
                f"num_samples x window must be at most {MAX_SAMPLE_STEPS:,} (pendular.agents.mppi.MAX_SAMPLE_STEPS: "
                f"one batch rolls out every sample's window), got {self.num_samples:,} x {window:,}"
            )
        self.iterations_per_step = _positive_int("iterations_per_step", s.iterations_per_step)
        if isinstance(s.replan_iterations, bool) or not isinstance(s.replan_iterations, int) or s.replan_iterations < 0:
            raise ValueError(f"replan_iterations must be an integer >= 0, got {s.replan_iterations!r}")
        self.replan_iterations = s.replan_iterations
        self.clip = bool(s.clip)
        self.tol = _in_range("tol", s.tol, 0.0, math.inf)
        self.patience = _positive_int("patience", s.patience)
        self.stop_early = bool(s.stop_early)
        self.keep_best = bool(s.keep_best)
        self.seed = s.seed
        self.rng = np.random.default_rng(s.seed)
        #: the settings this planner was built with (``sigma_decay`` resolved for the mode)
        self.settings = dataclasses.replace(s, sigma_decay=self.sigma_decay)
        self._mpc: dict[str, Any] | None = None

    @classmethod
    def paper(cls, env: gym.Env | PendularEnv, seed: int | None = 0, **overrides: Any) -> MPPI:
        """The paper's MPPI: Algorithm 2 (receding horizon, one iteration per applied control,
        the temperature fixed at lambda) with the authors' code's hyperparameters, since the
        paper states none: K = 1000 samples, a window of 10 steps, sigma = 10 (constant),
        lambda = 1.  From the authors' code, not from the paper: those four numbers only."""
        settings: dict[str, Any] = dict(
            num_samples=1000,
            mode="receding",
            planning_horizon=10,
            iterations_per_step=1,
            sigma=10.0,
            sigma_decay=1.0,
            lambda_=1.0,
            temperature="fixed",
        )
        settings.update(overrides)
        return cls(env, seed=seed, **settings)

    def _new_episode(self) -> None:
        super()._new_episode()
        self._mpc = None

    def reset(self, seed: int | None = None) -> None:
        """Forget the MPC state; with a seed, restart the noise generator from it."""
        if seed is not None:
            self.seed = seed
            self.rng = np.random.default_rng(seed)
        self._mpc = None

    # ---- problem data -----------------------------------------------------------------------
    @property
    def horizon(self) -> int:
        return self.base_env.horizon

    def _bounds(self) -> Any:
        """The control limit: a float when every control shares it (or ``inf`` without
        clipping), else the ``(nu,)`` array of per-control limits."""
        return self.base_env.max_torque if self.clip else math.inf

    def _design(self, design: Any) -> Any:
        try:
            d = self.base_env.robot.design_cls.coerce(design, self.base_env.design)
        except ValueError as err:
            raise ValueError(f"design: {err}") from None
        try:
            return d.map(lambda v: float(v.detach()) if isinstance(v, torch.Tensor) else float(v))
        except (TypeError, ValueError, RuntimeError):
            raise ValueError(f"design must have scalar fields (MPPI plans one design at a time), got {d}") from None

    def _x0(self, x0: Any) -> np.ndarray:
        nx = self.base_env.system.nx
        if x0 is None:
            return np.array(self.base_env.system.start, dtype=np.float64)
        x = np.asarray(x0.detach() if isinstance(x0, torch.Tensor) else x0, dtype=np.float64)
        if x.shape != (nx,) or not np.all(np.isfinite(x)):
            raise ValueError(f"x0 must be {nx} finite numbers {self.base_env.robot.state_names}, got {x0!r}")
        return x.copy()

    def _init(self, init: Any, horizon: int) -> np.ndarray:
        nu = self.base_env.system.nu
        if init is None:
            return np.zeros((horizon, nu))
        u = np.asarray(init.detach() if isinstance(init, torch.Tensor) else init, dtype=np.float64)
        if u.shape != (horizon, nu):
            raise ValueError(f"init must have shape (H, nu) = ({horizon}, {nu}), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError("init contains NaN or infinite values")
        # a copy: the caller's warm start is never modified (the authors' code corrupted
        # stored co-design trajectories by updating it in place)
        return np.clip(u, -self._bounds(), self._bounds())

    def _sigma_at(self, i: int) -> np.ndarray:
        return np.maximum(self.sigma_min, self.sigma * self.sigma_decay**i) if self.sigma_decay < 1 else self.sigma

    # ---- one iteration ------------------------------------------------------------------------
    def _iterate(
        self, system: Any, design: Any, x0: np.ndarray, u: np.ndarray, sigma: np.ndarray, with_nominal: bool
    ) -> dict[str, Any]:
        """One MPPI iteration on ``u (T, nu)`` (returns the new controls, not in place).

        With ``with_nominal`` the current ``u`` rides along as one extra noise-free column of
        the same batched rollout (its cost is the iteration's history entry; it takes no
        part in the weights).
        """
        t, nu = u.shape
        k = self.num_samples
        bound = self._bounds()
        # fresh noise for every sample, time step and iteration, from the agent's generator
        noise = self.rng.standard_normal((t, nu, k))
        noise *= sigma[None, :, None]
        # one (T, nu, K [+1]) batch, filled in place (no concatenation, few temporaries)
        batch = np.empty((t, nu, k + 1 if with_nominal else k))
        perturbed = batch[:, :, :k]
        np.add(u[:, :, None], noise, out=perturbed)
        if np.ndim(bound):  # one limit per control: broadcast over (T, nu, K)
            np.clip(perturbed, -bound[:, None], bound[:, None], out=perturbed)
            np.subtract(perturbed, u[:, :, None], out=noise)
        elif bound < math.inf:
            np.clip(perturbed, -bound, bound, out=perturbed)
            np.subtract(perturbed, u[:, :, None], out=noise)
        if with_nominal:
            batch[:, :, k] = u
        costs = rollout_costs(system, design, x0, batch)
        sample_costs = costs[:k]
        # the lambda term uses the base distribution's covariance Sigma_0 = diag(sigma_0^2)
        # (module docstring): with the current, decayed Sigma_i its implied prior
        # lambda/2 u' Sigma_i^-1 u would grow like 1 / sigma_i^2
        weights = mppi_weights(sample_costs, u, noise, self.sigma, self.lambda_, self.temperature, self.target_ess)
        if weights.finite:
            new_u = u + np.einsum("k,tjk->tj", weights.weights, noise)
            best_k = int(np.argmin(sample_costs))
        else:
            new_u, best_k = u.copy(), -1
        return {
            "controls": new_u,
            "nominal_cost": float(costs[k]) if with_nominal else float("nan"),
            "best_cost": float(sample_costs[best_k]) if best_k >= 0 else math.inf,
            "best_controls": perturbed[:, :, best_k].copy() if best_k >= 0 else None,
            "weights": weights,
        }

    # ---- open loop ----------------------------------------------------------------------------
    def _optimize(self, system: Any, design: Any, x0: np.ndarray, u: np.ndarray, iterations: int) -> dict[str, Any]:
        u = u.copy()
        history: list[float] = []
        best_history: list[float] = []
        temps: list[float] = []
        esses: list[float] = []
        sigmas: list[float] = []
        best_cost, best_u = math.inf, u.copy()
        converged = False
        done = 0
        for i in range(iterations):
            sigma = self._sigma_at(i)
            step = self._iterate(system, design, x0, u, sigma, with_nominal=True)
            nominal = step["nominal_cost"]
            history.append(nominal)
            if nominal < best_cost:
                best_cost, best_u = nominal, u.copy()
            if self.keep_best and step["best_cost"] < best_cost:
                best_cost, best_u = step["best_cost"], step["best_controls"]
            best_history.append(best_cost)
            temps.append(step["weights"].temperature)
            esses.append(step["weights"].ess)
            sigmas.append(float(sigma.max()))
            u = step["controls"]
            done = i + 1
            converged = self._stalled(best_history)
            if self.stop_early and converged:
                break
        final = float(rollout_costs(system, design, x0, u[:, :, None])[0])
        history.append(final)
        if final < best_cost or not self.keep_best:
            best_cost, best_u = final, u
        best_history.append(best_cost)
        return {
            "controls": best_u,
            "history": history,
            "best_history": best_history,
            "temperatures": temps,
            "ess": esses,
            "sigma": sigmas,
            "iterations": done,
            "converged": converged,
        }

    def _stalled(self, best_history: list[float]) -> bool:
        """Best cost improved by at most ``tol`` (relative) over the last ``patience`` iterations."""
        if len(best_history) <= self.patience:
            return False
        before, now = best_history[-1 - self.patience], best_history[-1]
        return math.isfinite(before) and before - now <= self.tol * abs(before)

    # ---- receding horizon -------------------------------------------------------------------
    def _window(self, remaining: int) -> int:
        return remaining if self.planning_horizon is None else min(self.planning_horizon, remaining)

    def _receding_step(
        self, system: Any, design: Any, x: np.ndarray, window: np.ndarray
    ) -> tuple[np.ndarray, list[Any], float]:
        """Iterate ``iterations_per_step`` times on the window from state ``x``.

        Also returns the cost of the incoming (warm-started) window, evaluated for free as
        an extra noise-free column of the first iteration's batch.
        """
        logs = []
        incoming = math.nan
        for i in range(self.iterations_per_step):
            step = self._iterate(system, design, x, window, self._sigma_at(i), with_nominal=i == 0)
            if i == 0:
                incoming = step["nominal_cost"]
            window = step["controls"]
            logs.append(step["weights"])
        return window, logs, incoming

    @staticmethod
    def _shift(window: np.ndarray, tail: np.ndarray | None) -> np.ndarray:
        # shift left and append the warm start's next control (zero without one); the
        # applied control is dropped, not wrapped round into the tail
        nxt = np.zeros_like(window[:1]) if tail is None else tail[None, :]
        return np.concatenate([window[1:], nxt], axis=0)

    def _receding(self, system: Any, design: Any, x0: np.ndarray, init: np.ndarray) -> dict[str, Any]:
        h = init.shape[0]
        window = init[: self._window(h)].copy()
        x = x0
        applied = np.zeros_like(init)
        temps: list[float] = []
        esses: list[float] = []
        history: list[float] = []
        all_finite = True
        bound = self._bounds()
        for t in range(h):
            window = window[: self._window(h - t)]
            window, logs, incoming = self._receding_step(system, design, x, window)
            temps += [w.temperature for w in logs]
            esses += [w.ess for w in logs]
            all_finite = all_finite and all(w.finite > 0 for w in logs)
            history.append(incoming)
            applied[t] = np.clip(window[0], -bound, bound)
            try:
                with np.errstate(all="ignore"):
                    nxt = system.step(tuple(float(v) for v in x), tuple(float(v) for v in applied[t]), design)
            except (ArithmeticError, ValueError):  # the physics overflowed (e.g. sin of a huge angle)
                nxt = (math.inf,) * len(x)
            x = np.array(nxt, dtype=np.float64)
            if not np.all(np.isfinite(x)):
                # diverged: nothing to plan from; the rest stays zero and plan() reports J = inf
                all_finite = False
                history += [math.inf] * (h - t - 1)
                break
            nxt_index = t + len(window)
            window = self._shift(window, init[nxt_index] if nxt_index < h else None)
        return {
            "controls": applied,
            "history": history,
            "best_history": None,
            "temperatures": temps,
            "ess": esses,
            "sigma": [float(self._sigma_at(i).max()) for i in range(self.iterations_per_step)],
            "iterations": h * self.iterations_per_step,
            "converged": all_finite,
        }

    # ---- public API -------------------------------------------------------------------------------
    def plan(self, x0: Any = None, design: Any = None, init: Any = None) -> MPPIResult:
        """Plan the env's whole horizon H from ``x0`` (default: the env's start state).

        design: None (the env's), a design dataclass or a dict of fields (floats).
        init: warm start ``(H, nu)`` (default zeros); never modified.
        Returns an :class:`MPPIResult` whose states and cost come from the twin (cost ``inf`` and
        states ``inf`` from the divergence on if even the returned controls diverge, never NaN).
        """
        start = time.perf_counter()
        x = self._x0(x0)
        d = self._design(design)
        u0 = self._init(init, self.horizon)
        system = self.base_env.system
        if self.mode == "open-loop":
            out = self._optimize(system, d, x, u0, self.iterations)
        else:
            out = self._receding(system, d, x, u0)
        twin = self.twin
        controls = torch.as_tensor(out["controls"], dtype=torch.float64)
        states = twin.rollout(torch.as_tensor(x), controls, d)
        bad = ~torch.isfinite(states).all(dim=-1)
        if bool(bad.any()):
            # even the best controls diverge on this design: no finite J exists along them.
            # J = inf, and the states are inf from the divergence on (never NaN)
            states[int(bad.nonzero()[0, 0]) :] = math.inf
            cost = math.inf
        else:
            cost = float(twin.cost(states, controls))
        return MPPIResult(
            states=states.numpy(),
            controls=out["controls"].copy(),
            cost=cost,
            cost_history=out["history"],
            iterations=out["iterations"],
            converged=out["converged"],
            wall_time=time.perf_counter() - start,
            info={"num_samples": self.num_samples, "seed": self.seed},
            best_history=out["best_history"],
            temperatures=out["temperatures"],
            ess=out["ess"],
            sigma=out["sigma"],
            mode=self.mode,
        )

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Receding-horizon MPC in the env (stable-baselines3 predictor protocol).

        The time step is the env's ``elapsed_steps``; at step 0 (or a new episode) the
        plan starts afresh.  Open-loop mode: plan the whole horizon at step 0, then at each
        later step re-plan the remaining steps from the observed state for
        ``replan_iterations`` iterations, warm-started with the shifted previous plan.
        Receding mode: the paper's window MPC.  Returns ``(action (nu,), None)``; an
        observation of shape ``(1, nx)`` gives an action of shape ``(1, nu)``.
        """
        actions = self._predict_vector(observation, episode_start, deterministic)
        if actions is not None:
            return actions, state
        obs = np.asarray(observation, dtype=np.float64)
        batched = obs.ndim == 2
        if batched:
            if obs.shape[0] != 1:
                raise ValueError(f"predict takes one observation (nx,) or (1, nx), got shape {obs.shape}")
            obs = obs[0]
        x = self._x0(obs)
        t = self.base_env.elapsed_steps
        h = self.horizon
        if t >= h:
            raise ValueError(f"the episode is over (elapsed_steps={t} >= horizon={h}); reset the env")
        restart = bool(np.any(episode_start)) if episode_start is not None else False
        self._check_stepping(t, x, restart)
        if self._mpc is None or t == 0 or restart or self._mpc["t"] != t - 1:
            self._mpc = {"t": -1, "plan": self._init(None, h), "window": None}
        mpc = self._mpc
        system = self.base_env.system
        d = self._design(None)
        if self.mode == "open-loop":
            iters = self.iterations if mpc["t"] < 0 else self.replan_iterations
            rest = mpc["plan"][t:]
            if iters > 0:
                rest = self._optimize(system, d, x, rest, iters)["controls"]
            mpc["plan"] = np.concatenate([mpc["plan"][:t], rest], axis=0)
            action = mpc["plan"][t].copy()
        else:
            window = mpc["window"] if mpc["window"] is not None else mpc["plan"][: self._window(h)].copy()
            window = window[: self._window(h - t)]
            window, _, _ = self._receding_step(system, d, x, window)
            action = np.clip(window[0], -self._bounds(), self._bounds())
            mpc["window"] = self._shift(window, None)
        mpc["t"] = t
        return (action[None, :] if batched else action), None


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer (>= 1), got {value!r}")
    return int(value)


def _in_range(
    name: str, value: Any, low: float, high: float, closed_low: bool = True, closed_high: bool = True
) -> float:
    ok = isinstance(value, (int, float, np.floating)) and not isinstance(value, bool) and math.isfinite(value)
    if ok:
        ok = (value >= low if closed_low else value > low) and (value <= high if closed_high else value < high)
    if not ok:
        lb = "[" if closed_low else "("
        rb = "]" if closed_high else ")"
        raise ValueError(f"{name} must be a finite number in {lb}{low}, {high}{rb}, got {value!r}")
    return float(value)
