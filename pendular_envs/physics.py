"""Equations of motion of the pendular robots, written once.

Every function here is pure and generic over the scalar type: a state is a tuple
of components, and each component may be a Python float, a NumPy array or a
torch tensor (all components broadcast together, batch dimensions first).  The
Gymnasium envs call these functions with floats, the torch twin with float64
tensors, and the planners with NumPy arrays, so the three can never drift.

There is no clipping and no angle wrapping here: torque limits belong to the env,
wrapping to whoever needs it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .bodies import PLANE_AXIS, BodyTree, Joint, RigidBody, planar_link

Components = tuple[Any, ...]
XDot = Callable[[Components, Components, Any, Any], Components]
Step = Callable[[Components, Components, Any, Any], Components]


def trig(value: Any) -> tuple[Callable[[Any], Any], Callable[[Any], Any]]:
    """Return ``(sin, cos)`` of the namespace that ``value`` belongs to."""
    if isinstance(value, (float, int)):  # also numpy float64, a float subclass
        return math.sin, math.cos
    if isinstance(value, (np.ndarray, np.generic)):
        return np.sin, np.cos
    # torch tensors (and anything else with .sin()/.cos() methods)
    return type(value).sin, type(value).cos


def pendulum_xdot(x: Components, u: Components, design: Any, consts: Any) -> Components:
    """Damped pendulum (paper section III-A-1), theta = 0 hanging down.

    ``m l^2 theta'' + m g l sin(theta) = -b theta' + u``

    x = (theta, dtheta) [rad, rad/s], u = (torque,) [N m];
    design: ``m`` [kg], ``l`` [m]; consts: ``g`` [m/s^2], ``damping`` b [N m s].
    """
    theta, dtheta = x
    m, length = design.m, design.l
    sin, _ = trig(theta)
    ddtheta = (u[0] - consts.damping * dtheta - m * consts.g * length * sin(theta)) / (m * length * length)
    return (dtheta, ddtheta)


def acrobot_xdot(x: Components, u: Components, design: Any, consts: Any) -> Components:
    """Acrobot in manipulator form (paper section III-A-2, Underactuated conventions).

    theta1 = 0 hangs down, theta2 is relative to link 1, the torque acts on the
    elbow only, each link's centre of mass is at l_i / 2 and its inertia about its
    own pivot is ``I_i = kappa m_i l_i^2`` (kappa = ``consts.inertia_coeff``)::

        M(q) q'' + C(q, q') q' = tau_g(q) + B u
        M = [[I1 + I2 + m2 l1^2 + 2 m2 l1 lc2 c2,  I2 + m2 l1 lc2 c2],
             [I2 + m2 l1 lc2 c2,                   I2               ]]
        C = [[-2 m2 l1 lc2 s2 dq2, -m2 l1 lc2 s2 dq2],
             [   m2 l1 lc2 s2 dq1,  0               ]]
        tau_g = [-m1 g lc1 s1 - m2 g (l1 s1 + lc2 s12), -m2 g lc2 s12],  B = [0, 1]

    The paper prints ``M^-1(-C q' tau_g + B u)``; the missing ``+`` is restored.
    M is inverted in closed form (it is 2 x 2 and positive definite).

    x = (theta1, theta2, dtheta1, dtheta2) [rad, rad/s], u = (elbow torque,) [N m].
    """
    th1, th2, dq1, dq2 = x
    m1, m2, l1, l2 = design.m1, design.m2, design.l1, design.l2
    g, kappa = consts.g, consts.inertia_coeff
    sin, cos = trig(th1)
    s1, s2, c2, s12 = sin(th1), sin(th2), cos(th2), sin(th1 + th2)
    lc1, lc2 = 0.5 * l1, 0.5 * l2
    inertia1 = kappa * m1 * l1 * l1
    inertia2 = kappa * m2 * l2 * l2
    coupling = m2 * l1 * lc2  # the paper's L2
    m11 = inertia1 + inertia2 + m2 * l1 * l1 + 2.0 * coupling * c2
    m12 = inertia2 + coupling * c2
    m22 = inertia2
    # right-hand side tau_g + B u - C q'
    h = coupling * s2
    rhs1 = -m1 * g * lc1 * s1 - m2 * g * (l1 * s1 + lc2 * s12) + 2.0 * h * dq2 * dq1 + h * dq2 * dq2
    rhs2 = -m2 * g * lc2 * s12 + u[0] - h * dq1 * dq1
    det = m11 * m22 - m12 * m12
    ddq1 = (m22 * rhs1 - m12 * rhs2) / det
    ddq2 = (m11 * rhs2 - m12 * rhs1) / det
    return (dq1, dq2, ddq1, ddq2)


def euler(xdot: XDot, dt: float) -> Step:
    """Forward Euler: ``x' = x + dt f(x, u)``."""

    def step(x: Components, u: Components, design: Any, consts: Any) -> Components:
        k = xdot(x, u, design, consts)
        return tuple(xi + dt * ki for xi, ki in zip(x, k))

    return step


def rk4(xdot: XDot, dt: float) -> Step:
    """Classical fourth-order Runge-Kutta with the control held over the step."""
    half = 0.5 * dt
    sixth = dt / 6.0

    def step(x: Components, u: Components, design: Any, consts: Any) -> Components:
        k1 = xdot(x, u, design, consts)
        k2 = xdot(tuple(xi + half * ki for xi, ki in zip(x, k1)), u, design, consts)
        k3 = xdot(tuple(xi + half * ki for xi, ki in zip(x, k2)), u, design, consts)
        k4 = xdot(tuple(xi + dt * ki for xi, ki in zip(x, k3)), u, design, consts)
        return tuple(xi + sixth * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4))

    return step


def pendulum_points(x: Components, design: Any) -> list[tuple[Any, Any]]:
    """Pivot and bob positions ``[(0, 0), (x, y)]`` [m], y up, theta = 0 hanging down."""
    sin, cos = trig(x[0])
    return [(0.0 * design.l, 0.0 * design.l), (design.l * sin(x[0]), -design.l * cos(x[0]))]


def acrobot_points(x: Components, design: Any) -> list[tuple[Any, Any]]:
    """Shoulder, elbow and tip positions [m], y up, theta1 = 0 hanging down."""
    sin, cos = trig(x[0])
    ex, ey = design.l1 * sin(x[0]), -design.l1 * cos(x[0])
    a = x[0] + x[1]
    return [(0.0 * ex, 0.0 * ey), (ex, ey), (ex + design.l2 * sin(a), ey - design.l2 * cos(a))]


def pendulum_bodies(design: Any, consts: Any) -> BodyTree:
    """The pendulum as a body tree: a point mass ``m`` at ``l`` below the pivot (floats)."""
    m, length = float(design.m), float(design.l)
    bob = RigidBody(
        name="pole",
        parent=None,
        pos=(0.0, 0.0, 0.0),
        joint=Joint("theta", "hinge", PLANE_AXIS, float(consts.damping)),
        mass=m,
        com=(0.0, 0.0, -length),
        inertia=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        tip=(0.0, 0.0, -length),
    )
    return BodyTree(bodies=(bob,), gravity=(0.0, 0.0, -float(consts.g)), actuated=("theta",))


def acrobot_bodies(design: Any, consts: Any) -> BodyTree:
    """The acrobot as a body tree: two links of pivot inertia ``kappa m_i l_i^2``, the elbow driven."""
    kappa = float(consts.inertia_coeff)
    m1, m2, l1, l2 = (float(v) for v in (design.m1, design.m2, design.l1, design.l2))
    link1 = planar_link("link1", None, (0.0, 0.0, 0.0), "theta1", m1, l1, kappa * m1 * l1 * l1)
    link2 = planar_link("link2", "link1", (0.0, 0.0, -l1), "theta2", m2, l2, kappa * m2 * l2 * l2)
    return BodyTree(bodies=(link1, link2), gravity=(0.0, 0.0, -float(consts.g)), actuated=("theta2",))


INTEGRATORS: dict[str, Callable[[XDot, float], Step]] = {"euler": euler, "rk4": rk4}


def quadratic(x: Sequence[Any], target: Sequence[float], weights: Sequence[float]) -> Any:
    """``sum_i w_i (x_i - x*_i)^2`` over components (zero weights skipped)."""
    total: Any = 0.0
    for xi, ti, wi in zip(x, target, weights):
        if wi != 0.0:
            d = xi - ti
            total = total + wi * d * d
    return total
