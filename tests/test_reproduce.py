"""`pendular reproduce --quick`: the report's numbers against the paper's, with stated tolerances.

One quick run (about 2 minutes on 2 shared cores, GIFs off) is shared by the checks below.
Tolerances: iLQR costs within 0.01 of the paper's 1207.17 and 749.56 (the paper prints two
decimals); the paper-preset MPPI means within 30% of the paper's (10 trials, and our preset is
Algorithm 2 as printed, not the authors' MPPI code); design trends exactly the paper's signs.
"""

from __future__ import annotations

import json
import math
import re

import gymnasium as gym
import numpy as np
import pytest
from pendular.train import reproduce as rp
from pendular.train.cli import main

import pendular_envs  # noqa: F401


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("report")
    assert main(["reproduce", "--out", str(out), "--quick", "--no-gifs", "--quiet"]) == 0
    numbers = json.loads((out / "numbers.json").read_text())
    return {"out": out, "numbers": numbers, "text": (out / "REPORT.md").read_text()}


def test_ilqr_matches_the_paper(report: dict) -> None:
    c = report["numbers"]["control"]
    for robot in ("pendulum", "acrobot"):
        for key in ("ilqr", "ilqr_zero_start"):
            j = c[f"{robot}/authors-code"][key]["cost"]
            assert abs(j - rp.PAPER[f"{robot}_ilqr"]) <= 0.01, (robot, key, j)
            assert c[f"{robot}/authors-code"][key]["success"]
        # iLQR never accepts a cost increase (Algorithm 1 line 29)
        hist = c[f"{robot}/authors-code"]["ilqr_zero_start"]["cost_history"]
        assert np.all(np.diff(hist) <= 1e-9)
    # the paper as printed: 50 controls; the acrobot's zero-control local minimum vs the multi-start (FACTS.md)
    assert abs(c["pendulum/printed"]["ilqr"]["cost"] - 1207.173) <= 0.01
    assert abs(c["acrobot/printed"]["ilqr_zero_start"]["cost"] - 4780.06) <= 0.01
    assert abs(c["acrobot/printed"]["ilqr"]["cost"] - 1470.97) <= 0.01
    assert not c["acrobot/printed"]["ilqr_zero_start"]["success"] and c["acrobot/printed"]["ilqr"]["success"]


def test_mppi_as_the_paper_describes(report: dict) -> None:
    c = report["numbers"]["control"]
    for robot in ("pendulum", "acrobot"):
        entry = c[f"{robot}/authors-code"]
        m = entry["mppi_paper"]
        assert m["n"] == 10 and len(m["costs"]) == 10
        assert math.isclose(m["mean"], float(np.mean(m["costs"])), rel_tol=1e-12)
        assert abs(m["mean"] - rp.PAPER[f"{robot}_mppi_mean"]) <= 0.3 * rp.PAPER[f"{robot}_mppi_mean"]
        # the paper: MPPI costs more than iLQR and fails to balance
        assert m["mean"] > entry["ilqr"]["cost"] and m["success_rate"] <= 0.1
        # beyond the paper: the default MPPI within 10% of iLQR's optimum (and the pendulum balanced;
        # the full run balances the acrobot within the strict success tolerance in about half the trials)
        d = entry["mppi_default"]
        assert d["mean"] <= 1.1 * entry["ilqr"]["cost"]
        if robot == "pendulum":
            assert d["success_rate"] == 1.0


def test_codesign_trends_and_the_authors_final_design(report: dict) -> None:
    cd = report["numbers"]["codesign"]
    for key in (
        "pendulum-ilqr/authors-code",
        "pendulum-mppi/authors-code",
        "acrobot-ilqr/authors-code",
        "pendulum-ilqr/printed",
        "acrobot-ilqr/printed",
    ):
        r = cd[key]
        assert r["final_cost"] < r["initial_cost"], key
        robot = key.split("-")[0]
        for name, sign in rp.PAPER_TRENDS[robot].items():
            assert np.sign(r["final_design"][name] - r["initial_design"][name]) == sign, (key, name)
    p = cd["pendulum-ilqr/authors-code"]
    assert len(p["costs"]) == 30 and p["monotone_decrease"]
    # the authors' code: 1207.17 -> 1044.54 at m = 0.1295 (float32 controls there: 0.3% gradient error)
    assert abs(p["costs"][0] - rp.PAPER["pendulum_ilqr"]) <= 0.01
    assert abs(p["final_cost"] - 1044.54) <= 0.5 and abs(p["final_design"]["m"] - 0.1295) <= 0.002
    # the constraint m l^2 = 4 holds along the path
    assert all(abs(d["m"] * d["l"] ** 2 - 4.0) <= 1e-9 for d in p["designs"])
    at = cd["acrobot_at_authors_final_design"]
    assert abs(at["design"]["l1"] - 0.709) <= 1e-12 and abs(at["design"]["l1"] + at["design"]["l2"] - 3.0) <= 1e-12
    assert abs(at["cost"] - rp.AUTHORS_CODE["acrobot_codesign_final_cost"]) <= rp.AUTHORS_FINAL_TOLERANCE
    # the global check's best grid point is no worse than the gradient path's end (J* decreases towards a bound)
    for key in ("pendulum-ilqr/authors-code", "acrobot-ilqr/authors-code"):
        g = cd[key]["global_check"]
        assert g["best_grid_cost"] <= cd[key]["final_cost"] and g["at_bound"]


def test_report_shows_the_numbers_and_its_figures_exist(report: dict) -> None:
    out, n, text = report["out"], report["numbers"], report["text"]
    assert all(c["ok"] for c in n["checks"]), [c for c in n["checks"] if not c["ok"]]
    for robot in ("pendulum", "acrobot"):
        assert f"{n['control'][f'{robot}/authors-code']['ilqr']['cost']:.4f}" in text
        assert f"{n['control'][f'{robot}/authors-code']['mppi_paper']['mean']:.2f}" in text
        assert str(rp.PAPER[f"{robot}_ilqr"]) in text and str(rp.PAPER[f"{robot}_mppi_mean"]) in text
    assert f"{n['codesign']['acrobot_at_authors_final_design']['cost']:.2f}" in text
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(images) >= 6 + 3 * 5 + 2
    for rel in images:
        assert (out / rel).is_file(), rel
    for fig in (4, 5, 6, 7, 8, 9, 10, 11):
        assert any(f"fig{fig}_" in rel for rel in images), fig
    assert (out / "acrobot-ilqr-authors-code" / "global.png").is_file()
    assert "## The paper as printed vs the code" in text and "## Beyond the paper" in text


def test_old_final_weight_env_pays_the_old_final_cost() -> None:
    # Oracle: zero torque, so J differs from the current cost only by (1 - 0.1) * dtheta_H^2.
    env = rp.with_final_weights("pendulum", {}, rp.OLD_PENDULUM_FINAL_WEIGHTS)
    ref = gym.make("pendular/Pendulum-v0")
    costs = []
    for e in (env, ref):
        e.reset()
        total, obs = 0.0, None
        for _ in range(e.unwrapped.horizon):
            obs, r, _, _, _ = e.step(np.zeros(1))
            total -= r
        costs.append(total)
    assert math.isclose(costs[1] - costs[0], 0.9 * obs[1] ** 2, rel_tol=1e-9)
    assert env.unwrapped.twin.system.cost.final_weights == (10.0, 0.1)


def test_settings_and_config_errors() -> None:
    assert rp.env_kwargs("acrobot", "authors-code", "ilqr") == {"preset": "authors-code", "horizon": 49}
    assert rp.env_kwargs("acrobot", "authors-code", "mppi") == {"preset": "authors-code"}
    assert rp.env_kwargs("pendulum", "printed", "ilqr") == {}
    with pytest.raises(ValueError, match="setting must be one of"):
        rp.env_kwargs("pendulum", "as-written", "ilqr")
    with pytest.raises(ValueError, match="mppi_trials must be an integer >= 1, got 0"):
        rp.ReproduceConfig(mppi_trials=0).checked()
    assert main(["reproduce", "--out", "/nonexistent/x", "--mppi-trials", "0", "--quiet"]) == 2
