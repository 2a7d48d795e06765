"""Single-solve time of the planner's start sets: ``ILQR(env, starts=...).plan()`` for each set.

Usage::

    .venv/bin/python bench/ilqr_starts.py                 # 35 alternating rounds per problem
    .venv/bin/python bench/ilqr_starts.py --repeats 11
    .venv/bin/python bench/ilqr_starts.py --mpc --repeats 5 --problems 0 1   # MPC episodes

For each problem (the paper's pendulum, the acrobot in the authors' setting and as printed, and
robots that are not the paper's), every start set is timed in one process, round-robin with the
order reversed every other round, on this process's CPU time (``time.process_time``: the
machine's other load counts less than on the wall clock); it prints the minimum and the median
per set and the cost each set reaches.  ``--mpc``: instead, one receding-horizon episode per call
(``mode="mpc"``, a 30-step window; only its first plan solves the start set, the re-plans are
warm-started), with the episode's return.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import time_interleaved  # noqa: E402  (a sibling module, not a package)

PROBLEMS = [
    ("pendulum", "pendular/Pendulum-v0", {}),
    ("acrobot authors' H49", "pendular/Acrobot-v0", {"preset": "authors-code", "horizon": 49}),
    ("acrobot as printed", "pendular/Acrobot-v0", {}),
    ("pendubot", "pendular/Pendubot-v0", {}),
    ("cart-pole", "pendular/CartPole-v0", {}),
]


def mpc_episode(env: Any, planner: Any) -> float:
    """One episode of ``planner.predict`` from the env's start state: its cost (minus the return)."""
    obs, _ = env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        action, _ = planner.predict(obs)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        done = terminated or truncated
    return -total


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=35, help="timed rounds per problem (default 35)")
    parser.add_argument("--warmup", type=int, default=3, help="untimed calls per set first (default 3)")
    parser.add_argument("--problems", nargs="+", type=int, default=None, help="indices into the problem list")
    parser.add_argument("--mpc", action="store_true", help="time MPC episodes instead of single plans")
    args = parser.parse_args(argv)

    import gymnasium as gym
    import torch
    from pendular.agents import ILQR
    from pendular.agents.ilqr_settings import FAST_STARTS, ROBUST_STARTS

    import pendular_envs  # noqa: F401  (registers the envs)

    torch.set_num_threads(1)
    sets = {"fast (zero, lqr, random)": FAST_STARTS, "robust (+ pump+, pump-)": ROBUST_STARTS}
    chosen = range(len(PROBLEMS)) if args.problems is None else args.problems
    for i in chosen:
        label, env_id, kwargs = PROBLEMS[i]
        env = gym.make(env_id, **kwargs)
        if args.mpc:
            calls = {
                name: functools.partial(mpc_episode, env, ILQR(env, starts=s, mode="mpc", mpc_horizon=30))
                for name, s in sets.items()
            }
        else:
            calls = {name: ILQR(env, starts=s).plan for name, s in sets.items()}
        timings = time_interleaved(
            calls,
            args.repeats,
            warmup=args.warmup,
            alternate=True,
            clock=time.process_time,
        )
        for name, t in timings.items():
            cost = t.result if args.mpc else t.result.cost  # an episode's cost, or the plan's J
            print(
                f"{label:22s} {name:26s} min {t.best * 1e3:7.2f} ms  median {t.median_ms:7.2f} ms  J {cost:.4f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
