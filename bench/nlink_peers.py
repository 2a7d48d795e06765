"""The n-link pendulum's single iLQR solve against Crocoddyl's box-FDDP on its native pinocchio model.

    .venv/bin/python bench/nlink_peers.py [--links 2 3 4 5 6 7] [--repeats 5] [--json out.json]

Issue 21's target: fully actuated ``pendular/NLinkPendulum-v0`` (``links=n``), horizon 50, dt 0.1,
``integrator="semi-implicit"`` on our side, ``IntegratedActionModelEuler`` (semi-implicit Euler) on
Crocoddyl's, over ``DifferentialActionModelFreeFwdDynamics`` of pinocchio's model of our URDF export
(:func:`ilqr_peers.crocoddyl_native_problem`: analytical derivatives, our weights in Crocoddyl's
conventions), the env's torque limits as Crocoddyl's control bounds (``SolverBoxFDDP``: ours is a
box-constrained DDP too), both from zero controls at the hanging start.  Ours: ``ILQR(env,
starts=("zero",))`` (the same single start) and the default ``ILQR(env)`` (five starts in one batch).

Both answers are re-scored on one model, ours (the semi-implicit step and the cost on floats), each
with its own feedback gains about its own trajectory (closed loop: the open-loop re-scoring, also
written to the json, amplifies the two models' per-step differences of ~1e-14 into O(10 %) of J from
n = 3); Crocoddyl's own optimum is printed beside its re-scored J.  Crocoddyl's plain ``SolverFDDP``
(no bounds) runs too: where no bound is active at the optimum it solves the same problem.  Warm: the
median of ``--repeats`` interleaved solves (our ``plan()`` includes its set-up and starts; Crocoddyl's
``solve()`` excludes building the shooting problem).  Needs the ``bench`` extra
(``pip install -c constraints.txt "pin==4.0.0" crocoddyl``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from pendular.agents import ILQR

import pendular_envs  # noqa: F401  (registers the envs)
from pendular_envs import ckernels

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _timing import time_interleaved  # noqa: E402  (a sibling module, not a package)
from ilqr_peers import crocoddyl_native_problem  # noqa: E402


def rescore(
    env: gym.Env, controls: np.ndarray, states: np.ndarray | None = None, gains: np.ndarray | None = None
) -> float:
    """``J`` of a solution on our model: the system's step and costs on floats from its start, with
    ``u_t = clip(controls_t + gains_t (x_t - states_t))`` (open loop where ``gains`` is ``None``)."""
    base = env.unwrapped
    system, design = base.twin.system, base.design
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    x = np.array(system.start, dtype=np.float64)
    total = 0.0
    for t, u in enumerate(np.asarray(controls, dtype=np.float64)):
        if gains is not None and states is not None:
            u = np.clip(u + gains[t] @ (x - states[t]), low, high)
        uu = tuple(float(v) for v in u)
        total += float(system.stage_cost(tuple(x), uu))
        x = np.array(system.step(tuple(float(v) for v in x), uu, design), dtype=np.float64)
    return total + float(system.final_cost(tuple(x)))


def fddp(problem: Any, max_iterations: int, bounded: bool) -> Any:
    """Crocoddyl's FDDP (``bounded``: its box variant, the running model's ``u_lb``/``u_ub``) from zero controls."""
    import crocoddyl

    solver = crocoddyl.SolverBoxFDDP(problem) if bounded else crocoddyl.SolverFDDP(problem)
    us = [np.zeros(problem.runningModels[0].nu)] * problem.T
    solver.solve(problem.rollout(us), us, max_iterations, False)
    return solver


CROCODDYL = {"crocoddyl_box_fddp": True, "crocoddyl_fddp": False}  # name -> bounded


def bench_links(n: int, repeats: int) -> dict[str, Any]:
    env = gym.make("pendular/NLinkPendulum-v0", links=n, integrator="semi-implicit", horizon=50)
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    problem = crocoddyl_native_problem(env)
    running = problem.runningModels[0]  # one model for every node
    running.u_lb, running.u_ub = low, high
    # one thread, as ours: its default (OpenMP over the nodes, 2 here) made solves 10-300x slower and
    # erratic on the shared cores (measured at n = 2: 3-840 ms against 2.8 ms)
    problem.nthreads = 1
    ours, single = ILQR(env), ILQR(env, starts=("zero",))
    ours.plan()
    ckernels.pending_builds()  # a fresh cache: time the optimized libraries, not the quick builds
    res, res_zero = ours.plan(), single.plan()
    # each solution with its own feedback (Crocoddyl's convention: u = us - K (x - xs))
    loops = {"ours": (res.controls, res.states, res.gains)}
    loops["ours_zero_start"] = (res_zero.controls, res_zero.states, res_zero.gains)
    iterations = {"ours": int(res.iterations), "ours_zero_start": int(res_zero.iterations)}
    solvers: dict[str, Any] = {"ours": ours.plan, "ours_zero_start": single.plan}
    own = {}
    for name, bounded in CROCODDYL.items():
        croc = fddp(problem, 200, bounded)
        loops[name] = (np.array(croc.us), np.array(croc.xs), -np.array(croc.K))
        iterations[name], own[name] = int(croc.iter), float(croc.cost)
        solvers[name] = lambda bounded=bounded: fddp(problem, 200, bounded)
    warm = {k: t.median_ms for k, t in time_interleaved(solvers, repeats).items()}
    at_bound = np.isclose(np.abs(res.controls), high, rtol=1e-9).any()
    return {
        "links": n,
        "J": {k: rescore(env, *loop) for k, loop in loops.items()},
        "J_open_loop": {k: rescore(env, loop[0]) for k, loop in loops.items()},
        "J_crocoddyl_own": own,
        "J_ours_reported": float(res.cost),
        "ours_at_a_bound": bool(at_bound),
        "iterations": iterations,
        "warm_ms": warm,
        "repeats": repeats,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--links", type=int, nargs="+", default=list(range(2, 8)))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    import torch

    torch.set_num_threads(1)
    print("| n | solver | J (re-scored on ours, closed loop) | iterations | warm solve ms | / box-FDDP |")
    print("|---:|---|---:|---:|---:|---:|")
    rows = []
    for n in args.links:
        r = bench_links(n, args.repeats)
        rows.append(r)
        for k, ms in r["warm_ms"].items():
            note = f" (own {r['J_crocoddyl_own'][k]:.4f})" if k in CROCODDYL else ""
            ratio = ms / r["warm_ms"]["crocoddyl_box_fddp"]
            print(f"| {n} | {k} | {r['J'][k]:.4f}{note} | {r['iterations'][k]} | {ms:.2f} | {ratio:.2f} |", flush=True)
        print(f"| {n} | (ours at a torque bound: {r['ours_at_a_bound']}) | | | | |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
