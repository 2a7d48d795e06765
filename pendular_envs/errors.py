"""The one exception a simulation raises when its numbers stop being finite."""

from __future__ import annotations


class DivergenceError(FloatingPointError):
    """The simulation diverged: a step's state, cost or an intermediate value of the physics
    became non-finite (overflow, a division by zero, a math domain error).

    Raised by ``PendularEnv.step`` from every such path (the step is not applied: ``reset()``
    to go on). A subclass of ``FloatingPointError``, so code that catches that keeps working;
    ``pendular.agents.evaluate`` scores such an episode ``J = inf`` with ``diverged=True``.
    """
