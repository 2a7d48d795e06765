"""The ``actuators`` objective: the control limit as a design variable.  Its gradient (the design
part by the closed-loop adjoint, the limit's part from the multipliers of the clipped controls)
against central differences of re-solved J*; a score against a separate solve on an env built at
that limit with the motor added by hand; a run's optimum against re-solves beside it; where each
robot's motors go; bad kwargs."""

import json

import numpy as np
import pytest
from pendular.agents import ILQR
from pendular.agents.ilqr_settings import ROBUST_STARTS
from pendular.train import actuators
from pendular.train.cli import main as cli
from pendular.train.codesign import CoDesign, CodesignConfig, make_env
from pendular.train.objectives import actuated as ac

import pendular_envs
from pendular_envs.envs import env_class
from pendular_envs.robot import with_point_masses

PENDULUM = {"env": "pendulum", "env_kwargs": {"horizon": 49}}
CARTPOLE = {"env": "cartpole"}
ACROBOT = {"env": "acrobot"}
DOUBLE = {"env": "double_pendulum"}


def setup(kwargs, config=PENDULUM):
    cd = CoDesign(CodesignConfig(objective="actuators", objective_kwargs=kwargs, **config))
    settings = ac.parse(kwargs, cd.base.robot)
    return cd, settings, ac.Evaluator(cd, settings)


def central_differences(evaluate, row, warm, rel=1e-6):
    out = np.empty(row.shape[0])
    for i in range(row.shape[0]):
        h = rel * max(1.0, abs(row[i]))
        up, down = row.copy(), row.copy()
        up[i] += h
        down[i] -= h
        out[i] = (evaluate(up, warm).value - evaluate(down, warm).value) / (2 * h)
    return out


@pytest.mark.parametrize(
    ("config", "kwargs", "row", "rtol"),
    [
        # the pendulum at 20 N m (unconstrained max |u| 30.7): the box is active
        (PENDULUM, {"limits": 20, "limit_bounds": [5, 60], "mass_weight": 10.0}, [1.0, 20.0], 1e-5),
        # the cart-pole at 10 N through a 0.5 m pulley: the motor (0.44 kg) rides on the cart
        (CARTPOLE, {"limits": 10, "limit_bounds": [2, 100], "mass_weight": 10.0, "pulley_radius": 0.5}, None, 1e-3),
        # the acrobot at 30 N m: the elbow motor (0.81 kg) a point mass on link 1 at the elbow
        (ACROBOT, {"limits": 30, "limit_bounds": [5, 60], "mass_weight": 10.0}, None, 1e-6),
        # the double pendulum at its env limits (no control clipped): the shoulder motor on the
        # base axis, the elbow's (0.51 kg) carried by link 1
        (DOUBLE, {"mass_weight": 10.0}, None, 1e-4),
    ],
    ids=["pendulum", "cartpole", "acrobot-elbow", "double-pendulum-elbow"],
)
def test_gradient_against_central_differences_of_resolved_costs(config, kwargs, row, rtol):
    cd, settings, evaluate = setup(kwargs, config)
    start, _ = ac.initial_row(cd, settings)
    row = start if row is None else np.array(row)
    here = evaluate(row)
    assert here.clipped > 0 or config is DOUBLE  # the multipliers' part is exercised
    fd = central_differences(evaluate, row, here.controls)
    np.testing.assert_allclose(here.grad, fd, rtol=rtol)
    # the limit's part is not the mass term alone: the clipped controls' multipliers dominate, or
    # with none clipped the carried motor's effect on J* through the dynamics (8.6 on the double
    # pendulum's elbow; nothing if the motor were not in the dynamics)
    _, mass_grad = evaluate.space.total_mass(row)
    assert abs(here.grad[-1] - settings.mass_weight * mass_grad[-1]) > (10.0 if here.clipped else 5.0)


def test_no_clipped_control_leaves_the_mass_term_alone():
    cd, settings, evaluate = setup({"limits": 45, "limit_bounds": [5, 60], "mass_weight": 10.0})
    row = np.array([1.0, 45.0])
    here = evaluate(row)
    assert here.clipped == 0
    motor_slope = actuators.MOTOR_SCALING.b * actuators.motor_mass("pendulum", 45.0) / 45.0
    assert here.grad[-1] == pytest.approx(10.0 * motor_slope, rel=1e-12)
    assert central_differences(evaluate, row, here.controls)[-1] == pytest.approx(here.grad[-1], rel=1e-5)


def test_score_equals_a_separate_solve_at_that_limit_with_the_motor_added_by_hand():
    cd, settings, evaluate = setup({"limits": 10, "mass_weight": 3.0, "pulley_radius": 0.5}, CARTPOLE)
    row, _ = ac.initial_row(cd, settings)
    here = evaluate(row)
    assert np.max(np.abs(here.controls)) <= 10.0 + 1e-12 and here.clipped > 0  # the box follows the limit
    motor = actuators.motor_mass("cartpole", 10.0, pulley_radius=0.5)
    env = make_env("cartpole", {"max_force": 10.0})
    base = pendular_envs.unwrap(env).design
    design = type(base)(**{**base.to_dict(), "mc": base.mc + motor})
    # its own robust starts beside the evaluation's controls: none may beat them (else the score
    # was not the optimum at that limit), and the env's box holds them
    alone = ILQR(env, control_limits="env", starts=ROBUST_STARTS).plan(design=design, warm_start=here.controls[0])
    assert np.max(np.abs(alone.controls)) <= 10.0 + 1e-12
    assert here.cost == pytest.approx(float(alone.cost), rel=1e-6)
    mass = base.mc + motor + base.mp
    assert here.total_mass == pytest.approx(mass, rel=1e-12)
    assert here.value == pytest.approx(float(alone.cost) + 3.0 * mass, rel=1e-6)


def test_run_finds_an_interior_limit_no_neighbour_beats(tmp_path):
    kwargs = {"limits": 20, "limit_bounds": [5, 60], "mass_weight": 10.0}
    cd = CoDesign(CodesignConfig(objective="actuators", objective_kwargs=kwargs, **PENDULUM))
    result = cd.run(tmp_path / "run", progress=False)
    data = json.loads((tmp_path / "run" / "result.json").read_text())
    assert data["objective"] == "actuators" and data["stop_reason"].startswith("converged")
    assert data["final_cost"] == result.final_cost < data["initial_cost"]
    tau = data["final_limits"]["torque"]
    assert 21.0 < tau < 35.0 and data["clipped_controls"] > 0  # between the clipped start and the free 30.7
    assert data["final_cost"] == pytest.approx(
        data["final_trajectory_cost"] + 10.0 * data["final_total_mass"], rel=1e-12
    )
    # re-solved beside the optimum (the design's own free parameter at its bound, m = 0.05)
    settings = ac.parse(kwargs, cd.base.robot)
    evaluate = ac.Evaluator(cd, settings)
    phi = np.array([data["final_design"]["m"], tau])
    assert evaluate(phi).value == pytest.approx(data["final_cost"], rel=1e-9)
    for factor in (0.97, 1.03):
        assert evaluate(np.array([phi[0], tau * factor])).value > data["final_cost"]


def test_joint_motors_follow_the_body_tree():
    def motors(env):
        return actuators.joint_motors(pendular_envs.unwrap(make_env(env, {})).robot)

    (p,) = motors("pendulum")
    assert p.field is None and p.in_dynamics
    (c,) = motors("cartpole")
    assert c.field == "mc" and c.force and c.in_dynamics
    (a,) = motors("acrobot")
    assert a.field == "motor_elbow_torque" and a.in_dynamics and "carried by link1 at joint link2" in a.doc
    shoulder, elbow = motors("double_pendulum")
    assert shoulder.in_dynamics and shoulder.field is None and elbow.field == "motor_elbow_torque"
    robot = pendular_envs.unwrap(make_env("acrobot", {})).robot
    (loose,) = actuators.joint_motors(robot, "total-mass-only")
    assert loose.field is None and not loose.in_dynamics


def test_the_elbow_motor_is_in_the_acrobot_dynamics():
    """The carried motor's mass is the design field ``motor_elbow_torque`` of the simulated design,
    counted once in ``M``; J* differs from the total-mass-only objective's (the same limit, the
    same structure), and equals a separate solve on the robot with the point mass fixed by hand."""
    kwargs = {"limits": 30, "limit_bounds": [5, 60], "mass_weight": 10.0}
    cd, settings, evaluate = setup(kwargs, ACROBOT)
    row, _ = ac.initial_row(cd, settings)
    here = evaluate(row)
    motor = actuators.motor_mass("pendulum", 30.0)  # a torque limit: the motor's own torque
    design = evaluate.space.numpy_design(row[None])
    assert float(design.motor_elbow_torque[0]) == pytest.approx(motor, rel=1e-12)
    assert here.total_mass == pytest.approx(1.0 + 2.0 + motor, rel=1e-12)
    _, _, loose = setup({**kwargs, "carried_motors": "total-mass-only"}, ACROBOT)
    other = loose(row)
    assert other.total_mass == pytest.approx(here.total_mass, rel=1e-12)
    assert abs(here.cost - other.cost) > 1.0
    robot = cd.base.robot
    by_hand = with_point_masses(robot, {0: (robot.bodies[1].offset, lambda d, c: motor)}, name="acrobot-by-hand")
    env = env_class(by_hand)(max_torque=30.0)
    alone = ILQR(env, control_limits="env", starts=ROBUST_STARTS).plan(
        design=cd.base.design, warm_start=here.controls[0]
    )
    assert here.cost == pytest.approx(float(alone.cost), rel=1e-6)


@pytest.mark.parametrize(
    ("env", "kwargs", "message"),
    [
        (
            "acrobot",
            '{"carried_motors": "refuse"}',
            "objective_kwargs.carried_motors must be one of ['point-mass', 'total-mass-only'], got 'refuse'",
        ),
        (
            "pendulum",
            '{"limits": 100, "limit_bounds": [5, 60]}',
            "objective_kwargs.limits [100.0] must lie in limit_bounds",
        ),
        ("pendulum", '{"mass_weight": -1}', "objective_kwargs.mass_weight must be a number in [0, inf), got -1"),
        ("pendulum", '{"limit_bounds": [3, 1]}', "objective_kwargs.limit_bounds must be [low, high] with 0 < low"),
        ("pendulum", '{"tau": 1}', "objective 'actuators': unknown objective_kwargs ['tau']"),
    ],
)
def test_bad_actuator_kwargs_exit_2_and_write_nothing(tmp_path, capsys, env, kwargs, message):
    out = tmp_path / "run"
    argv = ["codesign", "--env", env, "--objective", "actuators", "--objective-kwargs", kwargs]
    assert cli([*argv, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_closed_loop_warm_start_keeps_the_basin_where_replayed_controls_leave_it():
    # the cart-pole after 40 iterations: the same controls replayed at a limit 0.5 % higher drift
    # into another basin (F up by more than 1000), the plan's policy rolled out there does not
    kwargs = {"limits": 10, "limit_bounds": [2, 100], "mass_weight": 10.0, "pulley_radius": 0.5}
    cd = CoDesign(CodesignConfig(objective="actuators", objective_kwargs=kwargs, iterations=40, **CARTPOLE))
    result = cd.run(progress=False)
    evaluate = ac.Evaluator(cd, ac.parse(kwargs, cd.base.robot))
    row = np.asarray(result.history[-1]["design"])
    here = evaluate(row, np.asarray(result.final_controls)[None])
    assert here.value == pytest.approx(result.final_cost, rel=1e-7)  # re-solved from the run's controls
    moved = row.copy()
    moved[1] *= 1.005
    predicted = float(here.grad @ (moved - row))
    assert abs(evaluate(moved, here).value - here.value - predicted) < 1.0
    assert evaluate(moved, here.controls).value - here.value > 1000.0


@pytest.mark.parametrize(
    ("config", "kwargs"),
    [
        (PENDULUM, {"limits": 20, "limit_bounds": [5, 60], "mass_weight": 10.0}),
        (ACROBOT, {"limits": 30, "limit_bounds": [5, 60], "mass_weight": 10.0}),
    ],
    ids=["pendulum", "acrobot-elbow"],
)
def test_rows_at_different_limits_in_one_solve_equal_their_own_evaluations(config, kwargs):
    # the Hessian's differences of a run: rows beside the start, each at its own limit, one batched
    # solve with a box per row; each the bits of its own evaluation, from a previous one or none
    cd, settings, evaluate = setup(kwargs, config)
    start, _ = ac.initial_row(cd, settings)
    here = evaluate(start)
    rows = [start * np.r_[np.ones(start.size - 1), f] for f in (0.5, 0.8, 1.3)] + [start * 1.01]
    for warm in (here, None):
        together = evaluate.many(rows, warm)
        for row, got in zip(rows, together, strict=True):
            alone = evaluate(row, warm)
            assert (got.value, got.cost, got.clipped) == (alone.value, alone.cost, alone.clipped)
            np.testing.assert_array_equal(got.grad, alone.grad)
            np.testing.assert_array_equal(got.controls, alone.controls)
    assert len({round(e.cost, 6) for e in together}) == len(rows)  # the limits matter
