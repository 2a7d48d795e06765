"""The registry of robot declarations: one module per robot (see :mod:`pendular_envs.robot`).

Importing this package declares the built-in robots; :func:`register_robot` adds another
(``pendular_envs.register_env`` then makes it a Gymnasium env).
"""

from __future__ import annotations

from ..robot import Robot

#: short name -> declaration, in registration order
ROBOTS: dict[str, Robot] = {}


def register_robot(robot: Robot) -> Robot:
    """Add ``robot`` to the registry (``ValueError`` if its name or env id is taken by another)."""
    if not isinstance(robot, Robot):
        raise ValueError(f"register_robot needs a Robot, got {robot!r}")
    for other in ROBOTS.values():
        if other is not robot and (other.name == robot.name or other.env_id == robot.env_id):
            raise ValueError(f"a robot named {robot.name!r} or with env id {robot.env_id!r} is already registered")
    ROBOTS[robot.name] = robot
    return robot


def get_robot(name: str) -> Robot:
    """The declaration registered as ``name`` (``ValueError`` listing the known ones)."""
    try:
        return ROBOTS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown robot {name!r}; known: {sorted(ROBOTS)}") from None


def robot_for_design(design_cls: type) -> Robot:
    """The robot whose design dataclass is ``design_cls``."""
    for robot in ROBOTS.values():
        if robot.design_cls is design_cls:
            return robot
    raise ValueError(f"no registered robot has the design class {getattr(design_cls, '__name__', design_cls)!r}")


def _declare() -> None:
    from .acrobot import ACROBOT
    from .cartpole import CARTPOLE
    from .double_pendulum import DOUBLE_PENDULUM
    from .furuta import FURUTA
    from .pendubot import PENDUBOT
    from .pendulum import PENDULUM

    for robot in (PENDULUM, ACROBOT, PENDUBOT, DOUBLE_PENDULUM, CARTPOLE, FURUTA):
        register_robot(robot)


_declare()
