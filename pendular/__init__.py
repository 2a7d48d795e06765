"""pendular-codesign: design and control co-optimization of pendular robots.

One namespace for the project's packages, so their names cannot collide with a user's own
``agents/`` or ``train.py``:

- ``pendular_envs``: the Gymnasium envs and their torch twins (the Gymnasium module, so
  ``gym.make("pendular_envs:pendular/Pendulum-v0")`` works without a prior import);
- ``pendular.agents``: iLQR, MPPI and the evaluation harness;
- ``pendular.train``: co-design, RL baselines, sweeps and the command line
  (``pendular`` or ``python -m pendular``).
"""

from pendular_envs import __version__

__all__ = ["__version__"]
