"""The ``pendular`` command line: a thin layer over importable functions.

Each subcommand lives in its own module that defines ``add_parser(subparsers)``
(registering its arguments and ``set_defaults(run=...)``).  Bad input exits with
status 2 and one line naming the option, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import typing
from collections.abc import Iterable
from typing import Any

# subcommand name -> (module defining add_parser(subparsers), the command's one-line help).
# The help is here so that ``pendular --help`` lists every command without importing them
# (some import torch, about 2 s); each module's add_parser takes its line from command_help().
COMMANDS = {
    "demo": ("pendular.train.demo", "roll out a simple bang-bang swing in an env and write a GIF"),
    "train-rl": (
        "pendular.train.commands_rl",
        "train an SB3 agent (SAC, TD3, PPO) on an env; optionally design-conditioned",
    ),
    "evaluate": ("pendular.train.commands_rl", "score agents (ilqr, mppi, zero, RL run dirs) on the paper's J"),
    "compare": (
        "pendular.train.commands_rl",
        "table + plot: J of every agent on the initial and the co-designed design",
    ),
    "codesign": ("pendular.train.commands_codesign", "co-optimize design and control (paper Algorithm 3)"),
    "sweep": (
        "pendular.train.commands_sweep",
        "run a grid / random sweep of co-design, control or RL jobs (local pool or Ray)",
    ),
    "pareto": (
        "pendular.train.commands_pareto",
        "Pareto front of co-design: J* against total mass, the control limit buying a motor",
    ),
    "reproduce": (
        "pendular.train.reproduce",
        "regenerate every figure and number of the paper next to this package's (REPORT.md)",
    ),
    "objective-report": (
        "pendular.train.objective_report",
        "the designs of each co-design objective drawn to scale next to the trajectory-optimal ones",
    ),
    "export": (
        "pendular.train.commands_export",
        "write a robot at its design as a MuJoCo (MJCF) or URDF model file",
    ),
    "kernels": ("pendular.train.commands_kernels", "show the compiled kernels' backend and cache, or clear the cache"),
}


def command_help(command: str) -> str:
    """The one-line help of ``command`` (what ``pendular --help`` lists)."""
    return COMMANDS[command][1]


class UsageError(ValueError):
    """Bad command-line input: reported as one line, exit status 2."""


# ---- the convention every command follows ---------------------------------------------------------
# stdout carries the command's result as one JSON value, and only with --json; tables, summaries and
# progress go to stderr (so `pendular X --json | jq` and `pendular X 2>log` both work). The one
# exception is `pendular completion`, whose output is the script itself.


def add_json_option(parser: argparse._ActionsContainer) -> None:
    """``--json``: the command's result as one JSON value on stdout (see :func:`emit`)."""
    parser.add_argument(
        "--json",
        action="store_true",
        help="print the result as one JSON value on stdout (tables and progress always go to stderr)",
    )


def emit(args: argparse.Namespace, result: Any, text: str | None = None) -> None:
    """Report a command's outcome: ``result`` (JSON-able) on stdout with ``--json``; the human
    ``text`` (a table, a summary) on stderr, always (``--quiet`` silences progress, not this)."""
    if text:
        print(text, file=sys.stderr, flush=True)
    if getattr(args, "json", False):
        from .jsonio import strict_dumps

        print(strict_dumps(result), flush=True)


def env_names() -> list[str]:
    """The short names of every registered robot (:data:`pendular_envs.ENV_IDS`), for ``--env``'s
    help and shell completion."""
    import pendular_envs

    return list(pendular_envs.ENV_IDS)


def env_help(default: str | None = None) -> str:
    """``--env``'s help, listing the registry's robots (never a hand-typed list)."""
    shown = f" (default: {default})" if default else ""
    return f"robot: one of {', '.join(env_names())}, or a registered Gymnasium id{shown}"


def add_env_option(parser: argparse._ActionsContainer, default: str | None, default_text: str | None = None) -> None:
    """``--env`` with the registry's robots in its help and in shell completion (not enforced by
    argparse: a Gymnasium id registered from the user's code is valid too)."""
    action = parser.add_argument("--env", default=default, metavar="ENV", help=env_help(default_text or default))
    suggest(action, env_names())


def suggest(action: argparse.Action, words: Iterable[str]) -> argparse.Action:
    """Values shell completion offers after ``action``'s option, besides its ``choices``."""
    action.suggestions = list(words)  # type: ignore[attr-defined]
    return action


class DeprecatedAlias(argparse.Action):
    """An old spelling of an option: sets the same destination, and warns on stderr once used."""

    def __init__(self, option_strings: list[str], dest: str, new: str = "", **kwargs: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        print(f"{parser.prog}: warning: {option_string} is deprecated, use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def option_defaults(parser: argparse.ArgumentParser) -> dict[str, tuple[str, Any]]:
    """``{dest: (flag, default)}`` of the options added to ``parser`` so far (for
    :func:`refuse_options_with_resume`; store it with ``parser.set_defaults(option_defaults=...)``)."""
    return {
        a.dest: (a.option_strings[-1], a.default)
        for a in parser._actions
        if a.option_strings and a.dest != "help" and not isinstance(a, DeprecatedAlias)  # named by the new flag
    }


def refuse_options_with_resume(args: argparse.Namespace, allowed: tuple[str, ...] = ()) -> None:
    """A resumed run continues as its directory's ``config.json`` defines it: any option given
    besides ``--resume`` and the ``allowed`` ones (display options) is a :class:`UsageError`,
    never silently ignored."""
    given = [
        flag
        for dest, (flag, default) in args.option_defaults.items()
        # generated config options are absent unless given (their default is argparse.SUPPRESS)
        if dest not in ("resume", *allowed) and getattr(args, dest, default) != default
    ]
    if given:
        raise UsageError(
            f"--resume continues the run as its config.json defines it; remove {', '.join(given)} "
            "(to change the run, start a new one with --out)"
        )


def version() -> str:
    """The installed distribution's version (the package's own when run from a bare checkout)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version("pendular-codesign")
    except PackageNotFoundError:  # pragma: no cover - not installed
        import pendular_envs

        return pendular_envs.__version__


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (``pendular CMD: error: ...``), exit status 2."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(commands: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or, with ``commands``, of those only (their modules alone are
    imported; the others are listed by name and help, so ``--help`` and usage errors read the same)."""
    parser = _Parser(prog="pendular", description="Design and control co-optimization of pendular robots.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = set(COMMANDS) if commands is None else set(commands)
    for name, (module, help_line) in COMMANDS.items():
        if name in sub.choices:  # added by a module that defines several commands
            continue
        if name in wanted:
            importlib.import_module(module).add_parser(sub)
        else:
            sub.add_parser(name, help=help_line, add_help=False)
    for name, command in sub.choices.items():  # after each command's own options (not a config option)
        if name not in wanted:  # listed by name only
            continue
        command.add_argument(
            "--robot-file",
            action="append",
            default=None,
            metavar="FILE",
            help="a robot of your own, registered before the command runs (repeatable): a Python file that "
            "calls pendular_envs.register_robot (see examples/robots/three_link_arm.py), or a .urdf / MJCF "
            ".xml file imported with the defaults of pendular_envs.robot_from_urdf (name: the file's stem)",
        )
    p = sub.add_parser(
        "completion",
        help="print a shell completion script",
        description="Print the completion script of this CLI (generated from its parser). "
        'Bash: eval "$(pendular completion bash)" (or save it under ~/.local/share/bash-completion/'
        'completions/pendular); zsh: eval "$(pendular completion zsh)".',
    )
    p.add_argument("shell", choices=SHELLS, help="the shell")
    p.set_defaults(run=lambda args: print(completion_script(build_parser(), args.shell), end="") or 0)
    return parser


def _command_of(argv: list[str]) -> str | None:
    """The command ``argv`` names (its first argument that is not an option), else ``None``."""
    first = next((a for a in argv if not a.startswith("-")), None)
    return first if first in COMMANDS else None


SHELLS = ("bash", "zsh")


def completion_script(parser: argparse.ArgumentParser, shell: str) -> str:
    """A completion script for ``shell``: the commands, each command's options, and the allowed
    values after an option that has choices or suggestions (``--env``: the registered robots;
    files otherwise)."""
    if shell not in SHELLS:
        raise ValueError(f"shell must be one of {list(SHELLS)}, got {shell!r}")
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    top = [s for a in parser._actions for s in a.option_strings]
    cases = []
    for name, cmd in sub.choices.items():
        flags = [s for a in cmd._actions for s in a.option_strings]
        values = [
            f"            {'|'.join(a.option_strings)}) words={_quote(_words(_values(a)))} ;;"
            for a in cmd._actions
            if a.option_strings and _values(a)
        ]
        positional = [a for a in cmd._actions if not a.option_strings and a.choices]
        words = " ".join(flags + [str(c) for a in positional for c in a.choices])
        cases.append(
            f"        {name})\n"
            f"          words={_quote(words)}\n"
            f'          case "$prev" in\n' + "".join(v + "\n" for v in values) + "          esac ;;"
        )
    body = "\n".join(cases)
    script = f"""# {shell} completion of pendular (generated by: pendular completion {shell})
_pendular() {{
    local cur prev words
    cur="${{COMP_WORDS[COMP_CWORD]}}"
    prev="${{COMP_WORDS[COMP_CWORD-1]}}"
    if [[ $COMP_CWORD -eq 1 ]]; then
        words={_quote(" ".join([*sub.choices, *top]))}
    else
        case "${{COMP_WORDS[1]}}" in
{body}
        *) words="" ;;
        esac
    fi
    COMPREPLY=($(compgen -W "$words" -- "$cur"))
}}
complete -o default -F _pendular pendular
"""
    if shell == "zsh":
        script = "autoload -U +X bashcompinit && bashcompinit\n" + script
    return script


def _values(action: argparse.Action) -> list[Any]:
    """What completion offers after ``action``'s option: its choices, then its suggestions."""
    return [*(action.choices or ()), *getattr(action, "suggestions", ())]


def _words(values: Any) -> str:
    return " ".join(str(v) for v in values if v is not None)  # None: an optional field's unset value


def _quote(words: str) -> str:
    return "'" + words.replace("'", "'\\''") + "'"


def _torch_threads() -> None:
    # The planners' tensors are tiny: torch's intra-op threads only add contention
    # (measured 3-150x slower batched rollouts with 2 threads on a 2-core machine).
    # An entry-point choice, overridable with PENDULAR_TORCH_THREADS. torch is imported by the
    # commands that use it, after this: its thread pool then starts at OMP_NUM_THREADS.
    import os

    threads = os.environ.get("PENDULAR_TORCH_THREADS", "1")
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(int(threads))
    else:
        os.environ["OMP_NUM_THREADS"] = str(int(threads))


def load_robot_file(path: str) -> None:
    """Register the robot(s) of ``path`` (see ``--robot-file``); ``ValueError`` / ``OSError`` naming
    what is wrong, before anything is written."""
    import runpy
    from pathlib import Path

    from pendular_envs.robot_files import PARSERS, import_robot_file

    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".py":
        if not p.is_file():
            raise UsageError(f"--robot-file: no such file {path!r}")
        runpy.run_path(str(p), run_name=f"pendular_robot_file_{p.stem}")
    elif suffix in PARSERS:  # recorded (path, SHA-256): a resumed run or a sweep worker imports it again
        import_robot_file(p)
    else:
        raise UsageError(f"--robot-file must be a .py, .urdf or MJCF .xml file, got {path!r}")


def main(argv: list[str] | None = None) -> int:
    _torch_threads()
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command_of(argv)
    # one command's module is imported (``pendular --help``: none, 0.3 s instead of 2.5 s)
    try:
        parser = build_parser([command] if command else [])
    except ImportError as exc:  # the command's module needs an extra that is not installed
        return _missing(exc, command)
    # Everything imported so far (torch above all) lives for the whole process: freezing it
    # spares the first solve Python's first full collection of that heap (about 40 ms).
    import gc

    gc.freeze()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error already reported on one line
        return exc.code if isinstance(exc.code, int) else 2
    try:
        for path in getattr(args, "robot_file", None) or ():
            load_robot_file(path)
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
    except ImportError as exc:
        return _missing(exc, args.command)


def _missing(exc: ImportError, command: str | None) -> int:
    """One line with the install hint for a missing optional dependency (exit status 1); any
    other ImportError is a bug or a broken install, raised as it is."""
    from pendular_envs.optional import missing_hint

    hint = missing_hint(exc, f"pendular {command}")
    if hint is None:
        raise exc
    print(f"pendular {command}: error: {hint}", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
