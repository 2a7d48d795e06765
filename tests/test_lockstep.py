"""train/lockstep.py: tasks' planner calls merged into batched iLQR calls, each task given exactly
what its own planner returns (every field, the cost history's length included), exceptions
handed back, the rounds' bookkeeping."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from pendular.agents import ILQR
from pendular.train.lockstep import Lockstep, Request, merged_plan

FIELDS = ("cost", "controls", "states", "gains", "iterations", "converged")


def _same(got: object, want: object) -> None:
    for name in FIELDS:
        a, b = getattr(got, name), getattr(want, name)
        assert type(a) is type(b), name  # a batched call's arrays, an unbatched call's numbers
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), name)
    assert len(got.cost_history) == len(want.cost_history)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(np.array(got.cost_history), np.array(want.cost_history))  # type: ignore[attr-defined]
    for key in ("start", "start_costs", "regularization", "feedforward", "settings"):
        np.testing.assert_array_equal(np.asarray(got.info[key], dtype=object), np.asarray(want.info[key], dtype=object))  # type: ignore[attr-defined]


def _planners(limits: list[float]) -> list[ILQR]:
    return [ILQR(gym.make("pendular/Pendulum-v0", max_torque=v), control_limits="env") for v in limits]


def test_merged_requests_equal_each_planner_alone() -> None:
    planners = _planners([6.0, 15.0, 40.0])
    design = {"m": np.array([0.5, 1.0]), "l": np.array([1.5, 0.9])}
    # an unbatched request, a batched one and one batched by its warm start only
    warm = planners[0].plan().controls
    kwargs = [{"design": {"m": 1.0, "l": 1.0}}, {"design": design}, {"design": {"m": 0.8, "l": 1.2}}]
    kwargs[2]["design"] = {"m": np.array([0.8]), "l": np.array([1.2])}
    requests = [Request(p, kw, p._limits()) for p, kw in zip(planners, kwargs)]
    for got, req in zip(merged_plan(requests), requests):
        _same(got, req.planner.plan(**req.kwargs))
    # a planner with a box of its own setting joins the others' call (its settings reported as its own)
    planners.append(ILQR(gym.make("pendular/Pendulum-v0"), control_limits=(-9.0, 9.0)))
    with_warm = [Request(p, {"warm_start": warm}, p._limits()) for p in planners]
    for got, req in zip(merged_plan(with_warm), with_warm):
        _same(got, req.planner.plan(**req.kwargs))


def test_tasks_in_lockstep_get_their_own_planners_results() -> None:
    limits = [5.0, 12.0, 30.0, 8.0]

    def task(planner: object, k: int):  # noqa: ANN202 - k solves, each warm-started from the last
        out, warm = [], None
        for j in range(k):
            res = planner.plan(design={"m": 1.0 + 0.1 * j, "l": 1.0}, **({} if warm is None else {"init": warm}))  # type: ignore[attr-defined]
            out.append(res)
            warm = res.controls
        return out

    counts = [3, 1, 2, 3]
    alone = [task(p, k) for p, k in zip(_planners(limits), counts)]
    lockstep = Lockstep()
    shared = [lockstep.planner(p) for p in _planners(limits)]
    together = lockstep.run([lambda p=p, k=k: task(p, k) for p, k in zip(shared, counts)])
    for got, want in zip(together, alone):
        assert len(got) == len(want)
        for a, b in zip(got, want):
            _same(a, b)
    # round 1: 4 cold solves in one call; round 2: 3 tasks' init solves; round 3: 2
    assert [(r.requests, r.calls) for r in lockstep.rounds] == [(4, 1), (3, 1), (2, 1)]


def test_a_failing_task_raises_after_the_others_end() -> None:
    lockstep = Lockstep()
    planner = lockstep.planner(_planners([10.0])[0])
    finished = []

    def bad() -> None:
        planner.plan(design={"m": -1.0, "l": 1.0})  # a bad design: the planner's ValueError

    def good() -> float:
        finished.append(True)
        return 1.0

    with pytest.raises(ValueError, match="m"):
        lockstep.run([bad, good])
    assert finished == [True]
    # outside a run a proxy solves alone
    assert planner.plan().cost == _planners([10.0])[0].plan().cost
