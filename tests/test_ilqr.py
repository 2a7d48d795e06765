"""iLQR: oracle tests (Riccati LQR, autograd gradient), batching, the paper's costs, predict, errors."""

import dataclasses
import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
from pendular.agents import ILQR, ILQRResult
from pendular.agents.ilqr_problem import Members

import pendular_envs  # noqa: F401  (registers the envs)
from pendular_envs import PendulumDesign
from pendular_envs.kernels import UntraceableWarning


# ---- a linear system with a quadratic cost, behind the twin interface --------------------------
class LinearSystem:
    """``x' = A x + B u``, ``l = sum_i q_i x_i^2 + r |u|^2``, ``l_f = sum_i qf_i x_i^2``.

    Written on components, so it runs on floats, NumPy arrays and torch tensors
    like the package's own systems.
    """

    def __init__(self, a, b, q, r, qf, horizon, start):
        self.a, self.b = np.asarray(a, float), np.asarray(b, float)
        self.q, self.r, self.qf = list(q), float(r), list(qf)
        self.nx, self.nu = self.b.shape
        self.horizon = horizon
        self.start = tuple(start)
        self.target = (0.0,) * self.nx

    def step(self, x, u, design):
        out = []
        for i in range(self.nx):
            v = 0.0
            for j in range(self.nx):
                v = v + float(self.a[i, j]) * x[j]
            for j in range(self.nu):
                v = v + float(self.b[i, j]) * u[j]
            out.append(v)
        return tuple(out)

    def stage_cost(self, x, u):
        total = 0.0
        for qi, xi in zip(self.q, x):
            total = total + qi * xi * xi
        for uj in u:
            total = total + self.r * uj * uj
        return total

    def final_cost(self, x):
        total = 0.0
        for qi, xi in zip(self.qf, x):
            total = total + qi * xi * xi
        return total


def riccati_lqr(sys_, horizon, x0):
    """Textbook finite-horizon discrete LQR (Riccati), written independently of the planner."""
    a, b = sys_.a, sys_.b
    q, r, qf = 2 * np.diag(sys_.q), 2 * sys_.r * np.eye(sys_.nu), 2 * np.diag(sys_.qf)  # l = x'Qx/2
    p = qf
    gains = [None] * horizon
    for t in reversed(range(horizon)):
        k = -np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
        gains[t] = k
        p = q + a.T @ p @ (a + b @ k)
    x = np.asarray(x0, float)
    xs, us, cost = [x], [], 0.0
    for t in range(horizon):
        u = gains[t] @ x
        cost += 0.5 * (x @ q @ x + u @ r @ u)
        x = a @ x + b @ u
        xs.append(x)
        us.append(u)
    cost += 0.5 * x @ qf @ x
    return SimpleNamespace(states=np.array(xs), controls=np.array(us), gains=np.array(gains), cost=cost)


@pytest.fixture(scope="module")
def linear_model():
    dt = 0.1
    system = LinearSystem(
        a=[[1.0, dt, 0.0], [0.0, 1.0, dt], [0.1, 0.0, 0.95]],
        b=[[0.0, 0.0], [dt, 0.0], [0.0, 2 * dt]],
        q=[3.0, 1.0, 0.5],
        r=0.2,
        qf=[10.0, 5.0, 1.0],
        horizon=30,
        start=(1.0, -0.5, 2.0),
    )
    return SimpleNamespace(system=system, design=None)


def test_linear_quadratic_equals_riccati_lqr(linear_model):
    # a model of no pendular robot cannot be traced: the planner says so (once) and runs
    # the model's own functions
    with pytest.warns(UntraceableWarning, match="LinearSystem"):
        res = ILQR(linear_model, starts=("zero",)).plan()
    ref = riccati_lqr(linear_model.system, 30, linear_model.system.start)
    assert isinstance(res, ILQRResult)
    assert res.converged and res.iterations <= 2
    np.testing.assert_allclose(res.controls, ref.controls, rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.states, ref.states, rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.gains, ref.gains, rtol=0, atol=1e-8)
    assert res.cost == pytest.approx(ref.cost, rel=1e-10)
    # the default multi-start finds the same (unique) optimum, and says it converged: a start
    # pruned at exactly the converged start's cost is reported as the converged one
    res_all = ILQR(linear_model).plan()
    np.testing.assert_allclose(res_all.controls, ref.controls, rtol=0, atol=1e-8)
    assert res_all.converged
    x0 = np.random.default_rng(0).normal(size=(40, 3))
    batch = ILQR(linear_model).plan(x0=x0)
    assert batch.converged.all()
    for i in (0, 3, 6):
        ref_i = riccati_lqr(linear_model.system, 30, x0[i])
        np.testing.assert_allclose(batch.controls[i], ref_i.controls, rtol=0, atol=1e-8)


@pytest.fixture(scope="module")
def pendulum():
    env = gym.make("pendular/Pendulum-v0", horizon=49)
    return env, ILQR(env).plan()


@pytest.fixture(scope="module")
def acrobot_code():
    env = gym.make("pendular/Acrobot-v0", preset="authors-code", horizon=49)
    return env, ILQR(env).plan()


def test_paper_costs_pendulum(pendulum):
    _, res = pendulum
    assert res.converged
    # paper 1207.17 (FACTS: 1207.1735 with the authors' +1e-6 term); converged to 1e-12: 1207.172958
    assert res.cost == pytest.approx(1207.17296, abs=1e-4)
    assert np.abs(res.controls).max() == pytest.approx(30.70, abs=0.01)
    assert res.states.shape == (50, 2) and res.controls.shape == (49, 1) and res.gains.shape == (49, 1, 2)


def test_paper_costs_acrobot_authors_code(acrobot_code):
    _, res = acrobot_code
    assert res.converged
    assert res.cost == pytest.approx(749.56448, abs=1e-4)  # paper 749.56; converged to 1e-12: 749.564480
    assert np.abs(res.controls).max() == pytest.approx(37.04, abs=0.01)


def test_acrobot_as_printed_escapes_the_bad_local_minimum():
    env = gym.make("pendular/Acrobot-v0")
    res = ILQR(env).plan()
    assert res.cost == pytest.approx(1470.96724, abs=1e-4)  # zero controls alone end at 4780.06
    assert res.info["start"] == "lqr"
    zero_only = ILQR(env, starts=("zero",), max_iterations=200).plan()
    assert zero_only.cost == pytest.approx(4780.06, abs=0.01)


def test_warm_start_is_one_more_start_beside_the_default_ones():
    env = gym.make("pendular/Acrobot-v0")
    best = ILQR(env).plan()  # 1470.97 from its LQR start
    # zero controls alone end at 4780.06; the warm start (a neighbour's solution: here the
    # optimum itself) joins them as a second start and wins
    res = ILQR(env, starts=("zero",)).plan(warm_start=best.controls)
    assert res.info["start"] == "warm"
    assert res.info["start_costs"].shape == (2,)
    assert res.cost == pytest.approx(best.cost, rel=1e-9)
    assert res.iterations <= 2
    # batched: one warm start per problem
    batch = ILQR(env, starts=("zero",)).plan(x0=np.stack([env.unwrapped.system.start] * 2), warm_start=best.controls)
    assert list(batch.info["start"]) == ["warm", "warm"]
    with pytest.raises(ValueError, match="warm_start"):
        ILQR(env).plan(warm_start=np.zeros((49, 1)))
    with pytest.raises(ValueError, match="not both"):
        ILQR(env).plan(init=best.controls, warm_start=best.controls)


def test_plan_path_carries_better_minima_to_neighbouring_designs():
    # designs along the paper's constraint m l^2 = 4; from zero controls alone the heavier
    # designs end in worse swing-up minima than their neighbours' solutions lead to
    env = gym.make("pendular/Pendulum-v0", horizon=30)
    agent = ILQR(env, starts=("zero",))
    m = np.geomspace(0.3, 15.0, 8)
    design = {"m": m, "l": np.sqrt(4.0 / m)}
    alone = agent.plan(design=design)
    path = agent.plan_path(design=design)
    assert np.all(path.cost <= alone.cost * (1 + 1e-9))
    assert path.info["path_improved"] >= 1 and path.info["path_passes"] >= 1
    i = int(np.argmax(alone.cost / path.cost))
    assert path.cost[i] < 0.9 * alone.cost[i]
    # oracle: the env, at that design, returns minus the path solution's cost
    env.unwrapped.set_design(m=float(m[i]), l=float(np.sqrt(4.0 / m[i])))
    env.reset()
    total = sum(env.step(u)[1] for u in path.controls[i])
    assert total == pytest.approx(-path.cost[i], rel=1e-9)
    assert bool(path.converged[i])


def test_random_starts_take_one_scale_each():
    env = gym.make("pendular/Pendulum-v0", horizon=10)
    agent = ILQR(env, starts=("random", "zero", "random", "random"), init_scale=(1.0, 30.0), seed=3)
    starts = agent._starts(agent._problem(None, None, None, 10), 10)
    assert [name for name, _ in starts] == ["random", "zero", "random", "random"]
    rng = np.random.default_rng(3)
    for (_, u), scale in zip([starts[0], starts[2], starts[3]], (1.0, 30.0, 1.0)):
        np.testing.assert_array_equal(u[0], np.clip(scale * rng.standard_normal((10, 1)), -50.0, 50.0))
    for bad in ((), (1.0, -2.0), "big"):
        with pytest.raises(ValueError, match="init_scale"):
            ILQR(env, init_scale=bad)


def test_cost_never_increases(pendulum, acrobot_code):
    for _, res in (pendulum, acrobot_code):
        hist = np.asarray(res.cost_history)
        assert len(hist) == res.iterations + 1
        assert np.all(np.diff(hist) <= 0)
        assert hist[-1] == res.cost


@pytest.mark.parametrize("tolerance, ratio", [(1e-7, 1e-3), (1e-12, 1e-6)])
def test_gradient_vanishes_at_convergence(pendulum, acrobot_code, tolerance, ratio):
    # first-order optimality, checked with the twin's autograd (an independent derivative)
    for env, default in (pendulum, acrobot_code):
        res = default if tolerance == 1e-7 else ILQR(env, tolerance=tolerance).plan()
        assert res.converged
        twin = env.unwrapped.twin
        u = torch.tensor(res.controls, requires_grad=True)
        j = twin.trajectory_cost(twin.x0, u)
        (grad,) = torch.autograd.grad(j, u)
        assert j.item() == pytest.approx(res.cost, rel=1e-12)
        u0 = torch.zeros_like(u, requires_grad=True)
        (grad0,) = torch.autograd.grad(twin.trajectory_cost(twin.x0, u0), u0)
        assert grad.abs().max() < ratio * grad0.abs().max()


def test_batched_equals_individual_and_deterministic():
    env = gym.make("pendular/Pendulum-v0", horizon=49)
    agent = ILQR(env)
    masses = np.array([0.5, 1.0, 2.0])
    lengths = np.array([1.5, 2.0, 2.5])
    batch = agent.plan(design=PendulumDesign(m=torch.tensor(masses, requires_grad=True), l=lengths))
    assert batch.states.shape == (3, 50, 2) and batch.gains.shape == (3, 49, 1, 2)
    assert batch.cost.shape == (3,) and batch.converged.shape == (3,)
    for i in range(3):
        one = agent.plan(design={"m": masses[i], "l": lengths[i]})
        assert batch.cost[i] == pytest.approx(one.cost, rel=1e-9)
        np.testing.assert_allclose(batch.controls[i], one.controls, atol=1e-6)
        assert batch.iterations[i] == one.iterations
    again = agent.plan(design=PendulumDesign(m=masses, l=lengths))
    np.testing.assert_array_equal(again.controls, batch.controls)
    # a batch of start states, and a warm start that is left untouched
    x0 = np.array([[0.0, 0.0], [0.3, -0.2]])
    init = np.zeros((2, 49, 1))
    res = agent.plan(x0=x0, init=init)
    assert res.cost.shape == (2,) and np.all(init == 0)
    np.testing.assert_allclose(res.states[:, 0], x0)


def test_buffers_reused_across_solves_give_the_bits_of_a_fresh_planner():
    # the planner keeps its LQ/Riccati buffers between solves (per shape): solving other designs,
    # another batch size and a box-constrained problem in between must not leak into a solve
    env = gym.make("pendular/Acrobot-v0", preset="authors-code", horizon=20)
    agent = ILQR(env)
    first = agent.plan()
    agent.plan(design={"m1": np.array([3.0, 5.0]), "l1": np.array([0.8, 1.2])})
    agent.plan(design={"m1": 2.0}, x0=np.array([3.0, 0.1, 0.0, 0.0]))
    again = agent.plan()
    fresh = ILQR(env).plan()
    for res in (again, fresh):
        assert res.cost == first.cost
        np.testing.assert_array_equal(res.controls, first.controls)
        np.testing.assert_array_equal(res.gains, first.gains)
    bounded = ILQR(env, control_limits=(-2.0, 2.0))
    b1 = bounded.plan()
    bounded.plan(design={"m1": 2.0})
    b2 = bounded.plan()
    assert b2.cost == b1.cost and np.all(np.abs(b2.controls) <= 2.0)
    np.testing.assert_array_equal(b2.gains, b1.gains)


def test_batched_acrobot_solves_are_bit_identical_to_individual_ones():
    # A batch this size runs its line search on NumPy arrays, individual solves on Python
    # floats; both evaluate the same traced operations in the same order, so every
    # accepted step, every pruning decision and every result bit agree.  Design 28 of
    # this sample once ended in another local minimum in the batch (1e-11 rounding
    # differences, amplified over 21 iterations, changed when its start was pruned).
    if not _libm_matches_numpy():
        pytest.skip("NumPy's sin/cos differ from the C library's on this platform: equal to rounding only")
    env = gym.make("pendular/Acrobot-v0", preset="authors-code", horizon=49)
    agent = ILQR(env)
    base = env.unwrapped.design
    rng = np.random.default_rng(0)
    l1 = base.l1 * rng.uniform(0.7, 1.3, 64)
    l2 = base.l2 * rng.uniform(0.7, 1.3, 64)
    pick = np.array([28, 0, 5, 11, 17, 40, 52, 63])
    batch = agent.plan(design={"l1": l1[pick], "l2": l2[pick]})
    for b, i in enumerate(pick):
        one = agent.plan(design={"l1": float(l1[i]), "l2": float(l2[i])})
        assert batch.cost[b] == one.cost
        np.testing.assert_array_equal(batch.controls[b], one.controls)
        np.testing.assert_array_equal(batch.gains[b], one.gains)
        assert batch.iterations[b] == one.iterations
    assert batch.cost[0] == pytest.approx(1181.8075, abs=1e-3)


def _libm_matches_numpy() -> bool:
    probe = np.random.default_rng(5).uniform(-20.0, 20.0, 10_000)
    return np.array_equal(np.sin(probe), [math.sin(v) for v in probe]) and np.array_equal(
        np.cos(probe), [math.cos(v) for v in probe]
    )


def _float_rollouts(forward, members, xbar, ubar, gains, alphas, limits):
    """The closed-loop rollouts on Python floats, member by member and step by step (the oracle)."""
    from pendular.agents.ilqr_problem import member_design

    from pendular_envs.kernels import bind

    n, n_alpha = alphas.shape
    horizon, nu = ubar.shape[1:]
    nx = xbar.shape[-1]
    costs = np.full((n, n_alpha), np.inf)
    states = np.zeros((n, n_alpha, horizon + 1, nx))
    controls = np.zeros((n, n_alpha, horizon, nu))
    for i in range(n):
        b = bind(forward.system, forward.math_kernels, member_design(members, i))
        for a in range(n_alpha):
            ff = (ubar[i] + gains[i, ..., nx] * alphas[i, a]).tolist()
            x = tuple(members.x0[i].tolist())
            total, xs, us = 0.0, [x], []
            for t in range(horizon):
                u = []
                for j in range(nu):
                    v = ff[t][j]
                    for k in range(nx):
                        v = v + float(gains[i, t, j, k]) * (x[k] - float(xbar[i, t, k]))
                    if limits is not None:
                        v = min(max(v, float(limits[0][j])), float(limits[1][j]))
                    u.append(v)
                x, cost_t = b.step_cost(x, tuple(u), b.h)
                total += cost_t
                xs.append(x)
                us.append(u)
            total += b.final(x)
            costs[i, a], states[i, a], controls[i, a] = total, xs, us
    return SimpleNamespace(costs=costs, states=states, controls=controls)


@pytest.mark.parametrize("limits", [None, (np.array([-3.0]), np.array([2.5]))])
@pytest.mark.parametrize(
    "env_id, kwargs, fields",
    [("pendular/Pendulum-v0", {"horizon": 20}, ("m", "l")), ("pendular/Acrobot-v0", {"horizon": 20}, ("l1", "l2"))],
)
def test_float_and_numpy_rollouts_agree_bit_for_bit(env_id, kwargs, fields, limits):
    # the model's NumPy array rollouts (the line search without a compiler) against a loop on
    # Python floats written here, one traced float step per time step: the same operations in the
    # same order give the same bits (closed-loop law, clipping, integration and cost)
    if not _libm_matches_numpy():
        pytest.skip("NumPy's sin/cos differ from the C library's on this platform: equal to rounding only")
    env = gym.make(env_id, **kwargs)
    agent = ILQR(env)
    system = agent.system
    nx, nu, horizon, n = system.nx, system.nu, 20, 5
    rng = np.random.default_rng(3)
    base = env.unwrapped.design.to_dict()
    prob = agent._problem(
        rng.normal(0, 0.3, (n, nx)), {f: base[f] * rng.uniform(0.8, 1.2, n) for f in fields}, None, horizon
    )
    members = Members(x0=prob.x0, fields=prob.fields, raw_design=prob.raw_design, index=np.arange(n))
    xbar = rng.normal(0, 0.5, (n, horizon + 1, nx))
    ubar = rng.normal(0, 2.0, (n, horizon, nu))
    gains = rng.normal(0, 0.3, (n, horizon, nu, nx + 1))
    alphas = np.broadcast_to(np.array([1.0, 0.5, 0.125]), (n, 3))
    forward = agent._forward()
    a = _float_rollouts(forward, members, xbar, ubar, gains, alphas, limits)
    b = forward.rollouts_numpy(members, xbar, ubar, gains, alphas, limits)
    assert np.isfinite(a.costs).all()
    np.testing.assert_array_equal(a.costs, b.costs)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.controls, b.controls)
    assert b.states.shape == (n, 3, horizon + 1, nx) and b.controls.shape == (n, 3, horizon, nu)
    if limits is not None:
        assert b.controls.min() >= -3.0 and b.controls.max() <= 2.5
        assert (b.controls == 2.5).any() and (b.controls == -3.0).any()  # the limits were active


@pytest.mark.parametrize("env_id, kwargs", [("pendular/Pendulum-v0", {"horizon": 49}), ("pendular/Acrobot-v0", {})])
def test_forward_mode_and_autograd_derivatives_solve_alike(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    fwd = ILQR(env).plan()
    rev = ILQR(env, derivatives="autograd").plan()
    assert fwd.cost == pytest.approx(rev.cost, rel=1e-9)
    assert fwd.iterations == rev.iterations and fwd.info["start"] == rev.info["start"]
    np.testing.assert_allclose(fwd.controls, rev.controls, rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="derivatives must be one of"):
        ILQR(env, derivatives="finite-differences")


def test_control_limits_respected():
    env = gym.make("pendular/Pendulum-v0", horizon=49)
    res = ILQR(env, control_limits=(-12.0, 12.0)).plan()
    assert np.abs(res.controls).max() <= 12.0 + 1e-12
    assert np.all(np.diff(res.cost_history) <= 0) and math.isfinite(res.cost)
    free = ILQR(env).plan()
    assert res.cost > free.cost
    twin = env.unwrapped.twin
    j = float(twin.trajectory_cost(twin.x0, torch.as_tensor(res.controls)))
    assert j == pytest.approx(res.cost, rel=1e-10)
    small = gym.make("pendular/Pendulum-v0", horizon=49, max_torque=20.0)
    res_env = ILQR(small, control_limits="env").plan()
    assert np.abs(res_env.controls).max() <= 20.0 + 1e-12


def run_episode(env, agent):
    obs, _ = env.reset()
    total, done = 0.0, False
    while not done:
        action, _ = agent.predict(obs)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += reward
        done = terminated or truncated
    return total


def test_closed_loop_predict_reproduces_the_plan(pendulum):
    env, res = pendulum
    agent = ILQR(env)
    assert run_episode(env, agent) == pytest.approx(-res.cost, rel=1e-9)
    # a second episode re-uses the plan and gives the same return
    assert run_episode(env, agent) == pytest.approx(-res.cost, rel=1e-9)


def test_mpc_predict_tracks_the_optimum():
    env = gym.make("pendular/Pendulum-v0", horizon=49)
    best = ILQR(env).plan().cost
    total = run_episode(env, ILQR(env, mode="mpc"))
    assert -total == pytest.approx(best, rel=1e-4)


def test_divergence_or_cap_gives_best_iterate():
    env = gym.make("pendular/Acrobot-v0")
    res = ILQR(env, max_iterations=2, starts=("zero",)).plan()
    assert not res.converged and res.iterations == 2
    assert math.isfinite(res.cost) and np.all(np.isfinite(res.controls))
    assert res.cost == min(res.cost_history)


def test_bad_input_names_the_parameter():
    env = gym.make("pendular/Pendulum-v0", horizon=49)
    agent = ILQR(env)
    with pytest.raises(ValueError, match="x0"):
        agent.plan(x0=[float("nan"), 0.0])
    with pytest.raises(ValueError, match="x0"):
        agent.plan(x0=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="init"):
        agent.plan(init=np.zeros((48, 1)))
    with pytest.raises(ValueError, match="init"):
        agent.plan(init=np.full((49, 1), np.inf))
    with pytest.raises(ValueError, match="batch"):
        agent.plan(x0=np.zeros((2, 2)), design={"m": np.ones(3)})
    with pytest.raises(ValueError, match="m"):
        agent.plan(design={"m": -1.0})
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="max_iterations"):
            ILQR(env, max_iterations=bad)
    with pytest.raises(ValueError, match="control_limits"):
        ILQR(env, control_limits=(1.0, -1.0))
    with pytest.raises(ValueError, match="starts"):
        ILQR(env, starts=("nope",))
    with pytest.raises(ValueError, match="mode"):
        ILQR(env, mode="open")
    with pytest.raises(ValueError, match="unknown ILQR setting"):
        ILQR(env, iterations=3)


def test_envs_and_planners_pickle():
    # for process pools and Ray tasks: the env, its system and a used planner survive a
    # pickle round trip (compiled kernels are rebuilt in the new process) and plan the same
    import pickle

    from pendular.agents import MPPI

    env = gym.make("pendular/Acrobot-v0", preset="authors-code", horizon=49)
    agent = ILQR(env)
    res = agent.plan()
    copy = pickle.loads(pickle.dumps(agent))
    assert copy.system == agent.system and copy.system is not agent.system
    assert copy.plan().cost == res.cost
    env.reset(seed=0)
    env.step(np.array([1.0]))  # a stepped env holds its compiled step kernel
    env2 = pickle.loads(pickle.dumps(env))
    assert env2.unwrapped.design == env.unwrapped.design
    np.testing.assert_array_equal(env2.unwrapped.state, env.unwrapped.state)
    assert env2.step(np.array([0.5]))[1] == env.step(np.array([0.5]))[1]
    mppi = MPPI(env, num_samples=64, mode="open-loop", iterations=2, seed=3)
    assert pickle.loads(pickle.dumps(mppi)).plan().cost == mppi.plan().cost


def test_forward_mode_derivatives_of_a_batch_are_each_members_own():
    # every member of a batch of designs gets its own design's Jacobians, as a call on it alone
    env = gym.make("pendular/Acrobot-v0", horizon=12)
    agent = ILQR(env)
    m = 7
    rng = np.random.default_rng(2)
    base = env.unwrapped.design
    prob = agent._problem(
        None, {"l1": base.l1 * rng.uniform(0.7, 1.3, m), "m2": base.m2 * rng.uniform(0.7, 1.3, m)}, None, 12
    )
    states = rng.normal(0, 0.5, (m, 13, 4))
    controls = rng.normal(0, 2.0, (m, 12, 1))
    idx = np.arange(m)
    whole = agent._derivatives(states, controls, prob.fields, prob.raw_design, idx)
    assert not np.array_equal(whole["fz"][0], whole["fz"][3])  # the designs differ
    for i in (0, 3, 6):
        one = agent._derivatives(
            states[i : i + 1], controls[i : i + 1], {k: v[i : i + 1] for k, v in prob.fields.items()}, None, idx[:1]
        )
        np.testing.assert_array_equal(whole["fz"][i], one["fz"][0])


#: systems with state bounds: the CartPole's own track, two ends and a one-sided bound, and
#: bounds given to the pendulum and acrobot (whose tasks have none)
BOUNDED = {
    "cartpole": ("pendular/CartPole-v0", {}),
    "cartpole-two": (
        "pendular/CartPole-v0",
        {"state_bounds": ((0, -0.5, 1.0), (3, -2.0, math.inf)), "bound_weight": 7.0, "bound_margin": 0.1},
    ),
    "pendulum": (
        "pendular/Pendulum-v0",
        {"state_bounds": ((1, -2.0, 3.0),), "bound_weight": 40.0, "bound_margin": 0.25},
    ),
    "acrobot": (
        "pendular/Acrobot-v0",
        {"state_bounds": ((0, -1.0, 1.0), (2, -math.inf, 4.0)), "bound_weight": 1e3, "bound_margin": 0.05},
    ),
}


@pytest.mark.parametrize("name", sorted(BOUNDED))
def test_bounded_cost_hessians_are_autograds(name: str) -> None:
    # oracle: the Hessians assembled from the constant part and the penalty's diagonal equal
    # torch autograd's (the fallback for general costs) inside, at, near and beyond the margin
    env_id, bounds = BOUNDED[name]
    env = gym.make(env_id, horizon=5)
    if bounds:
        env.unwrapped.system = dataclasses.replace(env.unwrapped.system, **bounds)
    agent = ILQR(env)
    system = agent.system
    assert agent._hessian_cache["bounded"] is not None
    nx, nu, m, horizon = system.nx, system.nu, 6, 5
    rng = np.random.default_rng(3)
    states = rng.normal(0.0, 0.5, (m, horizon + 1, nx))
    for i, lo, hi in system.penalty_bounds:
        # the penalty's start exactly, 1e-9 either side, within the margin, 3 beyond, and 0
        # (inside every bound here)
        state_lo, state_hi = next((b[1], b[2]) for b in system.state_bounds if b[0] == i)
        values = [0.0]
        for end, state_end, out in ((lo, state_lo, -1.0), (hi, state_hi, 1.0)):
            if math.isfinite(end):
                values += [end, end - 1e-9, end + 1e-9, 0.5 * (end + state_end), end + 3.0 * out]
        states[..., i] = rng.choice(values, states.shape[:2])
    controls = rng.normal(0.0, 1.0, (m, horizon, nu))
    out: dict = {}
    agent._cost_expansions(out, states, controls)
    zt = torch.from_numpy(np.concatenate([states[:, :-1], controls], axis=-1))
    lzz, lfxx = agent._cost_hessian_values(zt, torch.from_numpy(np.ascontiguousarray(states[:, -1])))
    np.testing.assert_allclose(out["lzz"], lzz, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out["lf_xx"], lfxx, rtol=1e-12, atol=1e-12)
    base = agent._hessian_cache["bounded"].lzz
    assert np.any(out["lzz"] != base) and np.any(np.all(out["lzz"] == base, axis=(-2, -1)))  # both cases met
    # every state inside: the constant Hessians, broadcast (the backward pass's fast fill)
    out = {}
    agent._cost_expansions(out, np.zeros(states.shape), controls)
    assert out["lzz"].strides[:2] == (0, 0)
    np.testing.assert_array_equal(out["lzz"][0, 0], base)
