"""Long-horizon design gradients: open-loop and closed-loop adjoints against differences of J*.

At each horizon: one converged iLQR solve at the initial design (tolerance 1e-12), both gradients of
its J, and central differences of J* re-solved at phi +- 1e-5 phi from the solution's feedback
policy (the co-design's warm start).  The open-loop recursion multiplies the unstable
linearization over the horizon; the closed-loop one is stabilized by the plan's gains.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from pendular.train.codesign import CoDesign, CodesignConfig, LocalSearch


def row(env: str, horizon: int) -> dict[str, float]:
    kwargs: dict = {"horizon": horizon, **({"preset": "authors-code"} if env == "acrobot" else {})}
    tight = {"tolerance": 1e-12, "max_iterations": 300}
    out: dict[str, float] = {}
    for gradient in ("envelope", "closed-loop"):
        cd = CoDesign(CodesignConfig(env=env, env_kwargs=kwargs, controller_kwargs=tight, gradient=gradient))
        t0 = time.perf_counter()
        s = cd.solve(cd.phi0, None, 0)
        out[gradient] = float(s.grad[0, 0])
        out[f"{gradient} s"] = time.perf_counter() - t0
    h = 1e-5 * float(cd.phi0[0, 0])
    stencil = np.concatenate([cd.phi0 + h, cd.phi0 - h])
    re = cd.solve(stencil, cd.policy_warm(stencil, LocalSearch.at(cd.phi0[0], s, 0, 0)), 0, gradient=False)
    out["central differences"] = float((re.cost[0] - re.cost[1]) / (2 * h))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="pendulum", choices=["pendulum", "acrobot"])
    parser.add_argument("--horizons", type=int, nargs="+", default=[50, 150, 200, 300, 500, 1000, 4000])
    args = parser.parse_args()
    print(f"| {args.env} horizon | envelope (open loop) | closed loop | central differences of J* |")
    print("|---|---|---|---|")
    for horizon in args.horizons:
        r = row(args.env, horizon)
        print(
            f"| {horizon} | {r['envelope']:.6g} | {r['closed-loop']:.6f} | {r['central differences']:.6f} |", flush=True
        )


if __name__ == "__main__":
    main()
