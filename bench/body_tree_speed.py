"""The six robots' speed on the derived dynamics: iLQR warm single solve, MPPI K = 1000 open loop,
env steps per second, for comparing two checkouts (issue 21's "within 10 %" target).

One measurement round of one checkout per process (``--round``: the package on ``sys.path``
decides which checkout runs); the driver alternates checkouts round by round and reports medians
of CPU time (``process_time``; the box is shared, wall time is noisier)::

    .venv/bin/python bench/body_tree_speed.py --compare before=/path/to/checkout [--compare ...] [--rounds 3]

(a checkout: ``git archive <commit> pendular_envs pendular | tar -x -C /path/to/checkout``).

iLQR: ``ILQR(env).plan()`` after one warm-up (9 calls, median); MPPI: ``MPPI(env, num_samples=1000,
mode="open-loop", iterations=5).plan()`` (3 calls, median); steps: ``gym.make(id).step`` with a
zero action (2,000 steps, resets between episodes).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROBOTS = (
    ("pendulum, 49 controls", "pendular/Pendulum-v0", {"horizon": 49}),
    ("acrobot, authors'", "pendular/Acrobot-v0", {"preset": "authors-code", "horizon": 49}),
    ("cart-pole", "pendular/CartPole-v0", {}),
    ("double pendulum", "pendular/DoublePendulum-v0", {}),
    ("Furuta", "pendular/Furuta-v0", {}),
    ("pendubot", "pendular/Pendubot-v0", {}),
)


def _cpu(fn, calls: int) -> float:
    times = []
    for _ in range(calls):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return statistics.median(times)


def one_round() -> dict[str, dict[str, float]]:
    import gymnasium as gym
    import numpy as np
    from pendular.agents import ILQR, MPPI

    import pendular_envs  # noqa: F401  (registers the envs)
    from pendular_envs import ckernels

    out = {}
    for label, env_id, kwargs in ROBOTS:
        env = gym.make(env_id, **kwargs)
        ilqr = ILQR(env)
        ilqr.plan()
        mppi = MPPI(env, num_samples=1000, seed=0, mode="open-loop", iterations=5)
        mppi.plan()
        if hasattr(ckernels, "pending_builds"):  # (a checkout before the tiered builds has none)
            ckernels.pending_builds()  # time the optimized libraries, not a fresh cache's quick builds
        ilqr_s = _cpu(ilqr.plan, 9)
        mppi_s = _cpu(mppi.plan, 3)
        step_env = gym.make(env_id, **kwargs)
        step_env.reset(seed=0)
        zero = np.zeros(step_env.action_space.shape)
        steps = 2000

        def run_steps(step_env=step_env, zero=zero, steps=steps) -> None:
            for _ in range(steps):
                *_, terminated, truncated, _ = step_env.step(zero)
                if terminated or truncated:
                    step_env.reset()

        run_steps()
        step_s = _cpu(run_steps, 3)
        out[label] = {"ilqr_ms": 1e3 * ilqr_s, "mppi_ms": 1e3 * mppi_s, "steps_per_s": steps / step_s}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--round", action="store_true", help="measure one round of the checkout on sys.path")
    ap.add_argument(
        "--compare",
        action="append",
        default=[],
        metavar="LABEL=PATH",
        help="another checkout (a folder holding pendular_envs/ and pendular/), repeatable",
    )
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    if args.round:
        print(json.dumps(one_round()))
        return
    sides = {"this checkout": Path(__file__).resolve().parent.parent}
    for item in args.compare:
        label, sep, path = item.partition("=")
        if not sep or not label or not Path(path, "pendular_envs").is_dir():
            raise SystemExit(f"--compare: expected LABEL=PATH with PATH/pendular_envs a folder, got {item!r}")
        sides[label] = Path(path).resolve()
    results: dict[str, list] = {k: [] for k in sides}
    for _ in range(args.rounds):
        for side, root in sides.items():
            env = dict(os.environ, PYTHONPATH=str(root), OMP_NUM_THREADS="1")
            run = subprocess.run(
                [sys.executable, str(Path(__file__).resolve()), "--round"],
                env=env,
                cwd=root,
                capture_output=True,
                text=True,
                check=True,
            )
            results[side].append(json.loads(run.stdout.strip().splitlines()[-1]))
    names = list(sides)
    print(f"medians of {args.rounds} interleaved rounds; columns: {' / '.join(names)}")
    print("| robot | iLQR ms | MPPI ms | env steps/s |")
    print("|---|---:|---:|---:|")
    for label, _, _ in ROBOTS:
        med = {s: {k: statistics.median(r[label][k] for r in results[s]) for k in results[s][0][label]} for s in names}
        ilqr = " / ".join(f"{med[s]['ilqr_ms']:.3g}" for s in names)
        mppi = " / ".join(f"{med[s]['mppi_ms']:.3g}" for s in names)
        steps = " / ".join(f"{med[s]['steps_per_s'] / 1e3:.0f}k" for s in names)
        print(f"| {label} | {ilqr} | {mppi} | {steps} |")


if __name__ == "__main__":
    main()
