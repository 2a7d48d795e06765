"""The paper's acrobot (section III-A-2): two links, the torque at the elbow."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..designs import Constants, param
from ..physics import full_like
from ..robot import CodesignDefaults, ConstraintPreset, Control, Robot
from .common import interval, kappa_param
from .two_link import PAPER_CONSTRAINT, UPRIGHT_COST, TwoLinkDesign, two_link_bodies


@dataclass(frozen=True)
class AcrobotDesign(TwoLinkDesign):
    """Design of the acrobot: two links with centre of mass at mid-length."""


@dataclass(frozen=True)
class AcrobotConstants(Constants):
    # A link with its centre of mass at l/2 has kappa in [1/4, 1/2] (1/3 for a
    # uniform rod).  The authors' code used kappa = 1, which no real link
    # realizes; it is allowed because the paper's acrobot numbers need it.
    g: float = param(9.81, "gravitational acceleration", "m/s^2", closed=(True, False))
    inertia_coeff: float = kappa_param(0.5)
    # Where each link's centre of mass sits, as a fraction of its length: 1/2 for the paper's
    # links; 1 with kappa = 1 is a point mass at the link's end (the maywald2022 preset).  The
    # body tree reads it, so the dynamics, drawing, energy and export all follow it.
    com_fraction: float = param(
        0.5,
        "centre of mass of each link at com_fraction * l_i from its pivot",
        "-",
        valid=(0.0, 1.0),
        closed=(False, True),
    )


#: Acrobot presets.  "paper": the paper as printed (kappa = 1/2, design (1, 2, 1, 2)).
#: "authors-code": the setting of the authors' released code, which produced the
#: paper's acrobot numbers: kappa = 1 (I = m l^2) and, through its constant-inertia
#: reparameterization m_i = 4 / l_i^2, the design (4, 1, 1, 2).
#: "maywald2022": the acrobot of Maywald et al. (IROS 2022, "Co-optimization of acrobot design
#: and controller for increased certifiable stability"): point masses at the link ends
#: (com_fraction = 1, pivot inertias m_i l_i^2: kappa = 1), m1 = 0.608 kg at the elbow, 5 N m
#: at the elbow, no friction, their initial design m2 = 0.63 kg, l1 = 0.3 m, l2 = 0.2 m.  The
#: centre-of-mass-at-l/2 model cannot express it for any kappa and design (its gravity and
#: inertia terms then disagree), hence the com_fraction constant.
#: RK4 steps per 0.1 s control step of the maywald2022 preset.  Its short, light links fall from the
#: upright at up to 45 rad/s, and one RK4 step of 0.1 s overflows: the zero-control rollouts from 45 of
#: 144 noisy starts near the upright at 9 designs of the box (6 of the 16 starts of ``--objective
#: scenarios``).  4 steps: none overflows, energy drift up to 43 % at the initial design over 5 s;
#: 8: none, 3.9 % there, 23 % at the heaviest, shortest corner (bench/RESULTS.md, issue 23 item 7)
SUBSTEPS_MAYWALD = 8

ACROBOT_PRESETS: dict[str, dict[str, float]] = {
    "paper": {"m1": 1.0, "m2": 2.0, "l1": 1.0, "l2": 2.0, "inertia_coeff": 0.5},
    "authors-code": {"m1": 4.0, "m2": 1.0, "l1": 1.0, "l2": 2.0, "inertia_coeff": 1.0},
    "maywald2022": {
        "m1": 0.608,
        "m2": 0.63,
        "l1": 0.3,
        "l2": 0.2,
        "inertia_coeff": 1.0,
        "com_fraction": 1.0,
        "g": 9.81,
        "max_torque": 5.0,
        "substeps": SUBSTEPS_MAYWALD,
    },
}


def _fields_maywald(phi: Any, inv: Any) -> dict[str, Any]:
    return {"m1": full_like(phi[..., 0], inv["m1"]), "m2": phi[..., 0], "l1": phi[..., 1], "l2": phi[..., 2]}


#: Maywald et al.'s design box: m2 in [0.1, 1] kg, l1 and l2 in [0.2, 0.4] m (within the bounds)
MAYWALD_BOX = {"m2": (0.1, 1.0), "l1": (0.2, 0.4), "l2": (0.2, 0.4)}

MAYWALD_CONSTRAINT = ConstraintPreset(
    free=("m2", "l1", "l2"),
    invariants={"m1": lambda d: d["m1"]},
    to_fields=_fields_maywald,
    free_box=lambda b, inv: [interval(b[n], MAYWALD_BOX[n]) for n in ("m2", "l1", "l2")],
    doc="Maywald et al. (2022): m1 fixed, free m2 in [0.1, 1] kg, l1 and l2 in [0.2, 0.4] m",
    box=MAYWALD_BOX,
)

ACROBOT = Robot(
    name="acrobot",
    env_id="pendular/Acrobot-v0",
    env_class_name="AcrobotEnv",
    doc="The paper's acrobot: balance from (0.95 pi, 0, 0, 0) at (pi, 0, 0, 0), the torque at the elbow.",
    state_names=("theta1", "theta2", "dtheta1", "dtheta2"),
    design_cls=AcrobotDesign,
    constants_cls=AcrobotConstants,
    bodies=two_link_bodies(),
    controls=(Control("elbow_torque", "N m", joint=1, limit=50.0),),
    start=(0.95 * math.pi, 0.0, 0.0, 0.0),
    cost=UPRIGHT_COST,
    integrator="rk4",
    presets=ACROBOT_PRESETS,
    default_preset="paper",
    constraints={"paper": PAPER_CONSTRAINT, "maywald2022": MAYWALD_CONSTRAINT},
    codesign=CodesignDefaults(iterations=50, lr=0.01),
)
