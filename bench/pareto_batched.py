"""``pendular pareto`` in lockstep (one batched iLQR call per round) against its points one after the other.

    .venv/bin/python bench/pareto_batched.py [--repeats 3] [--json FILE]

Fronts: the cart-pole's default sweep (7 force limits, 5-40 N) and the pendulum's (6 torque
limits, 5-50 N m), both the paper constraint.  Each repeat runs the sweep with
``batched=False`` (each point's co-design alone) and ``batched=True`` (:mod:`train.lockstep`),
interleaved in one process; reported: the medians of the wall and process CPU times, the
iLQR ``plan()`` calls each made and their CPU time (counted by a pass-through planner on every
co-design's planners; in lockstep the rounds' merged calls) and whether the two fronts are the same to the
bit (costs, designs, controls).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

FRONTS = {
    "cartpole 7 limits": {"env": "cartpole"},
    "pendulum 6 limits": {"env": "pendulum", "limits": [5.0, 10.0, 15.0, 20.0, 30.0, 50.0]},
}


class Counted:
    """A planner whose ``plan()`` calls are counted and their CPU time summed (other attributes:
    the planner's)."""

    def __init__(self, inner: Any, counter: list[float]) -> None:
        self.inner, self.counter = inner, counter

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def plan(self, **kwargs: Any) -> Any:
        cpu = time.thread_time()
        try:
            return self.inner.plan(**kwargs)
        finally:
            self.counter[0] += 1
            self.counter[1] += time.thread_time() - cpu


def one(fields: dict[str, Any], batched: bool) -> dict[str, Any]:
    from pendular.train import lockstep, pareto
    from pendular.train.codesign import CoDesign

    config = pareto.ParetoConfig(**fields, batched=batched).checked()
    designs = [CoDesign(pareto.point_config(config, v)) for v in config.limits]
    counter = [0.0, 0.0]
    steps = lockstep.Lockstep()
    if not batched:
        for cd in designs:
            cd.route_planners(lambda p: Counted(p, counter))
    wall, cpu = time.perf_counter(), time.process_time()
    points = pareto.solve_points(config, designs, lockstep=steps)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return {
        "seconds": wall,
        "cpu_seconds": cpu,
        "plan_calls": sum(r.calls for r in steps.rounds) if batched else int(counter[0]),
        "requests": sum(r.requests for r in steps.rounds) if batched else int(counter[0]),
        "plan_cpu_seconds": sum(r.cpu_seconds for r in steps.rounds) if batched else counter[1],
        "rounds": len(steps.rounds) if batched else None,
        "points": [(p.cost, p.design, p.controls) for p in points],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3, help="interleaved runs of each mode")
    p.add_argument("--json", default=None, help="write the rows here")
    args = p.parse_args()
    out = {}
    for name, fields in FRONTS.items():
        one(fields, True)  # compiles what the batched shapes need, outside the timing
        runs: dict[str, list[dict[str, Any]]] = {"separate": [], "batched": []}
        for _ in range(args.repeats):
            for mode in runs:
                runs[mode].append(one(fields, mode == "batched"))
        same = all(r["points"] == runs["separate"][0]["points"] for rs in runs.values() for r in rs)
        row: dict[str, Any] = {"identical_fronts": same}
        for mode, rs in runs.items():
            row[mode] = {
                "seconds": statistics.median(r["seconds"] for r in rs),
                "cpu_seconds": statistics.median(r["cpu_seconds"] for r in rs),
                "plan_cpu_seconds": statistics.median(r["plan_cpu_seconds"] for r in rs),
                "plan_calls": rs[0]["plan_calls"],
                "requests": rs[0]["requests"],
                "rounds": rs[0]["rounds"],
            }
        row["cpu_ratio"] = row["batched"]["cpu_seconds"] / row["separate"]["cpu_seconds"]
        row["costs"] = [c for c, _, _ in runs["batched"][0]["points"]]
        out[name] = row
        print(name, json.dumps(row), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
