"""The batched training stack (train/rl_vector.py) against N per-env training stacks.

Oracle: ``DummyVecEnv`` of :func:`train.rl.make_training_env` (gym.make -> EpisodeRecorder ->
the wrappers of train/rl_wrappers.py with SB3's Monitor above the guards, one Python env per
sub-env), stepped with the
same seeds and actions: observations, rewards, dones and the infos SB3 reads must be equal, bit
for bit, through resets, the divergence guard (velocity limit and non-finite steps), the state
limits of the cart-pole, start noise and design sampling.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from pendular.train.rl import RLConfig, make_training_env, train_rl  # noqa: E402
from pendular.train.rl_vector import TrainingVecEnv  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

N = 4
INFO_KEYS = ("terminal_observation", "TimeLimit.truncated", "diverged", "left_state_limits")


def _pair(config: RLConfig, seed: int) -> tuple[DummyVecEnv, TrainingVecEnv]:
    singles = DummyVecEnv([lambda r=r: make_training_env(config, r) for r in range(N)])
    batched = TrainingVecEnv(config.env_id, N, config.wrappers, config.env_kwargs, seed=config.seed)
    singles.seed(seed)
    batched.seed(seed)
    return singles, batched


def _compare(config: RLConfig, steps: int, scale: float, seed: int = 3) -> dict[str, int]:
    """Step both with the same random actions; return how often each event happened."""
    singles, batched = _pair(config, seed)
    assert batched.observation_space == singles.observation_space
    assert batched.action_space == singles.action_space
    np.testing.assert_array_equal(batched.reset(), singles.reset())
    rng = np.random.default_rng(seed)
    counts = dict.fromkeys(("dones", "diverged", "left_state_limits", "episodes"), 0)
    low, high = singles.action_space.low, singles.action_space.high
    for _ in range(steps):
        a = np.clip(rng.normal(0.0, scale, (N, *singles.action_space.shape)), low, high).astype(np.float32)
        o1, r1, d1, i1 = singles.step(a)
        o2, r2, d2, i2 = batched.step(a)
        np.testing.assert_array_equal(o2, o1)
        np.testing.assert_array_equal(r2, r1)
        assert r2.dtype == r1.dtype
        np.testing.assert_array_equal(d2, d1)
        for a_info, b_info in zip(i1, i2):
            for key in INFO_KEYS:
                assert (key in a_info) == (key in b_info), key
                if key in a_info:
                    np.testing.assert_array_equal(b_info[key], a_info[key])
            assert ("episode" in a_info) == ("episode" in b_info)
            if "episode" in a_info:
                assert b_info["episode"]["r"] == a_info["episode"]["r"]
                assert b_info["episode"]["l"] == a_info["episode"]["l"]
                counts["episodes"] += 1
            counts["diverged"] += int("diverged" in a_info)
            counts["left_state_limits"] += int("left_state_limits" in a_info)
        counts["dones"] += int(d1.sum())
    return counts


def test_pendulum_defaults_equal_per_env_stacks():
    counts = _compare(RLConfig(env="pendulum", algo="ppo"), steps=160, scale=0.7)
    assert counts["episodes"] >= 3 * N and counts["dones"] == counts["episodes"]


def test_acrobot_divergence_guard_equals_per_env_stacks():
    # a low velocity limit: the guard ends many episodes early, others reach the horizon
    config = RLConfig(env="acrobot", algo="ppo", wrappers={"velocity_limit": 15.0, "reward_scale": 0.01})
    counts = _compare(config, steps=200, scale=0.5)
    assert counts["diverged"] >= 10 and counts["episodes"] >= 3


def test_cartpole_state_limits_and_options_equal_per_env_stacks():
    config = RLConfig(
        env="cartpole",
        algo="td3",
        wrappers={"terminal_at_horizon": False, "unit_actions": False, "start_noise": 0.05},
    )
    counts = _compare(config, steps=150, scale=30.0)
    assert counts["left_state_limits"] >= 3 and counts["episodes"] >= 1


def test_design_conditioned_stack_equals_per_env_stacks():
    config = RLConfig(env="pendulum", algo="sac", wrappers={"design_conditioning": "paper", "start_noise": 0.1})
    counts = _compare(config, steps=120, scale=0.7)
    assert counts["episodes"] >= 2 * N


def test_train_rl_on_the_native_vector_env(tmp_path):
    config = RLConfig(
        env="pendulum",
        algo="ppo",
        timesteps=512,
        n_envs=8,
        vector="native",
        hparams={"n_steps": 32, "batch_size": 64, "n_epochs": 1},
        eval_every=256,
        checkpoints=1,
    )
    result = train_rl(config, tmp_path / "run", progress=False)
    assert result.steps == 512
    assert np.isfinite(result.final.J[0]) and result.final.J[0] > 0
    assert [p["step"] for p in result.curve] == [256, 512]
    saved = RLConfig.from_dict(__import__("json").loads((tmp_path / "run" / "config.json").read_text()))
    assert saved.vector == "native" and saved.n_envs == 8


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"vector": "subproc"}, r"vector must be one of \['dummy', 'native'\], got 'subproc'"),
        ({"n_envs": 0}, r"n_envs must be None or an integer in \[1, 4,096\] \(the limit of RLConfig.n_envs\), got 0$"),
        ({"n_envs": 4097}, r"n_envs must be None or an integer in \[1, 4,096\] .*, got 4097"),
    ],
)
def test_bad_vector_options_name_the_parameter(changes, message):
    with pytest.raises(ValueError, match=message):
        RLConfig(env="pendulum", algo="ppo", **changes)


def test_linear_schedule_hparams():
    from pendular.train.rl import linear_schedule

    schedule = linear_schedule("lin_1e-3", "learning_rate")
    assert schedule(1.0) == 1e-3 and schedule(0.25) == 0.25e-3 and schedule(0.0) == 0.0
    assert linear_schedule(3e-4, "learning_rate") == 3e-4
    with pytest.raises(ValueError, match=r"hparam clip_range must be a number or 'lin_<number > 0>', got 'lin_x'"):
        linear_schedule("lin_x", "clip_range")


def test_without_the_guard_a_non_finite_step_raises_on_the_same_step():
    # velocity_limit None: the acrobot's RK4 under bang-bang torques overflows; the per-env stack
    # raises DivergenceError, the batched one FloatingPointError naming the sub-env, at the same step
    config = RLConfig(env="acrobot", algo="sac", wrappers={"velocity_limit": None, "reward_scale": 1.0})
    singles, batched = _pair(config, 3)
    np.testing.assert_array_equal(batched.reset(), singles.reset())
    rng = np.random.default_rng(3)
    raised = []
    for step in range(400):
        a = np.clip(rng.normal(0.0, 3.0, (N, 1)), -1, 1).astype(np.float32)
        errors = []
        for venv in (singles, batched):
            try:
                venv.step(a)
            except FloatingPointError as exc:
                errors.append(exc)
        if errors:
            raised = [step, len(errors), str(errors[-1])]
            break
    assert raised[:2] == [112, 2]
    assert raised[2].startswith("sub-env 1 diverged at step 12 (velocity_limit None")


def test_log_reward_transform_equals_per_env_stacks_and_is_monotone():
    from pendular.train.rl_wrappers import log_cost

    costs = np.array([0.0, 0.5, 3.0, 400.0])
    np.testing.assert_allclose(log_cost(-costs), -np.log(1.0 + costs), rtol=1e-15)
    assert np.all(np.diff(log_cost(-costs)) < 0)
    config = RLConfig(
        env="acrobot", algo="ppo", wrappers={"velocity_limit": 15.0, "reward_scale": 0.5, "reward_transform": "log"}
    )
    counts = _compare(config, steps=200, scale=0.5)
    assert counts["diverged"] >= 10 and counts["episodes"] >= 3
    cart = RLConfig(env="cartpole", algo="td3", wrappers={"reward_transform": "log", "unit_actions": False})
    assert _compare(cart, steps=150, scale=30.0)["left_state_limits"] >= 3
    with pytest.raises(ValueError, match=r"reward_transform must be one of \['linear', 'log'\], got 'sqrt'"):
        RLConfig(env="pendulum", wrappers={"reward_transform": "sqrt"})


def _episode_records(venv, steps: int, action: float, guard: str) -> tuple[list[tuple[float, int]], int]:
    """Step ``venv`` with a constant ``action``: the Monitor's (r, l) of every ended episode, and
    how many sub-env episodes the ``guard`` (its info key) ended."""
    venv.reset()
    records, guarded = [], 0
    for _ in range(steps):
        _, _, done, infos = venv.step(np.full((venv.num_envs, *venv.action_space.shape), action, np.float32))
        guarded += sum(int(d and guard in info) for d, info in zip(done, infos))
        records += [(info["episode"]["r"], info["episode"]["l"]) for info in infos if "episode" in info]
    return records, guarded


@pytest.mark.parametrize(
    ("env", "wrappers", "guard"),
    [
        # pushed one way, the cart leaves its track after 4 steps: the StateLimitGuard ends it
        ("cartpole", {}, "left_state_limits"),
        # full torque: the acrobot's velocities pass the limit and the DivergenceGuard ends it
        ("acrobot", {"velocity_limit": 25.0}, "diverged"),
    ],
)
def test_train_rl_counts_every_episode_a_guard_ends_as_the_zoo_stack(env, wrappers, guard):
    # train-rl's stacks (per-env and batched) and rl_zoo3's (Monitor(gym.make(id)) -> training_stack)
    # driven by a policy that triggers a guard in every episode: every episode ends with a Monitor
    # record, and the records (the env's cost so far plus the guard's penalty) are the same
    import gymnasium as gym
    from pendular.train.rl_wrappers import training_stack
    from stable_baselines3.common.monitor import Monitor

    config = RLConfig(env=env, algo="ppo", wrappers=wrappers)
    options = config.wrappers.to_dict()
    zoo = DummyVecEnv([lambda: training_stack(Monitor(gym.make(config.env_id)), **options)] * N)
    singles, batched = _pair(config, seed=0)
    zoo.seed(0)
    zoo_records, zoo_guarded = _episode_records(zoo, 60, 1.0, guard)
    assert zoo_guarded >= 2 * N and len(zoo_records) == zoo_guarded  # every episode is a guard's
    horizon = batched.horizon
    assert all(length < horizon and r < 0 for r, length in zoo_records)
    for venv in (singles, batched):
        records, guarded = _episode_records(venv, 60, 1.0, guard)
        assert guarded == zoo_guarded
        assert records == zoo_records  # counted, with the same return and length


def test_wide_starts_equal_per_env_stacks():
    # wide starts on top of start noise: the same generators give the same starts in both stacks
    config = RLConfig(
        env="acrobot", algo="ppo", wrappers={"wide_starts": 0.5, "wide_start_noise": 0.3, "start_noise": 0.02}
    )
    singles, batched = _pair(config, seed=5)
    starts = []
    for _ in range(6):  # reset, then whole episodes with zero torque: each row's next start
        np.testing.assert_array_equal(batched.reset(), singles.reset())
        starts.append(batched._x.copy())
        for _ in range(batched.horizon):
            zero = np.zeros((N, 1), dtype=np.float32)
            o1, r1, d1, _ = singles.step(zero)
            o2, r2, d2, _ = batched.step(zero)
            np.testing.assert_array_equal(o2, o1)
            np.testing.assert_array_equal(r2, r1)
            np.testing.assert_array_equal(d2, d1)
    # about half of the episodes start away from the task's start (beyond the start noise)
    away = np.abs(np.concatenate(starts) - np.array([0.95 * np.pi, 0, 0, 0])).max(axis=1) > 0.02
    assert 6 <= away.sum() <= 18
    counts = _compare(config, steps=150, scale=0.5)
    assert counts["episodes"] >= N
