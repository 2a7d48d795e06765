"""A box per problem in one batched iLQR solve (``plan(control_limits=(lo (B, nu), hi (B, nu)))``):
every problem's result is its own solve's, to the bit, on the compiled whole-solve, the Python
loop over the compiled kernels and the Python loop over the model's NumPy array rollouts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from pendular.agents import ILQR

from pendular_envs import ckernels

FIELDS = ("cost", "controls", "states", "gains", "iterations", "converged")

#: the robots: the pendulum (pumping starts), the cart-pole (a random start wins some) and the
#: acrobot (two states per joint, one control at the elbow)
CASES = [
    ("pendular/Pendulum-v0", {}),
    ("pendular/CartPole-v0", {}),
    ("pendular/Acrobot-v0", {"preset": "authors-code", "horizon": 49}),
]


def _planner(env: gym.Env, path: str, **settings: object) -> ILQR:
    planner = ILQR(env, **settings)
    if path != "fused":
        planner._fused = lambda: None  # type: ignore[method-assign]
    if path == "numpy rollouts":  # the compiled rollouts off: every rollout as one NumPy loop
        forward = planner._forward()
        forward._compiled_swaps, forward.compiled = ckernels.swaps(), None
    return planner


def _paths() -> list[str]:
    python = ["numpy rollouts"]
    return ["fused", "loop", *python] if ckernels.backend() == "c" else python


def _assert_row(batch: object, row: int, one: object) -> None:
    for name in FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(batch, name))[row], np.asarray(getattr(one, name)), name)
    assert batch.info["start"][row] == one.info["start"]  # type: ignore[attr-defined]
    np.testing.assert_array_equal(batch.info["start_costs"][row], one.info["start_costs"])  # type: ignore[attr-defined]


@pytest.mark.parametrize("path", _paths())
@pytest.mark.parametrize(("env_id", "kwargs"), CASES)
def test_a_box_per_problem_equals_the_separate_solves(env_id: str, kwargs: dict, path: str) -> None:
    env = gym.make(env_id, **kwargs)
    nu = env.action_space.shape[0]
    # tight boxes (clipped swing-ups, the pumping push follows the box) and one loose box
    hi = np.array([[5.0] * nu, [12.0] * nu, [40.0] * nu, [3.0] * nu])
    lo = -hi
    lo[1] = -7.0  # an asymmetric box
    planner = _planner(env, path, control_limits=(-1.0, 1.0))  # the setting's box is overridden
    if path == "fused":
        assert planner._fused() is not None
    batch = planner.plan(control_limits=(lo, hi))
    assert np.shape(batch.cost) == (4,)
    controls = np.asarray(batch.controls)
    assert np.all(controls <= hi[:, None]) and np.all(controls >= lo[:, None])
    assert np.unique(np.round(np.asarray(batch.cost), 6)).size == 4  # the boxes matter
    for b in range(4):
        _assert_row(batch, b, _planner(env, path, control_limits=(lo[b], hi[b])).plan())


@pytest.mark.parametrize("path", _paths())
def test_boxes_with_designs_and_warm_starts_equal_the_separate_solves(path: str) -> None:
    env = gym.make("pendular/Pendulum-v0")
    design = {"m": np.array([0.5, 1.0, 2.0]), "l": np.array([1.5, 1.0, 0.8])}
    hi = np.array([[8.0], [15.0], [30.0]])
    planner = _planner(env, path)
    first = planner.plan(design=design, control_limits=(-hi, hi))
    warm = np.asarray(first.controls) * 0.8
    for kind in ("init", "warm_start"):
        batch = planner.plan(design=design, control_limits=(-hi, hi), **{kind: warm})
        for b in range(3):
            one = _planner(env, path, control_limits=(-hi[b], hi[b])).plan(
                design={k: float(v[b]) for k, v in design.items()}, **{kind: warm[b]}
            )
            _assert_row(batch, b, one)


def test_one_box_per_call_is_the_settings_box_to_the_bit() -> None:
    env = gym.make("pendular/Acrobot-v0", preset="authors-code", horizon=49)
    box = (np.array([-6.0]), np.array([6.0]))
    setting = ILQR(env, control_limits=box).plan()
    per_call = ILQR(env).plan(control_limits=box)
    for name in FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(per_call, name)), np.asarray(getattr(setting, name)), name)
    # a box per problem, all equal: the batch is the shared box's
    rows = ILQR(env).plan(control_limits=(np.full((2, 1), -6.0), np.full((2, 1), 6.0)))
    for b in range(2):
        _assert_row(rows, b, setting)


def test_bad_boxes_name_the_parameter_and_the_allowed_values() -> None:
    planner = ILQR(gym.make("pendular/Pendulum-v0"))
    design = {"m": np.array([0.5, 1.0]), "l": np.array([1.0, 1.0])}
    with pytest.raises(ValueError, match=r"control_limits hi must be a number or have shape \(1,\) or \(B, 1\)"):
        planner.plan(control_limits=(-1.0, np.ones((2, 2))))
    with pytest.raises(ValueError, match="batch sizes of x0, design, init, warm_start and control_limits must agree"):
        planner.plan(design=design, control_limits=(-np.ones((3, 1)), np.ones((3, 1))))
    with pytest.raises(ValueError, match=r"control_limits must have lo <= hi, got lo \[\[2.0\], \[-1.0\]\]"):
        planner.plan(design=design, control_limits=(np.array([[2.0], [-1.0]]), 1.0))
    with pytest.raises(ValueError, match="control_limits lo must not be NaN"):
        planner.plan(control_limits=(np.nan, 1.0))
    with pytest.raises(ValueError, match=r"control_limits must be a pair \(lo, hi\)"):
        planner.plan(control_limits=5.0)
