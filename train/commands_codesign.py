"""``pendular codesign``: the command-line face of :mod:`train.codesign`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from .cli import option_defaults, refuse_options_with_resume
from .codesign import (
    CONTROLLERS,
    GRADIENTS,
    CoDesign,
    CodesignConfig,
    RunStore,
    global_check,
    resume,
    write_figures,
)


def json_object(text: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc.msg} at char {exc.pos}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object like '{{\"key\": 1}}', got {text!r}")
    return value


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "codesign",
        help="co-optimize design and control (paper Algorithm 3)",
        description="Alternate control optimization (iLQR or MPPI) with optimizer steps on the design.",
    )
    p.add_argument(
        "--env",
        default="pendulum",
        help="a robot's short name (pendulum, acrobot, ...) or a registered id (default pendulum)",
    )
    p.add_argument("--env-kwargs", type=json_object, default={}, help="JSON object passed to gym.make")
    p.add_argument("--controller", default="ilqr", help=f"one of {', '.join(CONTROLLERS)} (default ilqr)")
    p.add_argument("--controller-kwargs", type=json_object, default={}, help="JSON object for the controller")
    p.add_argument(
        "--iterations", type=int, default=None, help="design updates (default per robot: pendulum 30, acrobot 50)"
    )
    p.add_argument(
        "--lr", type=float, default=None, help="design learning rate (default per robot: pendulum 0.03, acrobot 0.01)"
    )
    p.add_argument("--optimizer", default="Adam", help="torch.optim class name (default Adam)")
    p.add_argument("--optimizer-kwargs", type=json_object, default={}, help="JSON object for the optimizer")
    p.add_argument(
        "--constraint",
        default="paper",
        help="a preset of the robot (paper: constant pivot inertias, see the README) or none (default paper)",
    )
    p.add_argument("--bounds", type=json_object, default=None, help="e.g. '{\"m\": [0.1, 5]}'")
    p.add_argument("--initial-design", type=json_object, default=None, help="JSON object of design fields")
    p.add_argument("--gradient", default="envelope", help=f"one of {', '.join(GRADIENTS)} (default envelope)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--starts", type=int, default=1, help="initial designs co-optimized as one batch")
    p.add_argument("--tol", type=float, default=None, help="early stop on relative cost change")
    p.add_argument("--grad-tol", type=float, default=1e-6, help="projected-gradient norm for the early stop")
    p.add_argument("--check-global", action="store_true", help="grid search J* over the feasible set at the end")
    p.add_argument("--grid-points", type=int, default=41)
    p.add_argument("--out", default="runs/codesign", help="run directory (default runs/codesign)")
    p.add_argument("--resume", metavar="RUN_DIR", default=None, help="continue an interrupted run")
    p.add_argument("--force", action="store_true", help="overwrite an existing run directory")
    p.add_argument("--no-gif", action="store_true", help="skip the GIF of the final design")
    p.add_argument("--no-plots", action="store_true", help="skip all figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run, option_defaults=option_defaults(p))


def run(args: argparse.Namespace) -> int:
    if args.resume is not None:
        out = Path(args.resume)
        refuse_options_with_resume(args, allowed=("quiet", "no_gif", "no_plots"))
        cd, result = resume(out, progress=not args.quiet)
    else:
        config = CodesignConfig(
            env=args.env,
            env_kwargs=args.env_kwargs,
            controller=args.controller,
            controller_kwargs=args.controller_kwargs,
            iterations=args.iterations,
            lr=args.lr,
            optimizer=args.optimizer,
            optimizer_kwargs=args.optimizer_kwargs,
            constraint=args.constraint,
            bounds=args.bounds,
            initial_design=args.initial_design,
            gradient=args.gradient,
            seed=args.seed,
            starts=args.starts,
            tol=args.tol,
            grad_tol=args.grad_tol,
            check_global=args.check_global,
            grid_points=args.grid_points,
        )
        cd = CoDesign(config)  # validates everything before anything is written
        out = Path(args.out)
        RunStore.prepare(out, args.force)
        try:
            result = cd.run(out, progress=not args.quiet)
        except KeyboardInterrupt:
            print(
                f"\nsaved up to the last finished iteration; continue with: pendular codesign --resume {out}",
                file=sys.stderr,
            )
            raise
    if cd.config.check_global:
        result.global_check = global_check(cd, result)
        RunStore(out).write_result(result)
    if not args.no_plots:
        write_figures(cd, result, out, gif=not args.no_gif)
    _summary(result, out)
    return 0


def _summary(result: Any, out: Path) -> None:
    b = result.best
    fmt = ", ".join(f"{k}={v:.4g}" for k, v in b["final_design"].items())
    print(f"J: {b['initial_cost']:.4f} -> {b['final_cost']:.4f}  final design: {fmt}")
    print(f"active bounds: {b['active_bounds'] or 'none'}; stop: {result.stop_reason}; {result.wall_time:.2f} s")
    if len(result.starts) > 1:
        s = result.to_dict()["final_cost_spread"]
        print(f"{len(result.starts)} starts: final J min {s['min']:.2f} mean {s['mean']:.2f} max {s['max']:.2f}")
    if result.global_check is not None:
        g = result.global_check
        print(
            f"global check: best grid J* {g['best_grid_cost']:.4f}; gap {g['gap']:.4g} ({100 * g['relative_gap']:.3g}%)"
        )
    print(f"run directory: {out}")
