"""A co-design run stopped by Ctrl-C (a ``KeyboardInterrupt``) in the control solve of one iteration."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import pytest
from pendular.train.codesign import CoDesign, CodesignConfig


@contextlib.contextmanager
def solve_interrupted_at(monkeypatch: pytest.MonkeyPatch, iteration: int) -> Iterator[None]:
    """Inside the block, the control solve of ``iteration`` raises ``KeyboardInterrupt``."""
    real_solve = CoDesign.solve

    def dying_solve(self, phi, warm, it):  # noqa: ANN001, ANN202
        if it == iteration:
            raise KeyboardInterrupt
        return real_solve(self, phi, warm, it)

    monkeypatch.setattr(CoDesign, "solve", dying_solve)
    try:
        yield
    finally:
        monkeypatch.setattr(CoDesign, "solve", real_solve)


def interrupted_run(monkeypatch: pytest.MonkeyPatch, config: CodesignConfig, out: Path, iteration: int) -> None:
    """Run ``config`` into ``out`` until the solve of ``iteration`` raises ``KeyboardInterrupt``."""
    with solve_interrupted_at(monkeypatch, iteration), pytest.raises(KeyboardInterrupt):
        CoDesign(config).run(out, progress=False)
