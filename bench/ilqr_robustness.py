"""How often does the default ``ILQR(env).plan()`` miss the best known control solution?

Usage::

    .venv/bin/python bench/ilqr_robustness.py                 # the full problem set
    .venv/bin/python bench/ilqr_robustness.py --quick         # 6 problems per family
    .venv/bin/python bench/ilqr_robustness.py --json bench/ilqr_robustness.json
    .venv/bin/python bench/ilqr_robustness.py --reuse FILE --baseline starts='["zero","lqr","random"]'

A problem is a robot, a horizon, a design and a start state.  The families below cover
designs across the co-design bounds (log-uniform, on the paper's constraint surfaces and
free in the whole box), the task's start state and random ones, both robots and several
horizons.  The **best known** cost of a problem is the lowest of the default planner's and
a large, expensive multi-start reference: zero, LQR, constant torques of both signs and
seeded Gaussian controls of several scales, every start solved without pruning and with
a high iteration cap.  A **miss** is a default solve more than ``--rtol`` (relative) above
the best known cost.  Problems are drawn from a seeded generator (``--seed``), so a run
is reproducible; another seed gives a fresh, held-back set.

``--baseline NAME=VALUE`` also solves every family with a second planner (the default's
settings with these changed) in the same run: its misses against the same best known costs,
and the time ratio default / baseline, from ``--repeats`` alternating timed calls (medians).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import statistics
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import time_interleaved  # noqa: E402  (a sibling module, not a package)


@dataclass(frozen=True)
class Family:
    """A group of problems that share an env (robot, preset, horizon)."""

    #: label in the tables
    name: str
    #: registered env id and its make keywords (the horizon among them)
    env_id: str
    kwargs: dict[str, Any]
    #: ``"constraint"``: designs on the paper's constraint surface; ``"free"``: the whole box
    designs: str
    #: ``"task"``: the task's start state; ``"random"``: angles uniform, velocities in [-2, 2]
    starts: str


FAMILIES = [
    Family("pendulum H49 m l^2=4, task start", "pendular/Pendulum-v0", {"horizon": 49}, "constraint", "task"),
    Family("pendulum H49 free, random start", "pendular/Pendulum-v0", {"horizon": 49}, "free", "random"),
    Family("pendulum H30 free, task start", "pendular/Pendulum-v0", {"horizon": 30}, "free", "task"),
    Family("pendulum H80 m l^2=4, random start", "pendular/Pendulum-v0", {"horizon": 80}, "constraint", "random"),
    Family(
        "acrobot code H49 constraint, task start",
        "pendular/Acrobot-v0",
        {"preset": "authors-code", "horizon": 49},
        "constraint",
        "task",
    ),
    Family(
        "acrobot code H49 free, random start",
        "pendular/Acrobot-v0",
        {"preset": "authors-code", "horizon": 49},
        "free",
        "random",
    ),
    Family("acrobot paper H50 free, task start", "pendular/Acrobot-v0", {}, "free", "task"),
    Family(
        "acrobot paper H35 constraint, random start", "pendular/Acrobot-v0", {"horizon": 35}, "constraint", "random"
    ),
]


@dataclass
class FamilyResult:
    """The numbers of one family."""

    name: str
    problems: int
    #: default solves more than rtol above the best known cost
    misses: int
    #: relative gaps (default / best - 1) of every problem
    gaps: list[float] = field(default_factory=list)
    #: best known costs and the default's costs
    best: list[float] = field(default_factory=list)
    default: list[float] = field(default_factory=list)
    #: which start found the best known cost (``"default"``: the default planner)
    found_by: list[str] = field(default_factory=list)
    #: the baseline planner's costs, misses and the time ratio default / baseline (``--baseline``)
    baseline: list[float] = field(default_factory=list)
    baseline_misses: int = 0
    time_ratio: float = math.nan
    #: wall time of the default's batched call (median of ``--repeats``) and of the reference
    default_seconds: float = 0.0
    reference_seconds: float = 0.0
    #: ILQR.plan_path over the family's designs in order along their constraint curve
    #: (families with designs on a curve and the task's start state only)
    path_gaps: list[float] = field(default_factory=list)
    path_misses: int = 0
    path_seconds: float = 0.0


def sample_designs(env: Any, kind: str, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """``n`` designs, log-uniform within the design class's co-design bounds."""
    base = env.unwrapped.design
    bounds = base.default_bounds()

    def logu(lo: float, hi: float, size: int) -> np.ndarray:
        return np.exp(rng.uniform(math.log(lo), math.log(hi), size))

    names = base.names()
    if kind == "free":
        return {k: logu(*bounds[k], n) for k in names}
    if names == ("m", "l"):  # the pendulum's paper constraint m l^2 = m0 l0^2
        c = base.m * base.l**2
        lo = max(bounds["m"][0], c / bounds["l"][1] ** 2)
        hi = min(bounds["m"][1], c / bounds["l"][0] ** 2)
        m = logu(lo, hi, n)
        return {"m": m, "l": np.sqrt(c / m)}
    # the acrobot's: m_i l_i^2 fixed, l1 + l2 fixed
    total = base.l1 + base.l2
    c1, c2 = base.m1 * base.l1**2, base.m2 * base.l2**2
    lo = max(bounds["l1"][0], total - bounds["l2"][1], math.sqrt(c1 / bounds["m1"][1]))
    hi = min(bounds["l1"][1], total - bounds["l2"][0], math.sqrt(c1 / bounds["m1"][0]))
    lo = max(lo, total - math.sqrt(c2 / bounds["m2"][0]))
    hi = min(hi, total - math.sqrt(c2 / bounds["m2"][1]))
    l1 = rng.uniform(lo, hi, n)
    l2 = total - l1
    return {"m1": c1 / l1**2, "m2": c2 / l2**2, "l1": l1, "l2": l2}


def sample_starts(env: Any, kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    system = env.unwrapped.system
    nx = system.nx
    if kind == "task":
        return np.broadcast_to(np.asarray(system.start, dtype=np.float64), (n, nx)).copy()
    n_angles = nx // 2
    x = np.empty((n, nx))
    x[:, :n_angles] = rng.uniform(-math.pi, math.pi, (n, n_angles))
    x[:, n_angles:] = rng.uniform(-2.0, 2.0, (n, nx - n_angles))
    return x


def reference(
    env: Any, x0: np.ndarray, design: dict[str, np.ndarray], args: argparse.Namespace
) -> tuple[np.ndarray, list[str]]:
    """Best cost per problem over many starts, each solved without pruning, to a high cap,
    and the name of the start that found it."""
    from pendular.agents import ILQR

    heavy = {"prune_starts": False, "max_iterations": args.reference_iterations}
    system = env.unwrapped.system
    horizon, nu = system.horizon, system.nu
    n = x0.shape[0]
    best = np.full(n, np.inf)
    names = [""] * n

    def take(cost: Any, name: str) -> None:
        c = np.where(np.isfinite(cost), cost, np.inf)
        for i in np.flatnonzero(c < best):
            names[i] = name
        np.minimum(best, c, out=best)

    costs = ILQR(env, starts=("zero", "lqr"), **heavy).plan(x0=x0, design=design).info["start_costs"]
    take(costs[:, 0], "zero")
    take(costs[:, 1], "lqr")
    limit = float(env.unwrapped.max_torque)
    for level in (0.1, 0.3):
        for sign in (1.0, -1.0):
            init = np.full((n, horizon, nu), sign * level * limit)
            take(ILQR(env, **heavy).plan(x0=x0, design=design, init=init).cost, f"constant {sign * level:+g}")
    for scale in args.reference_scales:
        for seed in range(args.reference_seeds):
            planner = ILQR(env, starts=("random",), init_scale=scale, seed=1000 + seed, **heavy)
            take(planner.plan(x0=x0, design=design).cost, f"random {scale:g}")
    return best, names


def draw_problems(fam: Family, n: int, rng: np.random.Generator) -> tuple[Any, dict[str, np.ndarray], np.ndarray]:
    """The env, designs and start states of a family's ``n`` problems."""
    import gymnasium as gym

    env = gym.make(fam.env_id, **fam.kwargs)
    design = sample_designs(env, fam.designs, n, rng)
    x0 = sample_starts(env, fam.starts, n, rng)
    return env, design, x0


def run_family(fam: Family, n: int, rng: np.random.Generator, args: argparse.Namespace) -> FamilyResult:
    from pendular.agents import ILQR

    env, design, x0 = draw_problems(fam, n, rng)
    planner = ILQR(env, **args.settings)
    planners = {"default": planner}
    if args.baseline_settings:
        planners["baseline"] = ILQR(env, **{**args.settings, **args.baseline_settings})
    for p in planners.values():
        p.plan(x0=x0[:2], design={k: v[:2] for k, v in design.items()})  # warm-up
    solves = {name: functools.partial(p.plan, x0=x0, design=design) for name, p in planners.items()}
    timings = time_interleaved(solves, args.repeats)  # alternating: load drifts hit both alike
    costs = {name: np.asarray(timing.result.cost, dtype=np.float64) for name, timing in timings.items()}
    default = costs["default"]
    t_default = timings["default"].median
    path: np.ndarray | None = None
    t_path = 0.0
    if fam.designs == "constraint" and fam.starts == "task":
        # the designs of a constraint curve in order along it: continuation (ILQR.plan_path)
        order = np.argsort(design[next(iter(design))])
        t = time.perf_counter()
        res = planner.plan_path(design={k: v[order] for k, v in design.items()}, x0=x0[order])
        t_path = time.perf_counter() - t
        path = np.empty(n)
        path[order] = res.cost
    t = time.perf_counter()
    previous = args.previous.get(fam.name)
    if previous is not None and len(previous["best"]) == n:
        ref = np.asarray(previous["best"])  # the best known from an earlier run of the same set
        found = previous.get("found_by", ["?"] * n)
    else:
        ref, found = reference(env, x0, design, args)
    t_ref = time.perf_counter() - t
    best = np.minimum(ref, np.where(np.isfinite(default), default, np.inf))
    baseline = costs.get("baseline")
    if baseline is not None:
        best = np.minimum(best, np.where(np.isfinite(baseline), baseline, np.inf))
    if path is not None:
        best = np.minimum(best, np.where(np.isfinite(path), path, np.inf))
    gaps = default / best - 1.0
    path_gaps = [] if path is None else (path / best - 1.0).tolist()
    found = ["default" if d <= r else f for d, r, f in zip(default, ref, found)]
    return FamilyResult(
        name=fam.name,
        problems=n,
        misses=int(np.sum(gaps > args.rtol)),
        gaps=gaps.tolist(),
        best=best.tolist(),
        default=default.tolist(),
        found_by=found,
        path_gaps=path_gaps,
        path_misses=sum(g > args.rtol for g in path_gaps),
        path_seconds=t_path,
        baseline=[] if baseline is None else baseline.tolist(),
        baseline_misses=0 if baseline is None else int(np.sum(baseline / best - 1.0 > args.rtol)),
        time_ratio=math.nan if baseline is None else t_default / timings["baseline"].median,
        default_seconds=t_default,
        reference_seconds=t_ref,
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="6 problems per family, a smaller reference")
    parser.add_argument("--problems", type=int, default=24, help="problems per family (default 24)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the problem set (default 0)")
    parser.add_argument("--rtol", type=float, default=1e-4, help="a miss: more than this above the best known")
    parser.add_argument("--families", nargs="+", type=int, default=None, help="indices into the family list")
    parser.add_argument("--reference-scales", nargs="+", type=float, default=[1.0, 3.0, 10.0, 30.0])
    parser.add_argument("--reference-seeds", type=int, default=4, help="random starts per scale")
    parser.add_argument("--reference-iterations", type=int, default=400)
    parser.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE", help="ILQR setting")
    parser.add_argument(
        "--baseline", action="append", default=[], metavar="NAME=VALUE", help="ILQR setting of a baseline planner"
    )
    parser.add_argument("--repeats", type=int, default=1, help="timed calls per planner and family (medians)")
    parser.add_argument("--json", type=Path, default=None, help="write the numbers to this file")
    parser.add_argument(
        "--reuse", type=Path, default=None, help="take the best known costs from an earlier --json of the same set"
    )
    args = parser.parse_args(argv)
    args.previous = {}
    if args.reuse is not None:
        old = json.loads(args.reuse.read_text())
        if old.get("seed") != args.seed:
            parser.error(f"--reuse {args.reuse}: written for --seed {old.get('seed')}, not {args.seed}")
        args.previous = {f["name"]: f for f in old["families"]}
    if args.quick:
        args.problems, args.reference_seeds = 6, 2
    args.settings, args.baseline_settings = {}, {}
    for items, out in ((args.setting, args.settings), (args.baseline, args.baseline_settings)):
        for item in items:
            name, _, value = item.partition("=")
            out[name] = json.loads(value)

    import torch

    torch.set_num_threads(1)
    rng = np.random.default_rng(args.seed)
    chosen = range(len(FAMILIES)) if args.families is None else args.families
    results = []
    head = f"{'family':44s} {'misses':>7s} {'max gap':>9s} {'mean gap':>9s} {'default':>8s} {'ref':>7s}"
    print(head + ("  baseline misses, time ratio" if args.baseline_settings else ""))
    for index, fam in enumerate(FAMILIES):
        if index not in chosen:
            # draw its problems anyway: every family gets the same problems whichever run
            draw_problems(fam, args.problems, rng)
            continue
        r = run_family(fam, args.problems, rng, args)
        results.append(r)
        print(
            f"{r.name:44s} {r.misses:3d}/{r.problems:<3d} {max(r.gaps):9.2e} {statistics.fmean(r.gaps):9.2e} "
            f"{r.default_seconds:7.2f}s {r.reference_seconds:6.1f}s"
            + (f"  {r.baseline_misses:3d}/{r.problems:<3d} {r.time_ratio:6.2f}x" if r.baseline else ""),
            flush=True,
        )
        if r.path_gaps:
            print(
                f"{'  ... plan_path along the curve':44s} {r.path_misses:3d}/{r.problems:<3d} {max(r.path_gaps):9.2e} "
                f"{statistics.fmean(r.path_gaps):9.2e} {r.path_seconds:7.2f}s",
                flush=True,
            )
        if args.json is not None:  # after every family: an interrupted run keeps what it did
            out = {"seed": args.seed, "settings": args.settings, "families": [asdict(r) for r in results]}
            args.json.write_text(json.dumps(out))
    total = sum(r.problems for r in results)
    misses = sum(r.misses for r in results)
    gaps = [g for r in results for g in r.gaps]
    print(
        f"all: {misses}/{total} misses ({100 * misses / total:.1f}%), max gap {100 * max(gaps):.3f}%, "
        f"default {sum(r.default_seconds for r in results):.2f} s in all",
        file=sys.stdout,
    )
    if args.baseline_settings:
        ratio = sum(r.default_seconds for r in results) / sum(r.default_seconds / r.time_ratio for r in results)
        base_misses = sum(r.baseline_misses for r in results)
        print(f"baseline: {base_misses}/{total} misses; time default / baseline {ratio:.2f}x")


if __name__ == "__main__":
    main()
