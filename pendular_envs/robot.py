"""The robot declaration: the single place that says what one pendular robot is.

A :class:`Robot` holds everything the rest of the package derives from: the
design and constants dataclasses (with units and bounds), the bodies of its
kinematic tree (joints, centres of mass, masses and inertias as functions of
the design: the source of the physics, :func:`pendular_envs.dynamics.xdot`,
generic over floats, NumPy arrays and torch tensors, and of rendering, plots,
energy and model export; a robot may instead give its own ``xdot`` or a
:class:`Manipulator` form), its controls (unit, joint and default limit of each), the
default task (start, cost, integrator, dt, horizon), its co-design constraint
presets and defaults, and its env presets.

Adding a robot is one file in :mod:`pendular_envs.robots` that builds a
:class:`Robot` and registers it (see the README).

State layout: ``x = (q_0 .. q_{n-1}, qdot_0 .. qdot_{n-1})`` with ``q_i`` the
coordinate of body ``i``'s joint, in the order of :attr:`Robot.bodies`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any

from . import dynamics, physics
from .bodies import BodyTree, Joint, RigidBody
from .costs import QuadraticCost
from .designs import Constants, Design
from .physics import manipulator_xdot

if TYPE_CHECKING:
    from .robot_files import RobotFile

Vec3 = tuple[Any, Any, Any]
Mat3 = tuple[Vec3, Vec3, Vec3]

#: joint kinds: rotation about ``axis`` (an angle, rad) or translation along it (m)
JOINTS = ("hinge", "slide")
#: how a body is drawn: a rod from its origin to ``tip``, a point mass only, or a cart (box)
SHAPES = ("link", "point", "cart")


def _no_tip(design: Any) -> Vec3 | None:
    return None


def _derived(x: Any, u: Any, design: Any, constants: Any) -> Any:
    """Placeholder default of :attr:`Robot.xdot`: replaced by the derived dynamics on construction."""
    raise AssertionError("Robot.__post_init__ replaces this default")  # pragma: no cover


@dataclass(frozen=True)
class Body:
    """One rigid body of the kinematic tree and the joint that connects it to its parent.

    The body's frame sits at its joint.  At ``q = 0`` it is its parent's frame moved by
    ``offset``; a hinge then rotates it about ``axis`` by ``q``, a slide moves it along
    ``axis`` by ``q``.  Functions of the design take a design dataclass (fields floats or
    tensors) and, for mass and inertia, the robot's constants too.
    """

    name: str
    """Body name (unique within the robot)."""
    parent: int | None
    """Index of the parent body in :attr:`Robot.bodies` (it comes earlier); ``None``: the world."""
    joint: str
    """``"hinge"`` (coordinate in rad) or ``"slide"`` (coordinate in m)."""
    axis: tuple[float, float, float]
    """Unit joint axis, in the parent's frame (the same in this body's frame at q = 0)."""
    offset: Callable[[Any], Vec3]
    """``offset(design)``: the joint's position (this frame's origin) in the parent's frame [m]."""
    com: Callable[[Any, Any], Vec3]
    """``com(design, constants)``: the centre of mass in this body's frame [m]."""
    mass: Callable[[Any, Any], Any]
    """``mass(design, constants)`` [kg]."""
    inertia: Callable[[Any, Any], Mat3]
    """``inertia(design, constants)``: rotational inertia about the centre of mass, in this
    body's axes [kg m^2], a 3 x 3 nested tuple."""
    shape: str = "link"
    """How it is drawn: ``"link"`` (a rod from the origin to ``tip``), ``"point"`` (a rod to
    ``tip``, the mass drawn at the centre of mass) or ``"cart"`` (a box at the origin)."""
    tip: Callable[[Any], Vec3 | None] = _no_tip
    """``tip(design)``: the drawn end of the link in this body's frame (``None``: nothing)."""

    def __post_init__(self) -> None:
        if self.joint not in JOINTS:
            raise ValueError(f"body {self.name}: joint must be one of {JOINTS}, got {self.joint!r}")
        if self.shape not in SHAPES:
            raise ValueError(f"body {self.name}: shape must be one of {SHAPES}, got {self.shape!r}")
        norm = math.sqrt(sum(a * a for a in self.axis))
        if len(self.axis) != 3 or abs(norm - 1.0) > 1e-12:
            raise ValueError(f"body {self.name}: axis must be a unit 3-vector, got {self.axis!r}")


@dataclass(frozen=True)
class Control:
    """One control input: a torque or force on one joint, with gear 1."""

    name: str
    """Name, e.g. ``"elbow_torque"`` or ``"force"``."""
    unit: str
    """``"N m"`` (a torque on a hinge) or ``"N"`` (a force on a slide)."""
    joint: int
    """Index of the coordinate (body) it acts on: column ``j`` of ``B`` is the unit vector ``e_joint``."""
    limit: float
    """Default limit: the env clips the control to ``[-limit, limit]``."""


@dataclass(frozen=True)
class Manipulator:
    """Equations of motion in manipulator form ``M(q) q'' + C(q, q') q' = tau_g(q) + B u - D q'``.

    Optional: a robot without one gets these from its bodies (:mod:`pendular_envs.dynamics`);
    one given here replaces them (e.g. a reduced model, or a form from another source).  Each
    function takes components (floats, arrays or tensors) and returns components
    (``mass_matrix``: rows of a symmetric matrix).  ``B`` comes from the controls and ``D``
    (diagonal viscous damping) from :attr:`Robot.damping`.
    """

    mass_matrix: Callable[[physics.Components, Any, Any], tuple[physics.Components, ...]]
    """``M(q; design, constants)``."""
    bias: Callable[[physics.Components, physics.Components, Any, Any], physics.Components]
    """``C(q, q') q'`` (Coriolis and centrifugal terms)."""
    gravity: Callable[[physics.Components, Any, Any], physics.Components]
    """``tau_g(q)``: the generalized gravity force (``-dV/dq``)."""


@dataclass(frozen=True)
class ConstraintPreset:
    """A co-design feasible set by reparameterization (see :mod:`pendular.train.constraints`).

    The free parameters ``phi`` map to a full design that satisfies the invariants (their
    values fixed at the initial design) by construction.
    """

    free: tuple[str, ...]
    """Names of the free design parameters (the optimizer's variables)."""
    invariants: Mapping[str, Callable[[Mapping[str, float]], float]]
    """``name -> f(design as a dict of floats)``: quantities held at their initial value."""
    to_fields: Callable[[Any, Mapping[str, float]], dict[str, Any]]
    """``to_fields(phi, invariants) -> {field: array}`` for ``phi (..., k)``, written once for NumPy
    arrays (real, or complex: co-design takes the map's Jacobian as a complex-step derivative) and
    torch tensors (differentiable): arithmetic, and :func:`pendular_envs.physics.sqrt` /
    :func:`~pendular_envs.physics.full_like` where a function is needed."""
    free_box: Callable[[Mapping[str, tuple[float, float]], Mapping[str, float]], list[tuple[float, float]]]
    """``free_box(bounds, invariants)``: per free parameter, the interval whose image keeps every
    design field inside its bounds."""
    doc: str = ""
    """One line for the README and ``--help``."""
    box: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    """The preset's own box of some free parameters (``name -> (low, high)``, part of the problem it
    reproduces, applied by :attr:`free_box`): bounds given for one of them must lie inside it
    (narrower is fine), else :func:`pendular.train.constraints.make_design_space` refuses them."""


@dataclass(frozen=True)
class CodesignDefaults:
    """Co-design settings used when a run leaves them unset."""

    iterations: int
    """Outer iterations."""
    lr: float
    """Learning rate of the design optimizer."""
    constraint: str = "paper"
    """Constraint preset."""
    warm_start: bool = True
    """``--method paper``: warm-start each solve from the previous one's controls, open loop (the
    paper's).  ``False`` for swing-ups: their open-loop controls replayed at the next design leave
    the solution's basin (the motion is chaotic), so each solve starts from the controller's own
    starts.  The default ``newton`` method warm-starts every robot in closed loop (the previous
    solution's feedback policy rolled out at the new design), which keeps the basin."""


@dataclass(frozen=True, eq=False)
class Robot:
    """Everything that distinguishes one pendular robot (see the module docstring).

    Compared and hashed by identity (a robot is declared once), and pickled by name: it
    holds functions that pickle cannot carry, and the registry (:mod:`pendular_envs.robots`,
    which installs the pickling rule) rebuilds it on import.
    """

    name: str
    """Short name (``pendulum``); also the env's short name for the CLI."""
    env_id: str
    """Gymnasium id, ``pendular/<Name>-v0``."""
    env_class_name: str
    """Name of the generated env class, e.g. ``PendulumEnv``."""
    doc: str
    """A paragraph: the task and the conventions (becomes the env class's docstring)."""
    state_names: tuple[str, ...]
    design_cls: type[Design]
    constants_cls: type[Constants]
    bodies: tuple[Body, ...]
    controls: tuple[Control, ...]
    xdot: physics.XDot = field(default=_derived, kw_only=True)
    """``xdot(x, u, design, constants) -> dx/dt`` on components (the robot's physics).  Left out:
    derived from :attr:`bodies` (:func:`pendular_envs.dynamics.xdot`), or from
    :attr:`manipulator` where one is given."""
    start: tuple[float, ...]
    cost: QuadraticCost
    integrator: str
    dt: float = 0.1
    horizon: int = 50
    substeps: int = 1
    """Integrator steps per control step (each of ``dt / substeps``, the control held): for a
    robot whose random full-range controls spin it faster than one integrator step of ``dt``
    can follow."""
    manipulator: Manipulator | None = None
    """A hand-written manipulator form to build ``xdot`` from instead of the bodies (``None``:
    derived from :attr:`bodies`)."""
    damping: Callable[[Any], tuple[float, ...]] = field(default=lambda c: ())
    """``damping(constants)``: viscous damping per coordinate (``()``: none)."""
    limit_keyword: str = "max_torque"
    """The env keyword of the control limits (``max_torque`` or ``max_force``)."""
    state_limits: Mapping[int, tuple[float, float]] = field(default_factory=dict)
    """Documented bounds of state components (index -> (low, high)), part of the task: the
    cart's track.  Not a force in the dynamics: the task's cost penalizes approaching them
    (:attr:`state_limit_weight`, :attr:`state_limit_margin`; every planner sees the penalty
    through the system's cost), the evaluation's success test needs the whole trajectory
    inside, RL training ends an episode that leaves them."""
    state_limit_weight: float = 1e5
    """Weight of the state limits' penalty per unit^2 (see
    :attr:`~pendular_envs.systems.System.state_bounds`)."""
    state_limit_margin: float = 0.0
    """Where the penalty starts, this far inside each limit (in the component's unit): a
    quadratic penalty's optimum ends slightly past its start, and the plan must stay inside."""
    state_limit_keyword: str | None = None
    """Env keyword that sets a symmetric bound on the (single) limited component, if any."""
    presets: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    """Named env settings (design fields and constants), selected with ``preset=``."""
    default_preset: str | None = None
    constraints: Mapping[str, ConstraintPreset] = field(default_factory=dict)
    """Co-design constraint presets (``none``, every parameter free, is always available)."""
    codesign: CodesignDefaults = CodesignDefaults(iterations=30, lr=0.03)
    view: tuple[Vec3, Vec3] = ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    """Rows of the drawing projection: screen ``(x, y) = (view[0] . p, view[1] . p)``."""
    variants: Callable[..., Robot] | None = None
    """A family of robots behind one env id: ``variants(**keywords) -> Robot`` makes the declaration
    for the env keywords it takes (the n-link pendulum's ``links=`` and ``actuated=``; this robot
    itself for its own), and ``gym.make`` builds that one's env."""
    variant_of: tuple[str, tuple[tuple[str, Any], ...]] | None = None
    """For a declaration made by a registered robot's :attr:`variants`: that robot's name and the
    keywords (how it pickles)."""
    source: RobotFile | None = None
    """The model file a ``--robot-file`` import read (:mod:`pendular_envs.robot_files`: its path and
    SHA-256, so that a resumed run or a sweep worker imports the same content again); None for a
    robot declared in code."""

    def __post_init__(self) -> None:
        given = self.xdot
        # the default, or one derived for another declaration (dataclasses.replace copies it): derive
        # this one's (from its own bodies or manipulator form)
        if given is _derived or (
            isinstance(given, partial) and given.func in (dynamics.xdot, manipulator_xdot) and given.args[0] is not self
        ):
            derived = partial(manipulator_xdot if self.manipulator is not None else dynamics.xdot, self)
            object.__setattr__(self, "xdot", derived)
        n = len(self.bodies)
        if len(self.state_names) != 2 * n:
            raise ValueError(f"{self.name}: {n} bodies need {2 * n} state names, got {self.state_names}")
        for i, b in enumerate(self.bodies):
            if b.parent is not None and not 0 <= b.parent < i:
                raise ValueError(f"{self.name}: body {b.name}'s parent must be an earlier body, got {b.parent}")
        for c in self.controls:
            if not 0 <= c.joint < n:
                raise ValueError(f"{self.name}: control {c.name} acts on joint {c.joint}, not in [0, {n})")
        if len(self.start) != 2 * n:
            raise ValueError(f"{self.name}: start must have {2 * n} entries")
        if self.variants is not None and not callable(self.variants):
            raise ValueError(f"{self.name}: variants must be a function of env keywords, got {self.variants!r}")
        if self.default_preset is not None and self.default_preset not in self.presets:
            raise ValueError(f"{self.name}: default_preset {self.default_preset!r} is not a preset")
        if self.codesign.constraint not in self.constraint_names():
            raise ValueError(
                f"{self.name}: codesign.constraint {self.codesign.constraint!r} is not one of its constraint presets "
                f"{list(self.constraint_names())}: declare it in constraints= or name another in CodesignDefaults"
            )

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nq(self) -> int:
        """Number of generalized coordinates (bodies)."""
        return len(self.bodies)

    @property
    def nu(self) -> int:
        return len(self.controls)

    @property
    def control_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.controls)

    @property
    def angles(self) -> tuple[bool, ...]:
        """Per state component: True for a hinge coordinate (an angle that wraps)."""
        q = tuple(b.joint == "hinge" for b in self.bodies)
        return q + (False,) * self.nq

    @property
    def control_limits(self) -> tuple[float, ...]:
        return tuple(c.limit for c in self.controls)

    def joint_damping(self, constants: Any) -> tuple[float, ...]:
        """Viscous damping per coordinate (zeros where the robot has none)."""
        d = tuple(self.damping(constants))
        return d if d else (0.0,) * self.nq

    def constraint_names(self) -> tuple[str, ...]:
        return (*self.constraints, "none")

    def body_tree(self, design: Any, constants: Any) -> Any:
        """The robot at one (float) design as a :class:`~pendular_envs.bodies.BodyTree`: the
        declared bodies evaluated, for model export and oracles.  Joints are named after the
        state's coordinates; damping and actuators come from the declaration."""
        damping = self.joint_damping(constants)
        bodies = []
        for i, b in enumerate(self.bodies):
            rows = b.inertia(design, constants)
            full = [[float(v) for v in row] for row in rows]
            scale = max(1e-300, max(abs(v) for row in full for v in row))
            for k in range(3):
                if full[k][k] < -1e-12 * scale:
                    kappa = getattr(constants, "inertia_coeff", None)
                    hint = "" if kappa is None else f" (inertia_coeff = {kappa:g}, it must be >= 1/4 for a link"
                    hint += "" if kappa is None else " with its centre of mass at l/2)"
                    raise ValueError(
                        f"body {b.name!r}: its inertia about the centre of mass {tuple(full[j][j] for j in range(3))} "
                        f"kg m^2 is negative: no rigid body realizes it{hint}"
                    )
                full[k][k] = max(full[k][k], 0.0)
            tip = b.tip(design)
            bodies.append(
                RigidBody(
                    name=b.name,
                    parent=None if b.parent is None else self.bodies[b.parent].name,
                    pos=tuple(float(v) for v in b.offset(design)),  # type: ignore[arg-type]
                    joint=Joint(self.state_names[i], b.joint, b.axis, float(damping[i])),  # type: ignore[arg-type]
                    mass=float(b.mass(design, constants)),
                    com=tuple(float(v) for v in b.com(design, constants)),  # type: ignore[arg-type]
                    inertia=(full[0][0], full[1][1], full[2][2], full[0][1], full[0][2], full[1][2]),
                    tip=(0.0, 0.0, 0.0) if tip is None else tuple(float(v) for v in tip),  # type: ignore[arg-type]
                )
            )
        actuated = tuple(self.state_names[c.joint] for c in self.controls)
        return BodyTree(bodies=tuple(bodies), gravity=(0.0, 0.0, -float(constants.g)), actuated=actuated)


#: a point mass carried by a body: ``(position(design) -> Vec3`` in the body's frame [m],
#: ``mass(design, constants)`` [kg]``)``
PointMass = tuple[Callable[[Any], Vec3], Callable[[Any, Any], Any]]

_POINT_INERTIA: Mat3 = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def _carried(body: Body, point: PointMass) -> Body:
    """``body`` with ``point`` fixed to it, lumped (:func:`pendular_envs.dynamics.lump`)."""

    def lumped(d: Any, c: Any) -> dynamics.Lumped:
        parts = [(body.mass(d, c), body.com(d, c), body.inertia(d, c)), (point[1](d, c), point[0](d), _POINT_INERTIA)]
        return dynamics.lump(parts)

    def mass(d: Any, c: Any) -> Any:
        return lumped(d, c).mass

    def com(d: Any, c: Any) -> Vec3:
        return lumped(d, c).com

    def inertia(d: Any, c: Any) -> Mat3:
        return lumped(d, c).inertia

    return dataclasses.replace(body, mass=mass, com=com, inertia=inertia)


def with_point_masses(robot: Robot, masses: Mapping[int, PointMass], *, name: str | None = None) -> Robot:
    """``robot`` with point masses fixed to some of its bodies: ``masses[i] = (position, mass)``
    puts ``mass(design, constants)`` kg at ``position(design)`` (in body ``i``'s frame), e.g. a
    joint's motor at the child joint's origin (``position = robot.bodies[child].offset``).

    Each carrying body's mass, centre of mass and inertia become those of the body and the
    point fixed together (:func:`pendular_envs.dynamics.lump`, the composition of the model
    importers' merged links), so the dynamics derived from the bodies, the energy, the drawing
    and the model export all include it; the functions stay generic over the scalar type
    (floats, arrays, tensors, traced values), so a mass that depends on the design is
    differentiated with it.  The result is a new declaration named ``name`` (default
    ``<robot>+point_masses``): it is not registered and does not pickle (the registry pickles
    robots by name).  A robot with a hand-written :attr:`Robot.manipulator` form, whose
    dynamics do not come from its bodies, is refused.
    """
    if robot.manipulator is not None:
        raise ValueError(
            f"with_point_masses: robot {robot.name!r} gives its own manipulator form, whose dynamics ignore its "
            "bodies; a point mass needs dynamics derived from the bodies (manipulator=None)"
        )
    n = len(robot.bodies)
    bodies = list(robot.bodies)
    for i, point in masses.items():
        if not (isinstance(i, int) and 0 <= i < n):
            raise ValueError(f"with_point_masses: body index must be an int in [0, {n}), got {i!r}")
        if not (isinstance(point, tuple) and len(point) == 2 and all(callable(f) for f in point)):
            raise ValueError(
                f"with_point_masses: masses[{i}] must be (position(design), mass(design, constants)), got {point!r}"
            )
        bodies[i] = _carried(robot.bodies[i], point)
    return dataclasses.replace(robot, name=name or f"{robot.name}+point_masses", bodies=tuple(bodies))
