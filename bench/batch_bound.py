"""How fast can one batched iLQR call of 64 designs be, at best, against 64 separate calls?

Usage::

    .venv/bin/python bench/batch_bound.py            # pendulum and acrobot, 64 designs
    .venv/bin/python bench/batch_bound.py --quick    # 16 designs, fewer repetitions

Issue 3 asks for a batch of 64 designs in one call to be 8x faster than 64 calls.  A
batched solve must give the same result as the separate solves (a tested requirement),
so it does the same work: the same member-iterations (one derivative evaluation and one
backward pass each) and the same closed-loop rollouts.  It can only do them more cheaply
by doing many members at once.  This script counts that work in the 64 separate solves,
then measures the cheapest per-member cost of each piece at any width up to the whole
batch (rollouts: the whole batch times all step sizes).  Its lower bound on the batched
call's time assumes every piece runs at that cheapest cost, with no Python overhead and no
tail of slowly converging designs.  The bound on the speed-up, separate time divided by
that lower bound, is therefore more than any implementation of this algorithm on these
NumPy kernels can reach.  The measured batched call is printed beside it.
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from _path import HERE  # first: this file's name must not shadow the agents package

import pendular_envs  # noqa: E402,F401
from agents import ILQR  # noqa: E402
from agents.ilqr import _augment, _backward  # noqa: E402

PROBLEMS = (
    ("pendulum", "pendular/Pendulum-v0", {"horizon": 49}, ("m", "l")),
    ("acrobot authors'-code", "pendular/Acrobot-v0", {"preset": "authors-code", "horizon": 49}, ("l1", "l2")),
)


def median_time(fn: Any, reps: int) -> float:
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


class Counter:
    """Counts member-iterations and member-rollouts, wrapping an agent's own methods."""

    def __init__(self, agent: ILQR) -> None:
        self.iterations = 0
        self.rollouts = 0
        derivatives, rollouts, float_rollout = agent._derivatives, agent._rollouts, agent._float_rollout

        def count_derivatives(states: np.ndarray, *a: Any) -> Any:
            self.iterations += states.shape[0]
            return derivatives(states, *a)

        def count_rollouts(members: Any, xbar: Any, ubar: Any, gains: Any, alphas: np.ndarray, limits: Any) -> Any:
            if alphas.size > agent.settings.float_rollouts_max:  # else counted in _float_rollout
                self.rollouts += alphas.size
            return rollouts(members, xbar, ubar, gains, alphas, limits)

        def count_float(*a: Any) -> Any:
            run = float_rollout(*a)

            def counted(alpha: float) -> Any:
                self.rollouts += 1
                return run(alpha)

            return counted

        agent._derivatives = count_derivatives  # type: ignore[method-assign]
        agent._rollouts = count_rollouts  # type: ignore[method-assign]
        agent._float_rollout = count_float  # type: ignore[method-assign]


def members_of(agent: ILQR, design: dict[str, np.ndarray], rows: np.ndarray, horizon: int) -> SimpleNamespace:
    prob = agent._problem(None, {f: v[rows] for f, v in design.items()}, None, horizon)
    return SimpleNamespace(x0=prob.x0, fields=prob.fields, raw_design=prob.raw_design, index=np.arange(rows.size))


def width_costs(agent: ILQR, mem: SimpleNamespace, states: np.ndarray, controls: np.ndarray, reps: int) -> tuple:
    """Seconds per member at this width: derivatives + backward pass, NumPy rollout, float rollout."""
    system = agent.system
    w = states.shape[0]
    idx = np.arange(w)
    mu = np.full(w, agent.settings.reg_init)
    limits = agent._limits()
    lo = hi = None
    if limits is not None:
        lo, hi = limits[0] - controls, limits[1] - controls

    def iteration() -> Any:
        d = agent._derivatives(states, controls, mem.fields, mem.raw_design, idx)
        fa, la, p = _augment(d)
        return _backward(fa, la, p, mu, system.nx, system.nu, lo, hi)

    gains = iteration().gains
    alphas = np.ones((w, 1))
    args = (mem, states, controls, gains, alphas, limits)
    t_iteration = median_time(iteration, reps) / w
    t_numpy = median_time(functools.partial(agent._rollouts_numpy, *args), reps) / w
    t_float = median_time(functools.partial(agent._rollouts_float, *args), reps) / w if w <= 8 else None
    return t_iteration, t_numpy, t_float


def per_member_costs(agent: ILQR, design: dict[str, np.ndarray], plans: Any, widths: list[int], reps: int) -> dict:
    """:func:`width_costs` at each width, for members at the batch's solutions."""
    states_all, controls_all = np.asarray(plans.states), np.asarray(plans.controls)
    n_designs, horizon = controls_all.shape[0], controls_all.shape[1]
    out: dict[str, dict[int, float]] = {"iteration": {}, "rollout_numpy": {}, "rollout_float": {}}
    for w in widths:
        rows = np.arange(w) % n_designs
        mem = members_of(agent, design, rows, horizon)
        t_iteration, t_numpy, t_float = width_costs(agent, mem, states_all[rows], controls_all[rows], reps)
        out["iteration"][w] = t_iteration
        out["rollout_numpy"][w] = t_numpy
        if t_float is not None:
            out["rollout_float"][w] = t_float
    return out


def separate_solves(agent: ILQR, design: dict[str, np.ndarray]) -> None:
    n = len(next(iter(design.values())))
    for i in range(n):
        agent.plan(design={f: float(v[i]) for f, v in design.items()})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="16 designs, fewer repetitions")
    parser.add_argument("--out", default=str(HERE / "batch_bound.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    n_designs = 16 if args.quick else 64
    reps = 3 if args.quick else 7
    rows = []
    for label, env_id, kwargs, fields in PROBLEMS:
        env = gym.make(env_id, **kwargs)
        agent = ILQR(env)
        n_starts = len(agent._starts(agent._problem(None, None, None, env.unwrapped.horizon), env.unwrapped.horizon))
        base = env.unwrapped.design.to_dict()
        rng = np.random.default_rng(0)  # the sample of bench/agents.py
        design = {f: base[f] * rng.uniform(0.7, 1.3, n_designs) for f in fields}
        batch = agent.plan(design=design)  # warm-up; its plans are the states the costs are measured at
        t_batch = median_time(functools.partial(agent.plan, design=design), max(1, reps // 2))
        t_separate = median_time(functools.partial(separate_solves, agent, design), max(1, reps // 2))
        counter_agent = ILQR(env)
        counter = Counter(counter_agent)
        separate_solves(counter_agent, design)
        width = n_designs * n_starts
        n_steps = len(agent.settings.step_sizes)
        widths = sorted({1, n_starts, 8, 32, width, width * n_steps})
        cost = per_member_costs(agent, design, batch, widths, reps)
        best_iteration = min(cost["iteration"][w] for w in widths if w <= width)
        best_rollout = min(min(cost["rollout_numpy"].values()), min(cost["rollout_float"].values()))
        lower = counter.iterations * best_iteration + counter.rollouts * best_rollout
        row = {
            "problem": label,
            "designs": n_designs,
            "starts": n_starts,
            "member_iterations": counter.iterations,
            "member_rollouts": counter.rollouts,
            "per_member_iteration_s": {str(w): v for w, v in cost["iteration"].items()},
            "per_member_rollout_numpy_s": {str(w): v for w, v in cost["rollout_numpy"].items()},
            "per_member_rollout_float_s": {str(w): v for w, v in cost["rollout_float"].items()},
            "separate_s": t_separate,
            "batched_s": t_batch,
            "batched_lower_bound_s": lower,
            "speedup_measured": t_separate / t_batch,
            "speedup_bound": t_separate / lower,
        }
        rows.append(row)
        print(f"## {label}: {n_designs} designs x {n_starts} starts")
        print(f"  work of the separate solves: {counter.iterations} member-iterations, {counter.rollouts} rollouts")
        print("  width   iteration/member   NumPy rollout/member   float rollout/member")
        for w in widths:
            fl = cost["rollout_float"].get(w)
            print(
                f"  {w:5d}   {1e6 * cost['iteration'][w]:11.1f} us   {1e6 * cost['rollout_numpy'][w]:15.1f} us"
                f"   {'' if fl is None else f'{1e6 * fl:15.1f} us'}"
            )
        print(
            f"  separate {1e3 * t_separate:.0f} ms; batched: measured {1e3 * t_batch:.0f} ms "
            f"({t_separate / t_batch:.1f}x), lower bound {1e3 * lower:.0f} ms (at most {t_separate / lower:.1f}x)"
        )
    Path(args.out).write_text(json.dumps(rows, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
