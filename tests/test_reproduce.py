"""`pendular reproduce --quick`: the report's numbers against the paper's, with stated tolerances.

One quick run (about 2 minutes on 2 shared cores, GIFs off) is shared by the checks below.
Tolerances: iLQR costs within 0.01 of the paper's 1207.17 and 749.56 (the paper prints two
decimals); the paper-preset MPPI mean of 100 (pendulum) or 40 (acrobot) trials within 3 standard errors of
the paper's, both ways; design trends exactly the paper's signs.
"""

from __future__ import annotations

import json
import math
import re

import gymnasium as gym
import numpy as np
import pytest
from pendular.train import reproduce_codesign as rcd
from pendular.train import reproduce_control as rc
from pendular.train import reproduce_settings as rs
from pendular.train.cli import main

import pendular_envs


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("report")
    assert main(["reproduce", "--out", str(out), "--quick", "--no-gif", "--quiet"]) == 0
    numbers = json.loads((out / "numbers.json").read_text())
    return {"out": out, "numbers": numbers, "text": (out / "REPORT.md").read_text()}


def test_ilqr_matches_the_paper(report: dict) -> None:
    c = report["numbers"]["control"]
    for robot in ("pendulum", "acrobot"):
        for key in ("ilqr", "ilqr_zero_start"):
            j = c[f"{robot}/authors-code"][key]["cost"]
            assert abs(j - rs.PAPER[f"{robot}_ilqr"]) <= 0.01, (robot, key, j)
            assert c[f"{robot}/authors-code"][key]["success"]
        # iLQR never accepts a cost increase (Algorithm 1 line 29)
        hist = c[f"{robot}/authors-code"]["ilqr_zero_start"]["cost_history"]
        assert np.all(np.diff(hist) <= 1e-9)
    # the paper as printed: 50 controls; the acrobot's zero-control local minimum vs the multi-start (FACTS.md)
    assert abs(c["pendulum/printed"]["ilqr"]["cost"] - 1207.173) <= 0.01
    assert abs(c["acrobot/printed"]["ilqr_zero_start"]["cost"] - 4780.06) <= 0.01
    assert abs(c["acrobot/printed"]["ilqr"]["cost"] - 1470.97) <= 0.01
    assert not c["acrobot/printed"]["ilqr_zero_start"]["success"] and c["acrobot/printed"]["ilqr"]["success"]


@pytest.mark.parametrize(("robot", "trials", "successes"), [("pendulum", 100, 5), ("acrobot", 40, 0)])
def test_mppi_as_the_paper_describes(report: dict, robot: str, trials: int, successes: int) -> None:
    c = report["numbers"]["control"]
    entry = c[f"{robot}/authors-code"]
    m = entry["mppi_paper"]
    assert m["n"] == 10 and len(m["costs"]) == 10
    assert math.isclose(m["mean"], float(np.mean(m["costs"])), rel_tol=1e-12)
    # the report's 10 trials are the first 10 of the same seeds: enough trials for a statistic
    more = rc.mppi_trials(rs.make_env(robot, entry["mppi_env_kwargs"]), trials, "paper")
    assert more["costs"][:10] == m["costs"]
    costs = np.array(more["costs"])
    # the paper's mean lies within 3 standard errors of ours, both ways (pendulum 1958.4 +- 24.0
    # against 1916.33; acrobot 7452.0 +- 75.4 against 7460.87, measured)
    standard_error = costs.std(ddof=1) / math.sqrt(trials)
    assert abs(costs.mean() - rs.PAPER[f"{robot}_mppi_mean"]) <= 3 * standard_error
    assert 0.2 * costs.mean() > 3 * standard_error  # a test that can fail: the interval is tight
    # the paper: MPPI costs more than iLQR in every trial and balances at most rarely (the
    # pendulum 2 of 100, the acrobot never)
    assert costs.min() > entry["ilqr"]["cost"]
    assert round(more["success_rate"] * trials) <= successes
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
        for name, sign in rs.PAPER_TRENDS[robot].items():
            assert np.sign(r["final_design"][name] - r["initial_design"][name]) == sign, (key, name)
    p = cd["pendulum-ilqr/authors-code"]
    assert len(p["costs"]) == 30 and p["monotone_decrease"]
    # the authors' code: 1207.17 -> 1044.54 at m = 0.1295 (float32 controls there: 0.3% gradient error)
    assert abs(p["costs"][0] - rs.PAPER["pendulum_ilqr"]) <= 0.01
    assert abs(p["final_cost"] - 1044.54) <= 0.5 and abs(p["final_design"]["m"] - 0.1295) <= 0.002
    # the constraint m l^2 = 4 holds along the path
    assert all(abs(d["m"] * d["l"] ** 2 - 4.0) <= 1e-9 for d in p["designs"])
    at = cd["acrobot_at_authors_final_design"]
    assert abs(at["design"]["l1"] - 0.709) <= 1e-12 and abs(at["design"]["l1"] + at["design"]["l2"] - 3.0) <= 1e-12
    assert abs(at["cost"] - rs.AUTHORS_CODE["acrobot_codesign_final_cost"]) <= rs.AUTHORS_FINAL_TOLERANCE
    # the global check's best grid point is no worse than the gradient path's end (J* decreases towards a bound)
    for key in ("pendulum-ilqr/authors-code", "acrobot-ilqr/authors-code"):
        g = cd[key]["global_check"]
        assert g["best_grid_cost"] <= cd[key]["final_cost"] and g["at_bound"]


def test_report_shows_the_numbers_and_its_figures_exist(report: dict) -> None:
    out, n, text = report["out"], report["numbers"], report["text"]
    # every claim of the paper holds but one: the pendulum's mass going to 0 without bounds
    assert [c["claim"] for c in n["checks"] if not c["ok"]] == [rs.UNBOUNDED_CHECK], n["checks"]
    for robot in ("pendulum", "acrobot"):
        assert f"{n['control'][f'{robot}/authors-code']['ilqr']['cost']:.4f}" in text
        assert f"{n['control'][f'{robot}/authors-code']['mppi_paper']['mean']:.2f}" in text
        assert str(rs.PAPER[f"{robot}_ilqr"]) in text and str(rs.PAPER[f"{robot}_mppi_mean"]) in text
    assert f"{n['codesign']['acrobot_at_authors_final_design']['cost']:.2f}" in text
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(images) >= 6 + 3 * 5 + 2
    for rel in images:
        assert (out / rel).is_file(), rel
    for fig in (4, 5, 6, 7, 8, 9, 10, 11):
        assert any(f"fig{fig}_" in rel for rel in images), fig
    assert (out / "acrobot-ilqr-authors-code" / "global.png").is_file()
    assert "## The paper as printed vs the code" in text and "## Beyond the paper" in text
    assert "pendulum_unbounded_mass.png" in images and rs.PAPER_UNBOUNDED_CLAIM in text


def test_unbounded_pendulum_has_an_interior_minimum(report: dict) -> None:
    # The audit's points along m l^2 = 4 (FACTS.md): 1034.124 at m 0.05, 1032.589 at 0.022, 1035.913 at 0.001.
    u = report["numbers"]["unbounded"]
    m, j = np.array(u["masses"]), np.array(u["costs"])
    assert m[0] == pytest.approx(1e-3) and m[-1] == pytest.approx(20.0) and all(u["converged"])
    assert u["interior_minimum"] and not u["paper_claim_holds"]
    mn = u["minimum"]
    assert mn["cost"] == pytest.approx(1032.5889, abs=1e-3) and mn["m"] == pytest.approx(0.0216, rel=2e-3)
    assert mn["m"] * mn["l"] ** 2 == pytest.approx(4.0, rel=1e-12)
    # the refined minimum is below every swept point and inside the bracket of its sweep neighbours
    i = u["sweep_min_index"]
    assert mn["cost"] <= j.min() and m[i - 1] < mn["m"] < m[i + 1]
    assert u["cost_at_lower_bound"] == pytest.approx(1034.1241, abs=1e-3)
    assert u["cost_at_smallest_mass"] == pytest.approx(1035.9133, abs=1e-3)
    # J* rises again towards m -> 0, up to the gravity-free limit
    assert mn["cost"] < u["cost_at_smallest_mass"] < u["limit_m_to_0"]["cost"]
    assert f"{mn['cost']:.4f}" in report["text"] and "**does not hold**" in report["text"]


def test_golden_section_finds_a_known_minimum() -> None:
    # exp(x) - 2x: minimum at ln 2, value 2 - 2 ln 2 (located to ~sqrt(machine eps): f is flat there)
    r = rcd.golden_section(lambda x: math.exp(x) - 2.0 * x, 0.0, 2.0, 1e-10)
    assert r.x == pytest.approx(math.log(2.0), abs=1e-7) and r.fx == pytest.approx(2.0 - 2.0 * math.log(2.0), abs=1e-14)
    assert len(r.evaluations) < 60 and min(fx for _, fx in r.evaluations) == r.fx
    with pytest.raises(ValueError, match="lo < hi"):
        rcd.golden_section(lambda x: x, 1.0, 0.0, 1e-3)


def test_gravity_free_limit_is_the_lq_optimum_and_the_limit_of_small_masses() -> None:
    from pendular.agents import ILQR

    env = rs.make_env("pendulum", {"horizon": 49}, g=0.0)
    system = pendular_envs.unwrap(env).system
    lq = rcd.lq_optimum(system, pendular_envs.PendulumDesign(m=1.0, l=2.0))
    # oracle 1: iLQR on the same linear-quadratic problem reaches the same optimum
    ilqr = ILQR(env, tolerance=1e-12).plan()
    assert lq["cost"] == pytest.approx(float(ilqr.cost), rel=1e-10)
    np.testing.assert_allclose(lq["controls"], ilqr.controls, atol=1e-6)
    # oracle 2: with gravity, J* along m l^2 = 4 tends to it as m -> 0 (m g l = g sqrt(4 m))
    with_g = rs.make_env("pendulum", {"horizon": 49})
    j = [float(ILQR(with_g).plan(design={"m": m, "l": (4.0 / m) ** 0.5}).cost) for m in (1e-6, 1e-10)]
    assert abs(j[1] - lq["cost"]) < abs(j[0] - lq["cost"]) < 0.2
    # the pendulum with gravity is not affine: refused
    with pytest.raises(ValueError, match="affine"):
        rcd.lq_optimum(pendular_envs.unwrap(with_g).system, pendular_envs.PendulumDesign(m=1.0, l=2.0))


def test_old_final_weight_env_pays_the_old_final_cost() -> None:
    # Oracle: zero torque, so J differs from the current cost only by (1 - 0.1) * dtheta_H^2.
    env = rs.with_final_weights("pendulum", {}, rs.OLD_PENDULUM_FINAL_WEIGHTS)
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
    assert rs.env_kwargs("acrobot", "authors-code", "ilqr") == {"preset": "authors-code", "horizon": 49}
    assert rs.env_kwargs("acrobot", "authors-code", "mppi") == {"preset": "authors-code"}
    assert rs.env_kwargs("pendulum", "printed", "ilqr") == {}
    with pytest.raises(ValueError, match="setting must be one of"):
        rs.env_kwargs("pendulum", "as-written", "ilqr")
    with pytest.raises(ValueError, match="mppi_trials must be an integer >= 1, got 0"):
        rs.ReproduceConfig(mppi_trials=0).checked()
    assert main(["reproduce", "--out", "/nonexistent/x", "--mppi-trials", "0", "--quiet"]) == 2


def test_report_has_figures_12_to_15_and_embeds_the_global_checks(report: dict) -> None:
    out, text = report["out"], report["text"]
    for name, (key, figure) in rcd.CODESIGN_FIGURES.items():
        assert (out / name).read_bytes() == (out / key.replace("/", "-") / figure).read_bytes()
        assert f"]({name})" in text and f"![Figure {name[3:5]}]" in text
    for key in ("pendulum-ilqr/authors-code", "acrobot-ilqr/authors-code"):
        folder = key.replace("/", "-")
        assert f"]({folder}/global.png)" in text and f"![global check, {key}]" in text
