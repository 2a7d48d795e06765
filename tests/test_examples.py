"""The examples run as documented (so the docs cannot rot)."""

import runpy
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_quickstart_runs_and_reports_the_paper_numbers(capsys):
    runpy.run_path(str(EXAMPLES / "quickstart.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "iLQR: J = 1207.17" in out
    assert "dJ/dm at the optimum (envelope theorem): 185.5" in out
    line = next(x for x in out.splitlines() if x.startswith("co-design:"))
    final_j = float(line.split("->")[1].split(",")[0])
    assert final_j == pytest.approx(1034.12, abs=0.005)  # IPOPT's simultaneous optimum: 1034.124 at m = 0.05
    assert "stop: converged, active bounds: ['m>=0.05']" in out
    line = next(x for x in out.splitlines() if x.startswith("paper co-design:"))
    final_j = float(line.split("->")[1].split(",")[0])
    assert final_j == pytest.approx(1044.50, abs=0.005)
