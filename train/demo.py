"""``pendular demo``: roll out a torque sequence in an env and write a GIF."""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import pendular_envs


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="roll out a simple bang-bang swing in an env and write a GIF")
    p.add_argument("--env", default="pendulum", help="pendulum, acrobot or a registered id")
    p.add_argument("--out", default="runs/demo", help="output directory")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    env_id = pendular_envs.resolve_env_id(args.env)
    env = gym.make(env_id, render_mode="rgb_array")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    obs, _ = env.reset(seed=0)
    frames = [np.asarray(env.render())]
    total = 0.0
    done = False
    # bang-bang on the last joint's velocity pumps energy; 10 N m spins the acrobot
    # so fast that RK4 at dt = 0.1 diverges, so it gets a gentler push
    amplitude = 2.0 if pendular_envs.unwrap(env).robot.name == "acrobot" else 10.0
    while not done:
        action = np.array([amplitude * np.sign(obs[-1] if abs(obs[-1]) > 1e-9 else 1.0)])
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        frames.append(np.asarray(env.render()))
        done = terminated or truncated
    from pendular_envs.rendering import save_gif

    path = save_gif(frames, out / "demo.gif", fps=env.metadata["render_fps"])
    print(f"{env_id}: J = {-total:.2f}; wrote {path}")
    return 0
