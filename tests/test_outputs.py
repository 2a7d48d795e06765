"""What people look at: GIF frames with t, u and J; axis units from the design metadata; rounded tables."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from matplotlib.figure import Figure
from pendular.agents.zero import ZeroTorque
from pendular.train import plots
from pendular.train.commands_rl import compare

import pendular_envs
from pendular_envs import rendering


def test_gif_frames_show_time_torque_and_running_cost(tmp_path, monkeypatch):
    statuses: list[str | None] = []
    draw = rendering.Renderer.draw

    def spy(self, *args, status=None, **kwargs):
        statuses.append(status)
        return draw(self, *args, status=status, **kwargs)

    monkeypatch.setattr(rendering.Renderer, "draw", spy)
    env = gym.make("pendular/Pendulum-v0", horizon=4)
    controls = np.array([[3.0], [-60.0], [0.5], [0.0]])  # -60 is clipped to -50 by the env
    rec = rendering.record_episode(env, controls, tmp_path / "e.gif", seed=0)
    assert len(statuses) == rec.frames == 5
    assert statuses[0] == "t = 0.0 s   J = 0.0"
    assert statuses[2].startswith("t = 0.2 s   u = -50.0 N m   J = ")  # the applied torque
    running = np.cumsum(-rec.rewards)
    for status, j in zip(statuses[1:], running):
        assert status.endswith(f"J = {j:.1f}")
    assert statuses[-1].endswith(f"J = {rec.cost:.1f}")
    # the status line is drawn: the frame differs from one without it
    r = rendering.Renderer(env.unwrapped.robot)
    base = env.unwrapped
    with_status = r.draw(base.state, base.design, status="t = 1.0 s")
    without = r.draw(base.state, base.design)
    assert with_status.shape == without.shape and not np.array_equal(with_status, without)


def test_axis_labels_carry_the_design_units():
    units = plots.design_units(pendular_envs.AcrobotDesign)
    assert units == {"m1": "kg", "m2": "kg", "l1": "m", "l2": "m"}
    assert plots.axis_label("m1", units) == "m1 [kg]" and plots.axis_label("phi", units) == "phi"


def _labels(path_fn, *args, **kwargs) -> list[tuple[str, str]]:
    captured: list[Figure] = []
    save = Figure.savefig

    def grab(self, *a, **k):
        captured.append(self)
        return save(self, *a, **k)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Figure, "savefig", grab)
        path_fn(*args, **kwargs)
    return [(ax.get_xlabel(), ax.get_ylabel()) for fig in captured for ax in fig.axes]


def test_codesign_figures_label_units_and_integer_iterations(tmp_path):
    history = [
        {"start": 0, "iteration": i, "cost": 100.0 - i, "design": {"m": 1.0 + 0.1 * i, "l": 2.0}, "free": [1.0 + i]}
        for i in range(3)
    ]
    units = plots.design_units(pendular_envs.PendulumDesign)
    labels = _labels(plots.plot_design, history, tmp_path / "d.png", "t", units=units)
    assert [y for _, y in labels] == ["m [kg]", "l [m]"] and labels[-1][0] == "co-design iteration"
    robot = gym.make("pendular/Pendulum-v0").unwrapped.robot
    poses = [("a", (0.0, 0.0), pendular_envs.PendulumDesign())]
    assert _labels(plots.plot_poses, robot, poses, (np.pi, 0.0), tmp_path / "p.png", "t") == [("x [m]", "z [m]")]
    check = {
        "grid_free": [[0.5], [1.0], [2.0]],
        "grid_cost": [90.0, 80.0, 85.0],
        "best_grid_free": [1.0],
        "gap": 1.0,
        "relative_gap": 0.01,
    }
    assert _labels(plots.plot_global, check, history, ["m"], tmp_path / "g.png", units)[0][0] == "m [kg]"
    # iteration axes tick at integers only
    fig = Figure()
    ax = fig.subplots()
    ax.plot([0, 1, 2], [3, 2, 1])
    plots.integer_ticks(ax.xaxis)
    fig.canvas.draw()
    assert all(float(t).is_integer() for t in ax.get_xticks())


def test_compare_table_rounds_the_designs(tmp_path):
    final = {"m": 0.129512345678, "l": 5.557212345678}
    compare("pendulum", {"horizon": 5}, final, [("zero", ZeroTorque())], tmp_path, progress=False)
    text = (tmp_path / "compare.md").read_text()
    assert '`{"m": 0.1295, "l": 5.557}`' in text and "0.129512345678" not in text
