"""Maywald et al.'s CMA-ES design optimization, run, against our ``roa`` co-design: both final designs scored
by both estimators, with wall times.

Their code is not part of this repository: it runs from a checkout of
dfki-ric-underactuated-lab/design_controller_cooptimization_acrobot (``--their-checkout``) in its own
environment (``--their-python``; the install commands are in bench/RESULTS.md, issue 23 section).

``--run-theirs``
    runs their ``scripts/cmaes_altopt_dc.py`` (the paper's design-first CMA-ES run: design stage over
    (m2, l1, l2) in [0.1, 1] x [0.2, 0.4]^2, sigma0 0.4, popsize_factor 4, 500 evaluations, their
    Najafi estimator with 100 000 states, 2 processes; then the controller stage) unchanged, in the
    foreground (start it with ``nohup``: hours on a busy box), and appends each design-stage
    evaluation to ``--their-log`` (JSONL: start and end time, process, design, value).  The only
    addition is that logging: their loss class's ``__call__`` is wrapped before their script runs.
(default) compare
    our run (``pendular codesign --objective roa`` on maywald2022, 500 evaluations), timed; their run
    as ``--their-log`` has it so far (evaluations done, wall time, time per evaluation, the best
    design so far: their final design once the stage has ended); then the designs (ours, theirs from
    the log, their published one) each scored by our estimator (search rays: what ``roa`` optimizes;
    check rays: fresh) and by theirs (their ``coop.roa_calc.calc_roa``, backend ``najafi``, 100 000
    states, Q = I, R = 1) under ``--their-python``, once per ``--their-seeds`` seed of NumPy's global
    generator (their estimator is unseeded in their optimizer), each call timed.  Our run and their
    estimator's scores already in ``--json`` (same design and seed) are kept, not recomputed: a rerun
    re-reads their log and scores only what is new.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

#: their published design-stage result (results/paper/cmaes/design-first/01_design/model_par.csv)
THEIR_PUBLISHED = (0.2205058149850633, 0.2003056968710561, 0.3990621374058071)
ENV = {"env": "acrobot", "env_kwargs": {"preset": "maywald2022"}, "constraint": "maywald2022"}

#: run under their interpreter: their script, each design-stage evaluation logged (argv: checkout, log)
RUN_THEIRS = r"""
import json, os, runpy, sys, time
checkout, log_path = sys.argv[1], sys.argv[2]
sys.path.insert(0, os.path.join(checkout, "src"))
import coop.loss_functions as lf
_orig = lf.roa_modelpar_lossfunc.__call__
def _logged(self, pars):
    t0 = time.time()
    loss = _orig(self, pars)
    rec = {"t_start": t0, "t_end": time.time(), "pid": os.getpid(),
           "scaled": [float(p) for p in pars],
           "design": [float(p) for p in self.rescale_pars(pars)], "loss": float(loss)}
    with open(log_path, "a") as f:
        f.write(json.dumps(rec) + "\n")
    return loss
lf.roa_modelpar_lossfunc.__call__ = _logged
os.chdir(os.path.join(checkout, "scripts"))
print("START", time.time(), flush=True)
runpy.run_path("cmaes_altopt_dc.py", run_name="__main__")
print("END", time.time(), flush=True)
"""

#: run under their interpreter: their estimator at each (design, seed) of argv[2] (JSON), one JSON line each
SCORE_THEIRS = r"""
import json, os, sys, tempfile, time
import numpy as np
sys.path.insert(0, os.path.join(sys.argv[1], "src"))
from coop.roa_calc import calc_roa
for design, seed in json.loads(sys.argv[2]):
    np.random.seed(seed)
    t = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        vol, rho, _ = calc_roa(c_par=[1.0, 1.0, 1.0, 1.0, 1.0], m_par=list(design), roa_backend="najafi",
                               najafi_evals=100000, robot="acrobot", save_dir=tmp)
    print(json.dumps({"design": design, "seed": seed, "volume": float(vol), "rho": float(rho),
                      "seconds": time.perf_counter() - t}), flush=True)
"""


def their_run(log: Path, checkout: Path) -> dict[str, Any]:
    """Their design stage as far as ``log`` has it (and their own ``time.txt``, in hours, once it ended)."""
    rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    if not rows:
        raise SystemExit(f"--their-log {log} has no evaluations yet")
    best = min(rows, key=lambda r: r["loss"])
    start, end = min(r["t_start"] for r in rows), max(r["t_end"] for r in rows)
    durations = sorted(r["t_end"] - r["t_start"] for r in rows)
    stage = checkout / "results" / "myresults" / "cmaes" / "design_first" / "01_design"
    done = (stage / "time.txt").exists()
    return {
        "evaluations": len(rows),
        "budget": 500,
        "finished": done,
        "wall_seconds_first_to_last_evaluation": end - start,
        "seconds_per_evaluation_throughput": (end - start) / len(rows),
        "seconds_per_evaluation_median": durations[len(durations) // 2],
        "processes": len({r["pid"] for r in rows}),
        "best_design": best["design"],
        "best_value": -best["loss"],
        "their_time_txt_hours": float(np.loadtxt(stage / "time.txt")) if done else None,
        "final_design": np.loadtxt(stage / "model_par.csv").tolist() if done else None,
    }


def ours() -> dict[str, Any]:
    from pendular.train.codesign import CoDesign, CodesignConfig

    t, cpu = time.perf_counter(), time.process_time()
    res = CoDesign(CodesignConfig(objective="roa", **ENV)).run(progress=False)
    d = res.to_dict()
    return {
        "final_design": d["final_design"],
        "evaluations": d["evaluations"],
        "search_volume": d["roa_volume"],
        "check_volume": d["check"]["final_roa_volume"],
        "seconds": time.perf_counter() - t,
        "cpu_seconds": time.process_time() - cpu,
    }


def our_estimates(design: tuple[float, float, float]) -> dict[str, float]:
    """Our estimator at ``design`` with Q = I, R = 1: the search rays (4000, seed 0) and the check (50 000, seed 1)."""
    import gymnasium as gym
    from pendular.train.objectives import roa_estimate as re

    import pendular_envs

    env = gym.make("pendular/Acrobot-v0", preset="maywald2022").unwrapped
    full = pendular_envs.AcrobotDesign(0.608, *design)
    lqr = re.upright_lqr(env.system, full, np.ones(4), np.ones(1))
    out = {}
    for name, rays in (("search", re.unit_sphere_samples(4, 4000, 0)), ("check", re.unit_sphere_samples(4, 50_000, 1))):
        out[name] = re.estimate(env.system, full, lqr, env.control_limit, rays).volume
    return out


def their_estimates(python: str, checkout: Path, jobs: list[tuple[list[float], int]]) -> list[dict[str, Any]]:
    """Their estimator at each ``(design, seed)`` of ``jobs``, in their interpreter (one process)."""
    if not jobs:
        return []
    proc = subprocess.run(
        [python, "-c", SCORE_THEIRS, str(checkout), json.dumps(jobs)], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise SystemExit(f"their estimator failed under {python}: {proc.stderr.strip().splitlines()[-1:]}")
    return [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--their-checkout", type=Path, required=True, help="their repository's work tree")
    p.add_argument("--their-python", default=sys.executable, help="the interpreter of their environment")
    p.add_argument("--their-log", type=Path, required=True, help="JSONL of their evaluations (written by --run-theirs)")
    p.add_argument("--run-theirs", action="store_true", help="run their CMA-ES (see above) instead of comparing")
    p.add_argument("--their-seeds", type=int, default=2, help="seeds of their estimator per design (0: skip it)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    if not (args.their_checkout / "src" / "coop").is_dir():
        p.error(f"--their-checkout {args.their_checkout} has no src/coop (their repository's work tree)")
    if args.their_seeds < 0:
        p.error(f"--their-seeds must be >= 0, got {args.their_seeds}")
    if args.run_theirs:
        cmd = [
            args.their_python,
            "-u",
            "-c",
            RUN_THEIRS,
            str(args.their_checkout.resolve()),
            str(args.their_log.resolve()),
        ]
        raise SystemExit(subprocess.call(cmd))
    old = json.loads(args.json.read_text()) if args.json and args.json.exists() else {}
    cached = old.get("ours")
    out: dict[str, Any] = {"ours": cached if cached and "cpu_seconds" in cached else ours()}
    print("ours", json.dumps(out["ours"]), flush=True)
    out["theirs"] = their_run(args.their_log, args.their_checkout)
    print("theirs", json.dumps(out["theirs"]), flush=True)
    designs = {
        "ours": tuple(out["ours"]["final_design"][k] for k in ("m2", "l1", "l2")),
        "theirs (this run)": tuple(out["theirs"]["final_design"] or out["theirs"]["best_design"]),
        "theirs (published)": THEIR_PUBLISHED,
    }
    cache = {(tuple(round(v, 12) for v in s["design"]), s["seed"]): s for s in old.get("their_estimator", [])}
    jobs = [
        (list(d), seed)
        for d in designs.values()
        for seed in range(args.their_seeds)
        if (tuple(round(v, 12) for v in d), seed) not in cache
    ]
    for s in their_estimates(args.their_python, args.their_checkout, jobs):
        cache[(tuple(round(v, 12) for v in s["design"]), s["seed"])] = s
        print("their estimator", json.dumps(s), flush=True)
    out["their_estimator"] = list(cache.values())
    out["designs"] = {}
    for name, d in designs.items():
        key = tuple(round(v, 12) for v in d)
        theirs = [s["volume"] for (k, _), s in sorted(cache.items(), key=lambda kv: kv[0][1]) if k == key]
        out["designs"][name] = {"design": list(d), "our_estimator": our_estimates(d), "their_estimator": theirs}
        print(name, json.dumps(out["designs"][name]), flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
