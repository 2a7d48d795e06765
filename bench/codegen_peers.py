"""Candidates for the code-generation layer (issue #22 item 2): this package's structured
intermediate form printed to C (:mod:`pendular_envs.ir`, :mod:`pendular_envs.cprint`) against
CasADi's SX graph and its own C code generator, on the six robots and n-link chains.

    .venv/bin/python -m pip install -c constraints.txt -e ".[bench]"    # casadi
    .venv/bin/python bench/codegen_peers.py [--links 3 5] [--repeats 5] [--json bench/codegen_peers.json]

Both trace the same, unchanged ``System.step``, ``stage_cost`` and ``final_cost`` (our tape; CasADi
``SX`` symbols, which have the ``sin``/``cos`` methods :func:`pendular_envs.physics.trig` falls back
to), with the design's fields as inputs (ours hoists their design-only part), and generate the
two functions an iLQR solve calls:

* *linearize*: along a trajectory of ``T`` steps (the env's horizon), the next state and its
  Jacobian in ``(x, u)``, the stage cost and its gradient, and the final cost's gradient: ours
  :func:`pendular_envs.model.linearize_c.jvp_c_source` (forward mode over the nodes); CasADi
  ``jacobian``/``gradient`` of the SX graph, ``Function.map(T)``;
* *rollout*: the closed-loop rollout ``u_t = ubar_t + k_t + K_t (x_t - xbar_t)``,
  ``x_{t+1} = f(x_t, u_t)`` with its total cost: ours
  :func:`pendular_envs.model.rollout_c.rollout_c_source`; CasADi ``Function.mapaccum(T)``.

Measured per system: the C source of each (bytes, lines), its compile time (``cc`` with the flags
:func:`pendular_envs.ckernels.flags` gives our linearization, the same for CasADi's code: -O3,
``-ffp-contract=off``, -O1 past 150 kB), the median time of one linearize call and of one rollout
call through each candidate's loader (ctypes; ``casadi.external``: the model layer's share of an
iteration), and the time of one solve: 10 Gauss-Newton iLQR iterations from zero controls (the
same NumPy backward pass and backtracking over step sizes 1, 1/2, ..., 1/64 for both; the cost
Hessians constant, :func:`pendular_envs.kernels.constant_cost_hessians`), each iteration one
linearize call and one rollout call per step size tried.  Median over ``--repeats`` solves after
one warm-up; the final J of both (the same algorithm, so they agree to rounding: a check of each
one's derivatives against the other's).  JAX, the other candidate the issue names, is tried on
the same ``System.step``: the reason it fails is recorded.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROBOTS = (
    ("pendulum", "pendular/Pendulum-v0", {}),
    ("acrobot", "pendular/Acrobot-v0", {}),
    ("pendubot", "pendular/Pendubot-v0", {}),
    ("cart-pole", "pendular/CartPole-v0", {}),
    ("double pendulum", "pendular/DoublePendulum-v0", {}),
    ("Furuta", "pendular/Furuta-v0", {}),
)
ALPHAS = tuple(0.5**k for k in range(7))
ITERATIONS = 10


def compile_c(source: str, work: Path, name: str, flags: tuple[str, ...]) -> tuple[Path, float]:
    """``source`` compiled with ``flags`` as the package compiles its kernels; the compiler's wall time."""
    from pendular_envs import ckernels

    (work / f"{name}.c").write_text(source)
    t0 = time.perf_counter()
    subprocess.run(
        [ckernels.compiler() or "cc", *flags, "-o", f"{name}.so", f"{name}.c", "-lm"],
        cwd=work,
        check=True,
        capture_output=True,
    )
    return work / f"{name}.so", time.perf_counter() - t0


def size(source: str) -> dict[str, int]:
    return {"bytes": len(source.encode()), "lines": len(source.splitlines())}


class Ours:
    """The package's printed C: its linearization and closed-loop rollout kernels."""

    def __init__(self, system: Any, design: Any, horizon: int, work: Path) -> None:
        import ctypes

        from pendular_envs import ckernels
        from pendular_envs.kernels import kernels
        from pendular_envs.model.linearize_c import forward_c, hoisted_rows, jvp_c_source
        from pendular_envs.model.rollout_c import CompiledRollouts, rollout_c_source

        kern = kernels(system, "numpy")
        floats = kernels(system, "math")
        assert kern is not None and floats is not None
        code = kern.step_code
        lin_src, roll_src = jvp_c_source(code), rollout_c_source(code)
        self.sources = {"linearize": size(lin_src), "rollout": size(roll_src)}
        #: the package's flags for its linearization (the larger source): CasADi's code gets the same
        self.flags = ckernels.flags(lin_src)
        lin_so, t_lin = compile_c(lin_src, work, "ours_linearize", ckernels.flags(lin_src))
        roll_so, t_roll = compile_c(roll_src, work, "ours_rollout", ckernels.flags(roll_src))
        self.compile_s = t_lin + t_roll
        lib = ctypes.CDLL(str(lin_so))
        p, i = ctypes.c_void_p, ctypes.c_int
        lib.linearize.argtypes = [i, i, p, p, p, i, p, p, p, p, p]
        lib.linearize.restype = None
        self._lin, self._forward_c = lib.linearize, forward_c
        self._h = kern.hoist(design)
        self._roll = CompiledRollouts(ctypes.CDLL(str(roll_so)))
        self._h_roll = np.array([[float(v) for v in floats.hoist(design)] or [0.0]])
        self._hoisted_rows = hoisted_rows

    def linearize(self, states: np.ndarray, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = self._forward_c(self._lin, self._h, states[None], controls[None])
        return out.fz[0], out.lz[0], out.lf_x[0]

    def rollout(self, x0: np.ndarray, ubar: np.ndarray, gains: np.ndarray, xbar: np.ndarray) -> tuple[float, Any, Any]:
        out = self._roll.rollouts(x0[None], ubar[None], gains[None], xbar[None], self._h_roll, None, np.ones((1, 1)))
        return float(out.costs[0, 0]), out.states[0, 0], out.controls[0, 0]


class CasADi:
    """CasADi's SX graph of the same functions, its C code generator, loaded by ``casadi.external``."""

    def __init__(self, system: Any, design: Any, horizon: int, work: Path, flags: tuple[str, ...]) -> None:
        import casadi as ca

        from pendular_envs.kernels import DesignValues

        nx, nu = system.robot.nx, system.robot.nu
        fields = tuple(system.robot.design_cls.names())
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        p = ca.SX.sym("p", len(fields))
        xs, us = tuple(x[i] for i in range(nx)), tuple(u[j] for j in range(nu))
        nxt = ca.vertcat(*system.step(xs, us, DesignValues({f: p[k] for k, f in enumerate(fields)})))
        stage = system.stage_cost(xs, us)
        final = system.final_cost(xs)
        z = ca.vertcat(x, u)
        lin = ca.Function("lin", [x, u, p], [nxt, ca.jacobian(nxt, z), stage, ca.gradient(stage, z)])
        lin_t = lin.map("lin_t", "serial", horizon, [2], [])
        fin = ca.Function("fin", [x], [final, ca.gradient(final, x)])
        ub, k, gain, xb = ca.SX.sym("ub", nu), ca.SX.sym("k", nu), ca.SX.sym("K", nu, nx), ca.SX.sym("xb", nx)
        uc = ub + k + ca.mtimes(gain, x - xb)
        ucs = tuple(uc[j] for j in range(nu))
        step = ca.vertcat(*system.step(xs, ucs, DesignValues({f: p[k_] for k_, f in enumerate(fields)})))
        cl = ca.Function("cl", [x, ub, k, gain, xb, p], [step, system.stage_cost(xs, ucs), uc])
        roll = cl.mapaccum("roll", horizon, [0], [0])
        gen = ca.CodeGenerator("casadi_kernels.c", {"with_header": False})
        for fn in (lin_t, fin, roll):
            gen.add(fn)
        gen.generate(str(work) + "/")
        src = (work / "casadi_kernels.c").read_text()
        self.sources = {"all": size(src)}
        so, self.compile_s = compile_c(src, work, "casadi_kernels", flags)
        self._lin = ca.external("lin_t", str(so))
        self._fin = ca.external("fin", str(so))
        self._roll = ca.external("roll", str(so))
        self._p = np.array([float(getattr(design, f)) for f in fields])
        self.nx, self.nu, self.horizon = nx, nu, horizon

    def linearize(self, states: np.ndarray, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        nx, nu, t = self.nx, self.nu, self.horizon
        _, jac, _, grad = self._lin(states[:-1].T, controls.T, self._p)
        fz = np.asarray(jac).reshape(nx, t, nx + nu).transpose(1, 0, 2)
        _, lfx = self._fin(states[-1])
        return fz, np.asarray(grad).T, np.asarray(lfx).ravel()

    def rollout(self, x0: np.ndarray, ubar: np.ndarray, gains: np.ndarray, xbar: np.ndarray) -> tuple[float, Any, Any]:
        nx, nu, t = self.nx, self.nu, self.horizon
        k = gains[:, :, nx]  # (T, nu)
        gain = gains[:, :, :nx].transpose(1, 0, 2).reshape(nu, t * nx)  # horizontally stacked K_t
        xs, stage, us = self._roll(x0, ubar.T, k.T, gain, xbar[:-1].T, np.tile(self._p, (t, 1)).T)
        states = np.vstack([x0, np.asarray(xs).T])
        final, _ = self._fin(states[-1])
        total = float(np.sum(np.asarray(stage))) + float(final)
        return total, states, np.asarray(us).T


def ilqr(model: Any, x0: np.ndarray, horizon: int, nu: int, lzz: np.ndarray, lfxx: np.ndarray) -> float:
    """Gauss-Newton iLQR, :data:`ITERATIONS` iterations from zero controls, backtracking over
    :data:`ALPHAS`; the same code for every model."""
    nx = x0.size
    zeros = np.zeros((horizon, nu, nx + 1))
    cost, states, controls = model.rollout(x0, np.zeros((horizon, nu)), zeros, np.zeros((horizon + 1, nx)))
    lxx, lux, luu = lzz[:nx, :nx], lzz[nx:, :nx], lzz[nx:, nx:]
    for _ in range(ITERATIONS):
        fz, lz, lfx = model.linearize(states, controls)
        gains = np.empty((horizon, nu, nx + 1))
        vx, vxx = lfx, lfxx
        for t in range(horizon - 1, -1, -1):
            a, b = fz[t, :, :nx], fz[t, :, nx:]
            qx, qu = lz[t, :nx] + a.T @ vx, lz[t, nx:] + b.T @ vx
            qxx, quu, qux = lxx + a.T @ vxx @ a, luu + b.T @ vxx @ b, lux + b.T @ vxx @ a
            sol = -np.linalg.solve(quu + 1e-9 * np.eye(nu), np.column_stack([qux, qu]))
            gains[t] = sol
            kk, kf = sol[:, :nx], sol[:, nx]
            vx = qx + kk.T @ quu @ kf + kk.T @ qu + qux.T @ kf
            vxx = qxx + kk.T @ quu @ kk + kk.T @ qux + qux.T @ kk
            vxx = 0.5 * (vxx + vxx.T)
        for alpha in ALPHAS:
            step = gains.copy()
            step[:, :, nx] *= alpha
            trial = model.rollout(x0, controls, step, states)
            if np.isfinite(trial[0]) and trial[0] < cost:
                cost, states, controls = trial
                break
    return cost


def try_jax(system: Any) -> str:
    """Whether JAX's tracer runs ``system.step`` unchanged (the reason where not)."""
    try:
        import jax
        import jax.numpy as jnp
    except ImportError:
        return "not installed"
    from pendular_envs.kernels import DesignValues

    fields = tuple(system.robot.design_cls.names())

    def step(x: Any, u: Any, p: Any) -> Any:
        nxt = system.step(tuple(x), tuple(u), DesignValues({f: p[k] for k, f in enumerate(fields)}))
        return jnp.stack(nxt)

    try:
        jax.jit(step)(jnp.zeros(system.robot.nx), jnp.zeros(system.robot.nu), jnp.ones(len(fields)))
    except Exception as exc:  # noqa: BLE001 - the reason is the result
        return f"{type(exc).__name__}: {str(exc).splitlines()[0][:160]}"
    return f"traces (jax {jax.__version__})"


def _per_call(model: Any, x0: np.ndarray, horizon: int, nu: int, calls: int = 50) -> dict[str, float]:
    """Median microseconds of one linearize call and one rollout call (the model layer's share
    of an iteration) along the zero-control trajectory."""
    nx = x0.size
    gains = np.zeros((horizon, nu, nx + 1))
    _, states, controls = model.rollout(x0, np.zeros((horizon, nu)), gains, np.zeros((horizon + 1, nx)))
    out = {}
    for key, fn in (
        ("linearize_us", lambda: model.linearize(states, controls)),
        ("rollout_us", lambda: model.rollout(x0, controls, gains, states)),
    ):
        times = []
        for _ in range(calls):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        out[key] = 1e6 * statistics.median(times)
    return out


def measure(label: str, env_id: str, kwargs: dict[str, Any], repeats: int) -> dict[str, Any]:
    import gymnasium as gym

    import pendular_envs
    from pendular_envs.kernels import constant_cost_hessians

    env = pendular_envs.unwrap(gym.make(env_id, **kwargs))
    env.reset(seed=0)
    system, design, horizon = env.system, env.design, env.horizon - 1
    out: dict[str, Any] = {"nx": system.robot.nx, "nu": system.robot.nu, "T": horizon}
    if system.state_bounds:  # the cart's track: CasADi's SX has no ``relu`` (physics.ramp's fallback)
        system = dataclasses.replace(system, state_bounds=())
        out["note"] = "state bounds' penalty dropped (both candidates)"
    hessians = constant_cost_hessians(system)
    if hessians is None:
        raise RuntimeError(f"{label}: the cost Hessians are not constant")
    x0 = np.asarray(env.state, dtype=np.float64)
    with tempfile.TemporaryDirectory() as tmp:
        ours = Ours(system, design, horizon, Path(tmp))
        models = {"ours": ours, "casadi": CasADi(system, design, horizon, Path(tmp), ours.flags)}
        out["flags"] = " ".join(ours.flags)
        for name, model in models.items():
            ilqr(model, x0, horizon, system.robot.nu, *hessians)  # warm-up
            times, cost = [], 0.0
            for _ in range(repeats):
                t0 = time.perf_counter()
                cost = ilqr(model, x0, horizon, system.robot.nu, *hessians)
                times.append(time.perf_counter() - t0)
            calls = _per_call(model, x0, horizon, system.robot.nu)
            out[name] = {
                **calls,
                "source": model.sources,
                "bytes": sum(s["bytes"] for s in model.sources.values()),
                "compile_s": model.compile_s,
                "solve_ms": 1e3 * statistics.median(times),
                "J": cost,
            }
    out["jax"] = try_jax(system)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument(
        "--links", type=int, nargs="*", default=[3, 5], help="n-link chains to add (every joint driven)"
    )
    parser.add_argument("--robots", nargs="*", default=None, help="labels of the six robots to run (default all)")
    parser.add_argument("--repeats", type=int, default=5, help="timed solves per candidate (median)")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args()
    try:
        import casadi
    except ImportError:
        sys.exit('codegen_peers.py needs CasADi: .venv/bin/python -m pip install -e ".[bench]"')
    problems = [r for r in ROBOTS if args.robots is None or r[0] in args.robots]
    problems += [(f"{n}-link chain", "pendular/NLinkPendulum-v0", {"links": n}) for n in args.links]
    results = {}
    for label, env_id, kwargs in problems:
        r = results[label] = measure(label, env_id, kwargs, args.repeats)
        o, c = r["ours"], r["casadi"]
        print(
            f"{label:16s} C kB ours {o['bytes'] / 1e3:7.1f} casadi {c['bytes'] / 1e3:7.1f} | compile s ours "
            f"{o['compile_s']:5.2f} casadi {c['compile_s']:5.2f} | solve ms ours {o['solve_ms']:7.2f} casadi "
            f"{c['solve_ms']:7.2f} | linearize us {o['linearize_us']:6.0f} / {c['linearize_us']:6.0f} | rollout us "
            f"{o['rollout_us']:5.0f} / {c['rollout_us']:5.0f} | J {o['J']:.9g} / {c['J']:.9g} | jax: {r['jax']}",
            flush=True,
        )
    if args.json is not None:
        meta = {
            "command": "bench/codegen_peers.py",
            "machine": f"{platform.machine()}, Python {platform.python_version()}",
        }
        meta["casadi"] = casadi.__version__
        args.json.write_text(json.dumps({**meta, "results": results}, indent=1) + "\n")


if __name__ == "__main__":
    main()
