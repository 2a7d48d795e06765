"""Planners on vector envs: a batch of observations in, one action per sub-env out."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from pendular.agents import ILQR, MPPI, evaluate
from pendular.agents.zero import ZeroTorque
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

H = 15
DESIGNS = ({"m": 1.0, "l": 2.0}, {"m": 0.6, "l": 1.5})


def _make(design: dict[str, float], monitor: bool = False):
    if monitor:
        return lambda: Monitor(gym.make("pendular/Pendulum-v0", horizon=H, **design))
    return lambda: gym.make("pendular/Pendulum-v0", horizon=H, **design)


def _returns(planner, venv, n: int) -> np.ndarray:
    """Sum of float64 rewards of each sub-env over one episode (H steps), stepped as a batch."""
    obs, _ = venv.reset(seed=0)
    total = np.zeros(n)
    for t in range(H):
        actions, _ = planner.predict(obs, episode_start=np.full(n, t == 0))
        assert actions.shape == (n, 1)
        obs, reward, terminated, truncated, _ = venv.step(actions)
        total += reward
    assert truncated.all()
    return total


def test_ilqr_on_a_gymnasium_vector_env_acts_per_sub_env_design():
    venv = gym.vector.SyncVectorEnv([_make(d) for d in DESIGNS])
    returns = _returns(ILQR(venv), venv, len(DESIGNS))
    # each sub-env's return is the one-env evaluation of its own design (an independent run)
    for design, ret in zip(DESIGNS, returns):
        expected = evaluate(ILQR(_make(design)()), "pendulum", env_kwargs={"horizon": H, **design}).J[0]
        assert -ret == pytest.approx(expected, rel=1e-12)
    assert returns[0] != pytest.approx(returns[1], rel=1e-3)  # the designs differ, so do the plans


def test_planners_in_sb3_evaluate_policy_with_two_envs():
    from stable_baselines3.common.evaluation import evaluate_policy

    venv = DummyVecEnv([_make(d, monitor=True) for d in DESIGNS])
    single = [evaluate(ILQR(_make(d)()), "pendulum", env_kwargs={"horizon": H, **d}).J[0] for d in DESIGNS]
    rewards, lengths = evaluate_policy(ILQR(venv), venv, n_eval_episodes=4, return_episode_rewards=True)
    assert lengths == [H] * 4
    # SB3 keeps float32 rewards: agreement to float32 rounding; episodes alternate between the envs
    assert sorted(-np.asarray(rewards)) == pytest.approx(sorted(single * 2), rel=1e-5)
    # a planner built on one env is bound to the vector env
    bound = ILQR(_make(DESIGNS[0])()).bind(venv)
    again, _ = evaluate_policy(bound, venv, n_eval_episodes=2, return_episode_rewards=True)
    assert sorted(-np.asarray(again)) == pytest.approx(sorted(single), rel=1e-5)


def test_mppi_and_zero_take_batches():
    venv = gym.vector.SyncVectorEnv([_make(d) for d in DESIGNS])
    mppi = MPPI(venv, num_samples=16, planning_horizon=5, iterations_per_step=2, seed=0)
    returns = _returns(mppi, venv, 2)
    assert np.all(np.isfinite(returns))
    zero = _returns(ZeroTorque(), venv, 2)
    # zero torque hanging still: (H + 1) x 10 pi^2 on any design
    assert -zero == pytest.approx([10 * np.pi**2 * (H + 1)] * 2, rel=1e-12)


def test_a_batch_for_a_single_env_planner_is_refused():
    planner = ILQR(_make(DESIGNS[0])())
    with pytest.raises(ValueError, match=r"got 2 observations, but this ILQR acts in one env: .*bind\(vec_env\)"):
        planner.predict(np.zeros((2, 2)))
    venv = DummyVecEnv([_make(d) for d in DESIGNS])
    with pytest.raises(ValueError, match=r"on a vector env of 2 envs takes observations \(2, nx\)"):
        ILQR(venv).predict(np.zeros((3, 2)))
