"""Single iLQR solves against Crocoddyl's DDP on the same problems, in one run (issue 12).

Usage::

    .venv/bin/python bench/ilqr_peers.py                 # 15 warm repeats per solver, writes bench/ilqr_peers.json
    .venv/bin/python bench/ilqr_peers.py --repeats 5 --no-json
    git worktree add /tmp/before COMMIT && .venv/bin/python bench/ilqr_peers.py --baseline /tmp/before

Problems: the paper's pendulum (49 controls) and the acrobot in the authors' setting (49
controls), as bench/agents.py times them.  Ours: the default ``ILQR(env).plan()`` (zero, LQR, random and
the two pumping starts in one batch since main after 54d3989; zero, LQR, random before, the runs in
bench/RESULTS.md) and, for the same work as a single-start peer, ``starts=("zero",)``.

Crocoddyl (``pip install crocoddyl "pin==4.0.0"``; pin 4.1.0 drops gravity in its forward
dynamics): ``SolverDDP`` from zero controls on Python action models of **this** discrete problem,
so that both solvers optimize the same J: the node's step and stage cost are this package's traced
kernels on Python floats (the same bits as the twin), the derivatives its forward-mode kernels (one
direction at a time on floats), the cost Hessians the constant ones.  For context, the pendulum
also with Crocoddyl's own C++ models (pinocchio on our URDF export,
``DifferentialActionModelFreeFwdDynamics`` + ``IntegratedActionModelEuler``): that is another
discretization (semi-implicit Euler where ours is explicit), so its optimum is another J and its
controls, re-scored on our model, are not a solution of ours.
Every answer is re-scored on bench/codesign_peers.py's independent NumPy model, and Crocoddyl's
J must equal ours before its time is reported.

"Warm": the median over repeats of the solve alone (our ``plan()`` includes its problem set-up and
starts; Crocoddyl's ``solve()`` excludes building its shooting problem, reported separately).
Times are ratios against ours in the same run; machine load moves both.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from pendular.agents import ILQR

import pendular_envs
from pendular_envs.kernels import bind, constant_cost_hessians, kernels

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import codesign_peers  # noqa: E402  (the independent re-scoring model)
from _timing import time_interleaved  # noqa: E402  (a sibling module, not a package)

PROBLEMS = {
    "pendulum": ("pendular/Pendulum-v0", {"horizon": 49}),
    "acrobot": ("pendular/Acrobot-v0", {"preset": "authors-code", "horizon": 49}),
}


def crocoddyl_problem(env: gym.Env) -> Any:
    """A ``crocoddyl.ShootingProblem`` of ``env``'s planning problem (exact: see the module docstring)."""
    try:
        import crocoddyl
    except ImportError as exc:
        raise SystemExit('bench/ilqr_peers.py needs crocoddyl: pip install crocoddyl "pin==4.0.0"') from exc
    base = env.unwrapped
    system = base.twin.system
    kern = kernels(system, "math")
    if kern is None:
        raise SystemExit(f"{base.robot.name}: no traced kernels, no exact Crocoddyl model")
    bound = bind(system, kern, base.design)
    hessians = constant_cost_hessians(system)
    if hessians is None:
        raise SystemExit(f"{base.robot.name}: cost Hessians not constant")
    lzz, lfxx = hessians
    nx, nu = system.nx, system.nu
    # one direction at a time on Python floats: n calls of the float kernel cost less than one
    # call with array tangents (NumPy's per-operation overhead on 3-5 element arrays)
    n = nx + nu
    directions = [tuple(1.0 if i == k else 0.0 for i in range(n)) for k in range(n)]
    step_cost, final, h = bound.step_cost, bound.final, bound.h

    class Running(crocoddyl.ActionModelAbstract):  # type: ignore[misc,name-defined]
        def __init__(self) -> None:
            crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(nx), nu, 0)

        def calc(self, data: Any, x: np.ndarray, u: np.ndarray | None = None) -> None:
            if u is None:  # Crocoddyl asks a running node for its cost at x alone: zero controls
                u = np.zeros(nu)
            nxt, cost = step_cost(tuple(x.tolist()), tuple(u.tolist()), h)
            data.xnext = np.array(nxt)
            data.cost = cost

        def calcDiff(self, data: Any, x: np.ndarray, u: np.ndarray | None = None) -> None:  # noqa: N802
            if u is None:
                u = np.zeros(nu)
            xs, us = tuple(x.tolist()), tuple(u.tolist())
            cols = [kern.step_cost_jvp(xs, us, h, d)[2:] for d in directions]
            jac = np.array([dnext for dnext, _ in cols]).T  # (nx, n)
            grad = np.array([dstage for _, dstage in cols], dtype=np.float64)
            data.Fx = jac[:, :nx]
            data.Fu = jac[:, nx:]
            data.Lx = grad[:nx]
            data.Lu = grad[nx:]
            data.Lxx = lzz[:nx, :nx]
            data.Luu = lzz[nx:, nx:]
            data.Lxu = lzz[:nx, nx:]

    class Terminal(crocoddyl.ActionModelAbstract):  # type: ignore[misc,name-defined]
        def __init__(self) -> None:
            crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(nx), nu, 0)

        def calc(self, data: Any, x: np.ndarray, u: np.ndarray | None = None) -> None:
            data.xnext = x
            data.cost = final(tuple(x.tolist()))

        def calcDiff(self, data: Any, x: np.ndarray, u: np.ndarray | None = None) -> None:  # noqa: N802
            xs = tuple(x.tolist())
            data.Lx = np.array([kern.final_jvp(xs, d)[1] for d in directions[:nx]], dtype=np.float64)
            data.Lxx = lfxx

    running = Running()
    x0 = np.asarray(system.start, dtype=np.float64)
    return crocoddyl.ShootingProblem(x0, [running] * base.horizon, Terminal())


def crocoddyl_native_problem(env: gym.Env) -> Any:
    """Crocoddyl's own C++ models of the pendulum (context, not the same problem): pinocchio's
    dynamics of our URDF export (a revolute joint: one angle coordinate, as ours, where a
    continuous joint's state would wrap the angle), ``DifferentialActionModelFreeFwdDynamics`` and
    ``IntegratedActionModelEuler`` (semi-implicit Euler, where ours is explicit), our weights
    rescaled for Crocoddyl's conventions (cost ``w r^2 / 2``, running cost integrated over ``dt``)."""
    import crocoddyl
    import pinocchio as pin

    base = env.unwrapped
    system = base.twin.system
    if system.nu != system.nx // 2:
        raise ValueError("the native models here are for fully actuated robots (the pendulum)")
    tree = pendular_envs.body_tree(env)
    urdf = pendular_envs.to_urdf(env).replace('type="continuous"', 'type="revolute"')
    urdf = urdf.replace("    <axis", '    <limit effort="1e6" velocity="1e6" lower="-1e6" upper="1e6"/>\n    <axis')
    model = pin.buildModelFromXML(urdf)
    model.gravity.linear = np.asarray(tree.gravity)
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFull(state)
    lzz, lfxx = constant_cost_hessians(system)  # Hessians = 2 x our weights
    nx, dt = system.nx, system.dt
    target = np.asarray(system.target, dtype=np.float64)

    def costs(weights: np.ndarray, control: float | None) -> Any:
        m = crocoddyl.CostModelSum(state, actuation.nu)
        x_res = crocoddyl.ResidualModelState(state, target, actuation.nu)
        m.addCost("x", crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelWeightedQuad(weights), x_res), 1.0)
        if control is not None:
            u_res = crocoddyl.ResidualModelControl(state, actuation.nu)
            act = crocoddyl.ActivationModelWeightedQuad(np.full(actuation.nu, control))
            m.addCost("u", crocoddyl.CostModelResidual(state, act, u_res), 1.0)
        return m

    running_costs = costs(np.diag(lzz)[:nx] / dt, float(lzz[nx, nx]) / dt)
    terminal_costs = costs(np.diag(lfxx).copy(), None)
    dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, running_costs)
    dam_t = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, terminal_costs)
    running = crocoddyl.IntegratedActionModelEuler(dam, dt)
    terminal = crocoddyl.IntegratedActionModelEuler(dam_t, 0.0)
    x0 = np.asarray(system.start, dtype=np.float64)
    return crocoddyl.ShootingProblem(x0, [running] * base.horizon, terminal)


def crocoddyl_solve(problem: Any, max_iterations: int) -> Any:
    import crocoddyl

    solver = crocoddyl.SolverDDP(problem)
    us = [np.zeros(problem.runningModels[0].nu)] * problem.T
    xs = problem.rollout(us)
    solver.solve(xs, us, max_iterations, True)
    return solver


def load_baseline(root: Path) -> Any:
    """The ``ILQR`` class of another checkout's ``agents/`` (e.g. ``git worktree add DIR COMMIT``),
    imported beside this one as the package ``baseline_agents``; it runs on this checkout's
    ``pendular_envs`` (kernels), so a change there speeds both up alike."""
    import importlib.util

    init = root / "agents" / "__init__.py"
    if not init.is_file():
        raise SystemExit(f"--baseline {root}: no agents/__init__.py there")
    spec = importlib.util.spec_from_file_location(
        "baseline_agents", init, submodule_search_locations=[str(init.parent)]
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["baseline_agents"] = module
    spec.loader.exec_module(module)
    return module.ILQR


def bench_problem(name: str, repeats: int, baseline: Any = None) -> dict[str, Any]:
    env_id, kwargs = PROBLEMS[name]
    env = gym.make(env_id, **kwargs)
    peer = codesign_peers.PROBLEMS[name]
    design = env.unwrapped.design.to_dict()
    ours = ILQR(env)
    single = ILQR(env, starts=("zero",))
    res, res_zero = ours.plan(), single.plan()
    t = time.perf_counter()
    problem = crocoddyl_problem(env)
    build_ms = 1e3 * (time.perf_counter() - t)
    solver = crocoddyl_solve(problem, 200)
    croc_controls = np.array(solver.us)
    j_ours = codesign_peers.rescore(peer, design, res.controls).J
    j_zero = codesign_peers.rescore(peer, design, res_zero.controls).J
    j_croc = codesign_peers.rescore(peer, design, croc_controls).J
    if not abs(j_croc - j_ours) <= 1e-6 * abs(j_ours):
        print(
            f"{name}: Crocoddyl's J {j_croc:.6f} is not ours {j_ours:.6f}: its time is not comparable", file=sys.stderr
        )
    solvers: dict[str, Any] = {
        "ours": ours.plan,
        "ours_zero_start": single.plan,
        "crocoddyl_ddp": lambda: crocoddyl_solve(problem, 200),
    }
    j = {"ours": j_ours, "ours_zero_start": j_zero, "crocoddyl_ddp": j_croc}
    iterations = {
        "ours": int(res.iterations),
        "ours_zero_start": int(res_zero.iterations),
        "crocoddyl_ddp": int(solver.iter),
    }
    own_native = None
    if baseline is not None:
        before = baseline(env)
        res_before = before.plan()
        if not np.array_equal(res_before.controls, res.controls):
            print(f"{name}: the baseline's controls differ from ours", file=sys.stderr)
        j["ours_baseline"] = codesign_peers.rescore(peer, design, res_before.controls).J
        iterations["ours_baseline"] = int(res_before.iterations)
        solvers["ours_baseline"] = before.plan
    if env.unwrapped.twin.system.nu == env.unwrapped.twin.system.nx // 2:
        native = crocoddyl_native_problem(env)
        native_solver = crocoddyl_solve(native, 200)
        j["crocoddyl_native_semi_implicit"] = codesign_peers.rescore(peer, design, np.array(native_solver.us)).J
        iterations["crocoddyl_native_semi_implicit"] = int(native_solver.iter)
        own_native = float(native_solver.cost)  # its own (semi-implicit) problem's optimum
        solvers["crocoddyl_native_semi_implicit"] = lambda: crocoddyl_solve(native, 200)
    # alternated, so that load changes hit every solver alike
    med = {k: timing.median_ms for k, timing in time_interleaved(solvers, repeats).items()}
    return {
        "problem": name,
        "env": [env_id, kwargs],
        "J": j,
        "J_ours_reported": float(res.cost),
        "J_crocoddyl_native_own_problem": own_native,
        "iterations": iterations,
        "warm_ms": med,
        "crocoddyl_problem_build_ms": build_ms,
        "ratio_ours_to_crocoddyl": med["ours"] / med["crocoddyl_ddp"],
        "ratio_zero_start_to_crocoddyl": med["ours_zero_start"] / med["crocoddyl_ddp"],
        "repeats": repeats,
    }


def versions() -> dict[str, str]:
    import importlib.metadata as md
    import platform

    out = {"python": platform.python_version()}
    for pkg in ("crocoddyl", "pin", "numpy", "torch", "pendular-codesign"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15, help="warm repeats per solver (median)")
    parser.add_argument("--problems", nargs="+", default=list(PROBLEMS), choices=list(PROBLEMS))
    parser.add_argument("--no-json", action="store_true", help="do not write bench/ilqr_peers.json")
    parser.add_argument(
        "--baseline", type=Path, default=None, help="a checkout (git worktree) whose ILQR is timed alongside"
    )
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    import torch

    torch.set_num_threads(1)
    baseline = load_baseline(args.baseline) if args.baseline is not None else None
    rows = [bench_problem(name, args.repeats, baseline) for name in args.problems]
    print("| problem | solver | J (re-scored) | iterations | warm solve | / Crocoddyl DDP (same problem) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        for k, ms in r["warm_ms"].items():
            own = r["J_crocoddyl_native_own_problem"] if k.startswith("crocoddyl_native") else None
            note = f" (its own problem: {own:.4f})" if own is not None else ""
            print(
                f"| {r['problem']} | {k} | {r['J'][k]:.4f}{note} | {r['iterations'][k]} | {ms:.2f} ms "
                f"| {ms / r['warm_ms']['crocoddyl_ddp']:.2f} |"
            )
    if not args.no_json:
        out = {
            "versions": versions(),
            "baseline": None if args.baseline is None else str(args.baseline),
            "results": rows,
        }
        (HERE / "ilqr_peers.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
