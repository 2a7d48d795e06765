"""The co-design experiments of ``pendular reproduce`` (paper section VI-C, Figures 10-15) and the
checks beyond the paper: J* of the pendulum along m l^2 = 4 beyond the design bounds (a sweep, a
golden-section refinement and the LQ optimum of the linear oscillator) and one evaluation harness
for planners and RL runs."""

from __future__ import annotations

import math
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import pendular_envs
from pendular_envs.model.rollouts import open_loop_costs

from .reproduce_control import mppi_paper_settings
from .reproduce_figures import new_figure, overlay_figures
from .reproduce_settings import (
    AUTHORS_CODE,
    GOLDEN_TOLERANCE,
    PAPER_TRENDS,
    PAPER_UNBOUNDED_CLAIM,
    UNBOUNDED_MASSES,
    ReproduceConfig,
    env_kwargs,
    make_env,
)


# ---------------------------------------------------------------------------------------------
# Co-design (section VI-C)
# ---------------------------------------------------------------------------------------------
def codesign_runs(cfg: ReproduceConfig) -> dict[str, Any]:
    """The paper's three co-design runs in the authors'-code setting, the two iLQR ones as printed."""
    from .codesign import CodesignConfig

    pendulum_mppi = mppi_paper_settings(make_env("pendulum", {}))
    specs = {
        "pendulum-ilqr/authors-code": ("pendulum", "ilqr", "authors-code", {}),
        "pendulum-mppi/authors-code": ("pendulum", "mppi", "authors-code", pendulum_mppi),
        "acrobot-ilqr/authors-code": ("acrobot", "ilqr", "authors-code", {}),
        "pendulum-ilqr/printed": ("pendulum", "ilqr", "printed", {}),
        "acrobot-ilqr/printed": ("acrobot", "ilqr", "printed", {}),
    }
    configs = {}
    for key, (robot, controller, setting, ckw) in specs.items():
        configs[key] = CodesignConfig(
            env=robot,
            env_kwargs=env_kwargs(robot, setting, controller),
            controller=controller,
            controller_kwargs=dict(ckw),
            method="paper",  # Algorithm 3 as the authors ran it (Adam, their iterations and lr)
            iterations=cfg.pendulum_iterations if robot == "pendulum" else cfg.acrobot_iterations,
            constraint="paper",
            grid_points=cfg.grid_points,
        )
    return configs


def codesign_section(cfg: ReproduceConfig, out: Path) -> tuple[dict[str, Any], list[Path]]:
    from .codesign import CoDesign, global_check, write_figures

    numbers: dict[str, Any] = {}
    files: list[Path] = []
    runs: dict[str, Any] = {}
    for key, config in codesign_runs(cfg).items():
        t0 = time.perf_counter()
        cd = CoDesign(config)
        result = cd.run(None, progress=False)
        robot = cd.base.robot.name
        # the global check is part of "beyond the paper": on the authors'-code runs with iLQR
        if key.endswith("authors-code") and config.controller == "ilqr":
            result.global_check = global_check(cd, result)
        folder = out / key.replace("/", "-")
        folder.mkdir(parents=True, exist_ok=True)
        files += write_figures(cd, result, folder, gif=cfg.gifs)
        initial, final = result.starts[0]["initial_design"], result.final_design
        trends = {name: int(np.sign(final[name] - initial[name])) for name in PAPER_TRENDS[robot] if name in final}
        entry = {
            "config": config.to_dict(),
            "initial_cost": result.initial_cost,
            "final_cost": result.final_cost,
            "initial_design": initial,
            "final_design": final,
            "costs": result.costs(),
            "designs": [h["design"] for h in result.history if h["start"] == 0],
            "trends": trends,
            "trends_match_paper": all(trends[n] == s for n, s in PAPER_TRENDS[robot].items()),
            "monotone_decrease": bool(np.all(np.diff([c for c in result.costs() if c is not None]) <= 1e-9)),
            "free_names": list(cd.space.free_names),
            "stop_reason": result.stop_reason,
            "folder": folder.name,
            "wall_time": time.perf_counter() - t0,
        }
        if result.global_check is not None:
            g = result.global_check
            entry["global_check"] = {k: g[k] for k in ("best_grid_free", "best_grid_design", "best_grid_cost", "gap")}
            entry["global_check"]["grid_points"] = len(g["grid_cost"])
            best = np.asarray(g["best_grid_free"])
            entry["global_check"]["at_bound"] = bool(
                np.any(np.isclose(best, cd.space.free_lower)) or np.any(np.isclose(best, cd.space.free_upper))
            )
        numbers[key] = entry
        runs[key] = (cd, result)
    # J* at the authors' final acrobot design (their l1 = 0.709), next to their 479.47
    cd, _ = runs["acrobot-ilqr/authors-code"]
    from pendular.agents import ILQR

    phi = np.array([[AUTHORS_CODE["acrobot_codesign_final_l1"]]])
    design = cd.designs(phi)[0]
    res = ILQR(cd.env).plan(design=design)
    numbers["acrobot_at_authors_final_design"] = {"design": design.to_dict(), "cost": float(res.cost)}
    files += overlay_figures(numbers, out)
    # Figures 12-15 under the paper's numbers, beside Figures 10 and 11 (the runs' own figures)
    for name, (key, figure) in CODESIGN_FIGURES.items():
        source = out / key.replace("/", "-") / figure
        shutil.copyfile(source, out / name)
        files.append(out / name)
    return numbers, files


#: report file -> (co-design run, its figure): the paper's Figures 12-15
CODESIGN_FIGURES = {
    "fig12_pendulum_codesign_poses.png": ("pendulum-ilqr/authors-code", "poses.png"),
    "fig13_acrobot_codesign_cost.png": ("acrobot-ilqr/authors-code", "cost.png"),
    "fig14_acrobot_codesign_design.png": ("acrobot-ilqr/authors-code", "design.png"),
    "fig15_acrobot_codesign_poses.png": ("acrobot-ilqr/authors-code", "poses.png"),
}


# ---------------------------------------------------------------------------------------------
# Beyond the paper: J* of the pendulum along m l^2 = 4 beyond the design bounds
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GoldenSection:
    """Minimum of a unimodal function on an interval, by golden-section search."""

    x: float
    """The best point evaluated."""
    fx: float
    """Its value."""
    evaluations: list[tuple[float, float]]
    """Every ``(x, f(x))`` evaluated, in order."""


def golden_section(f: Callable[[float], float], lo: float, hi: float, tol: float) -> GoldenSection:
    """Shrink ``[lo, hi]`` by the golden ratio per evaluation until it is ``tol`` wide."""
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi and tol > 0):
        raise ValueError(f"golden_section needs finite lo < hi and tol > 0, got [{lo}, {hi}], tol {tol}")
    inv_phi = (math.sqrt(5.0) - 1.0) / 2.0
    evaluations: list[tuple[float, float]] = []

    def value(x: float) -> float:
        fx = float(f(x))
        evaluations.append((x, fx))
        return fx

    a, b = lo, hi
    c, d = b - inv_phi * (b - a), a + inv_phi * (b - a)
    fc, fd = value(c), value(d)
    while b - a > tol:
        if fc <= fd:  # the minimum lies in [a, d]
            b, d, fd = d, c, fc
            c = b - inv_phi * (b - a)
            fc = value(c)
        else:  # in [c, b]
            a, c, fc = c, d, fd
            d = a + inv_phi * (b - a)
            fd = value(d)
    x, fx = min(evaluations, key=lambda e: e[1])
    return GoldenSection(x, fx, evaluations)


def lq_optimum(system: Any, design: Any) -> dict[str, Any]:
    """Exact optimum of an affine-dynamics, quadratic-cost control problem (batch least squares).

    ``x_{t+1} = A x_t + B u_t + c`` is read off ``system.step`` at ``design`` (and checked to be
    affine at random points), the states are stacked as ``X = Phi x_0 + Gamma U + offset`` and
    the cost, quadratic in ``U``, is minimized by one linear solve. For the pendulum with ``g = 0``
    this is the limit ``m -> 0`` along ``m l^2 = c``: the gravity torque ``m g l = g sqrt(c m)``
    vanishes there, leaving a damped rotor of inertia ``c``.
    """
    cost = system.cost
    nx, nu, h = system.nx, system.nu, system.horizon

    def step(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.array(system.step(tuple(x), tuple(u), design), dtype=np.float64)

    c0 = step(np.zeros(nx), np.zeros(nu))
    a_mat = np.stack([step(e, np.zeros(nu)) - c0 for e in np.eye(nx)], axis=1)
    b_mat = np.stack([step(np.zeros(nx), e) - c0 for e in np.eye(nu)], axis=1)
    rng = np.random.default_rng(0)
    for _ in range(3):
        x, u = rng.normal(size=nx), rng.normal(size=nu)
        if not np.allclose(step(x, u), a_mat @ x + b_mat @ u + c0, rtol=1e-12, atol=1e-12):
            raise ValueError("lq_optimum needs dynamics that are affine in (x, u)")
    phi = np.zeros((h + 1, nx, nx))
    gamma = np.zeros((h + 1, nx, h * nu))
    offset = np.zeros((h + 1, nx))
    phi[0] = np.eye(nx)
    for t in range(h):
        phi[t + 1] = a_mat @ phi[t]
        gamma[t + 1] = a_mat @ gamma[t]
        gamma[t + 1][:, t * nu : (t + 1) * nu] += b_mat
        offset[t + 1] = a_mat @ offset[t] + c0
    target = np.asarray(cost.target)
    hess = 2.0 * cost.control_weight * np.eye(h * nu)
    grad = np.zeros(h * nu)
    x0 = np.asarray(system.start)
    for t in range(h + 1):
        w = np.diag(cost.final_weights if t == h else cost.state_weights)
        free = phi[t] @ x0 + offset[t] - target
        hess += 2.0 * gamma[t].T @ w @ gamma[t]
        grad += 2.0 * gamma[t].T @ w @ free
    controls = np.linalg.solve(hess, -grad).reshape(h, nu)
    # J of the solution on the system itself (the model's rollout of its step and cost), not on
    # the stacked matrices
    start = np.asarray(system.start, dtype=np.float64).reshape(1, nx)
    total = float(open_loop_costs(system, design, start, controls[None])[0])
    return {"cost": total, "controls": controls}


def unbounded_section(cfg: ReproduceConfig) -> dict[str, Any]:
    """J* (iLQR) of the pendulum along the paper's constraint ``m l^2 = c`` from m = 1e-3 to 20 kg.

    One batched iLQR solve over a log-spaced sweep, golden-section refinement (in log m) of its
    lowest point between the neighbouring sweep points, and the limit ``m -> 0`` solved exactly
    (:func:`lq_optimum`): what the paper's "the mass will finally reach 0" would lead to.
    """
    from pendular.agents import ILQR

    from pendular_envs import PendulumDesign

    from .codesign import ILQR_CODESIGN_TOLERANCE

    t0 = time.perf_counter()
    kwargs = env_kwargs("pendulum", "authors-code", "ilqr")
    env = make_env("pendulum", kwargs)
    base = pendular_envs.unwrap(env)
    d0 = base.design.to_dict()
    c = float(d0["m"]) * float(d0["l"]) ** 2
    planner = ILQR(env, tolerance=ILQR_CODESIGN_TOLERANCE)

    def on_constraint(m: Any) -> PendulumDesign:
        return PendulumDesign(m=m, l=np.sqrt(c / m))

    masses = np.geomspace(*UNBOUNDED_MASSES, cfg.unbounded_points)
    res = planner.plan(design=on_constraint(masses))
    costs = np.asarray(res.cost, dtype=np.float64).reshape(-1)
    i = int(np.argmin(costs))
    interior = 0 < i < len(masses) - 1
    if interior:
        refined = golden_section(
            lambda log_m: float(planner.plan(design=on_constraint(math.exp(log_m))).cost),
            math.log(masses[i - 1]),
            math.log(masses[i + 1]),
            GOLDEN_TOLERANCE,
        )
        m_min, j_min = math.exp(refined.x), refined.fx
        golden = [[math.exp(x), fx] for x, fx in refined.evaluations]
    else:
        m_min, j_min, golden = float(masses[i]), float(costs[i]), []
    lo_bound = float(PendulumDesign.default_bounds()["m"][0])
    gravity_free = pendular_envs.unwrap(make_env("pendulum", kwargs, g=0.0)).system
    limit = lq_optimum(gravity_free, on_constraint(1.0))
    return {
        "env_kwargs": kwargs,
        "invariant_m_l2": c,
        "masses": masses.tolist(),
        "costs": costs.tolist(),
        "converged": [bool(v) for v in np.broadcast_to(res.converged, costs.shape)],
        "sweep_min_index": i,
        "interior_minimum": interior,
        "golden_evaluations": golden,
        "minimum": {"m": m_min, "l": math.sqrt(c / m_min), "cost": j_min},
        "default_lower_bound_m": lo_bound,
        "cost_at_lower_bound": float(planner.plan(design=on_constraint(lo_bound)).cost),
        "cost_at_smallest_mass": float(costs[0]),
        "limit_m_to_0": {"cost": limit["cost"], "method": "exact LQ optimum of the gravity-free pendulum"},
        "paper_claim": PAPER_UNBOUNDED_CLAIM,
        # "keeps decreasing as m -> 0": lowest at the smallest mass swept, and the limit lower still
        "paper_claim_holds": i == 0 and limit["cost"] <= float(costs[0]),
        "wall_time": time.perf_counter() - t0,
    }


def plot_unbounded(u: dict[str, Any], path: Path) -> Path:
    """J* against m along m l^2 = c: the whole sweep, and a zoom on the minimum."""
    fig = new_figure(10.0, 4.0)
    axes = fig.subplots(1, 2)
    m, j = np.asarray(u["masses"]), np.asarray(u["costs"])
    mn, limit = u["minimum"], u["limit_m_to_0"]["cost"]
    lo_bound = u["default_lower_bound_m"]
    zoom = m <= 4 * lo_bound
    for ax, keep in ((axes[0], np.ones_like(m, dtype=bool)), (axes[1], zoom)):
        ax.semilogx(m[keep], j[keep], "o-", ms=3, label="iLQR J* (sweep)")
        if u["golden_evaluations"]:
            g = np.asarray(u["golden_evaluations"])
            ax.semilogx(g[:, 0], g[:, 1], "x", ms=4, color="C1", label="golden-section evaluations")
        ax.axvspan(lo_bound, m.max(), color="C2", alpha=0.08, label="default co-design bounds")
        ax.axhline(limit, color="C3", ls="--", lw=1, label=f"limit m -> 0 (exact LQ): {limit:.3f}")
        ax.plot([mn["m"]], [mn["cost"]], "*", ms=12, color="C3", label=f"minimum {mn['cost']:.3f} at m = {mn['m']:.4f}")
        ax.set_xlabel("m [kg] (l = sqrt(4 / m))")
        ax.set_ylabel("J*")
        ax.grid(alpha=0.3)
    axes[1].set_ylim(min(j[zoom].min(), mn["cost"]) - 1.0, max(j[zoom].max(), limit) + 1.0)
    axes[1].set_xlim(m[zoom].min() / 1.2, m[zoom].max() * 1.2)
    axes[0].set_title("pendulum J* along m l^2 = 4, beyond the bounds", fontsize=10)
    axes[1].set_title("zoom: the interior minimum", fontsize=10)
    axes[1].legend(fontsize=7)
    fig.savefig(path)
    return path


# ---------------------------------------------------------------------------------------------
# Beyond the paper: one evaluation harness for planners (and RL runs)
# ---------------------------------------------------------------------------------------------
def comparison_section(cfg: ReproduceConfig, codesign: dict[str, Any]) -> dict[str, Any]:
    """J of planners (and given RL runs) on the initial and the co-designed pendulum,
    through :func:`agents.evaluation.evaluate` (J on the env's own rewards)."""
    from pendular.agents import ILQR, MPPI, ZeroTorque, evaluate

    t0 = time.perf_counter()
    run = codesign["pendulum-ilqr/authors-code"]
    kwargs = run["config"]["env_kwargs"]
    agents: list[tuple[str, Any]] = [
        ("iLQR (multi-start, closed loop)", lambda env: ILQR(env)),
        ("MPPI (this package's default)", lambda env: MPPI(env, seed=0)),
        ("MPPI (paper's preset)", lambda env: MPPI.paper(env, seed=0)),
        ("zero torque", ZeroTorque()),
    ]
    if cfg.rl_runs:
        from .rl import load_agent

        agents += [(f"RL: {Path(p).name}", load_agent(p)) for p in cfg.rl_runs]
    rows = []
    for name, agent in agents:
        initial = evaluate(agent, "pendulum", env_kwargs=kwargs, name=name, keep_trajectories=False)
        final = evaluate(
            agent, "pendulum", env_kwargs=kwargs, design=run["final_design"], name=name, keep_trajectories=False
        )
        rows.append(
            {
                "agent": name,
                "J_initial": initial.J_mean,
                "success_initial": initial.success_rate,
                "J_codesigned": final.J_mean,
                "success_codesigned": final.success_rate,
                "time_s": 0.5 * (initial.wall_time_mean + final.wall_time_mean),
            }
        )
    return {
        "env_kwargs": kwargs,
        "codesigned": run["final_design"],
        "rows": rows,
        "wall_time": time.perf_counter() - t0,
    }
