"""train/zoo/sac.yml: rl_zoo3 hyperparameters that reproduce `pendular train-rl --algo sac`."""

from __future__ import annotations

import importlib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from pendular.train.rl import DEFAULT_HPARAMS, DEFAULT_TIMESTEPS, RLConfig, make_training_env
from stable_baselines3 import SAC
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import pendular_envs

ZOO = Path(importlib.import_module("pendular.train").__file__).parent / "zoo" / "sac.yml"


def _wrapper(spec: object):
    """rl_zoo3's reading of one env_wrapper entry: 'module.name' or {'module.name': kwargs}."""
    name, kwargs = next(iter(spec.items())) if isinstance(spec, dict) else (spec, {})
    module, attr = name.rsplit(".", 1)
    return getattr(importlib.import_module(module), attr), kwargs or {}


@pytest.mark.parametrize("env_id", sorted(pendular_envs.ENV_IDS.values()))
def test_zoo_file_has_train_rls_sac_settings_and_wrappers(env_id):
    hp = dict(yaml.safe_load(ZOO.read_text())[env_id])
    assert hp.pop("n_timesteps") == DEFAULT_TIMESTEPS["sac"]
    assert hp.pop("policy") == "MlpPolicy"
    ((wrapper, kwargs),) = [_wrapper(w) for w in hp.pop("env_wrapper")]
    assert hp == DEFAULT_HPARAMS["sac"]
    # the zoo's stack (gym.make -> Monitor -> env_wrapper) sees what train_rl's learner sees
    zoo_env = wrapper(Monitor(gym.make(env_id)), **kwargs)
    ours = make_training_env(RLConfig(env=env_id))
    assert zoo_env.observation_space == ours.observation_space and zoo_env.action_space == ours.action_space
    (a, _), (b, _) = zoo_env.reset(seed=3), ours.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(0)
    for _ in range(5):
        action = rng.uniform(-1, 1, size=zoo_env.action_space.shape)
        za, zb = zoo_env.step(action), ours.step(action)
        np.testing.assert_array_equal(za[0], zb[0])
        assert za[1:4] == zb[1:4]  # the same scaled reward and episode flags
    # SB3 accepts the file's keywords
    n_envs = hp.pop("n_envs")
    SAC("MlpPolicy", DummyVecEnv([lambda: wrapper(Monitor(gym.make(env_id)), **kwargs)] * n_envs), **hp)
