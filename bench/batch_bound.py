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
batch (see :func:`lower_bound`; rollouts may also try several step sizes at once).  Its
lower bound on the batched call's time assumes every piece runs at that cheapest cost,
with no Python overhead and no tail of slowly converging designs.  The bound on the speed-up, separate time divided by
that lower bound, is therefore more than any implementation of this algorithm on these
NumPy kernels can reach.  The measured batched call is printed beside it.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from pendular.agents import ILQR
from pendular.agents.ilqr_backward import augment as _augment
from pendular.agents.ilqr_backward import backward as _backward
from pendular.agents.ilqr_problem import Members

import pendular_envs  # noqa: F401

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _timing import time_calls  # noqa: E402  (a sibling module, not a package)

PROBLEMS = (
    ("pendulum", "pendular/Pendulum-v0", {"horizon": 49}, ("m", "l")),
    ("acrobot authors'-code", "pendular/Acrobot-v0", {"preset": "authors-code", "horizon": 49}, ("l1", "l2")),
)


class Counter:
    """Counts member-iterations and member-rollouts, wrapping an agent's own methods."""

    def __init__(self, agent: ILQR) -> None:
        self.iterations = 0
        self.rollouts = 0
        forward = agent._forward()
        derivatives, rollouts = agent._derivatives, forward.rollouts

        def count_derivatives(states: np.ndarray, *a: Any) -> Any:
            self.iterations += states.shape[0]
            return derivatives(states, *a)

        def count_rollouts(members: Any, xbar: Any, ubar: Any, gains: Any, alphas: np.ndarray, limits: Any) -> Any:
            self.rollouts += alphas.size
            return rollouts(members, xbar, ubar, gains, alphas, limits)

        agent._derivatives = count_derivatives  # type: ignore[method-assign]
        forward.rollouts = count_rollouts  # type: ignore[method-assign]


def members_of(agent: ILQR, design: dict[str, np.ndarray], rows: np.ndarray, horizon: int) -> Members:
    prob = agent._problem(None, {f: v[rows] for f, v in design.items()}, None, horizon)
    return Members(x0=prob.x0, fields=prob.fields, raw_design=prob.raw_design, index=np.arange(rows.size))


def width_costs(
    agent: ILQR, mem: Members, states: np.ndarray, controls: np.ndarray, reps: int, iterations: bool
) -> tuple:
    """Seconds per member at this width: derivatives + backward pass (if ``iterations``), NumPy
    rollout."""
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
    t_iteration = time_calls(iteration, reps).median / w if iterations else None
    forward = agent._forward()
    t_numpy = time_calls(functools.partial(forward.rollouts_numpy, *args), reps).median / w
    return t_iteration, t_numpy


def per_member_costs(
    agent: ILQR, design: dict[str, np.ndarray], plans: Any, widths: list[int], width: int, reps: int
) -> dict:
    """:func:`width_costs` at each width (iterations up to ``width``), members at the batch's solutions."""
    states_all, controls_all = np.asarray(plans.states), np.asarray(plans.controls)
    n_designs, horizon = controls_all.shape[0], controls_all.shape[1]
    out: dict[str, dict[int, float]] = {"iteration": {}, "rollout_numpy": {}}
    for w in widths:
        rows = np.arange(w) % n_designs
        mem = members_of(agent, design, rows, horizon)
        t_iteration, t_numpy = width_costs(agent, mem, states_all[rows], controls_all[rows], reps, w <= width)
        if t_iteration is not None:
            out["iteration"][w] = t_iteration
        out["rollout_numpy"][w] = t_numpy
    return out


def lower_bound(counter: Counter, cost: dict, width: int, n_steps: int) -> tuple[float, dict[str, float]]:
    """Least time of a batched call that does the separate solves' work (see the module docstring).

    Per member-iteration: one derivative evaluation and backward pass at the cheapest
    per-member cost of any width up to the whole batch (``width``), and rollouts either
    (a) the ``r`` that the separate solves needed on average, each at the cheapest cost of
    any width up to ``width``, or (b) ``s >= 2`` step sizes tried at once for
    every member, ``s`` rollouts at the cost of width ``s * width``; whichever is cheaper
    (more step sizes needed than tried are not charged).
    """
    r = counter.rollouts / counter.iterations
    it = min(v for w, v in cost["iteration"].items() if w <= width)
    one = min(v for w, v in cost["rollout_numpy"].items() if w <= width)
    spec = min(s * cost["rollout_numpy"][s * width] for s in range(2, n_steps + 1))
    roll = min(r * one, spec)
    return counter.iterations * (it + roll), {"iteration": it, "rollouts": roll, "rollouts_per_iteration": r}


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
        t_batch = time_calls(functools.partial(agent.plan, design=design), max(1, reps // 2)).median
        t_separate = time_calls(functools.partial(separate_solves, agent, design), max(1, reps // 2)).median
        counter_agent = ILQR(env)
        counter = Counter(counter_agent)
        separate_solves(counter_agent, design)
        width = n_designs * n_starts
        n_steps = len(agent.settings.step_sizes)
        wide = [width * k for k in range(2, n_steps + 1)]
        widths = sorted({1, n_starts, 8, 32, width, *wide})
        cost = per_member_costs(agent, design, batch, widths, width, reps)
        lower, parts = lower_bound(counter, cost, width, n_steps)
        row = {
            "problem": label,
            "designs": n_designs,
            "starts": n_starts,
            "member_iterations": counter.iterations,
            "member_rollouts": counter.rollouts,
            "per_member_iteration_s": {str(w): v for w, v in cost["iteration"].items()},
            "per_member_rollout_numpy_s": {str(w): v for w, v in cost["rollout_numpy"].items()},
            "separate_s": t_separate,
            "batched_s": t_batch,
            "batched_lower_bound_s": lower,
            "bound_per_member_iteration_s": parts,
            "speedup_measured": t_separate / t_batch,
            "speedup_bound": t_separate / lower,
        }
        rows.append(row)
        print(f"## {label}: {n_designs} designs x {n_starts} starts")
        print(f"  work of the separate solves: {counter.iterations} member-iterations, {counter.rollouts} rollouts")
        print("  width   iteration/member   NumPy rollout/member")
        for w in widths:
            it = cost["iteration"].get(w)
            print(
                f"  {w:5d}   {'' if it is None else f'{1e6 * it:11.1f} us':>14s}   "
                f"{1e6 * cost['rollout_numpy'][w]:15.1f} us"
            )
        print(
            f"  separate {1e3 * t_separate:.0f} ms; batched: measured {1e3 * t_batch:.0f} ms "
            f"({t_separate / t_batch:.1f}x), lower bound {1e3 * lower:.0f} ms (at most {t_separate / lower:.1f}x)"
        )
        print(
            f"  bound per member-iteration: derivatives + backward {1e6 * parts['iteration']:.1f} us, rollouts "
            f"{1e6 * parts['rollouts']:.1f} us ({parts['rollouts_per_iteration']:.2f} needed per member-iteration)"
        )
    Path(args.out).write_text(json.dumps(rows, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
