"""The ``global`` co-design method as a step: trust-region Newton (:mod:`train.codesign.trust_region`)
from the initial design and from the best designs of a space-filling screen; the best wins."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..constraints import DesignSpace
from .records import LocalSearch
from .trust_region import NewtonStep


class GlobalStep(NewtonStep):
    """``method="global"``: its starts beyond the first are the screen's best designs."""

    name = "global"

    @classmethod
    def other_starts(cls, space: DesignSpace, n: int, rng: np.random.Generator) -> np.ndarray | None:
        """None: the other starts are the screen's best designs (:meth:`initial_searches`)."""
        return None

    def initial_searches(self, screen: dict[str, Any] | None) -> list[LocalSearch]:
        """Cold solves at the starts: the initial design, then the best screened designs."""
        c = self.config
        assert c.starts is not None
        out = super().initial_searches(screen)
        if screen is not None and c.starts > 1:
            cost = np.array([np.inf if v is None else v for v in screen["cost"]])
            order = [int(i) for i in np.argsort(cost, kind="stable") if np.isfinite(cost[i])][: c.starts - 1]
            free = np.array(screen["free"])[order]
            # warm-started from the screen's own solutions: the same control basins, at the run's tolerance
            again = self.cd.solve(free, np.array(screen["controls"])[order], 0)
            for row in range(len(order)):
                out.append(LocalSearch.at(free[row], again, row, solves=1))
        return out
