"""The ``scenarios`` objective: the batched mean against separate solves, its gradient against finite
differences of re-solved means, the CVaR's worst set, a run, bad kwargs."""

import json
import math

import numpy as np
import pytest
from pendular.train.cli import main as cli
from pendular.train.codesign import CoDesign, CodesignConfig
from pendular.train.objectives import scenarios as sc

PENDULUM = {"env": "pendulum", "env_kwargs": {"horizon": 49}}


def setup(kwargs, config=PENDULUM, seed=0):
    cd = CoDesign(CodesignConfig(objective="scenarios", objective_kwargs=kwargs, seed=seed, **config))
    settings = sc.parse(kwargs, cd.base.robot)
    return cd, settings, sc.ScenarioSet.draw(settings, cd.base.system, cd.base.robot.design_cls, seed)


def test_scenario_draw_is_seeded_and_scales_masses_only():
    cd, settings, a = setup({"count": 5, "mass_error": 0.1, "start_noise": 0.2})
    _, _, b = setup({"count": 5, "mass_error": 0.1, "start_noise": 0.2})
    np.testing.assert_array_equal(a.starts, b.starts)
    assert np.all(np.abs(a.starts - np.array(cd.base.system.start)) <= 0.2) and np.ptp(a.starts[:, 0]) > 0
    # pendulum fields (m, l): only the mass is scaled
    assert np.all(np.abs(a.factors[:, 0] - 1.0) <= 0.1) and np.ptp(a.factors[:, 0]) > 0
    np.testing.assert_array_equal(a.factors[:, 1], 1.0)


@pytest.mark.parametrize(
    "config",
    [PENDULUM, {"env": "acrobot", "env_kwargs": {"preset": "authors-code", "horizon": 49}}],
    ids=["pendulum", "acrobot"],
)
def test_batched_scenarios_equal_separate_solves(config):
    cd, settings, scen = setup({"count": 6, "mass_error": 0.1, "start_noise": 0.1}, config)
    phi = np.asarray(cd.phi0[0])
    ev = sc.evaluate(cd, scen, 1.0, phi)
    base = cd.space.designs(phi[None])[0]
    planner = cd._controller_for(0)
    separate = []
    for s in range(scen.starts.shape[0]):
        fields = {f: getattr(base, f) * scen.factors[s, i] for i, f in enumerate(base.names())}
        res = planner.plan(x0=scen.starts[s], design=type(base)(**fields))
        separate.append(float(res.cost))
    np.testing.assert_allclose(ev.costs, separate, rtol=1e-9)
    assert ev.value == pytest.approx(np.mean(separate), rel=1e-9)


def test_mean_gradient_against_finite_differences_of_resolved_means():
    cd, settings, scen = setup({"count": 8, "mass_error": 0.1, "start_noise": 0.05})
    phi = np.array([1.3])  # pendulum, paper constraint: m (l = sqrt(4 / m))
    ev = sc.evaluate(cd, scen, 1.0, phi)
    h = 1e-6
    up = sc.evaluate(cd, scen, 1.0, phi + h, ev.controls).value
    down = sc.evaluate(cd, scen, 1.0, phi - h, ev.controls).value
    assert ev.grad[0] == pytest.approx((up - down) / (2 * h), rel=1e-4)
    assert abs(ev.grad[0]) > 10.0


def test_cvar_averages_the_worst_scenarios_and_their_gradients():
    cd, settings, scen = setup({"count": 8, "start_noise": 0.3})
    phi = np.asarray(cd.phi0[0])
    mean = sc.evaluate(cd, scen, 1.0, phi)
    tail = sc.evaluate(cd, scen, 0.25, phi)
    worst = np.argsort(mean.costs)[-2:]
    assert sorted(tail.worst.tolist()) == sorted(worst.tolist())
    assert tail.value == pytest.approx(np.mean(np.sort(mean.costs)[-2:]), rel=1e-12) and tail.value > mean.value
    # the tail's gradient is the mean of those scenarios' gradients: check against differences
    h = 1e-6
    up = sc.evaluate(cd, scen, 0.25, phi + h, tail.controls).value
    down = sc.evaluate(cd, scen, 0.25, phi - h, tail.controls).value
    assert tail.grad[0] == pytest.approx((up - down) / (2 * h), rel=1e-4)


def test_scenarios_run_writes_result_and_is_never_above_its_start(tmp_path):
    kwargs = {"count": 4, "mass_error": 0.05}
    cd = CoDesign(CodesignConfig(objective="scenarios", objective_kwargs=kwargs, **PENDULUM))
    assert cd.config.method == "newton"
    result = cd.run(tmp_path / "run", progress=False)
    data = json.loads((tmp_path / "run" / "result.json").read_text())
    assert data["final_cost"] == result.final_cost <= data["initial_cost"]
    assert data["final_cost"] == pytest.approx(np.mean(data["scenario_costs"]), rel=1e-12)
    assert data["stop_reason"].startswith("converged")
    # the optimum of the mean lies at the mass bound, as the trajectory's does (m = 0.05)
    assert data["final_design"]["m"] == pytest.approx(0.05, rel=1e-12)
    settings = sc.parse(kwargs, cd.base.robot)
    scen = sc.ScenarioSet.draw(settings, cd.base.system, cd.base.robot.design_cls, 0)
    again = sc.evaluate(cd, scen, 1.0, np.array([data["final_design"]["m"]]))
    assert again.value == pytest.approx(data["final_cost"], rel=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ('{"count": 0}', "objective_kwargs.count must be an integer >= 1, got 0"),
        ('{"starts": [[1, 2, 3]]}', "objective_kwargs.starts must be a list of states, each 2 finite numbers"),
        ('{"cvar": 0}', "objective_kwargs.cvar must be a number in (0, 1], got 0"),
        ('{"mass_error": 0.7}', "objective_kwargs.mass_error must be a number in [0, 0.5), got 0.7"),
        ('{"g_error": 0.1}', "objective 'scenarios': unknown objective_kwargs ['g_error']"),
        # one batched solve of count x horizon (50) design-steps, bounded up front (it grew until killed)
        ('{"count": 20001}', "20,001 scenarios x 50 steps = 1,000,050 design-steps in one batched solve; at most"),
        ('{"count": 1000000000}', "objective_kwargs.count: 1,000,000,000 scenarios x 50 steps"),
    ],
)
def test_bad_scenario_kwargs_exit_2_and_write_nothing(tmp_path, capsys, kwargs, message):
    out = tmp_path / "run"
    argv = ["codesign", "--env", "pendulum", "--objective", "scenarios", "--objective-kwargs", kwargs]
    assert cli([*argv, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_given_starts_set_the_count():
    cd, settings, scen = setup({"starts": [[3.0, 0.0], [3.1, 0.2]]})
    assert settings.count == 2
    np.testing.assert_array_equal(scen.starts, [[3.0, 0.0], [3.1, 0.2]])
    assert not math.isnan(sc.evaluate(cd, scen, 1.0, np.asarray(cd.phi0[0])).value)


def test_closed_loop_gradient_matches_differences_where_the_envelope_one_does_not():
    # the printed acrobot, every parameter free, at the design where the open-loop envelope gradient
    # stalled the run (issue 23 item 1): the mean's gradient (the closed-loop adjoint with each
    # scenario's gains) equals central differences of re-solved means, the envelope one is far off
    kwargs = {"count": 16, "start_noise": 0.05, "mass_error": 0.05}
    cd, settings, scen = setup(kwargs, {"env": "acrobot", "constraint": "none"})
    phi = np.array([19.89, 0.237, 0.148, 4.105])
    ev = sc.evaluate(cd, scen, 1.0, phi)
    fd = np.empty(4)
    for i in range(4):
        e = np.zeros(4)
        e[i] = 1e-6 * max(1.0, phi[i])
        up = sc.evaluate(cd, scen, 1.0, phi + e, ev.controls).value
        down = sc.evaluate(cd, scen, 1.0, phi - e, ev.controls).value
        fd[i] = (up - down) / (2 * e[i])
    np.testing.assert_allclose(ev.grad, fd, rtol=1e-4, atol=1e-4 * np.max(np.abs(fd)))
    assert fd[2] == pytest.approx(97.743, rel=1e-3)  # dF/dl1 by differences
    rows = np.repeat(phi[None], 16, 0)
    _, envelope = sc.gradients.adjoint(
        cd.twin, sc._ScaledSpace(cd.space, scen.factors), rows, ev.controls, None, scen.starts
    )
    assert abs(envelope.mean(0)[2] - fd[2]) > 10 * abs(fd[2])


def test_maywald_scenarios_are_all_finite_and_one_step_of_0_1_s_is_one_clear_error():
    # Maywald et al.'s acrobot starts near the upright and falls at up to 45 rad/s: with one RK4
    # step per 0.1 s the zero-control rollouts from some noisy starts overflow and the planner has
    # no finite start there (one ValueError naming those scenarios, not a LinAlgError from a NaN
    # Hessian); the preset's 8 substeps solve all 16
    kwargs = {"count": 16, "start_noise": 0.05, "mass_error": 0.05}
    config = {"env": "acrobot", "env_kwargs": {"preset": "maywald2022"}, "constraint": "maywald2022"}
    cd, settings, scen = setup(kwargs, config)
    ev = sc.evaluate(cd, scen, 1.0, np.asarray(cd.phi0[0]))
    assert np.all(np.isfinite(ev.costs)) and math.isfinite(ev.value) and np.all(np.isfinite(ev.grad))
    coarse = dict(config, env_kwargs={"preset": "maywald2022", "substeps": 1})
    cd, settings, scen = setup(kwargs, coarse)
    ev = sc.evaluate(cd, scen, 1.0, np.asarray(cd.phi0[0]))
    assert ev.value == math.inf and 0 < int(np.sum(~np.isfinite(ev.costs))) < 16
    with pytest.raises(ValueError, match=r"not finite at the initial design .* scenarios \[6, 7, 8"):
        cd.run(progress=False)
