"""Actuators as design and Pareto fronts: the power-law fit against a known law and the cited data,
the motor's mass in the dynamics (body-tree energy, the cart's acceleration, MuJoCo export), the
non-dominated filter against its definition, each front point re-solved alone, and the CLI's errors."""

import dataclasses
import json
import math

import numpy as np
import pytest
from pendular.train import actuators, gradients
from pendular.train.cli import main as cli
from pendular.train.codesign import CoDesign, make_env
from pendular.train.lockstep import Lockstep
from pendular.train.pareto import ParetoConfig, non_dominated, point_config, run_pareto, solve_points

import pendular_envs
from pendular_envs import export, kinematics


def test_power_law_fit_recovers_a_known_law_exactly():
    data = tuple(actuators.MotorDatum(f"m{i}", t, 0.1 * t**0.7, "synthetic") for i, t in enumerate((1.0, 3.0, 20.0)))
    law = actuators.PowerLaw.fit(data)
    assert law.a == pytest.approx(0.1, rel=1e-12) and law.b == pytest.approx(0.7, rel=1e-12)


def test_fit_of_the_cited_motors():
    law = actuators.MOTOR_SCALING
    assert 0.0826 < law.a < 0.0827 and 0.6727 < law.b < 0.6728
    predicted = law.mass([d.peak_torque for d in actuators.MOTOR_DATA])
    measured = np.array([d.mass for d in actuators.MOTOR_DATA])
    assert np.all(np.abs(predicted / measured - 1) < 0.13)  # within 13 % of every datasheet
    # least squares: the log residuals sum to zero (the intercept's normal equation)
    assert abs(np.sum(np.log(predicted / measured))) < 1e-12
    with pytest.raises(ValueError, match="motor torque must be a finite number > 0 N m, got -1"):
        law.mass(-1)


def test_the_motor_mass_lands_on_the_cart_and_in_the_dynamics():
    config = ParetoConfig(limits=[10.0, 40.0])
    point = point_config(config, 40.0)
    env = pendular_envs.unwrap(make_env("cartpole", {}))
    motor = actuators.motor_mass("cartpole", 40.0)
    assert motor == pytest.approx(actuators.MOTOR_SCALING.mass(40.0 * actuators.PULLEY_RADIUS), rel=1e-15)
    assert point.initial_design["mc"] == pytest.approx(env.design.mc + motor, rel=1e-15)
    assert point.env_kwargs["max_force"] == 40.0 and point.controller_kwargs == {"control_limits": "env"}
    robot = env.robot
    heavy = robot.design_cls.coerce(point.initial_design)
    light = env.design
    # body-tree energy: the motor moves with the cart, 1/2 m v^2 more at cart speed v = 2
    x = (0.0, 0.3, 2.0, 0.0)
    de = kinematics.energy(robot, x, heavy, env.system.constants).kinetic
    de -= kinematics.energy(robot, x, light, env.system.constants).kinetic
    assert de == pytest.approx(0.5 * motor * 4.0, rel=1e-9)
    # dynamics: the same force accelerates the heavier cart less
    a_heavy = env.system.xdot((0.0, 0.0, 0.0, 0.0), (5.0,), heavy)[2]
    a_light = env.system.xdot((0.0, 0.0, 0.0, 0.0), (5.0,), light)[2]
    # at rest, pole hanging: the cart's effective mass is mc + mp (1 - lc^2 / I_p) with lc = l/2 and
    # the pivot inertia I_p = kappa mp l^2 (eliminate the pole's angular acceleration)
    kappa = env.system.constants.inertia_coeff
    pole = light.mp * (1.0 - 0.25 / kappa)
    assert a_light == pytest.approx(5.0 / (light.mc + pole), rel=1e-12)
    assert a_heavy == pytest.approx(5.0 / (light.mc + motor + pole), rel=1e-12)
    # the MuJoCo export carries it: the cart body's mass
    import mujoco

    model = mujoco.MjModel.from_xml_string(export.to_mjcf(env, heavy))
    masses = sorted(float(v) for v in model.body_mass[1:])
    assert any(v == pytest.approx(light.mc + motor, rel=1e-9) for v in masses)


def test_pendulum_motor_counts_in_total_mass_only():
    config = ParetoConfig(env="pendulum", limits=[10.0, 20.0])
    point = point_config(config, 20.0)
    env = pendular_envs.unwrap(make_env("pendulum", {}))
    assert point.initial_design == env.design.to_dict()  # on the axis: no field changes
    motor = actuators.motor_mass("pendulum", 20.0)
    assert actuators.total_mass({"m": 1.0, "l": 2.0}, env.robot.design_cls, motor, "pendulum") == 1.0 + motor


def test_non_dominated_matches_its_definition():
    rng = np.random.default_rng(0)
    for _ in range(20):
        c = rng.integers(0, 6, 12).astype(float)
        m = rng.integers(0, 6, 12).astype(float)
        want = [
            not any((c[j] <= c[i] and m[j] <= m[i]) and (c[j] < c[i] or m[j] < m[i]) for j in range(12))
            for i in range(12)
        ]
        assert non_dominated(c, m).tolist() == want
    assert non_dominated(np.array([1.0, math.inf]), np.array([2.0, 0.0])).tolist() == [True, False]


def test_front_points_are_non_dominated_and_each_re_solves_to_its_cost(tmp_path):
    config = ParetoConfig(limits=[5.0, 10.0, 20.0, 40.0], mass_weight=500.0)
    result = run_pareto(config, out=tmp_path / "front")
    front = result.front
    assert len(front) >= 2
    for p in front:
        for q in result.points:
            assert not (
                q.cost <= p.cost and q.total_mass <= p.total_mass and (q.cost < p.cost or q.total_mass < p.total_mass)
            )
    for p in result.points:
        # re-solved alone: a fresh planner at the point's limit and design, its own starts beside
        # the point's controls (none may beat them: else the point was not optimal at its limit)
        cd = CoDesign(point_config(config, p.limit))
        phi, controls = np.array([p.phi]), np.array([p.controls])
        alone = cd.solve(phi, controls, 0, warm_as_start=True, gradient=False)
        assert alone.cost[0] == pytest.approx(p.cost, rel=1e-9)
        # and the controls' cost by an independent rollout of the twin (float64 torch)
        assert gradients.autograd(cd.twin, cd.space, phi, controls)[0][0] == pytest.approx(p.cost, rel=1e-9)
        assert np.max(np.abs(controls)) <= p.limit + 1e-12  # within the motor's limit
    costs = [p.cost for p in result.points]
    assert costs[0] > 3000 and costs[-1] < 1100  # a weak motor cannot swing the pole up quickly
    chosen = result.points[result.weighted_choice]
    assert all(chosen.cost + 500 * chosen.total_mass <= p.cost + 500 * p.total_mass for p in result.points)
    saved = json.loads((tmp_path / "front" / "result.json").read_text())
    assert saved["front"] == [result.points.index(p) for p in front] and len(saved["motor_data"]) == 4
    assert (tmp_path / "front" / "pareto.png").stat().st_size > 10000


@pytest.mark.parametrize(("env", "limits"), [("pendulum", [5.0, 10.0, 20.0, 50.0]), ("cartpole", [5.0, 15.0, 40.0])])
def test_the_batched_front_is_the_separate_runs_to_the_bit(env, limits):
    config = ParetoConfig(env=env, limits=limits)
    lockstep = Lockstep()
    batched = solve_points(config, [CoDesign(point_config(config, v)) for v in limits], lockstep=lockstep)
    alone = dataclasses.replace(config, batched=False)
    separate = solve_points(alone, [CoDesign(point_config(alone, v)) for v in limits])
    for a, b in zip(batched, separate, strict=True):
        assert dataclasses.asdict(a) == dataclasses.asdict(b)  # costs, designs, controls: every bit
    # the solves of the points went together: the first round is every point's in one call, and
    # the rounds made fewer calls than the points asked for
    assert (lockstep.rounds[0].requests, lockstep.rounds[0].calls) == (len(limits), 1)
    assert sum(r.calls for r in lockstep.rounds) < sum(r.requests for r in lockstep.rounds)
    assert len({p.limit for p in batched}) == len(limits) and len({p.cost for p in batched}) == len(limits)


def test_the_cli_runs_the_points_one_after_the_other_on_request(tmp_path):
    runs = {}
    for name, flags in (("lockstep", []), ("separate", ["--separate"])):
        out = tmp_path / name
        argv = ["pareto", "--env", "pendulum", "--limits", "5,20", "--out", str(out), "--quiet", *flags]
        assert cli(argv) == 0
        runs[name] = json.loads((out / "result.json").read_text())
    assert runs["lockstep"]["config"]["batched"] is True and runs["separate"]["config"]["batched"] is False
    assert runs["lockstep"]["points"] == runs["separate"]["points"]


def cd_cls():
    return pendular_envs.robot_of(pendular_envs.resolve_env_id("cartpole")).design_cls


def test_refined_limit_lowers_the_weighted_objective_within_its_bracket():
    config = ParetoConfig(limits=[10.0, 20.0, 40.0], mass_weight=500.0, refine_tol=0.2)
    result = run_pareto(config)
    sweep, refined = result.points[:3], result.points[3:]
    assert len(refined) >= 4 and all(p.refined for p in refined) and not any(p.refined for p in sweep)
    assert all(20.0 <= p.limit <= 40.0 for p in refined)  # the neighbours of the sweep's choice (40)
    chosen = result.points[result.weighted_choice]
    best_sweep = min(p.cost + 500 * p.total_mass for p in sweep)
    assert chosen.refined and chosen.cost + 500 * chosen.total_mass < best_sweep
    # the search closed in on its choice: the last bracket (its last evaluation) lies within the tolerance
    assert abs(math.log(refined[-1].limit / chosen.limit)) <= 0.2
    # and co-designs one tolerance either side are no better beyond 0.1 % (the objective is flat
    # here: 1871-1873 over 25-32 N, the golden section's unimodality holds only roughly)
    best = chosen.cost + 500 * chosen.total_mass
    for factor in (math.exp(-0.2), math.exp(0.2)):
        limit = chosen.limit * factor
        side = CoDesign(point_config(config, limit)).run(progress=False)
        motor = actuators.motor_mass("cartpole", limit)
        mass = actuators.total_mass(side.final_design, cd_cls(), motor, "cartpole")
        assert side.final_cost + 500 * mass >= best * (1 - 1e-3)
    # every refined point is a co-design at its limit: its controls within the limit, its cost theirs
    cd = CoDesign(point_config(config, chosen.limit))
    controls = np.array([chosen.controls])
    assert np.max(np.abs(controls)) <= chosen.limit + 1e-12
    cost = gradients.autograd(cd.twin, cd.space, np.array([chosen.phi]), controls)[0][0]
    assert cost == pytest.approx(chosen.cost, rel=1e-9)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--limits", "5,-1"], "limits must be numbers > 0, got -1.0"),
        (["--limits", "5"], "limits must be a list of at least 2 numbers > 0"),
        (["--limits", ",".join(["1"] * 1001)], "limits must be at most 1,000 values (train.pareto.MAX_LIMITS"),
        (["--env", "acrobot"], "actuators as design are modelled for robots ['cartpole', 'pendulum'], got 'acrobot'"),
        (["--pulley-radius", "0"], "pulley_radius must be a finite number > 0 m, got 0.0"),
        (["--codesign", '{"env": "pendulum"}'], "codesign must not set 'env'"),
        (["--codesign", '{"iterationz": 3}'], "iterationz"),
        (["--refine-tol", "0.1"], "refine_tol needs mass_weight"),
        (["--refine-tol", "0", "--mass-weight", "1"], "refine_tol must be a number in (0, 10)"),
    ],
)
def test_bad_pareto_input_exits_2_and_writes_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "front"
    assert cli(["pareto", *argv, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()
