"""What a co-design method is to the driver: a :class:`Step` that the loop of
:func:`train.codesign.driver.run` calls once per outer iteration.

The driver owns everything around the algorithm (the run directory, the history, checkpoints
and resuming, progress, TensorBoard, the result file); a step owns only its method's state
and arithmetic, as an algorithm's ``train()`` under stable-baselines3's ``learn()``::

    start = step.begin(checkpoint, history)      # fresh (checkpoint None) or resumed
    it = start
    loop:
        while not step.finished(it):
            lines = step.iterate(it); it += 1     # history lines of one outer iteration
            save step.checkpoint(it, history, wall)  (None: nothing to save after this one)
        note = step.probe(it)                     # a global check that may go on (None: done)
        if note is None: break
        save step.checkpoint(it, history, wall)
    step.result(history, wall)
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..constraints import DesignSpace
from ..jsonio import finite_number
from .records import CodesignResult
from .settings import CodesignConfig
from .store import Checkpoint

if TYPE_CHECKING:
    from .problem import CoDesign


class Step(abc.ABC):
    """One co-design method bound to a :class:`~train.codesign.problem.CoDesign`."""

    #: the method's name (``CodesignConfig.method``)
    name: ClassVar[str]
    #: whether the method's checkpoints hold its search state (``Checkpoint.search``)
    keeps_search: ClassVar[bool] = False

    def __init__(self, cd: CoDesign) -> None:
        self.cd = cd
        self.config = cd.config

    # ---- before a run: the config's starts and checks ------------------------------------------
    @classmethod
    def initial_free(cls, space: DesignSpace, first: np.ndarray, config: CodesignConfig) -> np.ndarray:
        """Free parameters ``(starts, k)`` of the run's starts; ``first (1, k)`` is the initial design's,
        the others :meth:`other_starts` (seeded by the run's seed)."""
        assert config.starts is not None  # resolved() filled it
        if config.starts == 1:
            return first
        rng = np.random.default_rng(np.random.SeedSequence([config.seed, 7919]))
        others = cls.other_starts(space, config.starts - 1, rng)
        return first if others is None else np.concatenate([first, others], axis=0)

    @classmethod
    def other_starts(cls, space: DesignSpace, n: int, rng: np.random.Generator) -> np.ndarray | None:
        """The ``n`` starts after the first, ``(n, k)`` (``None``: the method finds its own later)."""
        return None

    @classmethod
    def check(cls, config: CodesignConfig) -> None:
        """``ValueError`` for what the resolved ``config`` cannot run, before anything is written
        (none by default)."""
        return None

    # ---- the run --------------------------------------------------------------------------------
    #: wall time of the run before it was interrupted (set by :meth:`begin` where it is carried)
    wall_before: float = 0.0

    @abc.abstractmethod
    def begin(self, checkpoint: Checkpoint | None, history: list[dict[str, Any]]) -> int:
        """Start afresh (``checkpoint`` ``None``) or continue from ``checkpoint`` (its ``history``
        restored); return the iteration to run next."""

    @abc.abstractmethod
    def total(self) -> int:
        """Iterations the progress bar counts to (it may grow after a :meth:`probe`)."""

    @abc.abstractmethod
    def finished(self, iteration: int) -> bool:
        """Whether the iterations are over before ``iteration`` runs."""

    @abc.abstractmethod
    def iterate(self, iteration: int) -> list[dict[str, Any]]:
        """Run one outer iteration; its history lines (one per start that ran)."""

    @abc.abstractmethod
    def checkpoint(self, next_iteration: int, history: list[dict[str, Any]], wall: float) -> Checkpoint | None:
        """The state to save after an iteration or a probe (``None``: nothing to save now)."""

    def probe(self, iteration: int) -> str | None:
        """After the iterations: a global check that may continue the run (then the progress
        bar's text of its outcome), or ``None`` when the run is over."""
        return None

    @abc.abstractmethod
    def result(self, history: list[dict[str, Any]], wall: float) -> CodesignResult:
        """The run's outcome from its ``history`` and its wall time (``result.json``)."""

    @abc.abstractmethod
    def postfix(self, line: dict[str, Any]) -> str:
        """The progress bar's text of an iteration's first history line."""


def format_number(value: Any, spec: str) -> str:
    """``value`` formatted with ``spec``, or ``none`` where it is not a finite number."""
    return format(value, spec) if finite_number(value) else "none"
