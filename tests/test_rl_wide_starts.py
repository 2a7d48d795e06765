"""The wide reset distribution of RL training (``WrapperConfig.wide_starts``, train/rl_wrappers.py).

Oracles: the distribution's own definition (a fraction of the starts on the segment from the
target to the task's start, uniform along it, within the noise of it), counted over many
resets; the evaluation stack never uses it; the batched stack draws the same starts
(tests/test_rl_vector.py).
"""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from pendular.agents.evaluation import EpisodeRecorder
from pendular.train.cli import main
from pendular.train.rl_wrappers import WideStarts, WrapperConfig, base_env, wrap

import pendular_envs  # noqa: F401  (registers the envs)


def _starts(config: WrapperConfig, n: int, env_id: str = "pendular/Pendulum-v0") -> np.ndarray:
    env = wrap(EpisodeRecorder(gym.make(env_id)), config, training=True, start_rng=np.random.default_rng(7))
    out = []
    for _ in range(n):
        env.reset()
        out.append(base_env(env).state.copy())
    return np.array(out)


def test_a_fraction_of_the_starts_lie_uniformly_on_the_segment_to_the_target():
    # pendulum: start (0, 0), target (pi, 0)
    x = _starts(WrapperConfig(wide_starts=0.3), 3000)
    wide = np.any(x != 0.0, axis=1)
    # binomial(3000, 0.3): std 25; +-4.5 std
    assert 790 <= wide.sum() <= 1010
    theta = x[wide, 0]
    assert np.all(x[wide, 1] == 0.0) and np.all((0.0 <= theta) & (theta <= math.pi))
    # uniform on [0, pi]: mean pi/2 (std of the mean 0.91/sqrt(900) = 0.03), a quarter below pi/4
    assert abs(theta.mean() - math.pi / 2) < 0.15
    assert abs(np.mean(theta < math.pi / 4) - 0.25) < 0.06


def test_wide_start_noise_spreads_every_component_around_the_segment():
    x = _starts(WrapperConfig(wide_starts=1.0, wide_start_noise=0.2), 2000)
    assert np.all(np.abs(x[:, 1]) <= 0.2) and np.abs(x[:, 1]).max() > 0.19
    assert abs(x[:, 1].mean()) < 0.02  # U(-0.2, 0.2): std of the mean 0.0026
    assert np.all((-0.2 <= x[:, 0]) & (x[:, 0] <= math.pi + 0.2))


def test_seeded_resets_repeat_and_evaluation_never_widens():
    env = wrap(EpisodeRecorder(gym.make("pendular/Acrobot-v0")), WrapperConfig(wide_starts=1.0), training=True)
    env.reset(seed=11)
    first = base_env(env).state.copy()
    env.reset()
    assert not np.array_equal(base_env(env).state, first)
    env.reset(seed=11)
    np.testing.assert_array_equal(base_env(env).state, first)
    evaluation = wrap(EpisodeRecorder(gym.make("pendular/Acrobot-v0")), WrapperConfig(wide_starts=1.0), training=False)
    evaluation.reset()
    np.testing.assert_array_equal(base_env(evaluation).state, base_env(evaluation).system.start)
    layer = evaluation
    while isinstance(layer, gym.Wrapper):
        assert not isinstance(layer, WideStarts)
        layer = layer.env


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"wide_starts": 1.5}, "wide_starts must be a fraction in [0, 1], got 1.5"),
        ({"wide_starts": -0.1}, "wide_starts must be a fraction in [0, 1], got -0.1"),
        ({"wide_start_noise": -1.0}, "wide_start_noise must be a finite number >= 0, got -1.0"),
        ({"wide_start_noise": math.inf}, "wide_start_noise must be a finite number >= 0, got inf"),
    ],
)
def test_bad_wide_start_options_name_the_option_and_range(values, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        WrapperConfig.from_dict(values)


def test_train_rl_options_are_saved_with_the_run(tmp_path, capsys):
    hparams = {"n_steps": 32, "batch_size": 32, "policy_kwargs": {"net_arch": [8, 8], "log_std_init": -2.0}}
    argv = ["train-rl", "--algo", "ppo", "--env", "acrobot", "--timesteps", "64", "--eval-every", "0"]
    argv += ["--hparams", json.dumps(hparams), "--wide-starts", "0.5", "--wide-start-noise", "0.1"]
    assert main([*argv, "--quiet", "--out", str(tmp_path / "run")]) == 0
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["wrappers"]["wide_starts"] == 0.5 and saved["wrappers"]["wide_start_noise"] == 0.1
    capsys.readouterr()
    assert main([*argv[:-4], "--wide-starts", "2", "--out", str(tmp_path / "bad")]) == 2
    assert "wide_starts must be a fraction in [0, 1], got 2" in capsys.readouterr().err


def test_train_horizon_lengthens_training_episodes_only(tmp_path):
    from pendular.train.rl import RLConfig, load_agent, make_training_env, train_rl
    from pendular.train.rl_vector import TrainingVecEnv

    config = RLConfig(
        env="acrobot",
        algo="ppo",
        timesteps=64,
        n_envs=2,
        eval_every=0,
        checkpoints=1,
        train_horizon=80,
        wrappers={"time_feature": False},  # the divergence guard kept: a random policy's episode may diverge
        hparams={"n_steps": 64, "batch_size": 32, "n_epochs": 1, "policy_kwargs": {"net_arch": [8]}},
    )
    assert config.training_env_kwargs == {"horizon": 80}
    for env in (make_training_env(config), None):
        lengths = []
        if env is not None:  # the per-env stack
            env.reset(seed=0)
            for t in range(1, 200):
                *_, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
                if terminated or truncated:
                    lengths.append(t)
                    break
        else:  # the batched stack
            venv = TrainingVecEnv(config.env_id, 2, config.wrappers, config.training_env_kwargs)
            venv.reset()
            for t in range(1, 200):
                _, _, dones, infos = venv.step(np.zeros((2, 1), np.float32))
                if dones.any():
                    lengths.append(t)
                    assert infos[0]["episode"]["l"] == 80
                    break
        assert lengths == [80]
    run = tmp_path / "run"
    result = train_rl(config, run)
    # scored on the task: 50 steps from its start, the same J as a fresh evaluation of the model
    from pendular.agents import evaluate

    again = evaluate(load_agent(run), config.env_id, env_kwargs=config.env_kwargs)
    assert len(again.to_dict(trajectories=True)["controls"][0]) == 50
    assert result.final.J[0] == again.J[0]


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"train_horizon": 80}, "train_horizon 80 needs time_feature off"),
        (
            {"train_horizon": 0, "wrappers": {"time_feature": False}},
            r"train_horizon must be None or an integer in \[1, 100,000\]",
        ),
    ],
)
def test_bad_train_horizon_names_the_option(values, message):
    from pendular.train.rl import RLConfig

    with pytest.raises(ValueError, match=message):
        RLConfig(env="acrobot", algo="ppo", **values)
