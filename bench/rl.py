"""RL baseline experiments: train (optional) and summarize SB3 runs against iLQR.

Usage::

    # train the grid (long: ~10-40 min per run on a shared 2-core machine)
    .venv/bin/python bench/rl.py --train --env pendulum --algo sac --timesteps 50000 --seeds 0 1 2
    # summarize every run directory matching runs/<algo>-<env>-s<seed>
    .venv/bin/python bench/rl.py --runs runs/sac-pend-s* runs/sac-acro-s*

The summary prints, per (env, algo, timesteps): J of the final model and of the
best checkpoint (mean +- std over seeds), the gap to iLQR's J on the same
episode, success rate and training wall time, as a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

SHORT = {"pendulum": "pend", "acrobot": "acro"}


def ilqr_cost(env: str) -> float:
    """iLQR's J on the env's default episode, through the same harness."""
    from pendular.agents import ILQR, evaluate

    return evaluate(lambda e: ILQR(e), env).J[0]


def unfinished_evaluation(run: Path) -> dict | None:
    """For a run stopped before the end: the latest checkpoint as "final", best_model.zip as "best"."""
    from pendular.agents import evaluate
    from pendular.train.rl import RLAgent, RLConfig, _algo_class, load_agent

    ckpts = sorted(run.glob("checkpoints/model_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1]))
    if not ckpts:
        return None
    config = RLConfig.from_dict(json.loads((run / "config.json").read_text()))
    steps = int(ckpts[-1].stem.split("_")[1])
    model = _algo_class(config.algo).load(ckpts[-1], device="cpu")
    final = evaluate(RLAgent(model, config), config.env_id, env_kwargs=config.env_kwargs)
    best = None
    if (run / "best_model.zip").is_file():
        best = evaluate(load_agent(run, which="best"), config.env_id, env_kwargs=config.env_kwargs).to_dict()
    # training time up to the checkpoint: from the SB3 csv log
    import csv

    rows = list(csv.DictReader(open(run / "logs" / "progress.csv")))
    t = [
        float(r["time/time_elapsed"])
        for r in rows
        if r.get("time/total_timesteps")
        and int(float(r["time/total_timesteps"])) <= steps
        and r.get("time/time_elapsed")
    ]
    return {"final": final.to_dict(), "best": best, "train_time_s": t[-1] if t else float("nan"), "steps": steps}


def summarize(run_dirs: list[Path]) -> str:
    groups: dict[tuple[str, str, int, bool], list[dict]] = defaultdict(list)
    for run in run_dirs:
        path = run / "evaluation.json"
        cfg = json.loads((run / "config.json").read_text())
        if path.is_file():
            ev = json.loads(path.read_text())
            steps = cfg["timesteps"]
        else:
            ev = unfinished_evaluation(run)
            if ev is None:
                print(f"skipping {run} (unfinished, no checkpoint yet)", file=sys.stderr)
                continue
            steps = ev["steps"]
            print(f"{run}: unfinished, using its {steps}-step checkpoint", file=sys.stderr)
        dc = cfg["wrappers"].get("design_conditioning") is not None
        groups[(cfg["env"], cfg["algo"], steps, dc)].append(ev)
    refs: dict[str, float] = {}
    lines = [
        "| env | algo | steps | seeds | J final (mean ± std) | J best ckpt (mean ± std) | iLQR J | gap final | "
        "gap best | success final | train time [s] (mean ± std) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for (env, algo, steps, dc), evs in sorted(groups.items()):
        if env not in refs:
            refs[env] = ilqr_cost(env)
        final = np.array([e["final"]["J"][0] for e in evs])
        best = np.array([e["best"]["J"][0] if e["best"] else np.nan for e in evs])
        times = np.array([e["train_time_s"] for e in evs])
        success = np.mean([e["final"]["success"][0] for e in evs])
        ref = refs[env]
        lines.append(
            f"| {env} | {algo}{' (design-cond.)' if dc else ''} | {steps} | {len(evs)} | "
            f"{final.mean():.1f} ± {final.std():.1f} | {np.nanmean(best):.1f} ± {np.nanstd(best):.1f} | "
            f"{ref:.2f} | {final.mean() / ref - 1:+.1%} | {np.nanmean(best) / ref - 1:+.1%} | "
            f"{success:.0%} | {times.mean():.0f} ± {times.std():.0f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", nargs="*", default=[], help="run directories to summarize")
    p.add_argument("--train", action="store_true", help="train the runs first (sequentially)")
    p.add_argument("--env", default="pendulum")
    p.add_argument("--algo", default="sac")
    p.add_argument("--timesteps", type=int, default=50_000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = p.parse_args(argv)
    runs = [Path(r) for r in args.runs]
    if args.train:
        for seed in args.seeds:
            out = Path("runs") / f"{args.algo}-{SHORT.get(args.env, args.env)}-s{seed}"
            cmd = ["pendular", "train-rl", "--env", args.env, "--algo", args.algo]
            cmd += ["--timesteps", str(args.timesteps), "--seed", str(seed), "--out", str(out)]
            subprocess.run([sys.executable, "-m", "pendular.train.cli", *cmd[1:]], check=True)
            runs.append(out)
    print(summarize(runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
