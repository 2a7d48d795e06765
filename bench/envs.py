"""Env step rates next to Gymnasium's classic-control envs, and twin rollout throughput.

Usage::

    .venv/bin/python bench/envs.py [--steps 20000] [--repeats 7]

Every env is built with ``gym.make`` (so it runs with the wrappers users get: OrderEnforcing
and PassiveEnvChecker; Gymnasium's envs also TimeLimit, while a pendular env owns its horizon and
its spec has no ``max_episode_steps``) and stepped with pre-sampled random
actions, resetting at the end of each episode (resets are part of the rate).  The
envs are timed in interleaved repeats in one process and the medians reported,
because the machine is shared and noisy.  Gymnasium's Pendulum-v1 and Acrobot-v1
are different models (see docs) but the same kind of system: the target is at
least half of their step rate.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import torch

import pendular_envs

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import time_interleaved  # noqa: E402  (a sibling module, not a package)

PAIRS = (
    ("pendulum", "pendular/Pendulum-v0", "Pendulum-v1"),
    ("acrobot", "pendular/Acrobot-v0", "Acrobot-v1"),
)


@dataclass
class StepRate:
    env_id: str
    steps_per_s: float  # median over repeats
    spread: tuple[float, float]  # min, max over repeats


def time_steps(env: gym.Env, actions: list) -> float:
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        try:
            _, _, terminated, truncated, _ = env.step(a)
        except FloatingPointError:  # pendular_envs.DivergenceError: full-torque random actions
            terminated = True  # overflow the acrobot in 3 of 300 episodes; a new episode, as at its end
        if terminated or truncated:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


def step_rates(env_ids: list[str], steps: int, repeats: int) -> dict[str, StepRate]:
    envs = {i: gym.make(i) for i in env_ids}
    actions = {}
    for i, env in envs.items():
        env.action_space.seed(0)
        actions[i] = [env.action_space.sample() for _ in range(steps)]
    samples: dict[str, list[float]] = {i: [] for i in env_ids}
    for _ in range(repeats):  # interleaved, so drifts in machine load hit all envs alike
        for i in env_ids:
            samples[i].append(time_steps(envs[i], actions[i]))
    return {i: StepRate(i, statistics.median(s), (min(s), max(s))) for i, s in samples.items()}


@dataclass
class RolloutRate:
    robot: str
    batch: int
    horizon: int
    forward_ms: float  # median wall time of one batched rollout + cost, no grad
    backward_ms: float  # median wall time of rollout + cost + backward to the controls


def rollout_rate(env_id: str, batch: int, horizon: int, repeats: int) -> RolloutRate:
    twin = gym.make(env_id).unwrapped.twin
    gen = torch.Generator().manual_seed(0)
    x0 = twin.x0.expand(batch, twin.nx).clone()
    controls = torch.rand(batch, horizon, twin.nu, generator=gen, dtype=torch.float64) * 10 - 5

    @torch.no_grad()
    def forward() -> None:
        twin.trajectory_cost(x0, controls)

    def backward() -> None:
        twin.trajectory_cost(x0, controls.clone().requires_grad_(True)).sum().backward()

    timings = time_interleaved({"forward": forward, "backward": backward}, repeats)
    return RolloutRate(
        robot=twin.system.robot.name,
        batch=batch,
        horizon=horizon,
        forward_ms=timings["forward"].median_ms,
        backward_ms=timings["backward"].median_ms,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="env steps per repeat")
    parser.add_argument("--repeats", type=int, default=7, help="repeats (medians reported)")
    args = parser.parse_args()

    ids = [i for _, ours, theirs in PAIRS for i in (ours, theirs)]
    rates = step_rates(ids, args.steps, args.repeats)
    print(f"pendular_envs {pendular_envs.__version__}, gymnasium {gym.__version__}, torch {torch.__version__}")
    print(f"torch threads {torch.get_num_threads()}; {args.steps} steps x {args.repeats} repeats\n")
    print("| env | steps/s (median) | min-max | vs Gymnasium |")
    print("|---|---|---|---|")
    for _, ours, theirs in PAIRS:
        r, g = rates[ours], rates[theirs]
        ratio = r.steps_per_s / g.steps_per_s
        print(f"| {ours} | {r.steps_per_s:,.0f} | {r.spread[0]:,.0f}-{r.spread[1]:,.0f} | {ratio:.2f}x |")
        print(f"| {theirs} | {g.steps_per_s:,.0f} | {g.spread[0]:,.0f}-{g.spread[1]:,.0f} | 1 |")
    # torch's intra-op threads help little at these sizes and hurt on a shared 2-core
    # machine, so the twin is timed with 1 thread and with torch's default
    default_threads = torch.get_num_threads()
    print("\n| twin | torch threads | batch x steps | rollout+cost (no grad) | traj-steps/s | + backward |")
    print("|---|---|---|---|---|---|")
    for threads in sorted({1, default_threads}):
        torch.set_num_threads(threads)
        for _, ours, _ in PAIRS:
            for batch in (1, 1000):
                r = rollout_rate(ours, batch, 50, repeats=max(args.repeats, 5))
                rate = batch * r.horizon / (r.forward_ms / 1e3)
                print(
                    f"| {r.robot} | {threads} | {batch} x {r.horizon} | {r.forward_ms:.2f} ms | {rate:,.0f} "
                    f"| {r.backward_ms:.2f} ms |"
                )
    torch.set_num_threads(default_threads)


if __name__ == "__main__":
    main()
