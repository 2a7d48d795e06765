"""The installed import names cannot collide with a research folder's own ``agents/`` or ``train.py``.

The README's import lines run in a fresh interpreter whose working directory (first on
``sys.path``) holds a ``train.py`` and an ``agents/`` package that raise when imported.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_import_lines() -> list[str]:
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    lines = {
        line.strip()
        for block in blocks
        for line in block.splitlines()
        if re.match(r"\s*(from|import) (pendular|pendular_envs)\b", line)
    }
    return sorted(lines)


def _shadowing_folder(tmp_path: Path) -> Path:
    (tmp_path / "train.py").write_text("raise RuntimeError('the user train.py was imported')\n")
    (tmp_path / "agents").mkdir()
    (tmp_path / "agents" / "__init__.py").write_text("raise RuntimeError('the user agents/ was imported')\n")
    return tmp_path


def _run(code: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_readme_imports_work_beside_a_users_train_and_agents(tmp_path: Path) -> None:
    lines = _readme_import_lines()
    assert any("pendular.agents" in line for line in lines)
    assert any("pendular.train" in line for line in lines)
    code = "\n".join(
        [
            *lines,
            "import sys",
            # nothing was imported under the old top-level names, so no module exists twice
            "assert not any(n == 'agents' or n.startswith(('agents.', 'train.')) or n == 'train'"
            " for n in sys.modules), sorted(n for n in sys.modules if n.split('.')[0] in ('agents', 'train'))",
            "print('ok')",
        ]
    )
    proc = _run(code, _shadowing_folder(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"


def test_gym_make_by_module_path_needs_no_prior_import(tmp_path: Path) -> None:
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('pendular_envs:pendular/Pendulum-v0')\n"
        "print(type(env.unwrapped).__module__)"
    )
    proc = _run(code, _shadowing_folder(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "pendular_envs.envs"


def test_python_dash_m_pendular_runs_the_cli(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "pendular", "--help"],
        cwd=_shadowing_folder(tmp_path),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "codesign" in proc.stdout
