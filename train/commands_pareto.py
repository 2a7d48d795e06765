"""``pendular pareto``: the command-line face of :mod:`train.pareto`."""

from __future__ import annotations

import argparse
from pathlib import Path

from .cli import add_env_option, command_help, emit
from .configargs import add_run_options, json_value
from .pareto import ParetoConfig, run_pareto


def _limits(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be numbers separated by commas like 5,10,20, got {text!r}") from None


def add_parser(sub: argparse._SubParsersAction) -> None:
    d = ParetoConfig()
    p = sub.add_parser(
        "pareto",
        help=command_help("pareto"),
        description=(
            "For each control limit, co-design the robot with a motor of that limit at its joint (mass from a "
            "power law fitted to published actuator datasheets, train.actuators), planner constrained to the "
            "limit (the points' co-designs in lockstep: each round's control solves one batched iLQR call); then "
            "mark the non-dominated (J*, total mass) points. Writes OUT/result.json and OUT/pareto.png."
        ),
    )
    add_env_option(p, default=d.env, default_text=f"{d.env}; with an actuator model: cartpole, pendulum")
    p.add_argument("--env-kwargs", type=json_value, default={}, help="JSON object of gym.make keyword arguments")
    p.add_argument(
        "--constraint", default=d.constraint, help=f"constraint preset of every point (default {d.constraint})"
    )
    p.add_argument("--limits", type=_limits, default=d.limits, help="control limits, comma-separated (N m, or N)")
    p.add_argument("--structure", type=json_value, default=None, help="JSON design without the motor (default: env's)")
    p.add_argument("--pulley-radius", type=float, default=d.pulley_radius, help="cart drive pulley radius (m)")
    p.add_argument("--mass-weight", type=float, default=None, help="name the point of least J* + w * total mass")
    p.add_argument(
        "--refine-tol", type=float, default=None, help="with --mass-weight: golden-section the limit to this log width"
    )
    p.add_argument("--codesign", type=json_value, default={}, help="JSON object of further CodesignConfig fields")
    p.add_argument(
        "--separate",
        action="store_true",
        help="co-design the points one after the other (default: in lockstep, one batched iLQR call per round; "
        "the same points)",
    )
    add_run_options(p, out_required=True, out_help="output directory (result.json, pareto.png)", force=True)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    for name in ("env_kwargs", "codesign"):
        if not isinstance(getattr(args, name), dict):
            raise ValueError(f"--{name.replace('_', '-')} must be a JSON object, got {getattr(args, name)!r}")
    config = ParetoConfig(
        env=args.env,
        env_kwargs=args.env_kwargs,
        constraint=args.constraint,
        limits=args.limits,
        structure=args.structure,
        pulley_radius=args.pulley_radius,
        mass_weight=args.mass_weight,
        refine_tol=args.refine_tol,
        codesign=args.codesign,
        batched=not args.separate,
    )
    result = run_pareto(config, out=args.out, progress=not args.quiet, force=args.force)
    out = Path(args.out)
    emit(args, result.to_dict(), f"{result.summary()}\nwritten: {out / 'result.json'}, {out / 'pareto.png'}")
    return 0
