"""A robot's kinematic tree: bodies, joints, masses and inertias, as plain data.

This is the robot as a model file would describe it (MuJoCo's MJCF, URDF): each
body hangs from its parent through one joint, carries a mass at its centre of
mass and an inertia tensor about that centre.  The exporters
(:mod:`pendular_envs.export`) write it out, and the tests derive the equations
of motion from it through a Lagrangian, independently of the hand-written
manipulator equations of :mod:`pendular_envs.physics`.

Conventions (those of MJCF):

- world z is up; the planar robots move in the x-z plane with hinge axis
  ``(0, -1, 0)``, so ``theta = 0`` hangs along -z and a positive angle swings
  the link towards +x (the renderer's x and y are the model's x and z);
- a body's frame is parallel to its parent's at ``q = 0`` and its origin is the
  joint's anchor; a hinge rotates the body about ``axis`` by ``q``, a slide
  translates it along ``axis`` by ``q`` (axes in the body's own frame);
- bodies are listed parents first, and the joints in that order are the state's
  coordinates ``q`` (the state is ``(q, dq/dt)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

Vec3 = tuple[float, float, float]
#: ``(Ixx, Iyy, Izz, Ixy, Ixz, Iyz)`` [kg m^2], about the centre of mass, body-frame axes
Inertia = tuple[float, float, float, float, float, float]

JOINT_KINDS = ("hinge", "slide")


@dataclass(frozen=True)
class Joint:
    """The one degree of freedom between a body and its parent."""

    name: str
    """Name of the coordinate: the state component it is (e.g. ``theta1``)."""
    kind: Literal["hinge", "slide"]
    """``hinge`` (rotation about ``axis``, q in rad) or ``slide`` (translation along it, q in m)."""
    axis: Vec3
    """Unit vector in the body's frame."""
    damping: float = 0.0
    """Viscous damping: generalized force ``-damping dq/dt`` [N m s / rad or N s / m]."""


@dataclass(frozen=True)
class RigidBody:
    """One rigid body of the tree."""

    name: str
    parent: str | None
    """Name of the parent body, ``None`` for the world."""
    pos: Vec3
    """Origin of this body's frame (its joint's anchor) in the parent's frame at q = 0 [m]."""
    joint: Joint
    mass: float
    """[kg]"""
    com: Vec3
    """Centre of mass in the body's frame [m]."""
    inertia: Inertia
    """Inertia tensor about the centre of mass, body-frame axes [kg m^2] (zero for a point mass)."""
    tip: Vec3
    """The link's far end in the body's frame [m]: geometry for viewers, no physics."""


@dataclass(frozen=True)
class BodyTree:
    """A robot at one design: its bodies, gravity and actuators."""

    bodies: tuple[RigidBody, ...]
    """Depth-first (parents first, a body's subtree before its next sibling); the joints in this
    order are the state's coordinates."""
    gravity: Vec3
    """Gravitational acceleration in world coordinates [m/s^2] (``(0, 0, -g)``)."""
    actuated: tuple[str, ...]
    """Joint driven by each control, in the action's order (a motor of gear 1: the control is
    the joint's generalized force, N m on a hinge, N on a slide)."""

    def __post_init__(self) -> None:
        seen: set[str] = set()
        joints = set()
        for b in self.bodies:
            if b.parent is not None and b.parent not in seen:
                raise ValueError(f"body {b.name!r}: parent {b.parent!r} must be listed before it")
            if b.name in seen:
                raise ValueError(f"body name {b.name!r} appears twice")
            seen.add(b.name)
            if b.joint.kind not in JOINT_KINDS:
                raise ValueError(f"joint {b.joint.name!r}: kind must be one of {JOINT_KINDS}, got {b.joint.kind!r}")
            if b.joint.name in joints:
                raise ValueError(f"joint name {b.joint.name!r} appears twice")
            joints.add(b.joint.name)
            if abs(math.hypot(*b.joint.axis) - 1.0) > 1e-12:
                raise ValueError(f"joint {b.joint.name!r}: axis must be a unit vector, got {b.joint.axis}")
            values = (b.mass, b.joint.damping, *b.pos, *b.com, *b.inertia, *b.tip, *b.joint.axis)
            if not all(math.isfinite(v) for v in values) or b.mass <= 0 or b.joint.damping < 0:
                raise ValueError(
                    f"body {b.name!r}: mass must be in (0, inf), damping in [0, inf) and every vector finite; "
                    f"got mass={b.mass!r}, damping={b.joint.damping!r}"
                )
            check_inertia(b)
        order = _depth_first(self.bodies)
        if order != [b.name for b in self.bodies]:
            raise ValueError(
                f"bodies must be listed depth-first (each after its parent's earlier children's subtrees), "
                f"as model files number their joints: {order}, got {[b.name for b in self.bodies]}"
            )
        for name in self.actuated:
            if name not in joints:
                raise ValueError(f"actuated joint {name!r} is not a joint of the tree; joints: {sorted(joints)}")

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The coordinates ``q`` in the state's order."""
        return tuple(b.joint.name for b in self.bodies)


def _depth_first(bodies: tuple[RigidBody, ...]) -> list[str]:
    """Body names in depth-first order, children in their listed order (MJCF's and URDF's joint order)."""
    children: dict[str | None, list[str]] = {}
    for b in bodies:
        children.setdefault(b.parent, []).append(b.name)
    order: list[str] = []
    stack = list(reversed(children.get(None, [])))
    while stack:
        name = stack.pop()
        order.append(name)
        stack.extend(reversed(children.get(name, [])))
    return order


def inertia_matrix(inertia: Inertia) -> np.ndarray:
    """The symmetric 3 x 3 tensor of ``(Ixx, Iyy, Izz, Ixy, Ixz, Iyz)``."""
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=np.float64)


def check_inertia(body: RigidBody) -> None:
    """``ValueError`` unless ``body.inertia`` is one a rigid body can have about its centre of mass.

    That is: positive semi-definite, with principal values obeying ``A + B >= C`` (each is a sum of
    two of the non-negative second moments of the mass distribution), to a relative 1e-12.
    """
    eig = np.linalg.eigvalsh(inertia_matrix(body.inertia))
    slack = 1e-12 * float(np.max(np.abs(eig)))
    if eig[0] < -slack:
        raise ValueError(
            f"body {body.name!r}: inertia {body.inertia} kg m^2 about its centre of mass is not positive "
            f"semi-definite (principal values {tuple(float(e) for e in eig)}): no rigid body has it"
        )
    if 2.0 * eig[-1] > eig.sum() + slack:
        raise ValueError(
            f"body {body.name!r}: principal inertias {tuple(float(e) for e in eig)} kg m^2 break the triangle "
            "inequality A + B >= C that every rigid body satisfies"
        )
