"""The torch twin agrees with the env (float64, 1e-12) and has correct gradients."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import pendular_envs

ENV_IDS = [robot.env_id for robot in pendular_envs.ROBOTS.values()]


def robot(env_id):
    return pendular_envs.robot_of(env_id)


def random_design(env_id, rng, low=0.3, high=3.0):
    return {k: float(rng.uniform(low, high)) for k in robot(env_id).design_cls.names()}


def random_state(env_id, rng):
    return rng.uniform(-4.0, 4.0, robot(env_id).nx)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("integrator", ["euler", "rk4", "semi-implicit"])
def test_env_step_equals_twin_step_on_random_states_controls_designs(env_id, integrator):
    rng = np.random.default_rng(10)
    env = gym.make(env_id, integrator=integrator)
    base = env.unwrapped
    for _ in range(40):
        design = random_design(env_id, rng)
        x = random_state(env_id, rng)
        u = rng.uniform(-0.8, 0.8, robot(env_id).nu) * base.control_limit  # within the limits
        env.reset(options={"state": x, "design": design})
        obs, *_ = env.step(u)
        twin = base.twin
        assert twin.design == base.design
        got = twin.step(torch.as_tensor(x), torch.as_tensor(u)).numpy()
        np.testing.assert_allclose(obs, got, rtol=1e-12, atol=1e-12)
        # the twin with an explicit design dict (not its own) agrees too
        got2 = pendular_envs.Twin(base.system, base.design.replace(**{k: 1.0 for k in design})).step(
            torch.as_tensor(x), torch.as_tensor(u), design=design
        )
        np.testing.assert_allclose(obs, got2.numpy(), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_env_episode_equals_batched_twin_rollout(env_id):
    rng = np.random.default_rng(11)
    env = gym.make(env_id)
    base = env.unwrapped
    n, horizon = 6, base.horizon
    # not too light: 50 steps of random torques spin a light two-link arm past RK4's stability
    designs = [random_design(env_id, rng, 0.8, 2.0) for _ in range(n)]
    x0 = np.stack([random_state(env_id, rng) * 0.3 for _ in range(n)])
    controls = rng.uniform(-3, 3, (n, horizon, robot(env_id).nu))
    env_states, env_returns = [], []
    for i in range(n):
        obs, _ = env.reset(options={"state": x0[i], "design": designs[i]})
        traj, total = [obs], 0.0
        for t in range(horizon):
            obs, reward, _, _, _ = env.step(controls[i, t])
            traj.append(obs)
            total += reward
        env_states.append(traj)
        env_returns.append(total)
    # one batched twin call: design fields of shape (n,), broadcasting over the batch
    batch = {k: torch.tensor([d[k] for d in designs], dtype=torch.float64) for k in designs[0]}
    twin = base.twin
    states = twin.rollout(torch.as_tensor(x0), torch.as_tensor(controls), design=batch)
    assert states.shape == (n, horizon + 1, base.system.nx)
    np.testing.assert_allclose(np.array(env_states), states.numpy(), rtol=1e-12, atol=1e-12)
    cost = twin.cost(states, torch.as_tensor(controls))
    np.testing.assert_allclose(-np.array(env_returns), cost.numpy(), rtol=1e-12)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_env_episode_under_feedback_equals_the_twin_policy_rollout(env_id):
    # oracle: the env stepped under u_t = controls_t + K_t (x_t - nominal_t), the law computed here
    # in NumPy from each observation; the twin's one rollout loop applies the same law in torch
    rng = np.random.default_rng(12)
    env = gym.make(env_id)
    base = env.unwrapped
    nx, nu = base.system.nx, base.system.nu
    n, horizon = 3, 20
    designs = [random_design(env_id, rng, 0.8, 2.0) for _ in range(n)]
    x0 = np.stack([random_state(env_id, rng) * 0.3 for _ in range(n)])
    limit = np.asarray(base.control_limit, dtype=np.float64)
    controls = rng.uniform(-0.3, 0.3, (n, horizon, nu)) * limit
    gains = rng.normal(0.0, 0.05, (n, horizon, nu, nx))
    nominal = rng.normal(0.0, 0.3, (n, horizon + 1, nx))
    env_states, env_controls = [], []
    for i in range(n):
        obs, _ = env.reset(options={"state": x0[i], "design": designs[i]})
        traj, applied = [obs], []
        for t in range(horizon):
            u = controls[i, t] + gains[i, t] @ (obs - nominal[i, t])
            assert np.all(np.abs(u) < limit)  # inside the env's box: no clipping on either side
            obs, *_ = env.step(u)
            traj.append(obs)
            applied.append(u)
        env_states.append(traj)
        env_controls.append(applied)
    batch = {k: torch.tensor([d[k] for d in designs], dtype=torch.float64) for k in designs[0]}
    r = base.twin.policy_rollout(x0, controls, batch, torch.as_tensor(gains), torch.as_tensor(nominal))
    np.testing.assert_allclose(r.controls.numpy(), np.array(env_controls), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r.states.numpy(), np.array(env_states), rtol=1e-12, atol=1e-12)
    # without feedback it is the open-loop rollout, to the bit
    open_loop = base.twin.policy_rollout(x0, controls, batch)
    assert torch.equal(open_loop.states, base.twin.rollout(x0, controls, batch))
    assert torch.equal(open_loop.controls, torch.as_tensor(controls))
    with pytest.raises(ValueError, match="gains and nominal must be given together"):
        base.twin.policy_rollout(x0, controls, batch, torch.as_tensor(gains))


def design_tensors(env_id, rng, batch=()):
    d = random_design(env_id, rng)
    return {k: torch.full(batch, v, dtype=torch.float64, requires_grad=True) for k, v in d.items()}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gradcheck_step_in_state_control_and_design(env_id):
    rng = np.random.default_rng(12)
    twin = gym.make(env_id).unwrapped.twin
    names = twin.design.names()
    x = torch.as_tensor(np.stack([random_state(env_id, rng) for _ in range(3)]), dtype=torch.float64)
    x.requires_grad_(True)
    u = torch.as_tensor(rng.uniform(-10, 10, (3, robot(env_id).nu)), dtype=torch.float64).requires_grad_(True)
    d = design_tensors(env_id, rng, batch=(3,))

    def step(x, u, *fields):
        return twin.step(x, u, design=dict(zip(names, fields)))

    assert torch.autograd.gradcheck(step, (x, u, *[d[n] for n in names]), eps=1e-6, atol=1e-7, rtol=1e-6)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gradcheck_rollout_and_cost_in_state_control_and_design(env_id):
    rng = np.random.default_rng(13)
    twin = gym.make(env_id).unwrapped.twin
    names = twin.design.names()
    x0 = torch.as_tensor(random_state(env_id, rng) * 0.5, dtype=torch.float64).requires_grad_(True)
    controls = torch.as_tensor(rng.uniform(-3, 3, (2, 6, robot(env_id).nu)), dtype=torch.float64).requires_grad_(True)
    d = design_tensors(env_id, rng)

    def rollout(x0, controls, *fields):
        return twin.rollout(x0, controls, design=dict(zip(names, fields)))

    def cost(x0, controls, *fields):
        return twin.trajectory_cost(x0, controls, design=dict(zip(names, fields)))

    inputs = (x0, controls, *[d[n] for n in names])
    assert torch.autograd.gradcheck(rollout, inputs, eps=1e-6, atol=1e-6, rtol=1e-5)
    assert torch.autograd.gradcheck(cost, inputs, eps=1e-6, atol=1e-5, rtol=1e-5)


def test_design_gradient_matches_central_difference_of_env_return():
    # an oracle outside torch: the env's own return under perturbed designs
    env = gym.make("pendular/Pendulum-v0")
    base = env.unwrapped
    controls = np.random.default_rng(14).uniform(-5, 5, (base.horizon, base.robot.nu))

    def env_cost(m):
        env.reset(options={"design": {"m": m, "l": 2.0}})
        return -sum(env.step(u)[1] for u in controls)

    m = torch.tensor(1.3, dtype=torch.float64, requires_grad=True)
    j = base.twin.trajectory_cost(base.twin.x0, torch.as_tensor(controls), design={"m": m, "l": 2.0})
    (grad,) = torch.autograd.grad(j, m)
    h = 1e-6
    fd = (env_cost(1.3 + h) - env_cost(1.3 - h)) / (2 * h)
    assert grad.item() == pytest.approx(fd, rel=1e-5)
