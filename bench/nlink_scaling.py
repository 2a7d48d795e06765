"""How the traced kernels grow with the links of a chain: the n-link pendulum, n = 1..8.

    .venv/bin/python bench/nlink_scaling.py [--links 1 2 3 4 5 6 7 8] [--timeout 110] [--busy] [--json out.json]

Each n runs in a fresh process with an empty kernel cache (``PENDULAR_CACHE_DIR``): it makes
``pendular/NLinkPendulum-v0`` with ``links=n`` (every joint driven, RK4, dt 0.1, horizon 50),
times ``ILQR(env)``, the first ``plan()`` (tracing and compiling every kernel the solve needs:
the first-ever plan on a machine; of it, the wall time of the compiler processes that finished
within it, "compile": for a library over ``ckernels.QUICK_SOURCE`` its quick -O0 build), then the
wait for the optimized builds still running behind it ("behind", ``ckernels.pending_builds``)
and a second ``plan()`` (the solve alone, on the optimized library), and counts the
generated sources: Python lines (the traced step and costs, their forward-mode derivatives,
the rollout templates) and C lines (the compiled libraries).  A process still running after
``--timeout`` seconds is stopped and reported as such (the brief caps a benchmark at about two
minutes).  Then the same with ``PENDULAR_KERNELS=python`` (no C: the Python kernels' solve).
``--busy`` keeps one core busy meanwhile (a second interpreter spinning), the loaded case.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import run_snippet  # noqa: E402  (a sibling module, not a package)

SNIPPET = """
import json, time
import gymnasium as gym, pendular_envs
from pendular.agents import ILQR
from pendular_envs import ckernels
from pendular_envs.kernels import kernels
compiling = []
_run = ckernels.subprocess.run
def timed_run(*args, **kwargs):
    t = time.perf_counter()
    try:
        return _run(*args, **kwargs)
    finally:
        compiling.append(time.perf_counter() - t)
ckernels.subprocess.run = timed_run
env = gym.make("pendular/NLinkPendulum-v0", links={n})
t0 = time.perf_counter()
agent = ILQR(env)
t1 = time.perf_counter()
first = agent.plan()
t2 = time.perf_counter()
within = sum(compiling)
ckernels.pending_builds()
tb = time.perf_counter()
second = agent.plan()
t3 = time.perf_counter()
sources = kernels(env.unwrapped.system, "math")._traced.sources
py = sum(len(s.splitlines()) for k, s in sources.items() if not k.startswith("library:"))
c = sum(len(s.splitlines()) for k, s in sources.items() if k.startswith("library:"))
print(json.dumps({{"construct": t1 - t0, "first plan": t2 - t1, "behind": tb - t2, "second plan": t3 - tb,
                  "compile": within, "same J": float(first.cost) == float(second.cost),
                  "compiles": len(compiling), "python lines": py,
                  "c lines": c, "J": float(second.cost), "iterations": int(getattr(second, "iterations", -1))}}))
"""


def run(n: int, env: dict[str, str], timeout: float) -> dict[str, float] | None:
    result: dict[str, float] | None = run_snippet(SNIPPET.format(n=n), env, timeout)
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--links", type=int, nargs="+", default=list(range(1, 9)))
    parser.add_argument("--timeout", type=float, default=110.0)
    parser.add_argument("--json", default=None)
    parser.add_argument("--busy", action="store_true", help="keep one core busy meanwhile")
    args = parser.parse_args(argv)
    rows = {}
    print(
        f"{'n':>2s} {'backend':>7s} {'ILQR()':>8s} {'1st plan':>9s} {'compile':>8s} {'behind':>7s} {'2nd plan':>9s} "
        f"{'py lines':>9s} {'C lines':>8s} {'J':>10s}"
    )
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if args.busy else None
    try:
        _measure(args, rows)
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


def _measure(args: argparse.Namespace, rows: dict[str, dict[str, float] | None]) -> None:
    for n in args.links:
        for backend in ("c", "python"):
            with tempfile.TemporaryDirectory() as cache:
                r = run(n, {"PENDULAR_CACHE_DIR": cache, "PENDULAR_KERNELS": backend}, args.timeout)
            rows[f"{n} {backend}"] = r
            if r is None:
                print(f"{n:2d} {backend:>7s}  stopped after {args.timeout:g} s")
                continue
            print(
                f"{n:2d} {backend:>7s} {r['construct']:8.3f} {r['first plan']:9.3f} {r['compile']:8.3f} "
                f"{r['behind']:7.3f} {r['second plan']:9.3f} "
                f"{r['python lines']:9d} {r['c lines']:8d} {r['J']:10.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
