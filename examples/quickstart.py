"""A five-minute tour: envs, the twin's design gradient, planners, co-design.

    .venv/bin/python examples/quickstart.py

Every step prints what it computed; tests/test_examples.py runs this file.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from pendular.agents import ILQR, evaluate
from pendular.train.codesign import CoDesign, CodesignConfig

import pendular_envs  # noqa: F401  (registers the envs)
from pendular_envs import PendulumDesign


def main() -> None:
    # 1. The paper's pendulum as a Gymnasium env; its return is exactly -J.
    env = gym.make("pendular/Pendulum-v0", horizon=49)
    base = env.unwrapped
    print("design:", base.design, "| horizon:", base.horizon, "| max torque:", base.max_torque)

    # 2. iLQR plans on the env's torch twin; the env pays the same cost for the plan.
    plan = ILQR(env).plan()
    print(f"iLQR: J = {plan.cost:.4f} in {plan.iterations} iterations (paper: 1207.17)")
    obs, _ = env.reset(seed=0)
    ret = sum(env.step(u)[1] for u in plan.controls)
    print(f"the env's return for the plan: {ret:.4f} (= -J)")

    # 3. The twin is differentiable in the design: dJ/dm with the controls held at u*.
    m = torch.tensor(1.0, dtype=torch.float64, requires_grad=True)
    l = torch.sqrt(4.0 / m)  # the paper's constraint: m l^2 constant
    twin = base.twin
    j = twin.trajectory_cost(twin.x0, torch.as_tensor(plan.controls), PendulumDesign(m=m, l=l))
    (grad,) = torch.autograd.grad(j, m)
    print(f"dJ/dm at the optimum (envelope theorem): {float(grad):.4f} (float64; FACTS: 185.539)")

    # 4. One evaluation harness for every agent (planners, SB3 models, zero torque).
    result = evaluate(lambda e: ILQR(e), "pendulum", env_kwargs={"horizon": 49})
    print(f"evaluate(ILQR): J = {result.J_mean:.4f}, success = {result.success_rate:.0%}")

    # 5. Co-design: by default trust-region Newton on the re-solved J*, to a KKT certificate ...
    codesign = CoDesign(CodesignConfig(env="pendulum", env_kwargs={"horizon": 49})).run(progress=False)
    d = codesign.final_design
    print(f"co-design: J {codesign.initial_cost:.2f} -> {codesign.final_cost:.2f}, m = {d['m']:.4f}, l = {d['l']:.3f}")
    print(f"  stop: {codesign.stop_reason}, active bounds: {codesign.best['active_bounds']}")
    # ... and the paper's Algorithm 3 (30 iterations of iLQR + Adam, lr 0.03) as a named mode.
    paper = CoDesign(CodesignConfig(env="pendulum", env_kwargs={"horizon": 49}, method="paper")).run(progress=False)
    d = paper.final_design
    print(f"paper co-design: J {paper.initial_cost:.2f} -> {paper.final_cost:.2f}, m = {d['m']:.4f}, l = {d['l']:.3f}")
    assert np.isclose(ret, -plan.cost)


if __name__ == "__main__":
    main()
