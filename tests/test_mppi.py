"""MPPI agent: determinism, the Algorithm 2 weights (oracle), robustness, quality (small sizes)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from pendular.agents import MPPI, MPPIResult, MPPISettings
from pendular.agents import mppi as mppi_module
from pendular.agents.base import PlanResult

import pendular_envs  # noqa: F401  (registers the envs)


def pendulum(horizon: int = 12) -> gym.Env:
    return gym.make("pendular/Pendulum-v0", horizon=horizon)


def acrobot(horizon: int = 8) -> gym.Env:
    return gym.make("pendular/Acrobot-v0", preset="authors-code", horizon=horizon)


def zero_cost(env: gym.Env) -> float:
    twin = env.unwrapped.twin
    u = torch.zeros(env.unwrapped.horizon, twin.nu, dtype=torch.float64)
    return float(twin.trajectory_cost(twin.x0, u))


SMALL_OPEN = dict(num_samples=64, mode="open-loop", iterations=6)
SMALL_RECEDING = dict(num_samples=64, mode="receding", planning_horizon=5, iterations_per_step=2)


@pytest.mark.parametrize("kw", [SMALL_OPEN, SMALL_RECEDING], ids=["open-loop", "receding"])
def test_result_fields_and_exact_cost(kw):
    env = pendulum()
    res = MPPI(env, seed=0, **kw).plan()
    assert isinstance(res, MPPIResult) and isinstance(res, PlanResult)
    assert res.states.shape == (13, 2) and res.states.dtype == np.float64
    assert res.controls.shape == (12, 1)
    assert np.all(np.abs(res.controls) <= env.unwrapped.max_torque)
    twin = env.unwrapped.twin
    j = float(twin.trajectory_cost(twin.x0, torch.as_tensor(res.controls)))
    assert res.cost == pytest.approx(j, rel=1e-12)
    # the env, executing the controls, pays exactly J
    env.reset()
    total = sum(-env.step(u)[1] for u in res.controls)
    assert total == pytest.approx(res.cost, rel=1e-10)
    assert res.wall_time > 0 and res.iterations > 0 and len(res.cost_history) > 0


@pytest.mark.parametrize("kw", [SMALL_OPEN, SMALL_RECEDING], ids=["open-loop", "receding"])
def test_deterministic_for_a_seed_and_seeds_differ(kw):
    env = acrobot()
    a = MPPI(env, seed=3, **kw).plan()
    b = MPPI(env, seed=3, **kw).plan()
    c = MPPI(env, seed=4, **kw).plan()
    np.testing.assert_array_equal(a.controls, b.controls)
    assert a.cost == b.cost and a.cost_history == b.cost_history
    assert a.cost_history[1:] != c.cost_history[1:]


def test_improves_on_the_initial_guess():
    env = pendulum(20)
    j0 = zero_cost(env)
    costs = [MPPI(env, seed=s, num_samples=100, mode="open-loop", iterations=25).plan() for s in range(3)]
    for res in costs:
        assert res.cost_history[0] == pytest.approx(j0, rel=1e-12)  # index 0: the initial guess
        assert res.cost < res.cost_history[0]
    assert np.mean([r.cost for r in costs]) < 0.8 * j0


def test_weights_match_a_hand_computation_of_algorithm_2():
    # oracle: Algorithm 2 lines 8 and 12-15 written out with plain loops
    rng = np.random.default_rng(7)
    k, t, nu = 6, 3, 2
    costs = rng.uniform(10.0, 14.0, size=k)
    u = rng.normal(size=(t, nu))
    noise = rng.normal(size=(t, nu, k))
    sigma = np.array([0.7, 1.3])
    lam = 2.5
    expected_s = np.empty(k)
    for j in range(k):
        s = costs[j]
        for step in range(t):
            s += lam * sum(u[step, i] / sigma[i] ** 2 * noise[step, i, j] for i in range(nu))
        expected_s[j] = s
    beta = min(expected_s)
    unnorm = [math.exp(-(s - beta) / lam) for s in expected_s]
    expected_w = np.array(unnorm) / sum(unnorm)

    out = mppi_module.mppi_weights(costs, u, noise, sigma, lam, temperature="fixed")
    np.testing.assert_allclose(out.augmented_costs, expected_s, rtol=1e-13)
    np.testing.assert_allclose(out.weights, expected_w, rtol=1e-12)
    assert out.temperature == lam
    assert out.ess == pytest.approx(1.0 / np.sum(expected_w**2))
    # the update u += sum_k w_k eps_k
    update = sum(expected_w[j] * noise[:, :, j] for j in range(k))
    np.testing.assert_allclose(np.einsum("k,tjk->tj", out.weights, noise), update, rtol=1e-12)


def test_one_iteration_of_the_agent_is_algorithm_2(monkeypatch):
    # record the batch the agent rolls out, then redo the update by hand
    seen = []
    real = mppi_module.rollout_costs

    def record(system, design, x0, controls):
        costs = real(system, design, x0, controls)
        seen.append((controls.copy(), costs.copy()))
        return costs

    monkeypatch.setattr(mppi_module, "rollout_costs", record)
    env, k, lam, sigma = pendulum(4), 16, 40.0, 2.0
    init = np.array([[3.0], [-1.0], [2.0], [0.5]])
    agent = MPPI(
        env,
        num_samples=k,
        seed=11,
        mode="open-loop",
        iterations=1,
        temperature="fixed",
        lambda_=lam,
        sigma=sigma,
        keep_best=False,
    )
    res = agent.plan(init=init)
    batch, costs = seen[0]
    noise = batch[:, 0, :k] - init  # (T, K), what was applied
    np.testing.assert_array_equal(batch[:, 0, k], init[:, 0])  # the nominal column
    s = costs[:k] + lam * (init[:, 0] / sigma**2) @ noise  # J_k + lambda sum_t u_t Sigma^-1 eps_t
    w = np.exp(-(s - s.min()) / lam)
    w /= w.sum()
    np.testing.assert_allclose(res.controls[:, 0], init[:, 0] + noise @ w, rtol=1e-12, atol=1e-12)


def test_adaptive_temperature_hits_the_target_ess():
    rng = np.random.default_rng(1)
    k = 500
    costs = rng.uniform(1000.0, 5000.0, size=k)  # costs in the thousands: lambda = 1 picks one sample
    u = np.zeros((4, 1))
    noise = rng.normal(size=(4, 1, k))
    fixed = mppi_module.mppi_weights(costs, u, noise, np.ones(1), 1.0, temperature="fixed")
    assert fixed.ess < 1.5  # one or two samples carry all the weight
    adapted = mppi_module.mppi_weights(costs, u, noise, np.ones(1), 1.0, temperature="ess", target_ess=0.05)
    assert adapted.ess == pytest.approx(0.05 * k, rel=0.05)
    assert adapted.weights.sum() == pytest.approx(1.0)


def test_non_finite_sample_costs_get_zero_weight():
    rng = np.random.default_rng(2)
    k = 8
    costs = rng.uniform(5.0, 6.0, size=k)
    costs[[1, 4]] = np.nan
    costs[6] = np.inf
    u = np.ones((2, 1))
    noise = rng.normal(size=(2, 1, k))
    out = mppi_module.mppi_weights(costs, u, noise, np.ones(1), 0.5, temperature="ess", target_ess=0.3)
    assert np.all(np.isfinite(out.weights))
    assert out.weights[[1, 4, 6]].tolist() == [0.0, 0.0, 0.0]
    assert out.weights.sum() == pytest.approx(1.0)
    assert out.finite == 5
    none = mppi_module.mppi_weights(np.full(k, np.nan), u, noise, np.ones(1), 0.5)
    assert none.finite == 0 and not np.any(none.weights)


def test_plan_survives_diverging_samples(monkeypatch):
    real = mppi_module.rollout_costs

    def poisoned(system, design, x0, controls):
        costs = real(system, design, x0, controls)
        if controls.shape[-1] > 1:  # poison half the samples of every batch (not the nominal)
            costs[: controls.shape[-1] // 2 : 1] = np.nan
            costs[1::7] = np.inf
        return costs

    monkeypatch.setattr(mppi_module, "rollout_costs", poisoned)
    env = pendulum()
    for kw in (SMALL_OPEN, SMALL_RECEDING):
        res = MPPI(env, seed=0, **kw).plan()
        assert np.all(np.isfinite(res.controls)) and math.isfinite(res.cost)
    # every sample non-finite: the plan stays at the initial guess, no NaN
    monkeypatch.setattr(mppi_module, "rollout_costs", lambda s, d, x, c: np.full(c.shape[-1], np.nan))
    res = MPPI(env, seed=0, **SMALL_OPEN).plan()
    np.testing.assert_array_equal(res.controls, np.zeros((12, 1)))


def test_fresh_noise_every_time_step_and_iteration(monkeypatch):
    batches = []
    real = mppi_module.rollout_costs

    def record(system, design, x0, controls):
        batches.append(controls.copy())
        return real(system, design, x0, controls)

    monkeypatch.setattr(mppi_module, "rollout_costs", record)
    MPPI(pendulum(), seed=0, num_samples=32, mode="open-loop", iterations=3).plan()
    first, second = batches[0][:, 0, :32], batches[1][:, 0, :32]
    # the authors' code reused one noise draw at all time steps
    assert not np.allclose(first[0], first[1])
    assert not np.allclose(first - first.mean(1, keepdims=True), second - second.mean(1, keepdims=True))


@pytest.mark.parametrize("kw", [SMALL_OPEN, SMALL_RECEDING], ids=["open-loop", "receding"])
def test_warm_start_is_not_modified_in_place(kw):
    env = pendulum()
    init = np.linspace(-3.0, 3.0, 12)[:, None]
    kept = init.copy()
    agent = MPPI(env, seed=0, **kw)
    res = agent.plan(init=init)
    np.testing.assert_array_equal(init, kept)
    assert not np.shares_memory(res.controls, init)
    init_t = torch.as_tensor(kept.copy())
    agent.plan(init=init_t)
    np.testing.assert_array_equal(init_t.numpy(), kept)


def test_warm_start_and_design_are_used():
    env = pendulum()
    agent = MPPI(env, seed=0, num_samples=64, mode="open-loop", iterations=1)
    good = MPPI(env, seed=1, num_samples=128, mode="open-loop", iterations=30).plan()
    warm = agent.plan(init=good.controls)
    assert warm.cost_history[0] == pytest.approx(good.cost, rel=1e-12)
    assert warm.cost <= good.cost + 1e-9  # keeps the best evaluated sequence
    heavy = MPPI(env, seed=0, **SMALL_OPEN).plan(design={"m": 2.0})
    twin = env.unwrapped.twin
    j = float(twin.trajectory_cost(twin.x0, torch.as_tensor(heavy.controls), {"m": 2.0}))
    assert heavy.cost == pytest.approx(j, rel=1e-12)


def test_predict_is_receding_horizon_mpc_matching_plan():
    env = pendulum(10)
    kw = dict(num_samples=64, mode="receding", planning_horizon=4, iterations_per_step=2)
    planned = MPPI(env, seed=5, **kw).plan()
    agent = MPPI(env, seed=5, **kw)
    obs, _ = env.reset()
    total, actions = 0.0, []
    for _ in range(10):
        action, state = agent.predict(obs)
        assert state is None and action.shape == (1,)
        actions.append(action)
        obs, reward, _, truncated, _ = env.step(action)
        total -= reward
    assert truncated
    np.testing.assert_allclose(np.array(actions), planned.controls, rtol=0, atol=1e-12)
    assert total == pytest.approx(planned.cost, rel=1e-10)


def test_predict_open_loop_replans_and_acts():
    env = pendulum(8)
    agent = MPPI(env, seed=0, num_samples=32, mode="open-loop", iterations=5, replan_iterations=1)
    obs, _ = env.reset()
    for _ in range(8):
        action, _ = agent.predict(obs[None, :])
        assert action.shape == (1, 1) and np.all(np.isfinite(action))
        obs, *_ = env.step(action[0])


def test_paper_preset():
    env = pendulum()
    agent = MPPI.paper(env, seed=0)
    assert agent.num_samples == 1000 and agent.mode == "receding" and agent.planning_horizon == 10
    assert agent.iterations_per_step == 1 and agent.temperature == "fixed"
    assert agent.lambda_ == 1.0 and agent.sigma.tolist() == [10.0] and agent.sigma_decay == 1.0
    res = MPPI.paper(env, seed=0, num_samples=50).plan()
    assert np.all(np.isfinite(res.controls))


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(num_samples=0), "num_samples"),
        (dict(num_samples=-5), "num_samples"),
        (dict(num_samples=2.5), "num_samples"),
        (dict(sigma=0.0), "sigma"),
        (dict(sigma=-1.0), "sigma"),
        (dict(sigma=float("nan")), "sigma"),
        (dict(mode="closed"), "mode"),
        (dict(temperature="hot"), "temperature"),
        (dict(target_ess=0.0), "target_ess"),
        (dict(lambda_=0.0), "lambda_"),
        (dict(planning_horizon=0), "planning_horizon"),
    ],
)
def test_bad_constructor_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        MPPI(pendulum(), **kwargs)


def test_settings_dataclass_records_the_constructor_keywords():
    import inspect

    # the constructor's keywords are the dataclass's fields, with the same defaults
    params = inspect.signature(MPPI).parameters
    assert params["num_samples"].default == MPPISettings.num_samples
    assert params["seed"].default == MPPISettings.seed
    agent = MPPI(pendulum(), 64, 3, mode="open-loop", sigma=4.0)
    assert agent.settings == MPPISettings(num_samples=64, seed=3, mode="open-loop", sigma=4.0, sigma_decay=0.98)
    assert MPPI(pendulum()).settings.sigma_decay == 0.8  # the receding default, resolved
    assert MPPI.paper(pendulum()).settings.planning_horizon == 10
    with pytest.raises(ValueError, match="unknown MPPI setting.*samples"):
        MPPI(pendulum(), samples=10)


def test_bad_plan_arguments():
    agent = MPPI(pendulum(), seed=0, **SMALL_OPEN)
    with pytest.raises(ValueError, match="x0"):
        agent.plan(x0=[float("nan"), 0.0])
    with pytest.raises(ValueError, match="x0"):
        agent.plan(x0=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="init"):
        agent.plan(init=np.zeros((11, 1)))
    with pytest.raises(ValueError, match="init"):
        agent.plan(init=np.full((12, 1), np.inf))
    with pytest.raises(ValueError, match="design"):
        agent.plan(design={"mass": 1.0})


@pytest.mark.slow
def test_reduced_quality_pendulum_near_ilqr():
    # 49 controls as the authors ran it; iLQR optimum 1207.17, zero control far above
    env = pendulum(49)
    j0 = zero_cost(env)
    costs = [MPPI(env, seed=s, num_samples=1000, mode="open-loop", iterations=200).plan().cost for s in range(2)]
    assert np.mean(costs) < 0.5 * j0
    assert np.mean(costs) < 1207.17 * 1.05


def _numpy_rollout_costs(system, design, x0, controls):
    # independent reference: the open-loop loop MPPI ran before the model layer, on the traced
    # NumPy kernels (the same bits as the generic functions), one (K,) array per component
    from pendular_envs.kernels import bind, kernels

    b = bind(system, kernels(system, "numpy"), design)
    with np.errstate(all="ignore"):
        x = tuple(np.full(controls.shape[-1], float(v)) for v in x0)
        total = np.zeros(controls.shape[-1])
        for t in range(controls.shape[0]):
            x, cost = b.step_cost(x, tuple(controls[t]), b.h)
            total = total + cost
        total = total + b.final(x)
    return np.where(np.isfinite(total), total, np.inf)


@pytest.mark.parametrize("name", sorted(pendular_envs.ROBOTS))
def test_rollout_costs_equal_the_numpy_loop_bit_for_bit(name, monkeypatch):
    # the model's open-loop costs (one compiled call where compiled kernels are on, the NumPy
    # array rollouts where they are off) against the NumPy loop; scales 30 and 1e4 diverge some
    # or all samples of most robots (cost inf on every path)
    from pendular_envs import ckernels
    from pendular_envs.model.rollouts import compiled_for

    env = gym.make(pendular_envs.ROBOTS[name].env_id)
    system, design = env.unwrapped.system, env.unwrapped.design
    assert ckernels.backend() != "c" or compiled_for(system) is not None  # the compiled path runs
    x0 = np.asarray(system.start, dtype=np.float64) + 0.1
    rng = np.random.default_rng(5)
    for scale in (1.0, 30.0, 1e4):
        controls = rng.normal(0.0, scale, (25, system.nu, 33))
        expected = _numpy_rollout_costs(system, design, x0, controls)
        assert np.isfinite(expected).any() or scale > 1.0
        np.testing.assert_array_equal(mppi_module.rollout_costs(system, design, x0, controls), expected)
        with monkeypatch.context() as m:
            m.setenv(ckernels.BACKEND_VARIABLE, "python")
            np.testing.assert_array_equal(mppi_module.rollout_costs(system, design, x0, controls), expected)
