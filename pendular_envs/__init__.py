"""Gymnasium envs of pendular robots with design parameters and torch twins.

Importing this package registers ``pendular/Pendulum-v0`` and
``pendular/Acrobot-v0``.
"""

from __future__ import annotations

import gymnasium as gym

from .bodies import BodyTree
from .designs import AcrobotConstants, AcrobotDesign, Design, PendulumConstants, PendulumDesign
from .envs import ACROBOT_PRESETS, DEFAULT_HORIZON, ONE_HORIZON, AcrobotEnv, PendularEnv, PendulumEnv, unwrap
from .export import body_tree, to_mjcf, to_urdf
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


def register(env_id: str, entry_point: str, horizon: int = DEFAULT_HORIZON) -> None:
    """Register a pendular env with Gymnasium's conventions (once; later calls are no-ops).

    The horizon is the spec's ``max_episode_steps`` (``gym.make``'s ``TimeLimit``, the
    only one), kept equal to the env's ``horizon`` by :func:`pendular_envs.envs.one_horizon`.
    """
    if env_id not in gym.registry:
        gym.register(env_id, entry_point=entry_point, max_episode_steps=horizon, additional_wrappers=(ONE_HORIZON,))


register(ENV_IDS["pendulum"], "pendular_envs.envs:PendulumEnv")
register(ENV_IDS["acrobot"], "pendular_envs.envs:AcrobotEnv")

__all__ = [
    "ACROBOT",
    "ACROBOT_PRESETS",
    "ENV_IDS",
    "PENDULUM",
    "ROBOTS",
    "AcrobotConstants",
    "AcrobotDesign",
    "AcrobotEnv",
    "BodyTree",
    "Design",
    "PendularEnv",
    "PendulumConstants",
    "PendulumDesign",
    "PendulumEnv",
    "QuadraticCost",
    "Robot",
    "System",
    "Twin",
    "DEFAULT_HORIZON",
    "register",
    "body_tree",
    "resolve_env_id",
    "to_mjcf",
    "to_urdf",
    "unwrap",
]
