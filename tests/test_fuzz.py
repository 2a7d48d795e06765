"""Property-based fuzzing of every registered robot (hypothesis): env keywords, designs inside and
outside their bounds, start states and actions.

Properties: no step returns a non-finite number (it raises ``DivergenceError`` instead); every
step that returns is the system's own ``f(x, u)`` and stage cost (generic physics, not the env's
kernels), so an episode's return is -J with a finite J; every other failure is a ``ValueError``
whose message names the parameter at fault; a planner never returns NaN. The robots come from
Gymnasium's registry (every ``pendular/...`` id), so a robot registered later is fuzzed without
touching this file. About 10,000 cases in all, split among the robots (the total stays the same
however many there are).
"""

from __future__ import annotations

import functools
import math
import re
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pendular_envs
from pendular_envs import DivergenceError
from pendular_envs.envs import env_keywords

ROBOT_IDS = sorted(i for i in gym.registry if i.startswith("pendular/"))
#: examples per property, over all robots together
TOTALS = {"keywords": 3600, "episodes": 6000, "planners": 400}
#: keywords that take objects, not values (their own tests cover them)
NOT_FUZZED = {"cost", "render_mode"}


def _examples(prop: str) -> int:
    return math.ceil(TOTALS[prop] / len(ROBOT_IDS))


def _fuzz_settings(prop: str) -> Any:
    return settings(
        max_examples=_examples(prop),
        deadline=None,
        derandomize=True,  # the same cases on every run: CI failures reproduce
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )


@functools.cache
def _base(env_id: str) -> pendular_envs.PendularEnv:
    return pendular_envs.unwrap(gym.make(env_id))


@functools.cache
def _keywords(env_id: str) -> list[str]:
    return [k for k in env_keywords(_base(env_id).robot) if k not in NOT_FUZZED]


def _names(message: str, names: Any) -> bool:
    """Whether ``message`` names one of ``names`` as a word (``m`` in "PendulumDesign.m must ...")."""
    return any(re.search(rf"(?<![A-Za-z0-9_]){re.escape(n)}(?![A-Za-z0-9_])", message) for n in names)


# ---- values: mostly plausible, some extreme, some of the wrong type ----------------------------------
def _reals(lo: float = 1e-3, hi: float = 1e3) -> st.SearchStrategy[float]:
    return st.one_of(
        st.floats(lo, hi),
        st.floats(-1e300, 1e300, allow_nan=False),
        st.sampled_from([0.0, -0.0, -1.0, 1e-300, 1e300, math.inf, -math.inf, math.nan]),
    )


_junk = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=3),
    st.lists(st.floats(-2, 2), max_size=2),
    st.complex_numbers(max_magnitude=10),
    st.integers(-3, 60).map(np.int64),
)


def _value_for(name: str, design_names: tuple[str, ...]) -> st.SearchStrategy[Any]:
    if name in design_names:
        return st.one_of(_reals(1e-2, 30), _junk)
    if name == "integrator":
        return st.one_of(st.sampled_from(["euler", "rk4", "RK4", ""]), _junk)
    if name == "horizon":
        return st.one_of(st.integers(-2, 60), st.integers(1, 60).map(np.int64), _junk)
    if name == "substeps":
        return st.one_of(st.integers(-2, 16), st.integers(1, 16).map(np.int64), _junk)
    if name == "dt":
        return st.one_of(st.floats(1e-3, 0.5), _reals(), _junk)
    if name == "preset":
        return st.one_of(st.sampled_from(["paper", "authors-code", "other"]), _junk)
    if name == "start":
        return st.one_of(st.lists(st.floats(-10, 10), min_size=1, max_size=5), _junk)
    return st.one_of(_reals(1e-2, 100), _junk)


@functools.cache
def _env_keywords(env_id: str) -> st.SearchStrategy[dict[str, Any]]:
    """Any subset of the env's keywords, each with a value (built once: strategies are costly)."""
    design_names = _base(env_id).robot.design_cls.names()
    values = {n: _value_for(n, design_names) for n in _keywords(env_id)}
    return st.fixed_dictionaries({}, optional=values)


# ---- property 1: construction ---------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ROBOT_IDS)
def test_env_keywords_make_an_env_or_a_value_error_naming_them(env_id):
    @_fuzz_settings("keywords")
    @given(kwargs=_env_keywords(env_id))
    def check(kwargs: dict[str, Any]) -> None:
        try:
            env = gym.make(env_id, **kwargs)
        except ValueError as exc:
            assert _names(str(exc), kwargs), f"{kwargs}: {exc}"
            return
        base = pendular_envs.unwrap(env)
        obs, _ = env.reset(seed=0)
        assert obs.shape == (base.robot.nx,) and np.all(np.isfinite(obs))
        for name in base.robot.design_cls.names():
            assert isinstance(getattr(base.design, name), float)

    check()


# ---- property 2: episodes -------------------------------------------------------------------------
_ENVS: dict[tuple[str, str, float], gym.Env] = {}


def _env(env_id: str, integrator: str, dt: float) -> gym.Env:
    """Envs made once per (robot, integrator, dt): making one traces its kernels (~0.1 s)."""
    key = (env_id, integrator, dt)
    if key not in _ENVS:
        _ENVS[key] = gym.make(env_id, integrator=integrator, dt=dt, horizon=12).unwrapped
    return _ENVS[key]


@functools.cache
def _episode(env_id: str) -> st.SearchStrategy[dict[str, Any]]:
    """An episode: integrator, dt, some design fields, a start state (or none), actions."""
    base = _base(env_id)
    design_cls = base.robot.design_cls
    design = {}
    for name in design_cls.names():
        lo, hi = design_cls.field_info(name)["bounds"]
        design[name] = st.one_of(
            st.floats(lo, hi),  # inside the co-design box
            st.floats(hi, 50 * hi),  # outside it, still physical
            st.floats(1e-6, lo),
            st.sampled_from([0.0, -1.0, math.inf, math.nan, 1e-300, 1e300]),  # not physical
        )
    # start states and actions: hypothesis picks their kind and scale, a seeded NumPy generator
    # their values (drawing each number through hypothesis costs more than the whole episode)
    return st.fixed_dictionaries(
        {
            "integrator": st.sampled_from(["euler", "rk4", "semi-implicit"]),
            "dt": st.sampled_from([0.01, 0.1, 0.5]),
            "design": st.fixed_dictionaries({}, optional=design),
            "state": st.one_of(st.none(), st.tuples(st.sampled_from(STATE_KINDS), st.sampled_from(SCALES))),
            "actions": st.tuples(st.sampled_from(ACTION_KINDS), st.sampled_from(SCALES), st.integers(1, 12)),
            "seed": st.integers(0, 2**32 - 1),
        }
    )


STATE_KINDS = ("uniform", "huge", "non-finite", "wrong-size")
ACTION_KINDS = ("uniform", "bang-bang", "non-finite", "wrong-size", "complex", "mixed")
SCALES = (0.1, 1.0, 10.0, 60.0, 1e6, 1e300)


def _state(kind: str, scale: float, nx: int, rng: np.random.Generator) -> np.ndarray:
    if kind == "uniform":
        return rng.uniform(-scale, scale, nx)
    if kind == "huge":
        return rng.uniform(-1, 1, nx) * 1e200
    if kind == "non-finite":
        x = rng.uniform(-scale, scale, nx)
        x[rng.integers(nx)] = rng.choice([np.nan, np.inf, -np.inf])
        return x
    return rng.uniform(-scale, scale, int(rng.choice([1, nx + 1])))


def _actions(kind: str, scale: float, n: int, nu: int, rng: np.random.Generator) -> list[Any]:
    out: list[Any] = []
    for t in range(n):
        k = rng.choice(ACTION_KINDS[:5]) if kind == "mixed" else kind
        if k == "uniform":
            out.append(rng.uniform(-scale, scale, nu))
        elif k == "bang-bang":
            out.append(np.full(nu, scale if t % 2 else -scale))
        elif k == "non-finite":
            out.append(np.full(nu, rng.choice([np.nan, np.inf, -np.inf])))
        elif k == "wrong-size":
            out.append(rng.uniform(-1, 1, int(rng.choice([0, nu + 1]))))
        else:
            out.append(rng.uniform(-scale, scale, nu) + 1j * rng.uniform(-1, 1, nu))
    return out


@pytest.mark.parametrize("env_id", ROBOT_IDS)
def test_episodes_step_finite_or_raise_a_documented_error(env_id):
    @_fuzz_settings("episodes")
    @given(case=_episode(env_id))
    def check(case: dict[str, Any]) -> None:
        env = _env(env_id, case["integrator"], case["dt"])
        rng = np.random.default_rng(case["seed"])
        options: dict[str, Any] = {"design": case["design"]}
        if case["state"] is not None:
            options["state"] = _state(*case["state"], env.robot.nx, rng)
        try:
            env.reset(seed=0, options=options)
        except ValueError as exc:
            assert _names(str(exc), [*case["design"], "state"]), f"{options}: {exc}"
            return
        system, design = env.system, env.design
        x = tuple(float(v) for v in env.state)
        total_reward, cost = 0.0, 0.0  # the episode's return, and J from the system's own functions
        for action in _actions(*case["actions"], env.robot.nu, rng):
            try:
                obs, reward, terminated, truncated, info = env.step(action)
            except DivergenceError:
                return  # documented: the simulation diverged (the step was not applied)
            except ValueError as exc:
                assert _names(str(exc), ["action"]), f"{action}: {exc}"
                continue
            assert np.all(np.isfinite(obs)) and math.isfinite(reward), f"{case}: obs {obs}, reward {reward}"
            assert np.all(np.abs(info["torque"]) <= env.max_torque)
            # values: the step is the system's x_{t+1} = f(x_t, u_t) and its reward minus the stage
            # cost (plus the final cost at the horizon), through the generic physics, not the kernels
            u = tuple(float(v) for v in np.atleast_1d(info["torque"]))
            step_cost = float(system.stage_cost(x, u))
            x = tuple(float(v) for v in system.step(x, u, design))
            if truncated:
                step_cost += float(system.final_cost(x))
            assert math.isfinite(step_cost), f"{case}: J not finite"
            np.testing.assert_allclose(obs, x, rtol=1e-9, atol=1e-12, err_msg=str(case))
            assert reward == pytest.approx(-step_cost, rel=1e-9, abs=1e-12), case
            total_reward += reward
            cost += step_cost
            x = tuple(float(v) for v in obs)
            if truncated:
                assert env.elapsed_steps == system.horizon
                assert total_reward == pytest.approx(-cost, rel=1e-9, abs=1e-12)  # return = -J
                return

    check()


# ---- property 3: planners never return NaN -------------------------------------------------------
@pytest.mark.parametrize("env_id", ROBOT_IDS)
def test_planners_never_return_nan(env_id):
    from pendular.agents import ILQR, MPPI

    @_fuzz_settings("planners")
    @given(case=_episode(env_id), planner=st.sampled_from(["ilqr", "mppi"]))
    def check(case: dict[str, Any], planner: str) -> None:
        env = gym.make(env_id, integrator=case["integrator"], dt=case["dt"], horizon=4)
        rng = np.random.default_rng(case["seed"])
        try:
            agent = (
                ILQR(env, max_iterations=3) if planner == "ilqr" else MPPI(env, num_samples=16, iterations=2, seed=0)
            )
            x0 = None if case["state"] is None else _state(*case["state"], env.unwrapped.robot.nx, rng)
            result = agent.plan(x0=x0, design=case["design"] or None)
        except ValueError as exc:  # a bad start state or design, named
            assert _names(str(exc), [*case["design"], "x0", "state", "design"]), f"{case}: {exc}"
            return
        for name in ("states", "controls"):
            assert not np.isnan(np.asarray(getattr(result, name))).any(), f"{planner} {case}: NaN {name}"
        assert not math.isnan(float(result.cost)), f"{planner} {case}"
        assert np.all(np.isfinite(result.controls))

    check()
