"""The pendubot: the acrobot's two links with the torque at the shoulder instead of the elbow."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..designs import param
from ..physics import Components
from ..robot import CodesignDefaults, Control, Robot
from .two_link import PAPER_CONSTRAINT, UPRIGHT_COST, TwoLinkConstants, TwoLinkDesign, two_link_bodies, two_link_xdot


@dataclass(frozen=True)
class PendubotDesign(TwoLinkDesign):
    """Design of the pendubot: two uniform links (centres of mass at mid-length)."""

    m1: Any = param(1.0, "mass of link 1 (shoulder, actuated)", "kg", bounds=(0.05, 20.0))
    m2: Any = param(1.0, "mass of link 2 (elbow, passive)", "kg", bounds=(0.05, 20.0))
    l1: Any = param(1.0, "length of link 1", "m", bounds=(0.1, 5.0))
    l2: Any = param(1.0, "length of link 2", "m", bounds=(0.1, 5.0))


@dataclass(frozen=True)
class PendubotConstants(TwoLinkConstants):
    """g and kappa (default 1/3: uniform rods)."""


def pendubot_xdot(x: Components, u: Components, design: Any, consts: Any) -> Components:
    """The pendubot: :func:`~pendular_envs.robots.two_link.two_link_xdot` with ``B = [1, 0]``.

    x = (theta1, theta2, dtheta1, dtheta2) [rad, rad/s], u = (shoulder torque,) [N m].
    """
    return two_link_xdot(x, design, consts, u[0], None)


PENDUBOT = Robot(
    name="pendubot",
    env_id="pendular/Pendubot-v0",
    env_class_name="PendubotEnv",
    doc="The pendubot: swing up from hanging (0, 0, 0, 0) to upright (pi, 0, 0, 0) with the shoulder torque "
    "alone (the elbow is passive).",
    state_names=("theta1", "theta2", "dtheta1", "dtheta2"),
    design_cls=PendubotDesign,
    constants_cls=PendubotConstants,
    bodies=two_link_bodies(),
    controls=(Control("shoulder_torque", "N m", joint=0, limit=50.0),),
    xdot=pendubot_xdot,
    start=(0.0, 0.0, 0.0, 0.0),
    cost=UPRIGHT_COST,
    integrator="rk4",
    constraints={"paper": PAPER_CONSTRAINT},
    codesign=CodesignDefaults(iterations=30, lr=0.01, warm_start=False),
)
