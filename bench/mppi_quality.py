"""MPPI quality over many seeds: cost distributions like the paper's Figures 5 and 8.

Runs ``MPPI(env, seed=s).plan()`` (the defaults) for seeds 0..N-1 on the pendulum
(49 controls) and the acrobot in the authors'-code setting (49 controls), and,
with ``--presets``, also the paper's preset ``MPPI.paper`` ("paper") and the open-loop
mode ("open-loop") for comparison.  Prints mean,
std, min, max and time per plan; writes histograms to ``bench/figures/`` and the
raw costs to ``bench/figures/mppi_quality.json``.

    .venv/bin/python bench/mppi_quality.py [--seeds 100] [--robots pendulum acrobot]
        [--presets default paper open-loop]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from pendular.agents import MPPI

import pendular_envs  # noqa: F401  (registers the envs)

ILQR_OPTIMUM = {"pendulum": 1207.17, "acrobot": 749.565}
PAPER_MPPI_MEAN = {"pendulum": 1916.33, "acrobot": 7460.87}
PRESETS = {
    "default": lambda env, seed: MPPI(env, seed=seed),
    "paper": lambda env, seed: MPPI.paper(env, seed=seed),
    "open-loop": lambda env, seed: MPPI(env, seed=seed, mode="open-loop"),
}
FIGURES = Path(__file__).resolve().parent / "figures"


def make_env(robot: str) -> gym.Env:
    if robot == "pendulum":
        return gym.make("pendular/Pendulum-v0", horizon=49)
    return gym.make("pendular/Acrobot-v0", preset="authors-code", horizon=49)


def run(robot: str, seeds: int, preset: str) -> dict:
    env = make_env(robot)
    costs, times = [], []
    for s in range(seeds):
        agent = PRESETS[preset](env, s)
        res = agent.plan()
        costs.append(res.cost)
        times.append(res.wall_time)
    c = np.array(costs)
    return {
        "robot": robot,
        "preset": preset,
        "seeds": seeds,
        "costs": costs,
        "mean": float(c.mean()),
        "std": float(c.std()),
        "min": float(c.min()),
        "max": float(c.max()),
        "time_per_plan_s": float(np.median(times)),
        "ilqr": ILQR_OPTIMUM[robot],
        "ratio_to_ilqr": float(c.mean() / ILQR_OPTIMUM[robot]),
    }


def histogram(result: dict) -> Path:
    import matplotlib

    matplotlib.use("Agg")  # here, not at import time of any library module
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.hist(result["costs"], bins=20, color="tab:blue", alpha=0.8)
    ax.axvline(result["ilqr"], color="k", ls="--", label=f"iLQR {result['ilqr']:.1f}")
    ax.axvline(result["mean"], color="tab:red", label=f"mean {result['mean']:.1f}")
    ax.set_xlabel("cost J")
    ax.set_ylabel("count")
    ax.set_title(f"{result['robot']} MPPI ({result['preset']}), {result['seeds']} seeds")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = FIGURES / f"mppi_{result['robot']}_{result['preset']}.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--robots", nargs="+", default=["pendulum", "acrobot"])
    parser.add_argument("--presets", nargs="+", default=["default"], choices=sorted(PRESETS))
    args = parser.parse_args()
    FIGURES.mkdir(exist_ok=True)
    out_path = FIGURES / "mppi_quality.json"
    presets = args.presets
    for robot in args.robots:
        for preset in presets:
            t0 = time.perf_counter()
            r = run(robot, args.seeds, preset)
            path = histogram(r)
            # re-read before writing: keep what other runs of this script stored meanwhile
            results = json.loads(out_path.read_text()) if out_path.exists() else {}
            results[f"{robot}/{preset}"] = r
            print(
                f"{robot:8s} {preset:7s} seeds={r['seeds']} mean={r['mean']:.2f} std={r['std']:.2f} "
                f"min={r['min']:.2f} max={r['max']:.2f} (iLQR {r['ilqr']}, x{r['ratio_to_ilqr']:.3f}) "
                f"time/plan={r['time_per_plan_s']:.2f}s total={time.perf_counter() - t0:.0f}s -> {path.name}",
                flush=True,
            )
            out_path.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
