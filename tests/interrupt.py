"""A co-design run stopped by Ctrl-C (a ``KeyboardInterrupt``) in the control solve of one iteration."""

from __future__ import annotations

from pathlib import Path

import pytest
from pendular.train.codesign import CoDesign, CodesignConfig


def interrupted_run(monkeypatch: pytest.MonkeyPatch, config: CodesignConfig, out: Path, iteration: int) -> None:
    """Run ``config`` into ``out`` until the solve of ``iteration`` raises ``KeyboardInterrupt``."""
    real_solve = CoDesign.solve

    def dying_solve(self, phi, warm, it):  # noqa: ANN001, ANN202
        if it == iteration:
            raise KeyboardInterrupt
        return real_solve(self, phi, warm, it)

    monkeypatch.setattr(CoDesign, "solve", dying_solve)
    with pytest.raises(KeyboardInterrupt):
        CoDesign(config).run(out, progress=False)
    monkeypatch.setattr(CoDesign, "solve", real_solve)
