"""Gymnasium envs of pendular robots with design parameters and torch twins.

Importing this package registers ``pendular/Pendulum-v0`` and
``pendular/Acrobot-v0``.
"""

from __future__ import annotations

import gymnasium as gym

from .designs import AcrobotConstants, AcrobotDesign, Design, PendulumConstants, PendulumDesign
from .envs import ACROBOT_PRESETS, AcrobotEnv, PendularEnv, PendulumEnv, unwrap
from .systems import ACROBOT, PENDULUM, ROBOTS, QuadraticCost, Robot, System
from .twin import Twin

__version__ = "0.1.0"

ENV_IDS = {"pendulum": "pendular/Pendulum-v0", "acrobot": "pendular/Acrobot-v0"}


def resolve_env_id(name: str) -> str:
    """Map a short name (``pendulum``, ``acrobot``) or a registered id to an env id."""
    if name in ENV_IDS:
        return ENV_IDS[name]
    if name in gym.registry:
        return name
    raise ValueError(
        f"unknown env {name!r}; use one of {sorted(ENV_IDS)} or a registered id such as {sorted(ENV_IDS.values())}"
    )


def _register() -> None:
    if ENV_IDS["pendulum"] not in gym.registry:
        gym.register(ENV_IDS["pendulum"], entry_point="pendular_envs.envs:make_pendulum")
    if ENV_IDS["acrobot"] not in gym.registry:
        gym.register(ENV_IDS["acrobot"], entry_point="pendular_envs.envs:make_acrobot")


_register()

__all__ = [
    "ACROBOT",
    "ACROBOT_PRESETS",
    "ENV_IDS",
    "PENDULUM",
    "ROBOTS",
    "AcrobotConstants",
    "AcrobotDesign",
    "AcrobotEnv",
    "Design",
    "PendularEnv",
    "PendulumConstants",
    "PendulumDesign",
    "PendulumEnv",
    "QuadraticCost",
    "Robot",
    "System",
    "Twin",
    "resolve_env_id",
    "unwrap",
]
