"""Sweep throughput: speed-up of 2 local workers over 1, and Ray's per-job overhead.

    .venv/bin/python bench/sweep.py                 # both parts
    .venv/bin/python bench/sweep.py --part speedup  # or: --part overhead

speedup
    an 8-job co-design sweep (acrobot, iLQR, ``--iterations`` solves per job, lr grid
    of 8 values), end-to-end ``run_sweep`` wall time (pool start included, validation
    and the once-per-process fork-server start excluded, reported apart) with 1 and 2
    workers, interleaved ``--repeats`` times; medians.
overhead
    tiny control jobs (one pendulum iLQR solve each) on 1 worker, local pool vs Ray
    (``ray.init(num_cpus=1)`` and Ray's first worker start timed separately).
    Per-job overhead = slope, over N = ``--small`` and ``--large`` jobs, of the median
    (sweep wall - sum of the jobs' own wall times): the fixed start-up cost cancels.

ceiling
    measured next to each speed-up repeat: a pure-Python loop on 1 vs 2 pool workers
    (start-up excluded), i.e. what a second process can gain on this machine at that
    moment.  On a shared machine the sweep's speed-up is bounded by it.

Prints Markdown rows for ``bench/RESULTS.md`` and the load average before and after.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from pendular.train.sweep import create_sweep, parse_sweep, run_sweep

LRS = [0.002, 0.004, 0.006, 0.008, 0.01, 0.012, 0.014, 0.016]


def timed_sweep(data: dict, backend: str, workers: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep"
        create_sweep(parse_sweep(data), out)
        t0 = time.perf_counter()
        result = run_sweep(out, backend=backend, workers=workers, progress=False)
        wall = time.perf_counter() - t0
        assert not result.failed, [result.records[j]["error"] for j in result.failed]
        jobs = sum(result.records[j]["wall_time"] for j in result.ok)
        finals = [result.records[j.id]["final_cost"] for j in result.jobs]
    return {"wall": wall, "job_time": jobs, "n": len(finals), "finals": finals}


def _spin(n: int) -> tuple[float, float]:
    t0 = time.time()
    x = 0
    for i in range(n):
        x += i
    return t0, time.time()


def ceiling(tasks: int = 4, work: int = 6_000_000) -> float:
    """What 2 processes can gain over 1 on this machine right now: the same pure-Python
    loop ``tasks`` times on a spawn pool of 1 and of 2 workers, span from the first
    task's start to the last one's end (pool start-up excluded)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    spans = {}
    for w in (1, 2):
        with ProcessPoolExecutor(w, mp_context=mp.get_context("spawn")) as pool:
            list(pool.map(_spin, [1000] * w))  # start the workers
            stamps = list(pool.map(_spin, [work] * tasks))
        spans[w] = max(e for _, e in stamps) - min(s for s, _ in stamps)
    return spans[1] / spans[2]


def speedup(iterations: int, repeats: int) -> None:
    data = {
        "base": {"env": "acrobot", "controller": "ilqr", "constraint": "paper", "iterations": iterations},
        "grid": {"lr": LRS},
    }
    walls: dict[int, list[float]] = {1: [], 2: []}
    finals: dict[int, list[float]] = {}
    ceilings = []
    for _ in range(repeats):
        ceilings.append(ceiling())
        print(f"  machine ceiling (2 vs 1 processes, pure CPU loop): {ceilings[-1]:.2f}x", flush=True)
        for w in (1, 2):
            r = timed_sweep(data, "local", w)
            walls[w].append(r["wall"])
            finals[w] = r["finals"]
            print(f"  workers={w}: {r['wall']:.2f} s (sum of job times {r['job_time']:.2f} s)", flush=True)
    assert finals[1] == finals[2], "results differ between 1 and 2 workers"
    m1, m2 = statistics.median(walls[1]), statistics.median(walls[2])
    print("| workers | sweep wall (median) | runs | speed-up |")
    print("|---|---|---|---|")
    print(f"| 1 | {m1:.2f} s | {', '.join(f'{w:.1f}' for w in walls[1])} | 1 |")
    print(f"| 2 | {m2:.2f} s | {', '.join(f'{w:.1f}' for w in walls[2])} | {m1 / m2:.2f}x |")
    print(f"machine ceiling, median: {statistics.median(ceilings):.2f}x ({', '.join(f'{c:.2f}' for c in ceilings)})")


def overhead(small: int, large: int, repeats: int) -> None:
    import ray

    def data(n: int) -> dict:
        ms = [0.5 + 0.05 * i for i in range(n)]
        return {"kind": "control", "base": {"env": "pendulum"}, "grid": {"initial_design.m": ms}}

    def measure(backend: str) -> dict[int, list[dict]]:
        runs: dict[int, list[dict]] = {small: [], large: []}
        for _ in range(repeats):
            for n in (small, large):
                runs[n].append(timed_sweep(data(n), backend, 1))
        return runs

    rows = {"local": measure("local")}
    t0 = time.perf_counter()
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    init = time.perf_counter() - t0
    try:
        t0 = time.perf_counter()
        timed_sweep(data(1), "ray", 1)  # starts Ray's worker process (it is then reused, as on a cluster)
        first = time.perf_counter() - t0
        rows["ray"] = measure("ray")
    finally:
        ray.shutdown()
    assert rows["local"][large][0]["finals"] == rows["ray"][large][0]["finals"], "backends differ"
    print(f"ray.init(num_cpus=1): {init:.2f} s; first 1-job sweep (Ray worker start): {first:.2f} s")
    print(f"| backend | N={small} wall | N={large} wall | mean job time | fixed cost | overhead per job |")
    print("|---|---|---|---|---|---|")
    for name, r in rows.items():
        # wall - sum of the jobs' own times, median over repeats: start-up + N x per-job overhead
        extra = {n: statistics.median(x["wall"] - x["job_time"] for x in r[n]) for n in r}
        wall = {n: statistics.median(x["wall"] for x in r[n]) for n in r}
        per_job = (extra[large] - extra[small]) / (large - small)
        fixed = extra[small] - small * per_job
        mean_job = statistics.median(x["job_time"] for x in r[large]) / large
        print(
            f"| {name} | {wall[small]:.2f} s | {wall[large]:.2f} s | {1e3 * mean_job:.0f} ms "
            f"| {fixed:.2f} s | {1e3 * per_job:.1f} ms |"
        )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--part", choices=["speedup", "overhead", "all"], default="all")
    p.add_argument("--iterations", type=int, default=20, help="solves per job of the speed-up sweep")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--small", type=int, default=4)
    p.add_argument("--large", type=int, default=36)
    args = p.parse_args()
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}; cores: {os.cpu_count()}")
    # The local backend's fork server starts once per process (it imports torch and the
    # runners); start it untimed, as a long sweep amortizes it, and report it.
    cold = timed_sweep({"kind": "control", "base": {"env": "pendulum"}}, "local", 1)
    print(f"cold start (fork server + 1 tiny job): {cold['wall']:.2f} s")
    if args.part in ("speedup", "all"):
        speedup(args.iterations, args.repeats)
    if args.part in ("overhead", "all"):
        overhead(args.small, args.large, args.repeats)
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
