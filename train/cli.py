"""The ``pendular`` command line: a thin layer over importable functions.

Each subcommand lives in its own module that defines ``add_parser(subparsers)``
(registering its arguments and ``set_defaults(run=...)``).  Bad input exits with
status 2 and one line naming the option, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Any

# subcommand name -> module defining add_parser(subparsers)
COMMANDS = {
    "demo": "pendular.train.demo",
    "train-rl": "pendular.train.commands_rl",
    "evaluate": "pendular.train.commands_rl",
    "compare": "pendular.train.commands_rl",
    "codesign": "pendular.train.commands_codesign",
    "sweep": "pendular.train.commands_sweep",
    "reproduce": "pendular.train.reproduce",
    "export": "pendular.train.commands_export",
}


class UsageError(ValueError):
    """Bad command-line input: reported as one line, exit status 2."""


def option_defaults(parser: argparse.ArgumentParser) -> dict[str, Any]:
    """``{dest: default}`` of the options added to ``parser`` so far (for
    :func:`refuse_options_with_resume`; store it with ``parser.set_defaults(option_defaults=...)``)."""
    return {a.dest: a.default for a in parser._actions if a.option_strings and a.dest != "help"}


def refuse_options_with_resume(args: argparse.Namespace, allowed: tuple[str, ...] = ()) -> None:
    """A resumed run continues as its directory's ``config.json`` defines it: any option given
    besides ``--resume`` and the ``allowed`` ones (display options) is a :class:`UsageError`,
    never silently ignored."""
    given = [
        "--" + dest.replace("_", "-")
        for dest, default in args.option_defaults.items()
        if dest not in ("resume", *allowed) and getattr(args, dest) != default
    ]
    if given:
        raise UsageError(
            f"--resume continues the run as its config.json defines it; remove {', '.join(given)} "
            "(to change the run, start a new one with --out)"
        )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pendular", description="Design and control co-optimization of pendular robots."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in dict.fromkeys(COMMANDS.values()):  # a module may define several commands
        importlib.import_module(module).add_parser(sub)
    return parser


def _torch_threads() -> None:
    # The planners' tensors are tiny: torch's intra-op threads only add contention
    # (measured 3-150x slower batched rollouts with 2 threads on a 2-core machine).
    # An entry-point choice, overridable with PENDULAR_TORCH_THREADS.
    import os

    import torch

    torch.set_num_threads(int(os.environ.get("PENDULAR_TORCH_THREADS", "1")))


def main(argv: list[str] | None = None) -> int:
    _torch_threads()
    parser = build_parser()
    # Everything imported so far (torch above all) lives for the whole process: freezing it
    # spares the first solve Python's first full collection of that heap (about 40 ms).
    import gc

    gc.freeze()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except (UsageError, ValueError) as exc:
        print(f"pendular {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a path the command cannot read or write (its message names it)
        print(f"pendular {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except FloatingPointError as exc:  # an integrator diverged (the env names where and why)
        print(f"pendular {args.command}: simulation diverged: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"pendular {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
