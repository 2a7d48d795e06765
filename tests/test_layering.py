"""The import layering of the README's architecture section: envs <- agents <- train.

A static scan of the sources with :mod:`ast` (nothing is imported, so a local import inside a
function or a ``TYPE_CHECKING`` block counts as much as one at the top): no module of
``pendular_envs`` (the model layer included) imports ``pendular.agents`` or ``pendular.train``,
and no module of ``agents/`` (installed as ``pendular.agents``) imports ``pendular.train``.
Relative imports are resolved against the module's installed name (``from ..train import x``
in ``agents/ilqr.py`` is ``pendular.train``), and ``importlib.import_module`` with a constant
name counts too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Source folder -> installed package (pyproject.toml's [tool.setuptools.package-dir]), lowest layer first.
LAYERS = (("pendular_envs", "pendular_envs"), ("agents", "pendular.agents"), ("train", "pendular.train"))


def _module_name(path: Path, source_dir: Path, package: str) -> tuple[str, bool]:
    """The installed dotted name of ``path`` under ``source_dir``, and whether it is a package's ``__init__``."""
    parts = list(path.relative_to(source_dir).with_suffix("").parts)
    is_package = parts[-1] == "__init__"
    if is_package:
        parts = parts[:-1]
    return ".".join([package, *parts]), is_package


def _resolve(module: str, is_package: bool, level: int, name: str | None) -> str:
    """The absolute module a ``from`` import names (``level`` leading dots, PEP 328)."""
    if level == 0:
        return name or ""
    base = module.split(".")
    drop = level - 1 if is_package else level
    if drop >= len(base):
        raise ValueError(f"relative import beyond the top of {module!r}: level={level}")
    anchor = base[: len(base) - drop]
    return ".".join(anchor + ([name] if name else []))


def imported_modules(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """Every module that ``source`` (the text of ``module``) imports, with the line: absolute names."""
    found: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(module, is_package, node.level, node.module)
            found.append((node.lineno, target))
            # ``from pendular import train`` imports the subpackage pendular.train.
            found.extend((node.lineno, f"{target}.{alias.name}") for alias in node.names if alias.name != "*")
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            found.append((node.lineno, node.args[0].value))
    return found


def _forbidden_for(layer: int) -> tuple[str, ...]:
    """The packages a module of ``LAYERS[layer]`` must not import: every layer above it."""
    return tuple(package for _, package in LAYERS[layer + 1 :])


def _names(target: str, forbidden: tuple[str, ...]) -> bool:
    return any(target == package or target.startswith(package + ".") for package in forbidden)


def upward_imports(root: Path, folder: str, package: str, forbidden: tuple[str, ...]) -> list[str]:
    """``file:line imports name`` for each import from ``root/folder`` of a package in ``forbidden``."""
    bad = []
    for path in sorted((root / folder).rglob("*.py")):
        module, is_package = _module_name(path, root / folder, package)
        for line, target in imported_modules(path.read_text(encoding="utf-8"), module, is_package):
            if _names(target, forbidden):
                bad.append(f"{path.relative_to(root).as_posix()}:{line} imports {target}")
    return bad


@pytest.mark.parametrize("layer", range(len(LAYERS) - 1), ids=[folder for folder, _ in LAYERS[:-1]])
def test_no_import_runs_back_up(layer):
    folder, package = LAYERS[layer]
    files = list((ROOT / folder).rglob("*.py"))
    assert len(files) >= 10, f"the scan found only {len(files)} modules under {folder}/"
    assert upward_imports(ROOT, folder, package, _forbidden_for(layer)) == []


@pytest.mark.parametrize(
    ("module", "is_package", "source", "expected"),
    [
        ("pendular.agents.ilqr", False, "from ..train import newton", "pendular.train.newton"),
        ("pendular.agents.ilqr", False, "from ..train.gradients import x", "pendular.train.gradients"),
        ("pendular.agents", True, "from ..train import cli", "pendular.train.cli"),
        ("pendular_envs.model.rollouts", False, "from .. import kernels", "pendular_envs.kernels"),
        ("pendular_envs.model", True, "from .rollouts import x", "pendular_envs.model.rollouts"),
        ("pendular_envs.twin", False, "import pendular.agents.mppi as m", "pendular.agents.mppi"),
        ("pendular_envs.twin", False, "importlib.import_module('pendular.train.cli')", "pendular.train.cli"),
        ("pendular_envs.twin", False, "def f():\n    from pendular import agents", "pendular.agents"),
    ],
)
def test_the_scan_resolves_each_form_of_import(module, is_package, source, expected):
    assert expected in [name for _, name in imported_modules(source, module, is_package)]


def test_the_scan_catches_an_upward_import(tmp_path):
    """An import planted in a copy of the tree is reported (the check above can fail)."""
    for folder, _ in LAYERS:
        (tmp_path / folder / "model").mkdir(parents=True)
        (tmp_path / folder / "model" / "__init__.py").write_text("")
    (tmp_path / "pendular_envs" / "model" / "rollouts.py").write_text(
        "import numpy\n\ndef f():\n    from pendular.train import cli\n"
    )
    (tmp_path / "agents" / "ilqr.py").write_text("from ..train.newton import minimize\nfrom ..agents import base\n")
    assert upward_imports(tmp_path, "pendular_envs", "pendular_envs", _forbidden_for(0)) == [
        "pendular_envs/model/rollouts.py:4 imports pendular.train",
        "pendular_envs/model/rollouts.py:4 imports pendular.train.cli",
    ]
    assert upward_imports(tmp_path, "agents", "pendular.agents", _forbidden_for(1)) == [
        "agents/ilqr.py:1 imports pendular.train.newton",
        "agents/ilqr.py:1 imports pendular.train.newton.minimize",
    ]
