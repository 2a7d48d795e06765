"""The figures of ``pendular reproduce`` (matplotlib OO API; the co-design runs' own figures come
from :func:`.codesign.write_figures`)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

import pendular_envs

from . import plots
from .reproduce_settings import PAPER, ROBOTS, make_env


# ---------------------------------------------------------------------------------------------
# Figures (matplotlib OO API; co-design figures come from train.codesign.write_figures)
# ---------------------------------------------------------------------------------------------
def new_figure(width: float = 6.0, height: float = 4.0) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=110, layout="constrained")


def plot_lines(
    series: dict[str, list[float]], path: Path, title: str, xlabel: str, ylabel: str, log: bool = False
) -> Path:
    fig = new_figure()
    ax = fig.subplots()
    for label, ys in series.items():
        ax.plot(range(len(ys)), ys, marker="o", ms=3, label=label)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.savefig(path)
    return path


def plot_histograms(groups: dict[str, list[float]], marks: dict[str, float], path: Path, title: str) -> Path:
    """Cost distributions over MPPI trials (Figures 5, 8), one panel per group, with reference lines.

    One panel each because the groups' costs can be an order of magnitude apart.
    """
    fig = new_figure(4.0 * len(groups), 3.8)
    axes = fig.subplots(1, len(groups), squeeze=False)[0]
    for ax, (label, costs) in zip(axes, groups.items()):
        ax.hist(costs, bins=max(5, min(30, len(costs) // 3)), color="C0", alpha=0.75, label=f"n = {len(costs)}")
        lo, hi = min(costs), max(costs)
        for i, (mark, value) in enumerate(marks.items()):
            # a reference line is drawn only near this panel's data (else the axis spans both)
            if lo / 1.5 <= value <= 1.5 * hi:
                ax.axvline(value, color=f"C{i + 2}", ls="--", lw=1.2, label=mark)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("total cost J")
        ax.set_ylabel("trials")
        plots.integer_ticks(ax.yaxis)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path)
    return path


def overlay_figures(codesign: dict[str, Any], out: Path) -> list[Path]:
    """Figures 10 and 11: the pendulum's co-design with iLQR and MPPI on one plot."""
    a, b = codesign["pendulum-ilqr/authors-code"], codesign["pendulum-mppi/authors-code"]
    paths = [
        plot_lines(
            {"iLQR": [np.nan if c is None else c for c in a["costs"]], "MPPI (paper's preset)": b["costs"]},
            out / "fig10_pendulum_codesign_cost.png",
            "Figure 10: pendulum co-design cost",
            "co-design iteration",
            "total cost J",
        )
    ]
    fig = new_figure(6.0, 4.4)
    axes = fig.subplots(2, 1, sharex=True)
    units = plots.design_units(pendular_envs.PendulumDesign)
    for ax, name in zip(axes, ("m", "l")):
        for label, run in (("iLQR", a), ("MPPI (paper's preset)", b)):
            ax.plot([d[name] for d in run["designs"]], marker="o", ms=3, label=label)
        ax.set_ylabel(plots.axis_label(name, units))
        ax.grid(alpha=0.3)
    axes[0].set_title("Figure 11: pendulum design during co-design (m l^2 = 4)", fontsize=10)
    axes[0].legend(fontsize=7)
    axes[1].set_xlabel("co-design iteration")
    plots.integer_ticks(axes[1].xaxis)
    path = out / "fig11_pendulum_codesign_design.png"
    fig.savefig(path)
    return paths + [path]


def control_figures(control: dict[str, Any], out: Path, gifs: bool) -> list[Path]:
    from pendular_envs import ROBOTS as ROBOT_SPECS

    files = []
    fig_ids = {"pendulum": (4, 5, 6), "acrobot": (7, 8, 9)}
    for robot in ROBOTS:
        f_ilqr, f_mppi, f_pose = fig_ids[robot]
        a, p = control[f"{robot}/authors-code"], control[f"{robot}/printed"]
        h_a, h_p = len(a["ilqr"]["controls"]), len(p["ilqr"]["controls"])
        series = {
            f"authors' code setting, {h_a} controls, from zero controls (paper)": a["ilqr_zero_start"]["cost_history"],
            f"authors' code setting, {h_a} controls, multi-start (default)": a["ilqr"]["cost_history"],
            f"as printed, {h_p} controls, from zero controls": p["ilqr_zero_start"]["cost_history"],
            f"as printed, {h_p} controls, multi-start (default)": p["ilqr"]["cost_history"],
        }
        files.append(
            plot_lines(
                series,
                out / f"fig{f_ilqr}_{robot}_ilqr_cost.png",
                f"Figure {f_ilqr}: {robot} cost during iLQR",
                "iLQR iteration",
                "total cost J",
                log=True,
            )
        )
        groups = {"paper's MPPI preset": a["mppi_paper"]["costs"], "default MPPI": a["mppi_default"]["costs"]}
        marks = {
            f"paper's mean {PAPER[f'{robot}_mppi_mean']}": PAPER[f"{robot}_mppi_mean"],
            f"iLQR J* {a['ilqr']['cost']:.2f}": a["ilqr"]["cost"],
        }
        files.append(
            plot_histograms(
                groups,
                marks,
                out / f"fig{f_mppi}_{robot}_mppi_costs.png",
                f"Figure {f_mppi}: {robot} MPPI cost over trials (authors' code setting)",
            )
        )
        env = make_env(robot, a["env_kwargs"])
        base = pendular_envs.unwrap(env)
        design, system = base.design, base.system
        poses = [
            ("initial pose", system.start, design),
            (f"iLQR final pose\nJ = {a['ilqr']['cost']:.2f}", a["ilqr"]["final_state"], design),
            (
                f"MPPI (paper's preset), typical\nJ = {a['mppi_paper']['typical_cost']:.2f}",
                a["mppi_paper"]["typical_final_state"],
                design,
            ),
            (
                f"MPPI (default), typical\nJ = {a['mppi_default']['typical_cost']:.2f}",
                a["mppi_default"]["typical_final_state"],
                design,
            ),
        ]
        files.append(
            plots.plot_poses(
                ROBOT_SPECS[robot],
                poses,
                system.target,
                out / f"fig{f_pose}_{robot}_poses.png",
                f"Figure {f_pose}: {robot}, initial and final poses (authors' code setting)",
            )
        )
        if gifs:
            files += _gifs(robot, a, out)
    return files


def _gifs(robot: str, entry: dict[str, Any], out: Path) -> list[Path]:
    try:
        from pendular_envs.rendering import record_episode
    except ImportError as exc:  # rendering is optional (pygame)
        print(f"skipping GIFs: {exc}", file=sys.stderr)
        return []
    files: list[Path] = []
    for name, controls in (
        ("ilqr", entry["ilqr"]["controls"]),
        ("mppi_paper", entry["mppi_paper"]["typical_controls"]),
        ("mppi_default", entry["mppi_default"]["typical_controls"]),
    ):
        kwargs = entry["env_kwargs"] if name == "ilqr" else entry["mppi_env_kwargs"]
        try:
            rec = record_episode(make_env(robot, kwargs), np.asarray(controls), out / f"{robot}_{name}.gif")
        except ImportError as exc:
            print(f"skipping GIFs: {exc}", file=sys.stderr)
            return files
        files.append(rec.path)
    return files
