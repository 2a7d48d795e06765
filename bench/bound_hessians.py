"""The cart-pole's default iLQR plan with its track bound's cost Hessians assembled (the
constant quadratic part plus the penalty's diagonal, :func:`pendular_envs.kernels.bounded_cost_hessians`)
against torch autograd at every iteration (the fallback for general costs, what the planner did
before), and against the same task without the bound (constant Hessians): times of one
``plan()`` in one process, the arms interleaved, medians of ``--repeats``.

Usage::

    .venv/bin/python bench/bound_hessians.py              # 7 repeats per arm
    .venv/bin/python bench/bound_hessians.py --repeats 3
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import time_interleaved  # noqa: E402  (a sibling module, not a package)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7, help="plans per arm (default 7)")
    parser.add_argument("--env", default="pendular/CartPole-v0", help="a registered env with state bounds")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be an integer >= 1, got {args.repeats}")

    import gymnasium as gym
    import numpy as np
    from pendular.agents import ILQR

    import pendular_envs  # noqa: F401  (registers the envs)

    env = gym.make(args.env)
    agent = ILQR(env)
    cache = agent._hessian_cache
    bounded = cache.get("bounded")
    if bounded is None:
        parser.error(f"{args.env}'s cost is not a quadratic plus a state-bound penalty")
    free_env = gym.make(args.env)
    free_env.unwrapped.system = dataclasses.replace(free_env.unwrapped.system, state_bounds=())
    free = ILQR(free_env)

    def assembled() -> object:
        cache["bounded"] = bounded
        return agent.plan()

    def autograd() -> object:
        cache.pop("bounded")
        try:
            return agent.plan()
        finally:
            cache["bounded"] = bounded

    arms = {"assembled": assembled, "autograd": autograd, "no bound": free.plan}
    timings = time_interleaved(
        arms,
        args.repeats,
        alternate=True,
        progress=lambda k: print(f"repeat {k}/{args.repeats}", file=sys.stderr),
    )
    results = {name: timing.result for name, timing in timings.items()}
    a, b = results["assembled"], results["autograd"]
    same = np.array_equal(a.controls, b.controls) and a.cost == b.cost
    med = {name: timing.median for name, timing in timings.items()}
    print(f"{args.env} default plan, median of {args.repeats}:")
    for name in arms:
        print(f"  {name:10s} {med[name]:.3f} s  J {results[name].cost!r}")
    print(f"  assembled / autograd {med['assembled'] / med['autograd']:.3f}")
    print(f"  assembled / no bound {med['assembled'] / med['no bound']:.3f}")
    print(f"  assembled and autograd plans bit-identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
