"""Figures of a co-design run (paper Figures 6, 9-15; :func:`write_figures` writes a run's) and of
an RL run, drawn with matplotlib's OO API.

No pyplot and no backend selection: ``Figure.savefig`` works headless without
touching global matplotlib state.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pendular_envs import Robot
from pendular_envs.optional import missing_dependency

if TYPE_CHECKING:
    from .codesign import CoDesign, CodesignResult, Solve


def axis_label(name: str, units: Mapping[str, str] | None) -> str:
    """``name [unit]`` from the design's declared units (``name`` alone where none is known)."""
    unit = (units or {}).get(name)
    return f"{name} [{unit}]" if unit and unit != "-" else name


def design_units(design_cls: Any) -> dict[str, str]:
    """``{field: unit}`` of a design dataclass, from its field metadata."""
    return {n: design_cls.field_info(n)["units"] for n in design_cls.names()}


def integer_ticks(axis: Any) -> None:
    """Ticks at integers only (iterations, counts)."""
    from matplotlib.ticker import MaxNLocator

    axis.set_major_locator(MaxNLocator(integer=True))


def _figure(width: float = 6.0, height: float = 4.0) -> Any:
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise missing_dependency("matplotlib", "plotting") from exc

    return Figure(figsize=(width, height), dpi=110, layout="constrained")


def plot_cost(history: list[dict[str, Any]], path: Path, title: str) -> Path:
    """Cost J*(theta_i) against iteration, one line per start (paper Figures 10, 13)."""
    fig = _figure()
    ax = fig.subplots()
    for k in sorted({h["start"] for h in history}):
        rows = [h for h in history if h["start"] == k]
        ax.plot(
            [h["iteration"] for h in rows],
            [np.nan if h["cost"] is None else h["cost"] for h in rows],
            marker="o" if len(rows) < 60 else None,
            ms=3,
            label=f"start {k}" if k else "initial design",
        )
    ax.set_xlabel("co-design iteration")
    ax.set_ylabel("total cost J")
    integer_ticks(ax.xaxis)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if len({h["start"] for h in history}) > 1:
        ax.legend(fontsize=7)
    fig.savefig(path)
    return path


def plot_learning_curve(
    curve: list[dict[str, float]], path: Path, title: str, reference: tuple[str, float] | None = None
) -> Path:
    """An RL run's deterministic J at its periodic evaluations against env steps, with a
    reference line (``(label, J)``, e.g. the iLQR optimum of the same task)."""
    fig = _figure()
    ax = fig.subplots()
    steps = [c["step"] for c in curve]
    costs = [c["J"] for c in curve]
    ax.plot(steps, costs, marker="o" if len(curve) < 60 else None, ms=3, label="policy (deterministic)")
    if reference is not None:
        ax.axhline(reference[1], color="k", ls="--", lw=1, label=f"{reference[0]}: {reference[1]:.2f}")
    finite = [c for c in costs if np.isfinite(c)]
    if finite and min(finite) > 0 and max(finite) / min(finite) > 20:
        ax.set_yscale("log")
    ax.set_xlabel("env steps")
    ax.set_ylabel("total cost J (the task episode)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.savefig(path)
    return path


def plot_design(
    history: list[dict[str, Any]], path: Path, title: str, start: int = 0, units: Mapping[str, str] | None = None
) -> Path:
    """Each design parameter against iteration (paper Figures 11, 14); ``units``: ``{name: unit}``
    for the axis labels (see :func:`design_units`)."""
    rows = [h for h in history if h["start"] == start]
    names = list(rows[0]["design"])
    fig = _figure(6.0, 1.0 + 1.6 * len(names))
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    its = [h["iteration"] for h in rows]
    for ax, name in zip(axes, names):
        ax.plot(its, [h["design"][name] for h in rows], color="C1")
        ax.set_ylabel(axis_label(name, units))
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("co-design iteration")
    integer_ticks(axes[-1].xaxis)
    fig.savefig(path)
    return path


def draw_robot(ax: Any, robot: Robot, state: Sequence[float], design: Any, **style: Any) -> None:
    """Draw the robot's links, masses and pivots (its kinematics, as the env renders it) on a
    matplotlib axis."""
    from pendular_envs.rendering import pose

    p = pose(robot, state, design)
    lw = style.pop("lw", 3)
    for a, b in p.links:
        ax.plot([a[0], b[0]], [a[1], b[1]], "-", lw=lw, **style)
    for point, _ in p.masses:
        ax.plot([point[0]], [point[1]], "o", ms=6, color=style.get("color"), alpha=style.get("alpha", 1.0))
    for cart in p.carts:
        ax.plot([cart[0]], [cart[1]], "s", ms=12, color=style.get("color"), alpha=style.get("alpha", 1.0))
    for pivot in p.pivots:
        ax.plot([pivot[0]], [pivot[1]], "ks", ms=4)


@dataclass(frozen=True)
class PosePanel:
    """One panel of :func:`plot_poses`: a pose and what happened up to it."""

    #: the panel's title (e.g. "co-designed, final pose")
    label: str
    #: the robot's state (q, dq/dt)
    state: Sequence[float]
    #: the design the pose is drawn at (its fields are listed with their units)
    design: Any
    #: the time of the pose in the episode [s] (None: not shown)
    time: float | None = None
    #: the control applied last, which led to this pose, in the robot's units (None: none yet)
    control: Sequence[float] | None = None
    #: the cost J accumulated up to the pose (None: not shown)
    cost: float | None = None


#: longest caption line of a pose panel [characters] (its width at 8.5 pt)
CAPTION_WIDTH = 44


def _pose_caption(robot: Robot, panel: PosePanel) -> str:
    """Two lines under a pose: ``t, u, J so far`` and the design with its units."""
    units = design_units(type(panel.design))
    parts = []
    if panel.time is not None:
        parts.append(f"t = {panel.time:.2f} s")
    if panel.control is not None:
        # + 0.0: a control that rounds to zero reads +0.00, not -0.00
        values = (float(f"{float(v):.2f}") + 0.0 for v in panel.control)
        parts.append("u = " + ", ".join(f"{v:+.2f} {c.unit}" for v, c in zip(values, robot.controls)))
    if panel.cost is not None:
        parts.append(f"J = {panel.cost:.2f}")
    fields = [
        f"{n} = {float(getattr(panel.design, n)):.3g}" + (f" {units[n]}" if units[n] not in ("", "-") else "")
        for n in panel.design.names()
    ]
    # the design's fields on as few lines as fit CAPTION_WIDTH characters
    design: list[str] = []
    for f in fields:
        if design and len(design[-1]) + 2 + len(f) <= CAPTION_WIDTH:
            design[-1] += ", " + f
        else:
            design.append(f)
    return "\n".join((["   ".join(parts)] if parts else []) + design)


def _widen_for_titles(fig: Any, axes: Sequence[Any], rounds: int = 4) -> None:
    """Widen ``fig`` until no axes title runs past the figure's edges or into its neighbour's
    (a two-control robot's status line is wider than a square panel)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    renderer = FigureCanvasAgg(fig).get_renderer()  # this figure's own canvas: no global state
    for _ in range(rounds):
        fig.draw_without_rendering()
        boxes = [ax.title.get_window_extent(renderer) for ax in axes]
        width = fig.bbox.width
        overflow = max([0.0, -boxes[0].x0, boxes[-1].x1 - width] + [a.x1 - b.x0 for a, b in zip(boxes, boxes[1:])])
        if overflow <= 0:
            return
        w, h = fig.get_size_inches()
        # each of the n panels' gaps gets the overflow again, and a margin
        fig.set_size_inches(w + len(axes) * (overflow / fig.dpi + 0.1), h)


def plot_poses(
    robot: Robot,
    poses: Sequence[PosePanel | tuple[str, Sequence[float], Any]],
    target: Sequence[float],
    path: Path,
    title: str,
) -> Path:
    """Poses side by side, e.g. the start and the initial and co-designed designs' final poses
    (paper Figures 6, 9, 12, 15).

    ``poses``: :class:`PosePanel` (or ``(label, state, design)``); each panel shows the target pose
    faintly, and under its title the time, the last control and J so far (those given), then the
    design with its units.  The figure's height leaves room for the titles and captions, so that
    none overlaps or is cut off (``tests/test_outputs.py`` checks the text boxes).
    """
    from pendular_envs.rendering import reach

    panels = [p if isinstance(p, PosePanel) else PosePanel(*p) for p in poses]
    captions = [_pose_caption(robot, p) for p in panels]
    lines = max(p.label.count("\n") + c.count("\n") + 2 for p, c in zip(panels, captions))
    width = 3.3
    # a square axes a little narrower than the panel, plus the suptitle, the title lines and the x label
    height = 0.85 * width + 0.35 + 0.17 * lines + 0.35
    fig = _figure(width * len(panels), height)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    extent = max(reach(robot, p.design) for p in panels)
    for ax, panel, caption in zip(axes, panels, captions):
        draw_robot(ax, robot, target, panel.design, color="0.75", lw=2, alpha=0.6)
        draw_robot(ax, robot, panel.state, panel.design, color="C0")
        ax.set_xlim(-1.1 * extent, 1.1 * extent)
        ax.set_ylim(-1.1 * extent, 1.1 * extent)
        ax.set_aspect("equal")
        # the caption is part of the title, so that the layout makes room for it
        ax.set_title(panel.label + "\n" + caption, fontsize=8.5, linespacing=1.35)
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("z [m]", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=10)
    _widen_for_titles(fig, axes)
    fig.savefig(path)
    return path


def plot_design_rows(
    rows: Sequence[tuple[str, Robot, Sequence[float], Sequence[tuple[str, Any]]]],
    path: Path,
    title: str,
) -> Path:
    """Designs drawn to scale at a pose, one row per problem: ``(row title, robot, state,
    [(label, design), ...])``.  Every panel of a row has the same axes (the row's largest reach),
    so lengths compare within a row; rows of different robots have their own scale (each panel's
    axis ticks in m)."""
    from pendular_envs.rendering import pose, reach

    cols = max(len(r[3]) for r in rows)
    fig = _figure(3.2 * cols, 2.6 * len(rows))
    subs = fig.subfigures(len(rows), 1, squeeze=False)[:, 0]
    for sub, (row_title, robot, state, designs) in zip(subs, rows):
        sub.suptitle(row_title, fontsize=8.5, fontweight="bold")
        axes = sub.subplots(1, cols, squeeze=False)[0]
        extent = max(reach(robot, d) for _, d in designs)
        # the vertical range the drawn poses use (an upright pose leaves the lower half empty)
        ys = [pt[1] for _, d in designs for link in pose(robot, state, d).links for pt in link]
        low, high = min(min(ys), 0.0) - 0.15 * extent, max(max(ys), 0.0) + 0.15 * extent
        for j, ax in enumerate(axes):
            if j >= len(designs):
                ax.set_axis_off()
                continue
            label, design = designs[j]
            draw_robot(ax, robot, state, design, color="C0" if j == 0 else "C3")
            ax.set_xlim(-1.15 * extent, 1.15 * extent)
            ax.set_ylim(low, high)
            ax.set_aspect("equal")
            ax.set_title(label, fontsize=7.5)
            ax.set_xlabel("x [m]", fontsize=7)
            ax.set_ylabel("z [m]", fontsize=7)
            ax.tick_params(labelsize=6)
            ax.grid(alpha=0.25)
    fig.suptitle(title, fontsize=9)
    fig.savefig(path, bbox_inches="tight")
    return path


def plot_global(
    check: dict[str, Any],
    history: list[dict[str, Any]],
    free_names: Sequence[str],
    path: Path,
    units: Mapping[str, str] | None = None,
) -> Path:
    """J*(phi) on the grid, with the gradient method's path (1-D: curve; 2-D: contour); ``units``
    label the free parameters' axes."""
    grid = np.asarray(check["grid_free"])
    cost = np.asarray(check["grid_cost"], dtype=np.float64)
    rows = [h for h in history if h["start"] == 0 and h["cost"] is not None]
    fig = _figure()
    ax = fig.subplots()
    if grid.shape[1] == 1:
        ax.plot(grid[:, 0], cost, "-", color="0.4", label="J* on the grid (iLQR)")
        ax.plot([h["free"][0] for h in rows], [h["cost"] for h in rows], "o-", ms=3, color="C3", label="co-design path")
        ax.set_xlabel(axis_label(free_names[0], units))
        ax.set_ylabel("J* (total cost)")
        if grid[0, 0] > 0 and grid[-1, 0] / grid[0, 0] > 10:
            ax.set_xscale("log")
        finite = cost[np.isfinite(cost)]
        if finite.size and finite.min() > 0 and finite.max() / finite.min() > 20:
            ax.set_yscale("log")
    else:
        n = int(round(np.sqrt(len(cost))))
        cs = ax.contourf(grid[:, 0].reshape(n, n), grid[:, 1].reshape(n, n), cost.reshape(n, n), levels=30)
        fig.colorbar(cs, ax=ax, label="J*")
        ax.plot([h["free"][0] for h in rows], [h["free"][1] for h in rows], "o-", ms=3, color="C3")
        ax.set_xlabel(axis_label(free_names[0], units))
        ax.set_ylabel(axis_label(free_names[1], units))
    ax.axvline(check["best_grid_free"][0], color="C2", ls="--", lw=1, label="best grid point")
    ax.set_title(f"global check: gap {check['gap']:.3g} ({100 * check['relative_gap']:.2g}%)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.savefig(path)
    return path


# ---------------------------------------------------------------------------------------------
# A co-design run's figures
# ---------------------------------------------------------------------------------------------
def write_figures(cd: CoDesign, result: CodesignResult, out: str | Path, gif: bool = True) -> list[Path]:
    """Cost and design curves, initial/final poses, global check and a GIF of the final design."""
    from .codesign.environment import make_env

    out = Path(out)
    robot = cd.base.robot
    label = f"{robot.name}, {cd.config.controller}, {cd.config.constraint} constraint"
    units = design_units(robot.design_cls)
    paths = [
        plot_cost(result.history, out / "cost.png", f"co-design cost ({label})"),
        plot_design(result.history, out / "design.png", f"design ({label})", start=result.best_start, units=units),
    ]
    design_cls = robot.design_cls
    init_design = design_cls(**result.starts[0]["initial_design"])
    final_design = design_cls(**result.final_design)
    first = [h for h in result.history if h["start"] == 0 and h["iteration"] == 0][0]
    init = _plan(cd, first)
    end = cd.base.system.horizon * cd.base.dt
    poses = [
        PosePanel("start pose", cd.base.system.start, init_design, time=0.0, cost=0.0),
        PosePanel(
            "initial design, final pose",
            init.states[0][-1],
            init_design,
            end,
            init.controls[0][-1],
            result.initial_cost,
        ),
        PosePanel(
            "co-designed, final pose",
            result.final_states[-1],
            final_design,
            end,
            result.final_controls[-1],
            result.final_cost,
        ),
    ]
    paths.append(plot_poses(robot, poses, cd.base.system.target, out / "poses.png", label))
    if result.global_check is not None:
        paths.append(plot_global(result.global_check, result.history, cd.space.free_names, out / "global.png", units))
    if gif:
        try:
            from pendular_envs.rendering import save_gif

            env = make_env(cd.env_id, cd.config.env_kwargs, render_mode="rgb_array")
            env.reset(options={"design": result.final_design})
            frames = [np.asarray(env.render())]
            for u in result.final_controls:
                env.step(u)
                frames.append(np.asarray(env.render()))
            env.close()
            paths.append(save_gif(frames, out / "final.gif", fps=env.metadata["render_fps"]))
        except ImportError as exc:  # rendering is optional (pygame)
            print(f"skipping the GIF: {exc}", file=sys.stderr)
    return paths


def _plan(cd: CoDesign, first: dict[str, Any]) -> Solve:
    """The initial design's solution (recomputed from the saved first solve)."""
    return cd.solve(np.array([first["free"]]), None, 0)
