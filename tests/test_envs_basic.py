"""Core env and twin properties (the env suite's own tests live beside this file)."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import pendular_envs


@pytest.mark.parametrize("env_id", [robot.env_id for robot in pendular_envs.ROBOTS.values()])
def test_sum_of_rewards_is_minus_twin_cost(env_id):
    env = gym.make(env_id)
    twin = env.unwrapped.twin
    rng = np.random.default_rng(0)
    controls = rng.uniform(-5, 5, size=(env.unwrapped.horizon, env.unwrapped.robot.nu))
    obs, _ = env.reset(seed=1)
    total, steps, truncated = 0.0, 0, False
    while not truncated:
        obs, reward, terminated, truncated, _ = env.step(controls[steps])
        assert not terminated
        total += reward
        steps += 1
    assert steps == env.unwrapped.horizon
    j = twin.trajectory_cost(twin.x0, torch.as_tensor(controls)).item()
    assert total == pytest.approx(-j, rel=1e-12)


def test_design_keywords_and_attributes():
    env = gym.make("pendular/Acrobot-v0", m1=1.5, m2=2.0, l1=1.0, l2=2.5)
    base = env.unwrapped
    assert (base.m1, base.m2, base.l1, base.l2) == (1.5, 2.0, 1.0, 2.5)
    assert isinstance(base.design, pendular_envs.AcrobotDesign)
    with pytest.raises(ValueError, match="m1"):
        gym.make("pendular/Acrobot-v0", m1=-1.0)
    with pytest.raises(ValueError, match="l"):
        gym.make("pendular/Pendulum-v0", l=float("nan"))
