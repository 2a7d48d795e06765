"""The dynamics derived from the body tree (pendular_envs.dynamics) against independent oracles.

- the six robots' hand-written manipulator forms (tests/manipulator_oracles.py), at random
  states, controls, designs and constants, on floats, NumPy arrays and torch tensors;
- the Lagrangian of the body tree (tests/lagrangian.py, autograd of T - V) on a 3-D tree that
  none of the robots is: a slide, a vertical hinge, an oblique hinge carrying an oblique slide,
  and a branch, offsets and
  centres of mass off every axis, full inertia tensors and damping;
- MuJoCo on the same robots through the export: tests/test_export.py.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import lagrangian
import numpy as np
import pytest
import torch
from manipulator_oracles import ORACLES

from pendular_envs import ROBOTS, System, dynamics
from pendular_envs.costs import QuadraticCost
from pendular_envs.designs import Constants, Design, param
from pendular_envs.kernels import kernels
from pendular_envs.robot import Body, CodesignDefaults, Control, Manipulator, Robot


def random_case(robot: Robot, rng: np.random.Generator) -> tuple[Design, Constants]:
    design = robot.design_cls(**{k: rng.uniform(*b) for k, b in robot.design_cls.default_bounds().items()})
    base = robot.constants_cls()
    changes: dict[str, float] = {"g": rng.uniform(1.0, 20.0)}
    for f in dataclasses.fields(base):
        if "damping" in f.name:
            changes[f.name] = rng.uniform(0.0, 2.0)
        elif f.name == "inertia_coeff":
            changes[f.name] = rng.uniform(0.25, 1.0)
    return design, dataclasses.replace(base, **changes)


@pytest.mark.parametrize("name", sorted(ORACLES))
def test_derived_dynamics_equal_the_hand_written_manipulator_forms(name: str) -> None:
    robot = ROBOTS[name]
    oracle = ORACLES[name]
    rng = np.random.default_rng(sum(map(ord, name)))
    for _ in range(40):
        design, consts = random_case(robot, rng)
        x = tuple(float(v) for v in rng.uniform(-4.0, 4.0, robot.nx))
        u = tuple(float(v) for v in rng.uniform(-30.0, 30.0, robot.nu))
        got, want = robot.xdot(x, u, design, consts), oracle(x, u, design, consts)
        assert all(type(v) is float for v in got)
        scale = max(abs(w) for w in want)
        assert got == pytest.approx(want, rel=1e-12, abs=1e-12 * scale)
    # batched states on NumPy arrays and torch tensors (one design each): the same code
    x = rng.uniform(-4.0, 4.0, (robot.nx, 64))
    u = rng.uniform(-30.0, 30.0, (robot.nu, 64))
    want = np.array(oracle(tuple(x), tuple(u), design, consts))
    got = np.array(robot.xdot(tuple(x), tuple(u), design, consts))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    xt, ut = torch.as_tensor(x), torch.as_tensor(u)
    got_t = torch.stack(robot.xdot(tuple(xt), tuple(ut), design, consts)).numpy()
    np.testing.assert_allclose(got_t, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


@dataclasses.dataclass(frozen=True)
class TreeDesign(Design):
    m: Any = param(1.0, "mass scale", "kg", bounds=(0.2, 5.0))
    l: Any = param(1.0, "length scale", "m", bounds=(0.2, 3.0))  # noqa: E741


@dataclasses.dataclass(frozen=True)
class TreeConstants(Constants):
    g: float = param(9.81, "gravitational acceleration", "m/s^2", closed=(True, False))


def _inertia(scale: Any, principal: tuple[float, float, float], angle: float) -> tuple[tuple[Any, ...], ...]:
    """``scale R diag(principal) R^T``, R a rotation about (1, 1, 1) / sqrt(3): off-diagonal terms."""
    c, s = math.cos(angle), math.sin(angle)
    k = 1.0 / math.sqrt(3.0)
    ax = (k, k, k)
    rot = [
        [
            (c if i == j else 0.0) + ax[i] * ax[j] * (1 - c) + s * [[0, -k, k], [k, 0, -k], [-k, k, 0]][i][j]
            for j in range(3)
        ]
        for i in range(3)
    ]
    full = [[sum(rot[i][a] * principal[a] * rot[j][a] for a in range(3)) for j in range(3)] for i in range(3)]
    return tuple(tuple(scale * v for v in row) for row in full)


OBLIQUE = (0.6, 0.0, 0.8)
TREE = Robot(
    name="tree3d",
    env_id="pendular/Tree3d-v0",
    env_class_name="Tree3dEnv",
    doc="A test tree: a cart, a turret on it, an oblique arm with a telescope, and a branch.",
    state_names=("x", "yaw", "pitch", "reach", "branch", "dx", "dyaw", "dpitch", "dreach", "dbranch"),
    design_cls=TreeDesign,
    constants_cls=TreeConstants,
    bodies=(
        Body(
            "cart",
            parent=None,
            joint="slide",
            axis=(1.0, 0.0, 0.0),
            offset=lambda d: (0.0, 0.1, 0.2),
            com=lambda d, c: (0.05, -0.02, 0.1),
            mass=lambda d, c: 2.0 * d.m,
            inertia=lambda d, c: _inertia(d.m, (0.2, 0.3, 0.4), 0.3),
        ),
        Body(
            "turret",
            parent=0,
            joint="hinge",
            axis=(0.0, 0.0, 1.0),
            offset=lambda d: (0.1, 0.0, 0.3 * d.l),
            com=lambda d, c: (0.1 * d.l, 0.05, 0.2),
            mass=lambda d, c: d.m,
            inertia=lambda d, c: _inertia(d.m * d.l, (0.1, 0.15, 0.2), 1.1),
        ),
        Body(
            "arm",
            parent=1,
            joint="hinge",
            axis=OBLIQUE,
            offset=lambda d: (0.2 * d.l, 0.1, 0.4),
            com=lambda d, c: (0.3 * d.l, -0.1, -0.5 * d.l),
            mass=lambda d, c: 0.7 * d.m,
            inertia=lambda d, c: _inertia(d.m * d.l * d.l, (0.05, 0.08, 0.1), 2.0),
        ),
        Body(
            "telescope",
            parent=2,
            joint="slide",
            axis=(0.0, 0.6, -0.8),
            offset=lambda d: (0.1, 0.2 * d.l, -0.3),
            com=lambda d, c: (0.05, 0.1, -0.2 * d.l),
            mass=lambda d, c: 0.4 * d.m,
            inertia=lambda d, c: _inertia(d.m, (0.02, 0.025, 0.03), 1.7),
        ),
        Body(
            "branch",
            parent=1,
            joint="hinge",
            axis=(0.0, -1.0, 0.0),
            offset=lambda d: (-0.2, 0.3 * d.l, 0.1),
            com=lambda d, c: (0.0, 0.1, -0.4 * d.l),
            mass=lambda d, c: 0.5 * d.m,
            inertia=lambda d, c: _inertia(d.m, (0.03, 0.04, 0.05), 0.7),
        ),
    ),
    controls=(
        Control("push", "N", joint=0, limit=10.0),
        Control("pitch_torque", "N m", joint=2, limit=5.0),
        Control("reach_force", "N", joint=3, limit=5.0),
    ),
    damping=lambda c: (0.3, 0.0, 0.2, 0.5, 0.1),
    start=(0.0,) * 10,
    cost=QuadraticCost(target=(0.0,) * 10, state_weights=(1.0,) * 10, control_weight=0.1, final_weights=(1.0,) * 10),
    integrator="rk4",
    codesign=CodesignDefaults(iterations=30, lr=0.03, constraint="none"),
)


def test_a_3d_tree_with_slides_and_a_branch_equals_its_lagrangian() -> None:
    rng = np.random.default_rng(21)
    for _ in range(5):
        design = TreeDesign(m=rng.uniform(0.2, 5.0), l=rng.uniform(0.2, 3.0))
        consts = TreeConstants(g=rng.uniform(1.0, 20.0))
        tree = TREE.body_tree(design, consts)
        x = rng.uniform(-3.0, 3.0, (16, TREE.nx))
        u = rng.uniform(-10.0, 10.0, (16, TREE.nu))
        want = lagrangian.xdot(tree, torch.as_tensor(x), torch.as_tensor(u)).numpy()
        got = np.array(TREE.xdot(tuple(x.T), tuple(u.T), design, consts)).T
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())
        # the mass matrix alone, symmetric, against the Lagrangian's d^2 T / dq'^2
        q = tuple(float(v) for v in x[0, :5])
        rows = np.array(dynamics.mass_matrix(TREE, q, design, consts), dtype=float)
        assert rows.shape == (5, 5) and np.array_equal(rows, rows.T)
        # M^-1 e_j: the Lagrangian's response at rest, without gravity, to a unit force on joint j
        force_tree = dataclasses.replace(
            tree, gravity=(0.0, 0.0, 0.0), actuated=tuple(b.joint.name for b in tree.bodies)
        )
        rest = torch.as_tensor(np.concatenate([q, np.zeros(5)])[None])
        inv = np.linalg.inv(rows)
        for j in range(5):
            acc = lagrangian.xdot(force_tree, rest, torch.as_tensor(np.eye(5)[j][None])).numpy()[0, 5:]
            np.testing.assert_allclose(inv[:, j], acc, rtol=1e-10, atol=1e-10 * np.abs(acc).max())


def test_the_3d_tree_traces_into_kernels_bit_for_bit() -> None:
    system = System(TREE, TreeConstants())
    k = kernels(system, "math")
    assert k is not None
    rng = np.random.default_rng(4)
    design = TreeDesign(m=1.3, l=0.8)
    for _ in range(10):
        x = tuple(rng.uniform(-2.0, 2.0, 10).tolist())
        u = tuple(rng.uniform(-5.0, 5.0, 3).tolist())
        assert k.step(x, u, k.hoist(design)) == system.step(x, u, design)


def test_a_given_xdot_or_manipulator_form_still_serves() -> None:
    pendulum = ROBOTS["pendulum"]

    def custom(x, u, design, consts):
        return (x[1], 42.0)

    fields = {f.name: getattr(pendulum, f.name) for f in dataclasses.fields(pendulum)}
    own = Robot(**{**fields, "name": "own", "env_id": "pendular/Own-v0", "xdot": custom})
    assert own.xdot is custom
    oracle = ORACLES["pendulum"]

    def gravity(q, d, c):
        return (-d.m * c.g * d.l * math.sin(q[0]),)

    form = Manipulator(
        mass_matrix=lambda q, d, c: ((d.m * d.l * d.l,),), bias=lambda q, qd, d, c: (0.0,), gravity=gravity
    )
    del fields["xdot"]
    declared = Robot(**{**fields, "name": "form", "env_id": "pendular/Form-v0", "manipulator": form})
    design, consts = pendulum.design_cls(m=0.7, l=1.3), pendulum.constants_cls(damping=0.4)
    x, u = (0.8, -1.1), (3.0,)
    assert declared.xdot(x, u, design, consts) == pytest.approx(oracle(x, u, design, consts), rel=1e-14)
    derived = Robot(**{**fields, "name": "derived", "env_id": "pendular/Derived-v0"})
    assert derived.xdot(x, u, design, consts) == pytest.approx(oracle(x, u, design, consts), rel=1e-14)
    # dataclasses.replace copies the derived xdot of the original: it is derived again from the copy's
    # own bodies (a pole twice as long is the oracle's pendulum at 2 l)
    longer = dataclasses.replace(
        pendulum,
        name="longer",
        env_id="pendular/Longer-v0",
        bodies=(dataclasses.replace(pendulum.bodies[0], com=lambda d, c: (0.0, 0.0, -2.0 * d.l)),),
    )
    want = oracle(x, u, pendulum.design_cls(m=0.7, l=2.6), consts)
    assert longer.xdot(x, u, design, consts) == pytest.approx(want, rel=1e-14)


def test_inverse_dynamics_undo_the_forward_dynamics() -> None:
    # M q'' + b = B u - D q' at the accelerations xdot returns (floats, every robot and the tree)
    rng = np.random.default_rng(9)
    for robot in [*ROBOTS.values(), TREE]:
        design, consts = random_case(robot, rng)
        x = tuple(float(v) for v in rng.uniform(-3.0, 3.0, robot.nx))
        u = tuple(float(v) for v in rng.uniform(-10.0, 10.0, robot.nu))
        acc = robot.xdot(x, u, design, consts)[robot.nq :]
        tau = dynamics.inverse_dynamics(robot, x, acc, design, consts)
        damping = robot.joint_damping(consts)
        want = [-damping[i] * x[robot.nq + i] for i in range(robot.nq)]
        for j, c in enumerate(robot.controls):
            want[c.joint] += u[j]
        assert tau == pytest.approx(want, rel=1e-10, abs=1e-10 * max(1.0, max(abs(w) for w in want)))


def test_gyroscopic_euler_form_equals_the_cross_product() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        w = tuple(float(v) for v in rng.normal(size=3))
        d = tuple(float(v) for v in rng.uniform(0.1, 3.0, 3))
        diag = ((d[0], 0.0, 0.0), (0.0, d[1], 0.0), (0.0, 0.0, d[2]))
        want = dynamics.vcross(w, dynamics.apply(diag, w))
        assert dynamics.gyroscopic(diag, w) == pytest.approx(want, rel=1e-13, abs=1e-13)
        # a full inertia: the cross product itself
        full = tuple(tuple(float(v) for v in row) for row in rng.normal(size=(3, 3)))
        assert dynamics.gyroscopic(full, w) == dynamics.vcross(w, dynamics.apply(full, w))
    # two equal moments held by one value (a rod's transverse axes): their term is a structural zero
    a = np.array([1.5, 2.5])
    rod = ((a, 0.0, 0.0), (0.0, a, 0.0), (0.0, 0.0, 0.0))
    w3 = (np.array([0.3, -1.0]), np.array([2.0, 0.5]), np.array([-0.7, 1.1]))
    got = dynamics.gyroscopic(rod, w3)
    assert type(got[2]) is float and got[2] == 0.0
    want3 = dynamics.vcross(w3, dynamics.apply(rod, w3))
    for g, w in zip(got, want3):
        np.testing.assert_allclose(np.broadcast_to(g, (2,)), np.broadcast_to(w, (2,)), rtol=1e-14, atol=1e-14)


def test_the_furutas_traced_step_carries_no_numerical_zeros() -> None:
    """The rod's inertia about its own axis (|c|^2 - c_z^2 = 0 in exact arithmetic) and the
    transverse moments' gyroscopic difference are structural zeros, and the pendulum's inertial force
    is formed in the arm's axes with the arm's centripetal terms paired (``dynamics._tumbling_share``):
    the Furuta's traced RK4 step has 759 statements (867 without the pairing, 933 with the force
    rotated back, 1203 with none of these, 665 with the hand-written equations)."""
    from pendular_envs import kernels as kmod
    from pendular_envs.kernels import trace_source

    furuta = ROBOTS["furuta"]
    tape = kmod._Tape()
    fields = tuple(furuta.design_cls.names())
    design = kmod.DesignValues({f: tape.input(f"p{k}", kmod._DESIGN) for k, f in enumerate(fields)})
    q = (tape.input("x0", kmod._STATE), tape.input("x1", kmod._STATE))
    pendulum = dynamics.links(furuta, q, design, furuta.constants_cls())[1]
    assert type(pendulum.inertia[2][2]) is float and pendulum.inertia[2][2] == 0.0
    assert pendulum.inertia[0][0] is pendulum.inertia[1][1]
    _, source, _ = trace_source(System(furuta, furuta.constants_cls()))
    step_src = source.split("def step(")[1].split("\ndef ")[0]
    statements = [s.strip() for s in step_src.splitlines()[1:] if " = " in s and "= x" not in s]
    statements = [s for s in statements if not s.startswith("(")]
    assert 740 <= len(statements) <= 780


def test_only_a_hinge_that_turns_against_its_parents_rotation_tumbles() -> None:
    """The inertial force goes to the parent in the parent's axes only where the hinge's axis is
    not structurally along the parent's rotation: never for a root or a planar chain (whose bits
    stay), the Furuta's pendulum (x against the arm's z) always."""
    from pendular_envs import kernels as kmod

    tape = kmod._Tape()
    w = tape.input("w", kmod._STATE)
    assert not dynamics._tumbling((0.0, 0.0, 1.0), dynamics.ZERO)
    assert not dynamics._tumbling((0.0, 0.0, 1.0), (0.0, 0.0, w))
    assert dynamics._tumbling((1.0, 0.0, 0.0), (0.0, 0.0, w))
    assert dynamics._tumbling((0.0, 1.0, 0.0), (0.0, 0.0, w))
    assert dynamics._tumbling((0.0, 0.0, 1.0), (w, 0.0, w))
    assert not dynamics._tumbling((1.0, 0.0, 0.0), (w, 0.0, 0.0))
