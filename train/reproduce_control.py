"""The control experiments of ``pendular reproduce`` (paper section VI-B, Figures 4-9): iLQR and
MPPI on both robots in both settings, the old final-cost weight and the paper-vs-code differences."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import pendular_envs

from .reproduce_settings import (
    OLD_PENDULUM_FINAL_WEIGHTS,
    ROBOTS,
    SETTINGS,
    ReproduceConfig,
    env_kwargs,
    make_env,
    success,
    summary,
    with_final_weights,
)


# ---------------------------------------------------------------------------------------------
# Control (section VI-B)
# ---------------------------------------------------------------------------------------------
def ilqr_run(env: gym.Env, **settings: Any) -> dict[str, Any]:
    from pendular.agents import ILQR

    res = ILQR(env, **settings).plan()
    return {
        "cost": float(res.cost),
        "cost_history": [float(c) for c in res.cost_history],
        "iterations": int(res.iterations),
        "converged": bool(res.converged),
        "start": res.info.get("start"),
        "max_abs_u": float(np.max(np.abs(res.controls))),
        "final_state": np.asarray(res.states)[-1].tolist(),
        "success": success(env, np.asarray(res.states)[-1]),
        "wall_time": float(res.wall_time),
        "controls": np.asarray(res.controls).tolist(),
    }


def mppi_trials(
    env: gym.Env, trials: int, preset: str, measure: Callable[[Any], float] | None = None
) -> dict[str, Any]:
    """``trials`` MPPI plans (seeds 0..trials-1) of the ``paper`` preset or the ``default`` MPPI.

    ``measure(result)``: an extra cost of each plan (e.g. under another cost function).
    """
    from pendular.agents import MPPI

    costs, extra, wins, times = [], [], [], []
    median_plan = None
    plans = []
    for seed in range(trials):
        agent = MPPI.paper(env, seed=seed) if preset == "paper" else MPPI(env, seed=seed)
        res = agent.plan()
        costs.append(float(res.cost))
        times.append(float(res.wall_time))
        wins.append(success(env, np.asarray(res.states)[-1]))
        if measure is not None:
            extra.append(float(measure(res)))
        plans.append(res)
    # the pose figures show the trial whose cost is the median (a typical run)
    order = np.argsort(costs)
    median_plan = plans[int(order[len(order) // 2])]
    out = {
        "preset": preset,
        "costs": costs,
        **summary(costs),
        "success_rate": float(np.mean(wins)),
        "time_per_plan": float(np.median(times)),
        "typical_final_state": np.asarray(median_plan.states)[-1].tolist(),
        "typical_cost": float(median_plan.cost),
        "typical_controls": np.asarray(median_plan.controls).tolist(),
    }
    if measure is not None:
        out["measured"] = summary(extra)
    return out


def mppi_paper_settings(env: gym.Env) -> dict[str, Any]:
    """Constructor keywords of :meth:`agents.MPPI.paper` (read off the preset, not retyped)."""
    from pendular.agents import MPPI

    agent = MPPI.paper(env, seed=0)
    return {
        "num_samples": agent.num_samples,
        "mode": agent.mode,
        "planning_horizon": agent.planning_horizon,
        "iterations_per_step": agent.iterations_per_step,
        "sigma": float(agent.sigma[0]),
        "sigma_decay": agent.sigma_decay,
        "lambda_": agent.lambda_,
        "temperature": agent.temperature,
    }


def control_section(cfg: ReproduceConfig) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for robot in ROBOTS:
        for setting in SETTINGS:
            key = f"{robot}/{setting}"
            t0 = time.perf_counter()
            env = make_env(robot, env_kwargs(robot, setting, "ilqr"))
            entry: dict[str, Any] = {
                "env_kwargs": env_kwargs(robot, setting, "ilqr"),
                "mppi_env_kwargs": env_kwargs(robot, setting, "mppi"),
                "design": pendular_envs.unwrap(env).design.to_dict(),
                "ilqr": ilqr_run(env),
            }
            # zero controls alone: the paper's initial guess (Algorithm 3, line 2)
            entry["ilqr_zero_start"] = ilqr_run(env, starts=("zero",))
            menv = make_env(robot, entry["mppi_env_kwargs"])
            # the pendulum's MPPI setting is the same in both (50 controls): run it once
            if robot == "pendulum" and setting == "printed":
                entry["mppi_paper"] = out["pendulum/authors-code"]["mppi_paper"]
                entry["mppi_paper_shared_with"] = "pendulum/authors-code"
            else:
                entry["mppi_paper"] = mppi_trials(menv, cfg.mppi_trials, "paper")
            if setting == "authors-code":
                n = cfg.default_mppi_trials if robot == "pendulum" else cfg.slow_mppi_trials
                entry["mppi_default"] = mppi_trials(menv, n, "default")
            entry["wall_time"] = time.perf_counter() - t0
            out[key] = entry
    return out


def old_weight_section(cfg: ReproduceConfig) -> dict[str, Any]:
    """The paper's 1916.33 vs the current code's 1842.53: the final-velocity weight 0.1."""
    t0 = time.perf_counter()
    kwargs = env_kwargs("pendulum", "authors-code", "mppi")
    current = pendular_envs.unwrap(make_env("pendulum", kwargs)).twin
    env = with_final_weights("pendulum", kwargs, OLD_PENDULUM_FINAL_WEIGHTS)

    def current_cost(res: Any) -> float:
        states = torch.as_tensor(np.asarray(res.states), dtype=torch.float64)
        controls = torch.as_tensor(np.asarray(res.controls), dtype=torch.float64)
        return float(current.cost(states, controls))

    trials = mppi_trials(env, cfg.mppi_trials, "paper", measure=current_cost)
    return {
        "final_weights": list(OLD_PENDULUM_FINAL_WEIGHTS),
        "current_final_weights": list(getattr(current.system.cost, "final_weights", ())),
        "mppi_paper_old_cost": trials,
        "wall_time": time.perf_counter() - t0,
    }


def differences_section() -> dict[str, Any]:
    """Each item of the paper-vs-code table, computed on its own (iLQR, multi-start)."""
    t0 = time.perf_counter()
    out: dict[str, Any] = {}
    # printed design (1, 2, 1, 2) with the code's inertia kappa = 1, 49 controls
    env = make_env("acrobot", {"preset": "authors-code", "horizon": 49, "m1": 1.0, "m2": 2.0, "l1": 1.0, "l2": 2.0})
    out["acrobot_printed_design_code_inertia"] = {
        "design": pendular_envs.unwrap(env).design.to_dict(),
        **_cost_only(env),
    }
    # code design (4, 1, 1, 2) with the printed inertia kappa = 1/2, 49 controls
    env = make_env("acrobot", {"preset": "authors-code", "horizon": 49, "inertia_coeff": 0.5})
    out["acrobot_code_design_printed_inertia"] = {
        "design": pendular_envs.unwrap(env).design.to_dict(),
        **_cost_only(env),
    }
    # horizon 49 vs 50 under the authors'-code setting
    out["pendulum_50_controls"] = _cost_only(make_env("pendulum", {}))
    out["acrobot_code_50_controls"] = _cost_only(make_env("acrobot", {"preset": "authors-code"}))
    out["wall_time"] = time.perf_counter() - t0
    return out


def _cost_only(env: gym.Env) -> dict[str, Any]:
    r = ilqr_run(env)
    return {"cost": r["cost"], "iterations": r["iterations"], "success": r["success"]}
