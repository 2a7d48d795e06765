"""Random full-range actions (what RL exploration applies): how many episodes diverge, and why.

Usage::

    .venv/bin/python bench/random_actions.py [--env pendubot furuta cartpole] [--episodes 300]
        [--substeps 1 2 3 4 8] [--limit 50 40] [--design m1=0.5 m2=0.5] [--preset NAME] [--reference 64]

Each episode is what the env runs for RL: ``gym.make(id)`` (the default design and task unless
``--design``/``--limit`` say otherwise), ``reset(seed=k)``, ``action_space.seed(k)``, then
uniform random actions over the whole action box for the episode's steps; an episode
*diverges* when the env raises :class:`pendular_envs.DivergenceError` (a state overflows to
inf / NaN).  Per setting (integrator substeps per control step x control limit) it prints:

- **diverged**: episodes that diverged, of those run;
- **peak**: the median over episodes of the episode's peak |joint speed| over its finite steps;
- **step error**: the integrator's one-control-step error from the *reference* trajectory's
  states (the largest |component| difference over the episode; median and max over
  episodes).  The reference runs the same actions on ``--reference`` RK4 substeps per control
  step (the motion itself, converged); its diverged count and peak speeds are printed first.

If the reference follows every episode and only the coarse integrator overflows, the
divergence is numerical: one integrator step too long for the speeds the torques reach.  If
the reference overflows too, the motion itself is too fast (the limits are the cause).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

import pendular_envs
from pendular_envs import ROBOTS, DivergenceError


@dataclass(frozen=True)
class Episode:
    """One random-action episode."""

    states: list[tuple[float, ...]]
    """The states visited, the start first (up to the last finite one)."""
    actions: list[tuple[float, ...]]
    """The actions applied (one per state after the start; the last one too if it diverged)."""
    diverged: bool
    """Whether the env ended it with a DivergenceError."""

    def peak_speed(self, nq: int) -> float:
        """Peak |joint speed| over the finite states."""
        return max(max(abs(v) for v in x[nq:]) for x in self.states)


def make_env(name: str, substeps: int, limit: float | None, design: dict[str, float], preset: str | None = None) -> Any:
    """The robot's env (its defaults or ``preset``'s, ``design`` fields and ``limit`` on every
    control) at ``substeps`` integrator steps per control step."""
    robot = ROBOTS[name]
    kwargs: dict[str, Any] = dict(design, **({} if preset is None else {"preset": preset}))
    if limit is not None:
        kwargs[robot.limit_keyword] = limit
    env = gym.make(robot.env_id, **kwargs)
    base = pendular_envs.unwrap(env)
    base.system = dataclasses.replace(base.system, substeps=substeps)
    return env


def run_episodes(env: Any, episodes: int) -> list[Episode]:
    """``episodes`` seeded uniform random-action episodes of ``env`` (episode k: seed k)."""
    out = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=episode)
        env.action_space.seed(episode)
        states, actions, diverged, truncated = [tuple(obs)], [], False, False
        while not truncated:
            action = env.action_space.sample()
            actions.append(tuple(float(a) for a in action))
            try:
                obs, _, _, truncated, _ = env.step(action)
            except DivergenceError:
                diverged = True
                break
            states.append(tuple(obs))
        out.append(Episode(states, actions, diverged))
    return out


def step_error(env: Any, reference: list[Episode]) -> list[float]:
    """Per reference episode, the largest one-control-step error of ``env``'s integrator from
    the reference's states with its actions (inf where the step overflows)."""
    base = pendular_envs.unwrap(env)
    system, design = base.system, base.design
    errors = []
    for ep in reference:
        worst = 0.0
        for x, u, want in zip(ep.states, ep.actions, ep.states[1:]):
            try:
                got = system.step(x, u, design)
                worst = max(worst, max(abs(a - b) for a, b in zip(got, want)))
            except (ArithmeticError, ValueError):
                worst = float("inf")
        errors.append(worst)
    return errors


def _design(pairs: list[str]) -> dict[str, float]:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"--design takes FIELD=VALUE pairs, got {pair!r}")
        out[key] = float(value)
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["pendubot", "furuta", "cartpole"], choices=sorted(ROBOTS))
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--substeps", type=int, nargs="+", default=None, help="default: 1 and the robot's own")
    parser.add_argument("--limit", type=float, nargs="+", default=None, help="default: the robot's own limits")
    parser.add_argument("--design", nargs="*", default=[], metavar="FIELD=VALUE", help="design fields (all --env)")
    parser.add_argument("--preset", default=None, help="the env's preset (robots with presets; all --env)")
    parser.add_argument("--reference", type=int, default=64, help="RK4 substeps per control step of the reference")
    args = parser.parse_args(argv)
    for name in ("episodes", "reference"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    design = _design(args.design)
    print("robot | limit | substeps | diverged | peak speed (median) | step error from the reference (median / max)")
    for name in args.env:
        robot = ROBOTS[name]
        for limit in args.limit or [None]:
            shown = "default" if limit is None else f"{limit:g}"
            reference = run_episodes(make_env(name, args.reference, limit, design, args.preset), args.episodes)
            peaks = [ep.peak_speed(robot.nq) for ep in reference]
            print(
                f"{name} | {shown} | reference {args.reference} | {sum(ep.diverged for ep in reference)}"
                f"/{len(reference)} | {statistics.median(peaks):.1f} (max {max(peaks):.1f}) | -",
                flush=True,
            )
            for n in args.substeps or sorted({1, robot.substeps}):
                env = make_env(name, n, limit, design, args.preset)
                got = run_episodes(env, args.episodes)
                speed = statistics.median(ep.peak_speed(robot.nq) for ep in got)
                errors = step_error(env, reference)
                print(
                    f"{name} | {shown} | {n} | {sum(ep.diverged for ep in got)}/{len(got)} | {speed:.1f} | "
                    f"{statistics.median(errors):.3g} / {max(errors):.3g}",
                    flush=True,
                )
                print(f"  done {name} limit={shown} substeps={n}", file=sys.stderr)


if __name__ == "__main__":
    main()
