"""MPPI speed: one iteration vs one batched twin rollout of the same size, and vs pytorch_mppi.

Measured in one process, medians of repeated runs (the machine is shared: read ratios).
For the pendulum and the acrobot (authors'-code setting), K = 1000 samples, T = 50 steps:

* ``twin.rollout``: the torch twin's batched rollout of K sequences (the public API);
* ``numpy rollout``: the same K rollouts with their exact costs, NumPy arrays through the same
  ``System.step`` (what the agent runs);
* ``MPPI iteration``: one full iteration of :class:`agents.MPPI` (noise, clip, rollout, weights
  with adaptive temperature, update);
* ``pytorch_mppi``: one ``command()`` of pytorch_mppi 0.9 on the twin's torch dynamics, with the
  paper's exact cost (computed from its stored states in ``terminal_state_cost``).

Then quality side by side on the 49-control problems: pytorch_mppi open loop (50 iterations of
``command(shift_nominal_trajectory=False)``, sigma 10 and 3, lambda 1) vs our default MPPI.

    .venv/bin/python bench/mppi.py [--repeats 15] [--quality-seeds 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from pendular.agents import MPPI
from pendular.agents.mppi import rollout_costs

import pendular_envs  # noqa: F401  (registers the envs)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import time_interleaved  # noqa: E402  (a sibling module, not a package)

K, T = 1000, 50


def make_env(robot: str, horizon: int) -> gym.Env:
    if robot == "pendulum":
        return gym.make("pendular/Pendulum-v0", horizon=horizon)
    return gym.make("pendular/Acrobot-v0", preset="authors-code", horizon=horizon)


def exact_cost_terms(twin):
    """running / terminal cost callables giving pytorch_mppi the paper's exact J."""
    system = twin.system
    x0 = twin.x0

    def running(state, u):  # all of J is computed from the stored trajectory below
        return torch.zeros(state.shape[0], dtype=torch.float64)

    def terminal(states, actions):
        # states (M, K, T, nx) are x_1..x_T; prepend x_0 for the paper's sum_t l(x_t, u_t) + l_f(x_T)
        m, k = states.shape[:2]
        first = x0.expand(m, k, 1, -1)
        xs = torch.cat([first, states[:, :, :-1]], dim=2)
        stage = system.stage_cost(xs.unbind(-1), actions.unbind(-1)).sum(-1)
        return stage + system.final_cost(states[:, :, -1].unbind(-1))

    return running, terminal


def pytorch_mppi_agent(env, sigma: float, seed: int, horizon: int):
    try:
        from pytorch_mppi import MPPI as TorchMPPI
    except ImportError as exc:
        raise ImportError('pytorch_mppi is not installed: pip install -e ".[bench]"') from exc

    base = env.unwrapped
    twin = base.twin
    design = twin.resolve_design(None)
    running, terminal = exact_cost_terms(twin)
    torch.manual_seed(seed)  # pytorch_mppi samples from torch's global generator
    limit = torch.tensor([base.max_torque], dtype=torch.float64)
    return TorchMPPI(
        lambda x, u: twin._step(x, u, design),
        running,
        twin.nx,
        noise_sigma=torch.eye(twin.nu, dtype=torch.float64) * sigma**2,
        num_samples=K,
        horizon=horizon,
        terminal_state_cost=terminal,
        lambda_=1.0,
        u_min=-limit,
        u_max=limit,
    )


def speed(robot: str, repeats: int) -> dict:
    env = make_env(robot, T)
    base = env.unwrapped
    twin, system = base.twin, base.system
    rng = np.random.default_rng(0)
    controls = rng.normal(0.0, 10.0, size=(K, T, twin.nu))
    x0 = np.array(system.start)
    x0_t = twin.x0.expand(K, -1).clone()
    controls_t = torch.as_tensor(controls)
    columns = np.ascontiguousarray(controls.transpose(1, 2, 0))  # (T, nu, K), the agent's layout
    design = base.design
    agent = MPPI(env, num_samples=K, seed=0, mode="open-loop")
    u = np.zeros((T, twin.nu))
    fns = {
        "twin_rollout_ms": lambda: twin.rollout(x0_t, controls_t),
        "numpy_rollout_ms": lambda: rollout_costs(system, design, x0, columns),
        "mppi_iteration_ms": lambda: agent._iterate(system, design, x0, u, agent.sigma, with_nominal=False),
    }
    try:
        tm = pytorch_mppi_agent(env, 10.0, 0, T)
        state = twin.x0
        fns["pytorch_mppi_iteration_ms"] = lambda: tm.command(state, shift_nominal_trajectory=False)
    except ImportError:
        pass
    # round-robin after a warm-up call each, so that load hits all alike
    out = {name: timing.median_ms for name, timing in time_interleaved(fns, repeats, warmup=1).items()}
    out.setdefault("pytorch_mppi_iteration_ms", float("nan"))
    return out


def quality(robot: str, seeds: int) -> dict:
    env = make_env(robot, 49)
    twin = env.unwrapped.twin
    res: dict[str, list[float]] = {}
    for sigma in (10.0, 3.0):
        costs, times = [], []
        for s in range(seeds):
            tm = pytorch_mppi_agent(env, sigma, s, 49)
            t0 = time.perf_counter()
            for _ in range(50):
                tm.command(twin.x0, shift_nominal_trajectory=False)
            times.append(time.perf_counter() - t0)
            u = tm.U.detach().clamp(-env.unwrapped.max_torque, env.unwrapped.max_torque)
            costs.append(float(twin.trajectory_cost(twin.x0, u)))
        res[f"pytorch_mppi sigma={sigma:g}"] = costs
        res[f"pytorch_mppi sigma={sigma:g} time"] = times
    costs, times = [], []
    for s in range(seeds):
        r = MPPI(env, seed=s).plan()
        costs.append(r.cost)
        times.append(r.wall_time)
    res["ours (default)"] = costs
    res["ours (default) time"] = times
    return res


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--quality-seeds", type=int, default=3)
    parser.add_argument("--robots", nargs="+", default=["pendulum", "acrobot"])
    parser.add_argument(
        "--threads", type=int, default=1, help="torch intra-op threads (2 oversubscribe this shared machine)"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)  # a benchmark script, not library code
    print(f"torch threads: {torch.get_num_threads()}; K = {K}, T = {T}; medians of {args.repeats}")
    print("| robot | twin.rollout | numpy rollout | MPPI iteration | iter / twin | iter / numpy | pytorch_mppi |")
    print("|---|---|---|---|---|---|---|")
    for robot in args.robots:
        s = speed(robot, args.repeats)
        print(
            f"| {robot} | {s['twin_rollout_ms']:.2f} ms | {s['numpy_rollout_ms']:.2f} ms | "
            f"{s['mppi_iteration_ms']:.2f} ms | {s['mppi_iteration_ms'] / s['twin_rollout_ms']:.2f} | "
            f"{s['mppi_iteration_ms'] / s['numpy_rollout_ms']:.2f} | {s['pytorch_mppi_iteration_ms']:.2f} ms |",
            flush=True,
        )
    if args.quality_seeds > 0:
        print(f"\nquality, 49 controls, seeds 0..{args.quality_seeds - 1} (exact J; time per plan)")
        for robot in args.robots:
            q = quality(robot, args.quality_seeds)
            for name, costs in q.items():
                if name.endswith("time"):
                    continue
                print(
                    f"{robot:8s} {name:24s} mean J {np.mean(costs):9.2f}  (min {np.min(costs):.2f}, "
                    f"max {np.max(costs):.2f})  {np.median(q[name + ' time']):.2f} s/plan",
                    flush=True,
                )


if __name__ == "__main__":
    main()
