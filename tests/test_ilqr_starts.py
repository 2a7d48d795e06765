"""The iLQR's energy-pumping starts (agents/pumping.py) and the multi-start's tie rule."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from pendular.agents import DEFAULT_STARTS, FAST_STARTS, ILQR, ROBUST_STARTS
from pendular.agents.pumping import KICK_STEPS, pumping_controls

import pendular_envs  # noqa: F401  (registers the envs)
from pendular_envs import kinematics
from pendular_envs.model.pump_c import mechanical_energy

OLD_STARTS = ("zero", "lqr", "random")


def test_default_starts_are_the_robust_set_and_paper_codesign_takes_the_fast_one():
    from pendular.train.codesign import CoDesign, CodesignConfig

    env = gym.make("pendular/Pendulum-v0")
    assert ILQR(env).settings.starts == DEFAULT_STARTS == ROBUST_STARTS == (*OLD_STARTS, "pump+", "pump-")
    assert FAST_STARTS == OLD_STARTS
    assert CoDesign(CodesignConfig(env="pendulum"))._controller_for(0).settings.starts == ROBUST_STARTS
    paper = CoDesign(CodesignConfig(env="pendulum", method="paper"))._controller_for(0)
    assert paper.settings.starts == FAST_STARTS


def total_energy(system, x, design) -> float:
    e = kinematics.energy(system.robot, tuple(float(v) for v in x), design, system.constants)
    return float(e.kinetic + e.potential)


# designs whose gravity torque m g l (19.6, 29.4 and 118 N m) is of the order of the push (50 N m)
# or above it (then only pumping swings it up); far below it the kick alone overshoots the
# target energy and the law does not settle (the start is still a swing for the iLQR to refine)
@pytest.mark.parametrize("design", [{"m": 1.0, "l": 2.0}, {"m": 2.0, "l": 1.5}, {"m": 8.0, "l": 1.5}])
def test_pumping_controls_swing_the_pendulum_up_to_the_target_energy(design):
    env = gym.make("pendular/Pendulum-v0", **design)
    base = env.unwrapped
    system = base.system
    push = np.asarray(base.action_space.high, dtype=np.float64)
    e_target = total_energy(system, system.target, base.design)
    e_start = total_energy(system, system.start, base.design)
    controls = {}
    for direction in (1.0, -1.0):
        u = pumping_controls(system, np.array([system.start]), [base.design], push, direction, system.horizon)[0]
        controls[direction] = u
        np.testing.assert_array_equal(u[:KICK_STEPS], np.broadcast_to(direction * push, (KICK_STEPS, push.size)))
        assert np.all(np.abs(u) <= push)
        # oracle: the env's own rollout of these controls, energy from the body tree
        env.reset()
        energies = [e_start]
        for ut in u:
            env.step(ut)
            energies.append(total_energy(system, base.state, base.design))
        # from hanging at rest to the upright state's energy level, and held near it (the
        # median over the second half of the horizon)
        assert e_start < e_target
        held = float(np.median(energies[len(energies) // 2 :]))
        assert abs(held - e_target) <= 0.05 * (e_target - e_start)
    # from rest at the bottom the two directions mirror
    np.testing.assert_allclose(controls[-1.0], -controls[1.0], rtol=0, atol=1e-9)


def test_added_starts_keep_the_results_where_they_reach_the_same_minimum():
    # the paper problems: the pump starts reach the same minima as the LQR start (pendulum:
    # 1207.17296053 from pump+, 2e-9 below LQR's 1207.17296263, within the convergence
    # tolerance); the earlier start's result is kept bit for bit
    for env in (
        gym.make("pendular/Pendulum-v0", horizon=49),
        gym.make("pendular/Acrobot-v0", preset="authors-code", horizon=49),
        gym.make("pendular/Acrobot-v0"),
    ):
        new, old = ILQR(env, starts=ROBUST_STARTS).plan(), ILQR(env, starts=OLD_STARTS).plan()
        assert new.info["start_costs"].shape == (5,)
        assert new.cost == old.cost and new.info["start"] == old.info["start"] == "lqr"
        np.testing.assert_array_equal(new.controls, old.controls)


def _registry_systems():
    from pendular_envs import ROBOTS
    from pendular_envs.systems import System

    return [System(robot, robot.constants_cls()) for _, robot in sorted(ROBOTS.items())]


def _designs(system, rng, n):
    names = system.robot.design_cls.names()
    values = {f: rng.uniform(0.3, 3.0, n) for f in names}
    floats = [SimpleNamespace(**{f: float(v[b]) for f, v in values.items()}) for b in range(n)]
    return floats, SimpleNamespace(**values)


@pytest.mark.parametrize("system", _registry_systems(), ids=lambda s: s.robot.name)
def test_traced_energy_is_the_body_tree_kinematics_bit_for_bit(system):
    from pendular_envs.kernels import kernels

    rng = np.random.default_rng(3)
    fn = mechanical_energy(system)
    floats, arrays = _designs(system, rng, 6)
    x = rng.normal(0.0, 3.0, (6, system.nx))
    k = kernels(system, "math")
    traced = k.state_function("mechanical_energy", fn)
    assert traced is not None
    for b, design in enumerate(floats):
        xb = tuple(x[b].tolist())
        (e,) = traced.evaluate(xb, traced.hoist(design))
        ref = kinematics.energy(system.robot, xb, design, system.constants)
        assert type(e) is float and e == ref.kinetic + ref.potential
    arr = kernels(system, "numpy").state_function("mechanical_energy", fn)
    xs = tuple(x[:, i].copy() for i in range(system.nx))
    (e,) = arr.evaluate(xs, arr.hoist(arrays))
    ref = kinematics.energy(system.robot, xs, arrays, system.constants)
    np.testing.assert_array_equal(e, ref.kinetic + ref.potential)


@pytest.mark.parametrize("system", _registry_systems(), ids=lambda s: s.robot.name)
def test_pumping_controls_are_those_of_the_generic_kinematics(system, monkeypatch):
    # oracle: the same law with the energy from the generic body-tree kinematics (the fallback
    # path, forced by a kernel that traces no state function), bit for bit: the compiled
    # rollout and the traced Python-float path; a push of 1e5 N m diverges some
    from pendular.agents import pumping

    from pendular_envs.kernels import Kernels

    rng = np.random.default_rng(4)
    floats, _ = _designs(system, rng, 6)
    x0 = rng.normal(0.0, 1.0, (6, system.nx))

    def run():
        return [
            pumping_controls(system, x0, floats, np.full(system.nu, push), d, 30)
            for push in (7.0, 1e5)
            for d in (1.0, -1.0)
        ]

    assert pumping._pump_c(system, x0, floats, np.full(system.nu, 7.0), 1.0, 30) is not None
    compiled = run()
    monkeypatch.setenv("PENDULAR_KERNELS", "python")
    traced = run()
    monkeypatch.setattr(Kernels, "state_function", lambda self, name, fn: None)
    generic = run()
    assert all(np.any(c != 0.0) for c in generic[:2])  # the push of 7 N m: no problem diverges at once
    for a, b, c in zip(compiled, traced, generic):
        np.testing.assert_array_equal(a, c)
        np.testing.assert_array_equal(b, c)
