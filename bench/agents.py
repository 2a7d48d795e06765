"""Planner benchmarks (issue 3): iLQR and MPPI quality and speed, medians of several runs.

Usage::

    .venv/bin/python bench/agents.py                    # iLQR, then MPPI (bench/mppi.py)
    .venv/bin/python bench/agents.py --quick            # fewer repetitions and a smaller batch
    .venv/bin/python bench/agents.py --planners ilqr

"First call" is timed in fresh Python processes: ``ILQR(env)`` (it traces and compiles the
system's kernels and checks its cost Hessians, once per process) and then the whole first
``plan()``, imports excluded, nothing else warmed up; "bare" is a plain process, "freeze"
one that calls ``gc.freeze()`` after its imports, as the ``pendular`` CLI does.  "Warm"
numbers are medians over repeated calls in one process.  MPPI speed and the pytorch_mppi
comparison are bench/mppi.py's (run from here with ``--planners mppi``); its 100-seed
quality distributions are bench/mppi_quality.py's.
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
from _timing import time_interleaved  # noqa: E402  (a sibling module, not a package)

# the problems of issue 3: (label, env id, make kwargs)
ILQR_PROBLEMS = [
    ("pendulum, 49 controls", "pendular/Pendulum-v0", {"horizon": 49}),
    ("acrobot authors'-code, 49 controls", "pendular/Acrobot-v0", {"preset": "authors-code", "horizon": 49}),
    ("acrobot as printed, 50 controls", "pendular/Acrobot-v0", {}),
]

# ``freeze``: gc.freeze() after the imports (as the ``pendular`` CLI does). Without it the
# first solve of a process also pays Python's first full garbage collection of torch's import
# heap (about 40 ms here), which cProfile attributes to whatever code allocates at that moment.
FIRST_CALL_SNIPPET = """
import gc, json, time, gymnasium as gym, pendular_envs, torch
torch.set_num_threads({threads})
from pendular.agents import ILQR
if {freeze}:
    gc.freeze()
env = gym.make({env_id!r}, **{kwargs!r})
t0 = time.perf_counter()
agent = ILQR(env)
t1 = time.perf_counter()
res = agent.plan()
t2 = time.perf_counter()
print(json.dumps({{"construct": t1 - t0, "seconds": t2 - t1, "cost": float(res.cost)}}))
"""


def first_call_seconds(
    env_id: str, kwargs: dict[str, Any], repeats: int, threads: int, freeze: bool = False
) -> tuple[list[float], list[float]]:
    """``ILQR(env)`` and the first ``plan()`` in fresh processes: (construct, plan) seconds."""
    construct, first = [], []
    for _ in range(repeats):
        code = FIRST_CALL_SNIPPET.format(env_id=env_id, kwargs=kwargs, threads=threads, freeze=freeze)
        proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        construct.append(row["construct"])
        first.append(row["seconds"])
    return construct, first


def costs_one_by_one(agent: Any, design: dict[str, Any]) -> list[float]:
    """``agent.plan`` once per design of the batch ``design`` (arrays per field): the costs."""
    n = len(next(iter(design.values())))
    return [agent.plan(design={f: float(v[i]) for f, v in design.items()}).cost for i in range(n)]


def bench_ilqr(args: argparse.Namespace) -> dict[str, Any]:
    import gymnasium as gym
    import numpy as np
    import torch

    # one torch thread (the fresh-process first calls too): on the shared 2-core machine,
    # intra-op threads made the big batched Jacobian calls 20x slower under load
    torch.set_num_threads(args.torch_threads)

    from pendular.agents import ILQR

    import pendular_envs  # noqa: F401

    repeats = 5 if args.quick else 15
    fresh = 3 if args.quick else 7
    results: dict[str, Any] = {"problems": []}
    from pendular.agents import DEFAULT_STARTS

    print(f"## iLQR (default ILQR(env).plan(): starts {' + '.join(DEFAULT_STARTS)}, solved as one batch)")
    print(
        f"{'problem':38s} {'J':>11s} {'iters':>5s} {'ILQR(env)':>10s} {'first bare':>11s} "
        f"{'first+freeze':>12s} {'warm':>8s} {'autograd':>9s}"
    )
    for label, env_id, kwargs in ILQR_PROBLEMS:
        env = gym.make(env_id, **kwargs)
        agent = ILQR(env)
        res = agent.plan()
        warm = [agent.plan().wall_time for _ in range(repeats)]
        reverse = ILQR(env, derivatives="autograd")
        reverse.plan()
        warm_autograd = [reverse.plan().wall_time for _ in range(repeats)]
        construct, first = first_call_seconds(env_id, kwargs, fresh, args.torch_threads)
        _, first_frozen = first_call_seconds(env_id, kwargs, fresh, args.torch_threads, freeze=True)
        row = {
            "problem": label,
            "cost": float(res.cost),
            "iterations": int(res.iterations),
            "converged": bool(res.converged),
            "start": res.info["start"],
            "max_abs_u": float(np.abs(res.controls).max()),
            "construct_ms": 1e3 * statistics.median(construct),
            "first_call_ms": 1e3 * statistics.median(first),
            "first_call_frozen_ms": 1e3 * statistics.median(first_frozen),
            "warm_ms": 1e3 * statistics.median(warm),
            "warm_autograd_ms": 1e3 * statistics.median(warm_autograd),
        }
        results["problems"].append(row)
        print(
            f"{label:38s} {row['cost']:11.4f} {row['iterations']:5d} {row['construct_ms']:8.1f}ms "
            f"{row['first_call_ms']:9.1f}ms {row['first_call_frozen_ms']:10.1f}ms {row['warm_ms']:6.1f}ms "
            f"{row['warm_autograd_ms']:7.1f}ms"
        )

    # a batch of different designs in one call vs one call per design
    n_designs = 16 if args.quick else 64
    batch_results = []
    for label, env_id, kwargs, fields in (
        ("pendulum", "pendular/Pendulum-v0", {"horizon": 49}, ("m", "l")),
        ("acrobot authors'-code", "pendular/Acrobot-v0", {"preset": "authors-code", "horizon": 49}, ("l1", "l2")),
    ):
        env = gym.make(env_id, **kwargs)
        agent = ILQR(env)
        base = env.unwrapped.design.to_dict()
        rng = np.random.default_rng(0)
        # designs within +-30% of the env's design (fields scaled independently)
        design = {f: base[f] * rng.uniform(0.7, 1.3, n_designs) for f in fields}
        agent.plan(design={f: v[:2] for f, v in design.items()})  # warm-up of the batched path
        reps = 1 if args.quick else 3
        arms = {
            "batch": functools.partial(agent.plan, design=design),
            "single": functools.partial(costs_one_by_one, agent, design),
        }
        timings = time_interleaved(arms, reps)  # alternated, so that load changes hit both alike
        batch, costs = timings["batch"].result, timings["single"].result
        tb, ts = timings["batch"].median, timings["single"].median
        agree = float(np.max(np.abs(np.asarray(costs) - batch.cost) / np.asarray(costs)))
        # what the race between starts costs in quality: the same batch without pruning
        unpruned = ILQR(env, prune_starts=False).plan(design=design)
        row = {
            "problem": label,
            "designs": n_designs,
            "batched_s": tb,
            "separate_s": ts,
            "speedup": ts / tb,
            "converged": int(np.sum(batch.converged)),
            "max_rel_cost_difference": agree,
            "total_cost": float(np.sum(batch.cost)),
            "total_cost_unpruned": float(np.sum(unpruned.cost)),
            "worse_than_unpruned": int(np.sum(batch.cost > unpruned.cost * (1 + 1e-6))),
        }
        batch_results.append(row)
        print(
            f"batch of {n_designs} {label} designs: one call {tb * 1e3:.0f} ms, {n_designs} calls "
            f"{ts * 1e3:.0f} ms, speed-up {ts / tb:.1f}x, converged {row['converged']}/{n_designs}, "
            f"max rel. cost difference {agree:.1e}; total J {row['total_cost']:.2f} "
            f"(without pruning {row['total_cost_unpruned']:.2f}, {row['worse_than_unpruned']} designs worse)"
        )
    results["batch"] = batch_results
    return results


def bench_mppi(args: argparse.Namespace) -> dict[str, Any]:
    """bench/mppi.py (its own process): one MPPI iteration vs one batched twin rollout, pytorch_mppi."""
    print("## MPPI (bench/mppi.py)", flush=True)
    cmd = [sys.executable, str(HERE / "mppi.py"), "--repeats", "5" if args.quick else "15"]
    cmd += ["--quality-seeds", "1" if args.quick else "3", "--threads", str(args.torch_threads)]
    subprocess.run(cmd, cwd=ROOT, check=True)
    return {}


PLANNERS = {"ilqr": bench_ilqr, "mppi": bench_mppi}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions, smaller batch")
    parser.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=list(PLANNERS))
    parser.add_argument("--torch-threads", type=int, default=1, help="torch.set_num_threads (default 1)")
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers to this file")
    args = parser.parse_args(argv)
    out = {}
    for name in args.planners:
        out[name] = PLANNERS[name](args)
        print()
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
