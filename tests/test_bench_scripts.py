"""The benchmark scripts start (argument parsing and imports) when run as ``python bench/<script>.py``.

Run as a script, bench/ comes first on sys.path; bench/agents.py cannot shadow the planners,
which are imported as ``pendular.agents``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p.name for p in (ROOT / "bench").glob("*.py") if not p.name.startswith("_"))


def test_every_script_is_listed() -> None:
    assert {"agents.py", "mppi.py", "codesign.py", "envs.py"} <= set(SCRIPTS)


@pytest.mark.parametrize("script", SCRIPTS)
def test_script_starts(script: str) -> None:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / script), "--help"], cwd=ROOT, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert "usage:" in proc.stdout
