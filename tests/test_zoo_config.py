"""train/zoo/{sac,td3,ppo}.yml: rl_zoo3's files, and the one source of `pendular train-rl`'s defaults.

rl_zoo3 is not a dependency: its reading of a hyperparameter file is re-done here from its documented
format (``_zoo_model``: pop n_timesteps / n_envs / env_wrapper, noise_type + noise_std -> action
noise, policy_kwargs text evaluated), independently of :mod:`pendular.train.zoo`, and the model it
builds is compared with the one train-rl builds.
"""

from __future__ import annotations

import importlib
import json
import signal
import sys
import types
from collections import OrderedDict
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml
from pendular.agents import evaluate
from pendular.train import rl, zoo
from pendular.train.cli import main
from pendular.train.rl import RLConfig, load_agent, make_training_env, torch_threads
from pendular.train.rl_wrappers import WrapperConfig
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv

import pendular_envs

ZOO = Path(importlib.import_module("pendular.train").__file__).parent / "zoo"
CLASSES = {"sac": SAC, "td3": TD3, "ppo": PPO}
ENV_IDS = sorted(pendular_envs.ENV_IDS.values())


@pytest.fixture(autouse=True)
def _restore_threads():
    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def _wrapper(spec: object):
    """rl_zoo3's reading of one env_wrapper entry: 'module.name' or {'module.name': kwargs}."""
    name, kwargs = next(iter(spec.items())) if isinstance(spec, dict) else (spec, {})
    module, attr = name.rsplit(".", 1)
    return getattr(importlib.import_module(module), attr), kwargs or {}


def _zoo_model(algo: str, env_id: str, seed: int):
    """The SB3 model rl_zoo3 builds from train/zoo/<algo>.yml (its preprocessing, re-done)."""
    hp = dict(yaml.safe_load((ZOO / f"{algo}.yml").read_text())[env_id])
    hp.pop("n_timesteps")
    policy = hp.pop("policy")
    ((wrapper, kwargs),) = [_wrapper(w) for w in hp.pop("env_wrapper")]
    n_envs = hp.pop("n_envs", 1)
    if isinstance(hp.get("policy_kwargs"), str):
        hp["policy_kwargs"] = eval(hp["policy_kwargs"])  # rl_zoo3 does this (a trusted file)
    for key in ("learning_rate", "clip_range", "clip_range_vf"):  # rl_zoo3's _preprocess_schedules
        if isinstance(hp.get(key), str):
            _, initial = hp[key].split("_")
            hp[key] = lambda progress_remaining, v=float(initial): progress_remaining * v  # its linear_schedule
    envs = DummyVecEnv([lambda: wrapper(Monitor(gym.make(env_id)), **kwargs)] * n_envs)
    if hp.get("noise_type") is not None:
        assert hp.pop("noise_type") == "normal"
        nu = envs.action_space.shape[0]
        hp["action_noise"] = NormalActionNoise(np.zeros(nu), hp.pop("noise_std") * np.ones(nu))
    return CLASSES[algo](policy, envs, seed=seed, device="cpu", **hp), (wrapper, kwargs)


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_robot_has_an_entry_that_train_rl_trains_with(algo, env_id, tmp_path):
    entry = yaml.safe_load((ZOO / f"{algo}.yml").read_text())[env_id]
    config = RLConfig(env=env_id, algo=algo, seed=4)
    assert config.timesteps == entry["n_timesteps"]
    theirs, (wrapper, kwargs) = _zoo_model(algo, env_id, seed=4)
    ours = rl._build_model(config, tmp_path, verbose=0)
    # the same algorithm settings, networks (same seed: same initial weights) and action noise
    assert type(ours) is type(theirs) and ours.n_envs == theirs.n_envs
    for key in sorted(set(entry) - {"n_timesteps", "policy", "env_wrapper", "n_envs", "noise_type", "noise_std"}):
        if key != "policy_kwargs":
            mine, zoos = getattr(ours, key), getattr(theirs, key)
            if callable(mine):  # SB3's schedules (learning rate, clip range): compare their values
                mine, zoos = [mine(p) for p in (1.0, 0.5, 0.3)], [zoos(p) for p in (1.0, 0.5, 0.3)]
            assert mine == zoos, key
    a, b = ours.policy.state_dict(), theirs.policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    if "noise_std" in entry:
        assert ours.action_noise._sigma.tolist() == theirs.action_noise._sigma.tolist()
    else:
        assert getattr(ours, "action_noise", None) is None
    # the zoo's stack (gym.make -> Monitor -> env_wrapper) sees what train_rl's learner sees
    zoo_env = wrapper(Monitor(gym.make(env_id)), **kwargs)
    env = make_training_env(config)
    assert zoo_env.observation_space == env.observation_space and zoo_env.action_space == env.action_space
    (x, _), (y, _) = zoo_env.reset(seed=3), env.reset(seed=3)
    np.testing.assert_array_equal(x, y)
    rng = np.random.default_rng(0)
    for _ in range(5):
        action = rng.uniform(-1, 1, size=zoo_env.action_space.shape)
        za, zb = zoo_env.step(action), env.step(action)
        np.testing.assert_array_equal(za[0], zb[0])
        assert za[1:4] == zb[1:4]  # the same scaled reward and episode flags


def _fake_zoo(tmp_path: Path, monkeypatch, text: str, algo: str = "ppo") -> None:
    """train/zoo/<algo>.yml replaced by ``text`` (the real files elsewhere) for this test."""
    folder = tmp_path / "zoo"
    folder.mkdir(exist_ok=True)
    for other in zoo.ZOO_ALGOS:
        (folder / f"{other}.yml").write_text((ZOO / f"{other}.yml").read_text())
    (folder / f"{algo}.yml").write_text(text)
    monkeypatch.setattr(zoo, "zoo_file", lambda a: folder / f"{a}.yml")


@pytest.fixture
def fresh_zoo_cache():
    zoo._parse.cache_clear()
    yield
    zoo._parse.cache_clear()


def test_the_zoo_file_is_train_rls_only_default(tmp_path, monkeypatch, fresh_zoo_cache):
    edited = """pendular/Pendulum-v0:
  n_timesteps: 777
  policy: 'MlpPolicy'
  n_envs: 2
  gamma: 0.5
  policy_kwargs: "dict(net_arch=[8, 8])"
  env_wrapper:
    - pendular.train.rl_wrappers.training_stack: {velocity_limit: 20.0, start_noise: 0.1}
"""
    _fake_zoo(tmp_path, monkeypatch, edited)
    config = RLConfig(algo="ppo")
    assert config.timesteps == 777
    assert config.resolved_hparams == {"n_envs": 2, "gamma": 0.5, "policy_kwargs": {"net_arch": [8, 8]}}
    assert config.wrappers == WrapperConfig(velocity_limit=20.0, start_noise=0.1)
    # a dict is laid over the file's wrapper options; a WrapperConfig is taken as it is
    assert RLConfig(algo="ppo", wrappers={"start_noise": 0.0}).wrappers == WrapperConfig(velocity_limit=20.0)
    assert RLConfig(algo="ppo", wrappers=WrapperConfig()).wrappers == WrapperConfig()
    assert RLConfig(algo="ppo", hparams={"gamma": 0.7}).resolved_hparams["gamma"] == 0.7
    # the other algorithms keep their own files
    assert RLConfig(algo="sac").timesteps == 20_000
    # and the CLI: defaults from the file, the flags over them
    out = tmp_path / "run"
    argv = ["train-rl", "--algo", "ppo", "--velocity-limit", "30", "--timesteps", "8", "--eval-every", "0"]
    argv += ["--hparams", '{"n_steps": 4, "batch_size": 4, "n_epochs": 1}', "--out", str(out), "--quiet"]
    assert main(argv) == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["wrappers"]["velocity_limit"] == 30 and saved["wrappers"]["start_noise"] == 0.1
    assert saved["resolved_hparams"]["gamma"] == 0.5 and saved["resolved_hparams"]["n_steps"] == 4


STACK = "env_wrapper: [pendular.train.rl_wrappers.training_stack]"


@pytest.mark.parametrize(
    "entry, message",
    [
        (f"{{n_timesteps: 10, policy: MlpPolicy, {STACK}, normalize: true}}", "'normalize' is an rl_zoo3 option"),
        (f"{{n_timesteps: 10, policy: CnnPolicy, {STACK}}}", "policy must be 'MlpPolicy'"),
        (f"{{n_timesteps: 0, policy: MlpPolicy, {STACK}}}", "n_timesteps must be a positive integer"),
        (
            f"{{n_timesteps: 10, policy: MlpPolicy, {STACK}, learning_rate: exp_1e-3}}",
            r"learning_rate must be a number or 'lin_<number > 0>', got 'exp_1e-3'",
        ),
        (f"{{n_timesteps: 10, policy: MlpPolicy, {STACK}, clip_range: lin_1_0}}", r"got 'lin_1_0'"),
        (f"{{n_timesteps: 10, policy: MlpPolicy, {STACK}, clip_range_vf: lin_0}}", r"got 'lin_0'"),
        (f"{{n_timesteps: 10, policy: MlpPolicy, {STACK}, policy_kwargs: 'dict(a=nn.ReLU)'}}", "dict(key=literal"),
        (f"{{n_timesteps: 10, policy: MlpPolicy, {STACK}, noise_std: 0.1}}", "noise_std needs a noise_type"),
        ("{n_timesteps: 10, policy: MlpPolicy}", "env_wrapper must be pendular.train.rl_wrappers.training_stack"),
        (
            "{n_timesteps: 10, policy: MlpPolicy, env_wrapper: [gymnasium.wrappers.TimeAwareObservation]}",
            "env_wrapper must be pendular.train.rl_wrappers.training_stack",
        ),
    ],
)
def test_what_train_rl_cannot_follow_is_refused_by_name(tmp_path, monkeypatch, fresh_zoo_cache, entry, message):
    _fake_zoo(tmp_path, monkeypatch, f"pendular/Pendulum-v0: {entry}\n")
    with pytest.raises(ValueError, match="Pendulum-v0") as err:
        RLConfig(algo="ppo")
    assert message in str(err.value)


def test_an_env_without_an_entry_is_refused_naming_the_file(tmp_path, monkeypatch, fresh_zoo_cache):
    _fake_zoo(tmp_path, monkeypatch, "pendular/Pendulum-v0: {n_timesteps: 10, policy: MlpPolicy}\n", algo="td3")
    with pytest.raises(ValueError, match=r"td3\.yml has no entry for 'pendular/Acrobot-v0'"):
        RLConfig(env="acrobot", algo="td3")


def test_torch_threads_default_to_one_unless_omp_num_threads_says(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    assert torch_threads() == 1 and torch_threads(3) == 3
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    assert torch_threads() == 2 and torch_threads(1) == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "lots")
    with pytest.raises(ValueError, match="OMP_NUM_THREADS must be an integer >= 1, got 'lots'"):
        torch_threads()
    with pytest.raises(ValueError, match="threads must be an integer >= 1, got 0"):
        torch_threads(0)


def test_train_rl_sets_and_records_its_thread_count(tmp_path, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    hp = {"learning_starts": 8, "batch_size": 8, "policy_kwargs": {"net_arch": [8]}}
    torch.set_num_threads(1)
    result = rl.train_rl(RLConfig(timesteps=16, hparams=hp, eval_every=0), tmp_path / "r", progress=False)
    assert result.torch_threads == 2 and torch.get_num_threads() == 2
    assert json.loads((tmp_path / "r" / "evaluation.json").read_text())["torch_threads"] == 2


def _zoo_run_folder(root: Path, algo: str, env_id: str, options: dict) -> Path:
    """An rl_zoo3 log folder as rl_zoo3.train writes it (its layout and OrderedDict YAML dumps),
    holding an untrained model of the zoo file's settings."""
    name = env_id.replace("/", "-")
    folder = root / algo / f"{name}_1"
    (folder / name).mkdir(parents=True)
    hp = yaml.safe_load((ZOO / f"{algo}.yml").read_text())[env_id]
    hp["env_wrapper"] = [{"pendular.train.rl_wrappers.training_stack": options}]
    args = {"algo": algo, "env": env_id, "env_kwargs": None, "n_timesteps": -1, "seed": 12, "num_threads": 1}
    (folder / name / "config.yml").write_text(yaml.dump(OrderedDict(sorted(hp.items()))))
    (folder / name / "args.yml").write_text(yaml.dump(OrderedDict(sorted(args.items()))))
    wrapper, _ = _wrapper(hp["env_wrapper"][0])
    model = CLASSES[algo]("MlpPolicy", wrapper(Monitor(gym.make(env_id)), **options), seed=5, device="cpu")
    model.save(folder / name)
    return folder


@pytest.mark.parametrize("algo, env_id", [("sac", "pendular/Pendulum-v0"), ("ppo", "pendular/Acrobot-v0")])
def test_evaluate_of_a_zoo_run_gives_the_j_enjoy_reports_over_the_reward_scale(tmp_path, algo, env_id, capsys):
    options = {"reward_scale": 0.25, "velocity_scale": 0.3}
    folder = _zoo_run_folder(tmp_path / "logs", algo, env_id, options)
    agent = load_agent(folder)
    assert agent.config.wrappers == WrapperConfig(**options) and agent.config.algo == algo
    J = evaluate(agent, env_id).J[0]
    # rl_zoo3.enjoy's episode: the zoo stack in a DummyVecEnv (float32 rewards), deterministic actions
    wrapper, _ = _wrapper({"pendular.train.rl_wrappers.training_stack": options})
    monitor = Monitor(gym.make(env_id))
    envs = DummyVecEnv([lambda: wrapper(monitor, **options)])
    obs, total, done = envs.reset(), 0.0, [False]
    while not done[0]:
        action, _ = agent.model.predict(obs, deterministic=True)
        obs, reward, done, _ = envs.step(action)
        total += float(reward[0])
    assert J == pytest.approx(-monitor.get_episode_rewards()[-1], rel=1e-12)  # the env's own reward: -J
    assert J == pytest.approx(-total / options["reward_scale"], rel=1e-5)  # enjoy's "Episode Reward"
    # and the CLI table
    assert main(["evaluate", "--env", env_id, "--agents", str(folder)]) == 0
    assert f"{J:.2f}" in capsys.readouterr().err
    with pytest.raises(ValueError, match="has no best_model.zip"):
        load_agent(folder, which="best")


def test_a_zoo_file_of_your_own_gives_the_defaults(tmp_path):
    # e.g. a robot of your own, or settings tuned elsewhere: the same file rl_zoo3 takes as --conf-file
    mine = tmp_path / "mine.yml"
    mine.write_text(
        "pendular/Pendulum-v0:\n  n_timesteps: 24\n  policy: MlpPolicy\n  learning_starts: 8\n  batch_size: 8\n"
        "  policy_kwargs: 'dict(net_arch=[8])'\n"
        "  env_wrapper:\n    - pendular.train.rl_wrappers.training_stack: {velocity_scale: 0.5}\n"
    )
    config = RLConfig(algo="td3", zoo_file=str(mine))
    assert config.timesteps == 24 and config.wrappers == WrapperConfig(velocity_scale=0.5)
    assert config.resolved_hparams == {"learning_starts": 8, "batch_size": 8, "policy_kwargs": {"net_arch": [8]}}
    out = tmp_path / "run"
    assert main(["train-rl", "--algo", "td3", "--zoo-file", str(mine), "--eval-every", "0", "--out", str(out)]) == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["zoo_file"] == str(mine) and saved["timesteps"] == 24 and saved["wrappers"]["velocity_scale"] == 0.5
    assert load_agent(out).config.wrappers == WrapperConfig(velocity_scale=0.5)
    # an edited file is read again
    mine.write_text(mine.read_text().replace("n_timesteps: 24", "n_timesteps: 32"))
    assert RLConfig(algo="td3", zoo_file=str(mine)).timesteps == 32
    with pytest.raises(ValueError, match=r"zoo file '.*nope\.yml': no such file"):
        RLConfig(zoo_file=str(tmp_path / "nope.yml"))


class _Push:
    """A policy (SB3's predictor protocol) pushing every control to its upper limit."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.ones((len(obs), 1), dtype=np.float32), state


def _zoo_stack(env_id: str, **options):
    """rl_zoo3's env as SB3's make_vec_env builds it: Monitor(gym.make(id)), then the env_wrapper."""
    wrapper, _ = _wrapper({"pendular.train.rl_wrappers.training_stack": options})
    return wrapper(Monitor(gym.make(env_id)), **options)


def test_the_zoo_monitor_counts_the_episodes_a_guard_ends():
    # pushed one way, the cart leaves its track after 4 steps: StateLimitGuard ends the episode,
    # and the Monitor (above the guards) records it with the guard's penalty
    envs = DummyVecEnv([lambda: _zoo_stack("pendular/CartPole-v0")])
    steps = []

    def budget(local_vars, global_vars):
        steps.append(1)
        if len(steps) > 3 * 50:  # three full episodes: more is an evaluation that never ends
            raise AssertionError("evaluate_policy did not end: the Monitor missed the guarded episodes")

    from stable_baselines3.common.evaluation import evaluate_policy

    rewards, lengths = evaluate_policy(_Push(), envs, n_eval_episodes=3, return_episode_rewards=True, callback=budget)
    assert lengths == [4, 4, 4] and len(steps) == 12
    ((monitor,),) = [envs.get_attr("env")]  # the training stack's inner wrappers, down to the Monitor
    while not isinstance(monitor, Monitor):
        monitor = monitor.env
    assert monitor.get_episode_lengths() == [4, 4, 4]
    assert rewards == pytest.approx(monitor.get_episode_rewards(), rel=1e-6)  # Monitor rounds to 6 digits
    assert all(r < -6000 for r in rewards)  # the env's cost of 4 steps and the penalty for the 46 left


def test_rl_zoo3s_periodic_evaluation_ends_on_the_cart_pole(tmp_path):
    # what rl_zoo3.train runs with --eval-freq: SB3's EvalCallback on its own zoo stack, here with
    # a velocity limit that every episode's first steps pass, so every episode is a guard's
    from stable_baselines3.common.callbacks import EvalCallback

    options = {"velocity_limit": 0.05}
    train, test = (DummyVecEnv([lambda: _zoo_stack("pendular/CartPole-v0", **options)]) for _ in range(2))
    model = PPO("MlpPolicy", train, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    evals = EvalCallback(test, n_eval_episodes=2, eval_freq=32, log_path=str(tmp_path), verbose=0)

    def never_ended(signum, frame):
        raise AssertionError("the periodic evaluation did not end: the Monitor missed the guarded episodes")

    before = signal.signal(signal.SIGALRM, never_ended)
    signal.alarm(120)  # a hang fails the test (the learning itself takes a few seconds)
    try:
        model.learn(64, callback=evals)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, before)
    results = np.load(tmp_path / "evaluations.npz")
    assert results["timesteps"].tolist() == [32, 64] and results["ep_lengths"].shape == (2, 2)
    assert (results["ep_lengths"] < 50).all()  # every evaluated episode ended by the guard


@pytest.mark.parametrize(
    ("env", "steps", "scale"),
    [
        ("pendulum", 1_000_000, 0.005),
        ("acrobot", 1_000_000, 0.002),
        ("double_pendulum", 1_000_000, 0.002),
        ("nlink_pendulum", 1_000_000, 0.002),
        ("pendubot", 1_000_000, 0.002),
    ],
)
def test_the_ppo_settings_found_with_many_envs_are_the_zoos(env, steps, scale, tmp_path):
    # bench/RESULTS.md, "An RL agent that balances the authors' acrobot" and "The other robots with
    # the many-envs settings" (the two-link chains, the pendubot): train-rl's defaults now
    config = RLConfig(env=env, algo="ppo")
    assert config.timesteps == steps and config.wrappers.reward_scale == scale
    hp = config.resolved_hparams
    keys = ("n_envs", "n_steps", "batch_size", "learning_rate", "use_sde", "target_kl", "policy_kwargs")
    assert {k: hp[k] for k in keys} == {
        "n_envs": 64,
        "n_steps": 64,
        "batch_size": 1024,
        "learning_rate": "lin_3e-4",
        "use_sde": True,
        "target_kl": 0.02,
        "policy_kwargs": {"log_std_init": -2},
    }
    # the schedule SB3 is given: 3e-4 times the progress remaining (rl_zoo3's linear_schedule)
    model = rl._build_model(
        RLConfig(env=env, algo="ppo", n_envs=2, hparams={"n_steps": 8, "batch_size": 16}), tmp_path, 0
    )
    assert [model.lr_schedule(p) for p in (1.0, 0.5, 0.0)] == [3e-4, 1.5e-4, 0.0]
    assert model.clip_range(0.5) == 0.2


def test_a_zoo_run_with_rl_zoo3s_schedule_objects_loads_without_rl_zoo3(tmp_path, monkeypatch):
    # rl_zoo3 pickles its own SimpleLinearSchedule for "lin_<v>": a stand-in module here, gone
    # when the run is loaded (as rl_zoo3 is where it is not installed)
    standin = types.ModuleType("zoo_schedule_standin")
    exec(
        "class Linear:\n    def __init__(self, v):\n        self.v = v\n"
        "    def __call__(self, p):\n        return p * self.v\n",
        standin.__dict__,
    )
    monkeypatch.setitem(sys.modules, standin.__name__, standin)
    env_id = "pendular/Pendulum-v0"
    folder = _zoo_run_folder(tmp_path / "logs", "ppo", env_id, {"reward_scale": 0.005})
    name = env_id.replace("/", "-")
    stack = _zoo_stack(env_id, reward_scale=0.005)
    PPO("MlpPolicy", stack, learning_rate=standin.Linear(3e-4), n_steps=64, seed=5, device="cpu").save(folder / name)
    monkeypatch.delitem(sys.modules, standin.__name__)
    with pytest.raises(ModuleNotFoundError):
        PPO.load(folder / f"{name}.zip", device="cpu")
    agent = load_agent(folder)  # the run's config.yml says lin_3e-4 (ppo.yml): the schedule from there
    assert [agent.model.lr_schedule(p) for p in (1.0, 0.5)] == [3e-4, 1.5e-4]
    assert np.isfinite(evaluate(agent, env_id).J[0])
