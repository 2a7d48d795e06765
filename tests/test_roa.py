"""The ``roa`` objective: CARE against closed forms and published matrices, the level test against
a brute-force grid and simulation, the maywald2022 preset against point-mass mechanics, CMA-ES,
the objective plumbing (config, CLI, result.json)."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from pendular.train.cli import main as cli
from pendular.train.cmaes import minimize
from pendular.train.codesign import CoDesign, CodesignConfig
from pendular.train.objectives import roa as roa_objective
from pendular.train.objectives import roa_estimate as re
from pendular.train.riccati import care

import pendular_envs

MAYWALD_ENV = {"env": "acrobot", "env_kwargs": {"preset": "maywald2022"}, "constraint": "maywald2022"}
#: Maywald et al.'s designs (m2, l1, l2) and final weights (their results/paper/cmaes/design-first files)
THEIR_INITIAL = (0.63, 0.3, 0.2)
THEIR_DESIGN = (0.2205058149850633, 0.2003056968710561, 0.3990621374058071)
THEIR_Q = (2.078843655723468, 0.1538035067160622, 0.9867082322731233, 0.9967357142640522)
THEIR_R = (0.6194011588574857,)
#: their S at THEIR_DESIGN with THEIR_Q, THEIR_R (design-first/Smatrix)
THEIR_S = np.array(
    [
        [628.7633789797735, 230.1738287023760, 125.5287542905294, 63.39191785502793],
        [230.1738287023760, 85.09832955664275, 46.03695975722733, 23.25674822539514],
        [125.5287542905294, 46.03695975722733, 25.15924793042861, 12.70385734900750],
        [63.39191785502793, 23.25674822539514, 12.70385734900750, 6.421969892541532],
    ]
)


def maywald(design=THEIR_INITIAL):
    env = gym.make("pendular/Acrobot-v0", preset="maywald2022").unwrapped
    return env.system, pendular_envs.AcrobotDesign(0.608, *design), env.control_limit


# ---- CARE -------------------------------------------------------------------------------------
def test_care_double_integrator_closed_form():
    # x'' = u, Q = I, R = 1: S = [[sqrt 3, 1], [1, sqrt 3]], K = [1, sqrt 3]
    sol = care(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1))
    r3 = math.sqrt(3.0)
    np.testing.assert_allclose(sol.S, [[r3, 1.0], [1.0, r3]], rtol=0, atol=1e-13)
    np.testing.assert_allclose(sol.K, [[1.0, r3]], rtol=0, atol=1e-13)
    assert sol.residual < 1e-14 and np.all(sol.closed_loop_eigenvalues.real < 0)


def test_care_scalar_closed_form_and_random_residuals():
    # a s + s a - s^2 b^2 / r + q = 0: s = r (a + sqrt(a^2 + b^2 q / r)) / b^2 (the positive root)
    a, b, q, r = 1.7, 0.6, 2.5, 0.3
    sol = care(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]))
    assert sol.S[0, 0] == pytest.approx(r * (a + math.sqrt(a * a + b * b * q / r)) / (b * b), rel=1e-14)
    rng = np.random.default_rng(5)
    for _ in range(5):
        A, B = rng.normal(size=(4, 4)) * 2, rng.normal(size=(4, 2))
        sol = care(A, B, np.eye(4), np.diag([1.0, 3.0]))
        res = A.T @ sol.S + sol.S @ A - sol.S @ B @ np.linalg.solve(np.diag([1.0, 3.0]), B.T) @ sol.S + np.eye(4)
        assert np.max(np.abs(res)) < 1e-10 * max(1.0, np.max(np.abs(sol.S)))
        assert np.all(np.linalg.eigvalsh(sol.S) > 0) and np.all(sol.closed_loop_eigenvalues.real < 0)


def test_care_refuses_an_unstabilizable_pair():
    with pytest.raises(ValueError, match="no stabilizing solution"):
        care(np.diag([1.0, -1.0]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1))
    with pytest.raises(ValueError, match="R must be positive definite"):
        care(np.eye(2), np.ones((2, 1)), np.eye(2), -np.eye(1))


def test_lqr_matches_maywalds_published_s_matrix():
    system, design, _ = maywald(THEIR_DESIGN)
    lqr = re.upright_lqr(system, design, np.array(THEIR_Q), np.array(THEIR_R))
    np.testing.assert_allclose(lqr.S, THEIR_S, rtol=1e-7)


def test_complex_step_linearization_equals_central_differences():
    system, design, _ = maywald()
    x0 = np.array([2.9, 0.3, 0.4, -0.2])
    a, b = re.linearize_continuous(system, design, x0, 1)
    h = 1e-6
    f = lambda x, u: np.array(system.xdot(tuple(x), (u,), design))  # noqa: E731
    fd_a = np.stack([(f(x0 + h * e, 0.0) - f(x0 - h * e, 0.0)) / (2 * h) for e in np.eye(4)], axis=1)
    np.testing.assert_allclose(a, fd_a, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b[:, 0], (f(x0, h) - f(x0, -h)) / (2 * h), rtol=1e-6, atol=1e-6)


# ---- the maywald2022 preset --------------------------------------------------------------------
def test_maywald_preset_values_and_constraint_box():
    env = gym.make("pendular/Acrobot-v0", preset="maywald2022").unwrapped
    assert env.design == pendular_envs.AcrobotDesign(0.608, 0.63, 0.3, 0.2)
    c = env.system.constants
    assert (c.inertia_coeff, c.com_fraction, c.g, env.max_torque) == (1.0, 1.0, 9.81, 5.0)
    space = CoDesign(CodesignConfig(objective="roa", **MAYWALD_ENV)).space
    assert space.free_names == ("m2", "l1", "l2")
    np.testing.assert_array_equal(space.free_lower, [0.1, 0.2, 0.2])
    np.testing.assert_array_equal(space.free_upper, [1.0, 0.4, 0.4])
    assert space.designs(np.array([[0.5, 0.25, 0.35]]))[0] == pendular_envs.AcrobotDesign(0.608, 0.5, 0.25, 0.35)


def test_maywald_bounds_outside_its_box_are_one_error_and_narrower_ones_are_kept(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["codesign", "--env", "acrobot", "--env-kwargs", '{"preset": "maywald2022"}', "--constraint"]
    argv += ["maywald2022", "--objective", "roa", "--bounds", '{"l1": [0.2, 0.5]}', "--out", str(out), "--quiet"]
    assert cli(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(
        "error: bounds for l1 = [0.2, 0.5] leave the box of constraint 'maywald2022': "
        "l1 must lie within [0.2, 0.4] (narrower bounds are fine)"
    )
    assert len(err.splitlines()) == 1 and not out.exists()
    with pytest.raises(ValueError, match=r"bounds for m2 = \[0.05, 0.9\] leave the box .* within \[0.1, 1\]"):
        CoDesign(CodesignConfig(objective="roa", bounds={"m2": [0.05, 0.9]}, **MAYWALD_ENV))
    narrower = {"m2": [0.3, 1.0], "l2": [0.2, 0.35]}
    space = CoDesign(CodesignConfig(objective="roa", bounds=narrower, **MAYWALD_ENV)).space
    np.testing.assert_array_equal(space.free_lower, [0.3, 0.2, 0.2])
    np.testing.assert_array_equal(space.free_upper, [1.0, 0.4, 0.35])
    box = {"m2": [0.1, 1.0], "l1": [0.2, 0.4], "l2": [0.2, 0.4]}  # the box itself is within it
    space = CoDesign(CodesignConfig(objective="roa", bounds=box, **MAYWALD_ENV)).space
    np.testing.assert_array_equal(space.free_upper, [1.0, 0.4, 0.4])


def _point_mass_energy(x, m1, m2, l1, l2, g):
    """T + V of two point masses, m1 at the elbow and m2 at the tip (theta1 = 0 hangs down)."""
    q, qd = x[:2], x[2:]
    v1 = l1 * qd[0] * np.array([math.cos(q[0]), math.sin(q[0])])
    v2 = v1 + l2 * (qd[0] + qd[1]) * np.array([math.cos(q[0] + q[1]), math.sin(q[0] + q[1])])
    y1 = -l1 * math.cos(q[0])
    y2 = y1 - l2 * math.cos(q[0] + q[1])
    return 0.5 * m1 * v1 @ v1 + 0.5 * m2 * v2 @ v2 + g * (m1 * y1 + m2 * y2)


def test_maywald_preset_steps_follow_the_fall_from_the_upright():
    # its short, light links fall from near the upright at up to 45 rad/s: one RK4 step of 0.1 s
    # overflows (why `--objective scenarios` found no finite J* there), the preset's 8 substeps keep
    # the free motion's energy (point masses, written here) over 5 s
    env = gym.make("pendular/Acrobot-v0", preset="maywald2022").unwrapped
    assert env.system.substeps == 8 and env.system.to_dict()["substeps"] == 8
    coarse = gym.make("pendular/Acrobot-v0", preset="maywald2022", substeps=1).unwrapped
    assert coarse.system.substeps == 1
    design = env.design
    args = (design.m1, design.m2, design.l1, design.l2, 9.81)
    starts = np.array(env.system.start) + np.random.default_rng(0).uniform(-0.05, 0.05, (16, 4))
    drift, overflowed = [], 0
    for x0 in starts:
        x, y = x0.copy(), x0.copy()
        with np.errstate(all="ignore"):
            for _ in range(50):
                x = np.array([float(v) for v in env.system.step(tuple(x), (0.0,), design)])
                y = np.array([float(v) for v in coarse.system.step(tuple(y), (0.0,), design)])
        e0 = _point_mass_energy(x0, *args)
        drift.append(abs(_point_mass_energy(x, *args) - e0) / (abs(e0) + 1.0))
        overflowed += not (np.all(np.isfinite(y)) and np.abs(y).max() < 1e5)
    assert max(drift) < 0.05 and np.abs(x).max() > 5.0  # it did fall
    assert overflowed >= 3
    with pytest.raises(ValueError, match=r"substeps must be a positive integer \(>= 1\), got 0"):
        gym.make("pendular/Acrobot-v0", preset="maywald2022", substeps=0)


def _point_mass_lagrangian(q, qd, m1, m2, l1, l2, g):
    """L = T - V of two point masses, m1 at the elbow and m2 at the tip (theta1 = 0 hangs down)."""
    p1 = np.array([l1 * math.sin(q[0]), -l1 * math.cos(q[0])])
    p2 = p1 + np.array([l2 * math.sin(q[0] + q[1]), -l2 * math.cos(q[0] + q[1])])
    v1 = l1 * qd[0] * np.array([math.cos(q[0]), math.sin(q[0])])
    v2 = v1 + l2 * (qd[0] + qd[1]) * np.array([math.cos(q[0] + q[1]), math.sin(q[0] + q[1])])
    return 0.5 * m1 * v1 @ v1 + 0.5 * m2 * v2 @ v2 - g * (m1 * p1[1] + m2 * p2[1])


def test_maywald_dynamics_satisfy_point_mass_euler_lagrange():
    # d/dt dL/dqd - dL/dq = B u, with L of point masses written here, derivatives by differences
    system, design, _ = maywald((0.4, 0.27, 0.33))
    args = (0.608, 0.4, 0.27, 0.33, 9.81)
    lag = lambda z: _point_mass_lagrangian(z[:2], z[2:], *args)  # noqa: E731
    h = 1e-4
    eye = np.eye(4)

    def grad(z):
        return np.array([(lag(z + h * e) - lag(z - h * e)) / (2 * h) for e in eye])

    def hess(z):
        return np.stack([(grad(z + h * e) - grad(z - h * e)) / (2 * h) for e in eye], axis=1)

    rng = np.random.default_rng(3)
    for _ in range(4):
        z = rng.uniform(-2.0, 2.0, 4)
        u = rng.uniform(-5.0, 5.0)
        qdd = np.array([float(v) for v in system.xdot(tuple(z), (u,), design)])[2:]
        hz = hess(z)
        # d/dt (dL/dqd) = d2L/dqd dq qd + d2L/dqd2 qdd
        lhs = hz[2:, :2] @ z[2:] + hz[2:, 2:] @ qdd - grad(z)[:2]
        np.testing.assert_allclose(lhs, [0.0, u], atol=2e-5 * max(1.0, abs(u)))


# ---- the level test ----------------------------------------------------------------------------
def test_ellipsoid_volume_closed_form():
    assert re.ellipsoid_volume(np.diag([4.0, 9.0]), 2.0) == pytest.approx(math.pi * 2.0 / 6.0, rel=1e-15)
    assert re.ellipsoid_volume(np.diag([1.0, 4.0, 1.0, 1.0]), 3.0) == pytest.approx(
        math.pi**2 / 2 * 9.0 / 2.0, rel=1e-14
    )


def _pendulum_case(max_torque=5.0):
    env = gym.make("pendular/Pendulum-v0", max_torque=max_torque).unwrapped
    system, design, limits = env.system, env.design, env.control_limit
    return system, design, limits, re.upright_lqr(system, design, np.ones(2), np.ones(1))


@pytest.mark.parametrize("max_torque", [5.0, 1.0])  # 1 N m: the saturation sets the level (0.957 vs 1.878)
def test_level_test_against_a_brute_force_grid_and_simulation(max_torque):
    system, design, limits, lqr = _pendulum_case(max_torque)
    est = re.estimate(system, design, lqr, limits, re.unit_sphere_samples(2, 400, 0))
    # Vdot on a dense grid with the pendulum written here: m l^2 th'' = u - b th' - m g l sin th
    th, om = np.meshgrid(np.linspace(-1.5, 1.5, 2401), np.linspace(-3.5, 3.5, 2401))  # holds {V < 2.2}
    xb = np.stack([th.ravel(), om.ravel()], axis=1)
    u = np.clip(-xb @ lqr.K.T, -max_torque, max_torque)[:, 0]
    m, ell, b, g = 1.0, 2.0, 1.0, 9.81
    acc = (u - b * xb[:, 1] - m * g * ell * np.sin(np.pi + xb[:, 0])) / (m * ell * ell)
    vdot = 2.0 * np.einsum("mi,ij,mj->m", xb, lqr.S, np.stack([xb[:, 1], acc], axis=1))
    level = np.einsum("mi,ij,mj->m", xb, lqr.S, xb)
    grid_rho = float(np.min(level[(vdot >= 0.0) & (level > 1e-12)]))  # Vdot = 0 at the target itself
    assert grid_rho < 2.2
    # the grid's first failure lies at or just beyond the true level (its spacing)
    assert 0.995 * grid_rho < est.rho <= grid_rho
    # every start of a grid inside the estimated set converges (a sampled test is no proof: check it)
    inside = xb[level < est.rho][::300]
    final = re.simulate_saturated(system, design, lqr, limits, lqr.target + inside, duration=20.0, dt=0.01)
    assert inside.shape[0] > 200
    np.testing.assert_allclose(final, np.broadcast_to(lqr.target, final.shape), atol=1e-6)


def test_simulation_leaves_the_set_beyond_the_true_region():
    # the brute-force region is larger than the Lyapunov level, but not unbounded: at 5 N m the
    # pendulum (m g l = 19.6 N m) cannot hold 90 degrees
    system, design, limits, lqr = _pendulum_case()
    final = re.simulate_saturated(system, design, lqr, limits, np.array([[math.pi / 2, 0.0]]), duration=20.0)
    assert abs(final[0, 0] - math.pi) > 1.0


def test_estimates_at_maywalds_designs_are_pinned_and_verified_by_simulation():
    rays = re.unit_sphere_samples(4, 4000, 0)
    expected = {
        (THEIR_INITIAL, (1.0,) * 4, (1.0,)): (0.01499, 3.6e-4),
        (THEIR_DESIGN, (1.0,) * 4, (1.0,)): (1.26917, 9.019),
        (THEIR_DESIGN, THEIR_Q, THEIR_R): (1.33677, 15.146),
    }
    for (d, q, r), (rho, vol) in expected.items():
        system, design, limits = maywald(d)
        lqr = re.upright_lqr(system, design, np.array(q), np.array(r))
        est = re.estimate(system, design, lqr, limits, rays)
        assert est.rho == pytest.approx(rho, rel=2e-3) and est.volume == pytest.approx(vol, rel=1e-2)
        rng = np.random.default_rng(11)
        g = rng.standard_normal((60, 4))
        z = g / np.linalg.norm(g, axis=1, keepdims=True) * rng.random((60, 1)) ** 0.25
        xb = math.sqrt(est.rho) * np.linalg.solve(np.linalg.cholesky(lqr.S).T, z.T).T
        final = re.simulate_saturated(system, design, lqr, limits, lqr.target + xb, duration=10.0)
        err = final - lqr.target
        assert np.all(np.einsum("mi,ij,mj->m", err, lqr.S, err) < 1e-3 * est.rho)


# ---- CMA-ES ------------------------------------------------------------------------------------
def test_cmaes_finds_the_minimum_of_a_shifted_quadratic_and_is_seeded():
    target = np.array([0.3, 0.7, 0.55])

    def f(y):
        return np.sum((y - target) ** 2 * np.array([1.0, 10.0, 100.0]), axis=1)

    a = minimize(f, np.full(3, 0.5), np.random.default_rng(1), max_evaluations=700)
    b = minimize(f, np.full(3, 0.5), np.random.default_rng(1), max_evaluations=700)
    np.testing.assert_allclose(a.x, target, atol=1e-5)
    assert a.value < 1e-9 and np.array_equal(a.x, b.x) and a.evaluations <= 700


def test_cmaes_keeps_to_the_box_with_the_optimum_outside():
    res = minimize(lambda y: np.sum((y - 1.5) ** 2, axis=1), np.full(2, 0.2), np.random.default_rng(0))
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-6)


# ---- plumbing ----------------------------------------------------------------------------------
def test_roa_run_writes_volume_and_cost(tmp_path):
    kwargs = {"evaluations": 42, "rays": 300, "check_rays": 500, "verify": 20}
    cd = CoDesign(CodesignConfig(objective="roa", objective_kwargs=kwargs, seed=3, **MAYWALD_ENV))
    assert cd.config.method == "global"
    result = cd.run(tmp_path / "run", progress=False)
    data = json.loads((tmp_path / "run" / "result.json").read_text())
    assert data["final_cost"] == -data["roa_volume"] and data["roa_volume"] == result.roa_volume
    assert data["roa_volume"] > 100 * data["initial_roa_volume"] > 0
    assert set(data["final_design"]) == {"m1", "m2", "l1", "l2"} and data["final_design"]["m1"] == 0.608
    assert data["verification"]["converged"] == 20 and data["evaluations"] <= 42
    history = (tmp_path / "run" / "history.jsonl").read_text().splitlines()
    assert len(history) == data["generations"] > 1
    # no checkpoint to resume from: one line, exit 2, the run's files untouched
    before = (tmp_path / "run" / "result.json").read_bytes()
    assert cli(["codesign", "--resume", str(tmp_path / "run"), "--quiet"]) == 2
    assert (tmp_path / "run" / "result.json").read_bytes() == before
    # the same seed, the same run
    again = CoDesign(CodesignConfig(objective="roa", objective_kwargs=kwargs, seed=3, **MAYWALD_ENV)).run()
    assert again.final_design == result.final_design and again.roa_volume == result.roa_volume


@pytest.mark.parametrize(
    ("objective", "kwargs", "message"),
    [
        (
            "volume",
            "{}",
            "objective must be one of ['trajectory', 'roa', 'scenarios', 'closed-loop', 'actuators'], got 'volume'",
        ),
        ("roa", '{"rayz": 10}', "objective 'roa': unknown objective_kwargs ['rayz']"),
        ("roa", '{"q": [1, 1]}', "objective_kwargs.q must be a list of 4 numbers > 0"),
        ("roa", '{"r": [0]}', "objective_kwargs.r[0] must be a finite number > 0, got 0"),
        ("roa", '{"rays": 3}', "objective_kwargs.rays must be an integer >= 16, got 3"),
        # bounded before anything is allocated (10**9 rays asked for 14.9 GiB at once)
        ("roa", '{"rays": 1000001}', "objective_kwargs.rays must be at most 1,000,000 (train.objectives.roa.MAX_RAYS)"),
        ("roa", '{"check_rays": 1000000000}', "objective_kwargs.check_rays must be at most 1,000,000"),
        ("roa", '{"optimize_weights": true, "q": [20, 1, 1, 1]}', "initial weight 20 (entry 0 of q then r)"),
        ("trajectory", '{"rays": 10}', "objective 'trajectory' takes no objective_kwargs"),
    ],
)
def test_bad_objective_or_kwargs_exit_2_and_write_nothing(tmp_path, capsys, objective, kwargs, message):
    out = tmp_path / "run"
    argv = ["codesign", "--env", "acrobot", "--env-kwargs", '{"preset": "maywald2022"}', "--constraint"]
    argv += ["maywald2022", "--objective", objective, "--objective-kwargs", kwargs, "--out", str(out), "--quiet"]
    assert cli(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_roa_refuses_a_gradient_method():
    with pytest.raises(ValueError, match=r"objective 'roa' works with method\(s\) \['global'\], got method 'newton'"):
        CoDesign(CodesignConfig(objective="roa", method="newton", **MAYWALD_ENV))


def test_roa_weights_leave_r0_fixed_and_the_volume_is_scale_invariant():
    system, design, limits = maywald(THEIR_DESIGN)
    rays = re.unit_sphere_samples(4, 500, 0)
    vols = []
    for c in (1.0, 7.0):
        lqr = re.upright_lqr(system, design, c * np.array(THEIR_Q), c * np.array(THEIR_R))
        vols.append(re.estimate(system, design, lqr, limits, rays).volume)
    assert vols[1] == pytest.approx(vols[0], rel=1e-9)
    settings = roa_objective.parse({"optimize_weights": True, "r": [0.5]}, system.robot)
    cd = CoDesign(CodesignConfig(objective="roa", **MAYWALD_ENV))
    problem = roa_objective.RoaProblem(system, cd.space, limits, settings, rays)
    y = problem.to_unit(np.array(THEIR_DESIGN), (1.0, 2.0, 3.0, 4.0), (0.5,))
    assert y.shape == (7,)
    phi, q, r = problem.from_unit(y)
    np.testing.assert_allclose(phi, THEIR_DESIGN, rtol=1e-14)
    np.testing.assert_allclose(q, [1.0, 2.0, 3.0, 4.0], rtol=1e-14)
    assert r.tolist() == [0.5] and settings.evaluations == 1000
