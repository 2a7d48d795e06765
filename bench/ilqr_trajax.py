"""Single iLQR solves against trajax's jit-compiled iLQR on the same problems, in one process (issue 12).

Setup (trajax is not on PyPI; jax and jaxlib are)::

    .venv/bin/python -m pip install jax jaxlib
    .venv/bin/python -m pip install --no-deps "trajax @ git+https://github.com/google/trajax"
    .venv/bin/python bench/ilqr_trajax.py [--repeats 15] [--json bench/ilqr_trajax.json]

Problems: bench/ilqr_peers.py's (the paper's pendulum and the acrobot in the authors' setting, 49
controls, dt 0.1).  Trajax's ``optimizers.ilqr`` from zero controls (its default stopping rule), on
bench/codesign_peers.py's independent model written in ``jax.numpy`` (the same model that re-scores
every answer; float64: ``jax_enable_x64``), the cost ``sum_t l(x_t, u_t) + l_f(x_T)`` as
``cost(x, u, t)`` with the final state's term at ``t = T``.  Ours: the default ``ILQR(env).plan()``
(five starts in one batch) and ``starts=("zero",)``, the single-start work trajax does.

Warm times: the median over ``--repeats`` of a call after the first (trajax's first call compiles;
its time is reported on its own); process CPU time and wall time.  Both run in this process, the
solvers in turn each repeat, so machine load hits them alike.  Each answer's J is re-scored on the
independent NumPy model before its time is reported.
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

import pendular_envs  # noqa: F401  (registers the envs)

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import codesign_peers  # noqa: E402  (the independent model)
from _timing import time_interleaved  # noqa: E402
from ilqr_peers import PROBLEMS  # noqa: E402


def trajax_solver(problem: codesign_peers.Problem, batch: bool = False) -> Any:
    """A jitted ``U0 -> (U, obj, iterations)`` of trajax's iLQR on ``problem`` at its initial design;
    ``batch``: ``(U0, designs) -> ...`` over a batch of designs (``{field: (B,)}``) with ``jax.vmap``."""
    try:
        import jax
        import jax.numpy as jnp
        from trajax import optimizers
    except ImportError as exc:  # pragma: no cover - optional peer
        raise SystemExit(f"this benchmark needs jax and trajax ({exc}); see the module docstring") from None
    jax.config.update("jax_enable_x64", True)
    step = codesign_peers.step_fn(problem, jnp)
    horizon = problem.horizon

    def cost(x: Any, u: Any, t: Any) -> Any:
        stage = codesign_peers.state_cost(problem, x)
        return jnp.where(t == horizon, stage, stage + codesign_peers.CONTROL_WEIGHT * jnp.sum(u**2))

    x0 = jnp.array(problem.start, dtype=jnp.float64)

    def solve_at(u0: Any, design: dict[str, Any]) -> Any:
        def dynamics(x: Any, u: Any, t: Any) -> Any:
            return jnp.stack(step(x, u, design))

        out = optimizers.ilqr(cost, dynamics, x0, u0)
        return out[1], out[2], out[6]

    if batch:
        solve_batch = jax.jit(jax.vmap(solve_at, in_axes=(None, 0)))

        def run_batch(u0: np.ndarray, designs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
            u, obj, _ = solve_batch(jnp.asarray(u0), {k: jnp.asarray(v) for k, v in designs.items()})
            return np.asarray(u.block_until_ready()), np.asarray(obj)

        return run_batch
    solve = jax.jit(lambda u0: solve_at(u0, dict(problem.initial)))

    def run(u0: np.ndarray) -> tuple[np.ndarray, float, int]:
        u, obj, iterations = solve(jnp.asarray(u0))
        return np.asarray(u.block_until_ready()), float(obj), int(iterations)

    return run


#: the designs of a batch: bench/agents.py's (within +-30 % of the env's design, two fields
#: scaled independently, seed 0)
BATCH_FIELDS = {"pendulum": ("m", "l"), "acrobot": ("l1", "l2")}


def bench_batch(name: str, n_designs: int, repeats: int) -> dict[str, Any]:
    """``n_designs`` designs in one call: ours (one batched ``plan``) and trajax (``jax.vmap``)."""
    env_id, kwargs = PROBLEMS[name]
    problem = codesign_peers.PROBLEMS[name]
    env = gym.make(env_id, **kwargs)
    ours = ILQR(env)
    base = env.unwrapped.design.to_dict()
    rng = np.random.default_rng(0)
    partial = {f: base[f] * rng.uniform(0.7, 1.3, n_designs) for f in BATCH_FIELDS[name]}
    designs = {f: np.asarray(partial.get(f, np.full(n_designs, base[f])), dtype=np.float64) for f in problem.initial}
    trajax = trajax_solver(problem, batch=True)
    u0 = np.zeros((problem.horizon, 1))
    t0 = time.perf_counter()
    trajax(u0, designs)
    first = time.perf_counter() - t0
    calls = {"ours": lambda: ours.plan(design=partial), "trajax vmap": lambda: trajax(u0, designs)}
    timing = time_interleaved(calls, repeats, warmup=1, alternate=True)
    ours_j = np.asarray(timing["ours"].result.cost)
    trajax_j = np.asarray(timing["trajax vmap"].result[1])
    return {
        "designs": n_designs,
        "trajax first call (compile) [s]": first,
        "ours wall median [ms]": 1e3 * timing["ours"].median,
        "trajax vmap wall median [ms]": 1e3 * timing["trajax vmap"].median,
        "ours sum of J": float(ours_j.sum()),
        "trajax sum of J": float(trajax_j.sum()),
        "designs where trajax's J is higher by > 1e-6": int(np.sum(trajax_j > ours_j * (1 + 1e-6))),
        "designs where ours is higher by > 1e-6": int(np.sum(ours_j > trajax_j * (1 + 1e-6))),
    }


def bench_problem(name: str, repeats: int) -> dict[str, Any]:
    env_id, kwargs = PROBLEMS[name]
    problem = codesign_peers.PROBLEMS[name]
    env = gym.make(env_id, **kwargs)
    ours, single = ILQR(env), ILQR(env, starts=("zero",))
    trajax = trajax_solver(problem)
    u0 = np.zeros((problem.horizon, 1))
    t0 = time.perf_counter()
    trajax(u0)
    first = time.perf_counter() - t0
    calls = {"ours (default starts)": ours.plan, "ours (zero start)": single.plan, "trajax": lambda: trajax(u0)}
    out: dict[str, Any] = {"trajax first call (compile) [s]": first}
    for clock, timer in (("cpu", time.process_time), ("wall", time.perf_counter)):
        timing = time_interleaved(calls, repeats, warmup=1, alternate=True, clock=timer)
        for label, t in timing.items():
            out.setdefault(label, {})[f"{clock} median [ms]"] = 1e3 * t.median
            out[label][f"{clock} min [ms]"] = 1e3 * t.best
    for label, result in (("ours (default starts)", ours.plan()), ("ours (zero start)", single.plan())):
        out[label]["J"] = codesign_peers.rescore(problem, problem.initial, result.controls).J
        out[label]["iterations"] = int(result.iterations)
    u, obj, iterations = trajax(u0)
    out["trajax"].update(J=codesign_peers.rescore(problem, problem.initial, u).J, objective=obj, iterations=iterations)
    return out


def _line(row: dict[str, Any]) -> str:
    return ", ".join(f"{k} {v:.4f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--problems", nargs="+", choices=sorted(PROBLEMS), default=sorted(PROBLEMS, reverse=True))
    parser.add_argument("--batch", type=int, default=64, help="designs of the batched comparison (0: none)")
    parser.add_argument("--json", default=None, help="write the results here")
    args = parser.parse_args(argv)
    import jax

    results = {"versions": {"jax": jax.__version__}, "problems": {}}
    for name in args.problems:
        print(f"ilqr_trajax: {name} ...", file=sys.stderr)
        results["problems"][name] = r = bench_problem(name, args.repeats)
        print(f"{name}: trajax first call {r['trajax first call (compile) [s]']:.2f} s")
        for label, row in r.items():
            if isinstance(row, dict):
                print(f"  {label:22s} {_line(row)}")
        if args.batch:
            b = results["problems"][name]["batch"] = bench_batch(name, args.batch, max(1, args.repeats // 5))
            print(f"  batch: {_line(b)}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
