"""The native vector env (pendular_envs.vector) against N single envs, and its SB3 adapter.

Oracles: ``SyncVectorEnv`` / SB3's ``DummyVecEnv`` of ``gym.make`` envs (stepped one by one on
Python floats) with the same designs, seeds and actions must give the same observations,
rewards and flags bit for bit; the episode return must be ``-J`` of the applied controls
computed with the system's generic functions.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import pendular_envs
from pendular_envs.vector import PendularVectorEnv, make_vec, vector_env_class, vector_spec

ENV_IDS = sorted(pendular_envs.ENV_IDS.values())
N = 4
HORIZON = 6
EXAMPLE_URDF = Path(__file__).resolve().parent.parent / "examples" / "robots" / "three_link_arm.urdf"


def _designs(env_id: str, n: int = N) -> list:
    """``n`` different valid designs: the default with its first field scaled."""
    base = pendular_envs.env_class(pendular_envs.robot_of(env_id))().design
    first = base.names()[0]
    return [base.replace(**{first: getattr(base, first) * (1.0 + 0.15 * i)}) for i in range(n)]


def _singles(env_id: str, designs: list, **kwargs) -> gym.vector.SyncVectorEnv:
    return gym.vector.SyncVectorEnv(
        [lambda d=d: gym.make(env_id, **d.to_dict(), **kwargs) for d in designs], autoreset_mode=AutoresetMode.NEXT_STEP
    )


def _actions(env_id: str, steps: int, n: int = N, seed: int = 0) -> np.ndarray:
    limit = pendular_envs.env_class(pendular_envs.robot_of(env_id))().control_limit
    # some beyond the limits, so the clipping is compared too
    return np.random.default_rng(seed).uniform(-0.6, 0.6, size=(steps, n, limit.size)) * limit


@pytest.mark.parametrize("backend", ["c", "python"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sub_envs_are_single_envs_exactly(env_id, backend, monkeypatch):
    monkeypatch.setenv("PENDULAR_KERNELS", backend)
    designs = _designs(env_id)
    kwargs = {"horizon": HORIZON, "reset_noise": 0.05}
    vec = make_vec(env_id, N, designs=designs, **kwargs)
    assert vec._batch.backend == ("c" if backend == "c" else "numpy")
    singles = _singles(env_id, designs, **kwargs)
    obs, info = vec.reset(seed=7)
    obs_s, _ = singles.reset(seed=7)
    assert np.array_equal(obs, obs_s)
    actions = _actions(env_id, 2 * HORIZON + 4) * 3  # mostly clipped
    actions[:, :, 0] /= 3
    for a in actions:
        got, want = vec.step(a), singles.step(a)
        for k in range(4):
            assert np.array_equal(got[k], want[k]), (k, got[k], want[k])
        assert got[0].dtype == want[0].dtype and got[1].dtype == want[1].dtype
        assert np.array_equal(got[4]["t"], want[4]["t"])
        for key in ("cost", "control"):  # absent from SyncVectorEnv's info where every sub-env restarts
            if key in want[4]:
                assert np.array_equal(got[4][key], want[4][key])
                assert np.array_equal(got[4]["_" + key], want[4]["_" + key])
            else:
                assert not got[4]["_" + key].any()
    singles.close()


def test_return_is_minus_j_of_the_generic_functions():
    env_id = "pendular/Acrobot-v0"
    designs = _designs(env_id)
    vec = make_vec(env_id, N, designs=designs, horizon=HORIZON)
    obs, _ = vec.reset(seed=0)
    system = vec.system
    returns = np.zeros(N)
    x = [tuple(row) for row in obs]
    cost = np.zeros(N)
    for t, a in enumerate(_actions(env_id, HORIZON)):
        obs, reward, terminated, truncated, info = vec.step(a)
        returns += reward
        assert not terminated.any() and truncated.all() == (t == HORIZON - 1)
        for i in range(N):
            u = tuple(info["control"][i])
            cost[i] += system.stage_cost(x[i], u)
            x[i] = system.step(x[i], u, designs[i])
    cost += [system.final_cost(xi) for xi in x]
    assert np.allclose(returns, -cost, rtol=1e-12, atol=0)
    assert np.array_equal(obs, np.array(x))


def test_next_step_autoreset_ignores_the_action_and_pays_nothing():
    vec = make_vec("pendulum", 3, horizon=2)
    start = np.array(vec.system.start)
    vec.reset(seed=0)
    a = np.full((3, 1), 5.0)
    vec.step(a)
    obs, reward, _, truncated, info = vec.step(a)
    assert truncated.all() and not np.allclose(obs, start)
    obs, reward, terminated, truncated, info = vec.step(np.full((3, 1), np.nan))  # ignored: resetting
    assert np.array_equal(obs, np.tile(start, (3, 1))) and np.array_equal(reward, np.zeros(3))
    assert not truncated.any() and not info["_cost"].any() and np.array_equal(info["t"], [0, 0, 0])
    assert vec.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP


def test_same_step_autoreset_hands_over_the_final_observation():
    nxt = make_vec("acrobot", 2, horizon=3)
    same = make_vec("acrobot", 2, horizon=3, autoreset_mode="SameStep")
    nxt.reset(seed=1)
    same.reset(seed=1)
    a = np.ones((2, 1))
    for _ in range(3):
        o_next, r_next, _, tr_next, _ = nxt.step(a)
        o_same, r_same, _, tr_same, info = same.step(a)
        assert np.array_equal(r_next, r_same) and np.array_equal(tr_next, tr_same)
    assert np.array_equal(info["final_obs"], o_next) and info["_final_obs"].all()
    assert np.array_equal(info["final_info"]["t"], [3, 3])
    assert np.array_equal(o_same, np.tile(same.system.start, (2, 1))) and np.array_equal(info["t"], [0, 0])


def test_disabled_autoreset_and_a_reset_mask():
    vec = make_vec("pendulum", 3, horizon=1, autoreset_mode=AutoresetMode.DISABLED)
    vec.reset(seed=0)
    vec.step(np.ones((3, 1)))
    with pytest.raises(RuntimeError, match="sub-env 0 ended its episode"):
        vec.step(np.ones((3, 1)))
    obs, info = vec.reset(options={"reset_mask": np.array([False, True, False]), "state": [1.0, 2.0]})
    assert np.array_equal(obs[1], [1.0, 2.0]) and not np.array_equal(obs[0], [1.0, 2.0])
    assert np.array_equal(info["_t"], [False, True, False])


@pytest.mark.parametrize(
    "options",
    [
        {"design": {"m": 0.05}, "state": [np.nan, 0.0]},
        {"design": {"m": 0.05}, "noise": "x"},
        {"design": {"m": [0.05, 0.1, 0.2]}, "noise": -1.0},
        {"constants": {"g": 3.0}, "noise": np.inf},
        {"constants": {"g": 3.0}, "state": [0.0]},
        {"design": {"m": 0.05}, "constants": {"g": -1.0}},
    ],
)
def test_a_failed_vector_reset_changes_nothing(options):
    # as the single env's reset (test_envs_api): every option checked before any is applied, so
    # the designs, the shared constants, the states, the step counts and the generators stay
    vec = make_vec("pendulum", 3)
    twin = make_vec("pendulum", 3)
    for env in (vec, twin):
        env.reset(seed=[1, 2, 3], options={"noise": 0.1})
        env.step(np.ones((3, 1)))
    designs, constants = vec.designs, vec.system.constants
    with pytest.raises(ValueError):
        vec.reset(seed=[7, 8, 9], options=options)
    assert vec.designs == designs and vec.system.constants == constants
    for _ in range(3):  # the episode goes on as the untouched copy's, and so do its resets
        a, b = vec.step(np.full((3, 1), 2.0)), twin.step(np.full((3, 1), 2.0))
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(vec.reset(options={"noise": 0.1})[0], twin.reset(options={"noise": 0.1})[0])


def test_designs_per_sub_env_through_reset_options_are_kept():
    vec = make_vec("pendulum", 3)
    vec.reset(options={"design": {"m": [0.5, 1.0, 2.0]}})
    assert [d.m for d in vec.designs] == [0.5, 1.0, 2.0]
    vec.reset(options={"design": [{"l": 1.5}, {}, {"l": 3.0}]})  # the rest kept
    assert [(d.m, d.l) for d in vec.designs] == [(0.5, 1.5), (1.0, vec.designs[1].l), (2.0, 3.0)]
    vec.reset(options={"state": [1.0, 0.0]})
    assert [d.m for d in vec.designs] == [0.5, 1.0, 2.0]
    # the new designs are what is stepped: from the same state the three swing differently
    obs, *_ = vec.step(np.zeros((3, 1)))
    assert len({tuple(row) for row in obs}) == 3
    with pytest.raises(ValueError, match=r"m"):
        vec.reset(options={"design": {"m": [1.0, -1.0, 1.0]}})
    assert [d.m for d in vec.designs] == [0.5, 1.0, 2.0]  # unchanged by the refused one
    with pytest.raises(ValueError, match=r"design field m must be one number or 3"):
        vec.reset(options={"design": {"m": [1.0, 2.0]}})


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: make_vec("pendulum", 0), r"num_envs must be an integer in \[1, inf\), got 0"),
        (lambda: make_vec("pendulum", 2, autoreset_mode="later"), r"autoreset_mode must be one of"),
        (
            lambda: make_vec("pendulum", 2, horizon=12, max_episode_steps=40),
            r"max_episode_steps=40 is not the horizon \(12\): .*give horizon=40",
        ),
        (lambda: make_vec("pendulum", 2).step(np.zeros((3, 1))), r"actions must have shape \(2, 1\)"),
        (lambda: make_vec("pendulum", 2).reset(seed=[1]), r"seed must be an integer, None or a sequence of 2"),
        (lambda: make_vec("pendulum", 2).reset(options={"colour": 1}), r"unknown reset option"),
        (lambda: make_vec("pendulum", 2).reset(options={"state": [[0.0, 0.0]] * 3}), r"reset option 'state'"),
    ],
)
def test_bad_input_names_the_parameter(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_nan_action_raises_and_divergence_names_the_sub_env():
    vec = make_vec("acrobot", 2)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must be finite .* row 1"):
        vec.step(np.array([[0.0], [np.nan]]))
    vec.reset(options={"state": [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1e200, 1e200]]})
    before = vec.reset(options={"state": [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1e200, 1e200]]})[0]
    with pytest.raises(pendular_envs.DivergenceError, match=r"sub-env 1 diverged at step 0"):
        vec.step(np.zeros((2, 1)))
    vec.reset(options={"state": before})  # the failed step was not applied: a reset goes on


def test_make_vec_through_gymnasium_and_the_spec():
    assert vector_spec("acrobot") is gym.spec("pendular/Acrobot-v0") and pendular_envs.make_vec is make_vec
    spec = gym.spec("pendular/Acrobot-v0")
    assert spec.vector_entry_point == "pendular_envs.vector:AcrobotVectorEnv" and spec.additional_wrappers == ()
    vec = gym.make_vec("pendular/Acrobot-v0", num_envs=5, vectorization_mode="vector_entry_point", l2=1.5)
    assert isinstance(vec, PendularVectorEnv) and type(vec) is vector_env_class("acrobot")
    assert vec.num_envs == 5 and vec.system.horizon == 50 and all(d.l2 == 1.5 for d in vec.designs)
    assert vec.observation_space.shape == (5, 4) and vec.action_space.shape == (5, 1)
    assert vec.spec is not None and vec.spec.kwargs["num_envs"] == 5
    # the vector env is the ids' default; "sync" still gives Gymnasium's SyncVectorEnv
    assert type(gym.make_vec("pendular/Acrobot-v0", num_envs=2)) is vector_env_class("acrobot")
    assert isinstance(gym.make_vec("pendular/Acrobot-v0", 2, vectorization_mode="sync"), gym.vector.SyncVectorEnv)
    # max_episode_steps: only as the horizon's value (no TimeLimit here to give it another meaning)
    seven = gym.make_vec(spec, num_envs=2, horizon=7, max_episode_steps=7)
    assert seven.system.horizon == 7
    nine = make_vec("acrobot", 2, horizon=9, l2=1.5)
    assert nine.system.horizon == 9
    again = gym.make_vec(nine.spec)  # the spec remakes the same vector env
    assert type(again) is type(nine) and again.num_envs == 2 and again.system.horizon == 9
    assert again.designs == nine.designs


def test_a_family_variant_is_vectorized_as_itself():
    vec = gym.make_vec("pendular/NLinkPendulum-v0", num_envs=2, links=3, horizon=HORIZON)
    single = gym.make("pendular/NLinkPendulum-v0", links=3, horizon=HORIZON)
    assert vec.robot is single.unwrapped.robot and vec.single_observation_space == single.observation_space
    assert vec.designs == (single.unwrapped.design,) * 2


@pytest.fixture
def urdf_robot_id():
    """A robot registered from a URDF file (``register_robot``), removed again after the test."""
    robot = pendular_envs.robot_from_urdf(EXAMPLE_URDF, name="vec_three_link")
    env_id = pendular_envs.register_robot(robot)
    yield env_id
    pendular_envs.ROBOTS.pop(robot.name, None)
    pendular_envs.ENV_IDS.pop(robot.name, None)
    gym.registry.pop(env_id, None)


@pytest.mark.parametrize("env_id", [*ENV_IDS, "urdf"])
def test_registered_ids_make_the_vector_env_with_sync_trajectories(env_id, request):
    """``gym.make_vec(id, vectorization_mode="vector_entry_point", **design)`` against
    ``"sync"`` with the same keywords, seeds and actions: the same arrays bit for bit."""
    if env_id == "urdf":
        env_id = request.getfixturevalue("urdf_robot_id")
        assert gym.spec(env_id).vector_entry_point == "pendular_envs.vector:VecThreeLinkVectorEnv"
    design = _designs(env_id, 2)[1].to_dict()
    kwargs = {"horizon": HORIZON, "reset_noise": 0.05, **design}
    vec = gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec(env_id, num_envs=N, vectorization_mode="sync", **kwargs)
    assert isinstance(vec, PendularVectorEnv) and all(d.to_dict() == design for d in vec.designs)
    assert np.array_equal(vec.reset(seed=11)[0], sync.reset(seed=11)[0])
    for a in _actions(env_id, 2 * HORIZON + 2):
        got, want = vec.step(a), sync.step(a)
        for k in range(4):
            assert np.array_equal(got[k], want[k]), (env_id, k, got[k], want[k])
    sync.close()


def test_sb3_adapter_is_dummy_vec_env_exactly():
    from pendular.train.sb3_vector import SB3VecEnv
    from stable_baselines3.common.vec_env import DummyVecEnv

    env_id = "pendular/CartPole-v0"
    designs = _designs(env_id, 3)
    ours = SB3VecEnv(env_id, 3, designs=designs, horizon=4, reset_noise=0.1)
    theirs = DummyVecEnv([lambda d=d: gym.make(env_id, **d.to_dict(), horizon=4, reset_noise=0.1) for d in designs])
    ours.seed(3)
    theirs.seed(3)
    assert np.array_equal(ours.reset(), theirs.reset())
    for a in _actions(env_id, 10, 3):
        o1, r1, d1, i1 = ours.step(a)
        o2, r2, d2, i2 = theirs.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and r1.dtype == r2.dtype
        assert np.array_equal(d1, d2)
        for mine, other in zip(i1, i2):
            assert mine["TimeLimit.truncated"] == other["TimeLimit.truncated"]
            assert mine["t"] == other["t"] and mine["cost"] == other["cost"]
            assert ("terminal_observation" in mine) == ("terminal_observation" in other)
            if "terminal_observation" in other:
                assert np.array_equal(mine["terminal_observation"], other["terminal_observation"])
    assert ours.get_attr("design") == list(designs)


def test_sb3_trains_on_the_adapter():
    from pendular.train.sb3_vector import SB3VecEnv
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(SB3VecEnv("pendulum", 8, horizon=10))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps == 256
    assert len(model.ep_info_buffer) == 256 // 10 // 8 * 8 and all(e["l"] == 10 for e in model.ep_info_buffer)


def test_constants_are_shared_and_change_for_every_sub_env():
    vec = make_vec("pendulum", 2)
    obs, _ = vec.reset(options={"constants": {"g": 3.0}, "state": [1.0, 0.0]})
    single = gym.make("pendular/Pendulum-v0", g=3.0)
    single.reset(options={"state": [1.0, 0.0]})
    want = single.step(np.array([0.5]))
    got = vec.step(np.full((2, 1), 0.5))
    assert vec.system.constants.g == 3.0
    assert np.array_equal(got[0], np.tile(want[0], (2, 1))) and np.array_equal(got[1], [want[1]] * 2)
    with pytest.raises(ValueError, match=r"'constants' changes every sub-env"):
        vec.reset(options={"constants": {"g": 4.0}, "reset_mask": np.array([True, False])})
    assert vec.system.constants.g == 3.0


def test_divergence_end_stops_only_the_diverged_sub_env():
    # oracle: a single env with the same start steps exactly as the sub-env that did not diverge
    start = [[0.95 * np.pi, 0.0, 0.0, 0.0], [0.0, 0.0, 1e200, 1e200]]
    vec = make_vec("acrobot", 2, divergence="end", autoreset_mode="Disabled")
    vec.reset(seed=0, options={"state": start})
    obs, reward, terminated, truncated, info = vec.step(np.array([[3.0], [3.0]]))
    single = gym.make("pendular/Acrobot-v0")
    single.reset(seed=0)
    s_obs, s_reward, *_ = single.step(np.array([3.0]))
    np.testing.assert_array_equal(obs[0], s_obs)
    assert reward[0] == s_reward and reward[1] == 0.0
    np.testing.assert_array_equal(obs[1], start[1])  # the diverged sub-env keeps its state
    assert terminated.tolist() == [False, True] and not truncated.any()
    assert info["diverged"].tolist() == [False, True] and info["t"].tolist() == [1, 0]
    with pytest.raises(RuntimeError, match=r"sub-env 1 ended"):
        vec.step(np.zeros((2, 1)))  # until it is reset
    vec.reset(options={"reset_mask": np.array([False, True])})
    vec.step(np.zeros((2, 1)))
    same = make_vec("acrobot", 2, divergence="end", autoreset_mode="SameStep")
    same.reset(options={"state": start})
    obs, _, terminated, _, info = same.step(np.zeros((2, 1)))
    assert terminated[1] and info["_final_obs"].tolist() == [False, True]
    np.testing.assert_array_equal(info["final_obs"][1], start[1])
    np.testing.assert_allclose(obs[1], [0.95 * np.pi, 0.0, 0.0, 0.0])  # reset in the same step
    with pytest.raises(ValueError, match=r"divergence must be 'raise' or 'end', got 'ignore'"):
        make_vec("acrobot", 2, divergence="ignore")
