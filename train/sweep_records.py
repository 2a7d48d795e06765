"""What a sweep recorded: ``jobs.jsonl``, the jobs still to run, the outcome and the summary files.

``jobs.jsonl`` holds one record per finished attempt (appended and fsync'd by :class:`_Log`; a
line torn by a kill is skipped on reading); the latest record of a job decides whether it runs
again (:func:`pending`). ``summary.csv``, ``summary.md`` and ``summary.png`` tabulate and plot the
latest record of every job (:func:`write_summary`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .jsonio import strict_dumps
from .sweep_jobs import RESULT_FILE, _resumable
from .sweep_spec import Job, SweepSpec, _fmt_params, _fmt_value, _is_number


@dataclass
class SweepResult:
    """Outcome of :func:`run_sweep`: the latest record of every job, in job order."""

    out: Path
    jobs: list[Job]
    records: dict[str, dict[str, Any]]
    ran: list[str]
    backend: str
    wall_time: float
    summary: dict[str, Path] = field(default_factory=dict)

    @property
    def ok(self) -> list[str]:
        return [j.id for j in self.jobs if self.records.get(j.id, {}).get("status") == "ok"]

    @property
    def failed(self) -> list[str]:
        return [j.id for j in self.jobs if self.records.get(j.id, {}).get("status") == "failed"]

    @property
    def missing(self) -> list[str]:
        return [j.id for j in self.jobs if j.id not in self.records]


def read_records(out: str | Path) -> dict[str, dict[str, Any]]:
    """Latest record per job id from ``jobs.jsonl`` (a line torn by a kill is ignored)."""
    path = Path(out) / "jobs.jsonl"
    records: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return records
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except (json.JSONDecodeError, RecursionError):  # torn by a kill, or not ours
            continue
        if isinstance(rec, dict) and "id" in rec:
            records[rec["id"]] = rec
    return records


def pending(out: str | Path, jobs: list[Job]) -> dict[str, str]:
    """Jobs still to run, ``{id: mode}``: everything without an ``ok`` record and a result file."""
    out = Path(out)
    records = read_records(out)
    todo: dict[str, str] = {}
    for job in jobs:
        run_dir = out / "jobs" / job.id
        rec = records.get(job.id)
        if rec is not None and rec.get("status") == "ok" and (run_dir / RESULT_FILE[job.kind]).is_file():
            continue
        lost = rec is None or bool(rec.get("lost"))  # no record, or the worker or node died under it
        interrupted = lost and _resumable(job.kind, run_dir)
        todo[job.id] = "continue" if interrupted else "fresh"
    return todo


class _Log:
    """Appends each finished job's record to ``jobs.jsonl`` (flushed) and prints a line."""

    def __init__(self, path: Path, total: int, progress: bool, backend: str) -> None:
        self.path, self.total, self.progress, self.backend, self.done = path, total, progress, backend, 0
        self.attempts = {k: r.get("attempt", 1) for k, r in read_records(path.parent).items()}
        if path.exists() and path.stat().st_size > 0:
            with open(path, "rb+") as f:
                f.seek(-1, os.SEEK_END)
                if f.read(1) != b"\n":  # a line torn by a kill: end it, so the next record starts clean
                    f.write(b"\n")

    def add(self, record: dict[str, Any]) -> None:
        self.attempts[record["id"]] = self.attempts.get(record["id"], 0) + 1
        record = {**record, "backend": self.backend, "attempt": self.attempts[record["id"]]}
        with open(self.path, "a") as f:
            f.write(strict_dumps(record) + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.done += 1
        if self.progress:
            what = (
                f"J {record['final_cost']:.2f}"
                if record["status"] == "ok" and record["final_cost"] is not None
                else record["error"] or "no final cost"
            )
            label = _fmt_params(record["params"]) or record["id"]
            print(
                f"[{self.done}/{self.total}] {record['status']:6s} {label}: {what} ({record['wall_time']:.1f} s)",
                file=sys.stderr,
                flush=True,
            )


def summary_rows(jobs: list[Job], records: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per job (job order): swept values, status, J, final design, time, error."""
    rows = []
    for job in jobs:
        rec = records.get(job.id, {})
        row: dict[str, Any] = {"job": job.id, "status": rec.get("status", "missing")}
        row.update(job.params)
        row["initial_J"] = rec.get("initial_cost")
        row["final_J"] = rec.get("final_cost")
        for k, v in (rec.get("final_design") or {}).items():
            row[f"design.{k}"] = v
        row["wall_time_s"] = rec.get("wall_time")
        row["error"] = rec.get("error")
        rows.append(row)
    return rows


def write_summary(
    out: str | Path, spec: SweepSpec, jobs: list[Job], records: dict[str, dict[str, Any]]
) -> dict[str, Path]:
    """``summary.csv``, ``summary.md`` and ``summary.png`` (final J vs each swept option)."""
    out = Path(out)
    rows = summary_rows(jobs, records)
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _csv_value(row.get(k)) for k in columns})
    (out / "summary.csv").write_text(buf.getvalue())
    (out / "summary.md").write_text(_markdown(spec, rows))
    paths = {"csv": out / "summary.csv", "md": out / "summary.md"}
    plot = plot_summary(spec, rows, out / "summary.png")
    if plot is not None:
        paths["plot"] = plot
    return paths


def _csv_value(v: Any) -> Any:
    if isinstance(v, (dict, list)):
        return json.dumps(v, separators=(",", ":"))
    return "" if v is None else v


def _md_value(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(_csv_value(v)).replace("|", "\\|")


def _markdown(spec: SweepSpec, rows: list[dict[str, Any]]) -> str:
    ok = [r for r in rows if r["status"] == "ok" and r["final_J"] is not None]
    failed = [r for r in rows if r["status"] == "failed"]
    missing = [r for r in rows if r["status"] == "missing"]
    lines = [f"# Sweep {spec.name} ({spec.kind})", ""]
    if spec.description:
        lines += [spec.description, ""]
    lines.append(f"{len(rows)} jobs: {len(ok)} ok, {len(failed)} failed, {len(missing)} not run.")
    if ok:
        best = min(ok, key=lambda r: r["final_J"])
        lines.append(f"Best final J = {best['final_J']:.6g}: {_fmt_params({k: best[k] for k in spec.swept})}.")
    lines.append("")
    design_cols = sorted({k for r in rows for k in r if k.startswith("design.")})
    header = ["job", "status", *spec.swept, "initial J", "final J", "final design", "time [s]", "error"]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "---|" * len(header))
    for r in rows:
        design = ", ".join(f"{c[7:]}={r[c]:.4g}" for c in design_cols if r.get(c) is not None)
        cells = [r["job"], r["status"], *[r.get(k) for k in spec.swept]]
        cells += [r["initial_J"], r["final_J"], design, r["wall_time_s"], r["error"]]
        lines.append("| " + " | ".join(_md_value(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def plot_summary(spec: SweepSpec, rows: list[dict[str, Any]], path: Path) -> Path | None:
    """Final J of every finished job against each swept option (mean over the other options as a line)."""
    keys = [k for k in spec.swept if k != "seed"] or spec.swept
    ok = [r for r in rows if r["status"] == "ok" and r["final_J"] is not None and math.isfinite(r["final_J"])]
    if not keys or not ok:
        return None
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.2 * len(keys), 3.6), dpi=110, layout="constrained")
    axes = fig.subplots(1, len(keys), squeeze=False)[0]
    for ax, key in zip(axes, keys):
        values = [r.get(key) for r in ok]
        numeric = all(_is_number(v) for v in values)
        if numeric:
            xs = [float(v) for v in values if v is not None]  # all numbers (checked above)
            if min(xs) > 0 and max(xs) / min(xs) >= 20:
                ax.set_xscale("log")
        else:
            labels = list(dict.fromkeys(_fmt_value(v) for v in values))
            xs = [labels.index(_fmt_value(v)) for v in values]
            ax.set_xticks(range(len(labels)), labels, rotation=20 if len(labels) > 3 else 0)
        ys = [r["final_J"] for r in ok]
        ax.scatter(xs, ys, s=18, alpha=0.7, label="jobs")
        groups = sorted(set(xs))
        if len(groups) < len(xs):  # repeated values: mean over seeds and the other options
            means = [float(np.mean([y for x, y in zip(xs, ys) if x == g])) for g in groups]
            ax.plot(groups, means, color="C1", marker="_", label="mean")
            ax.legend(fontsize=8)
        ax.set_xlabel(key)
        ax.set_ylabel("final J*")
        ax.grid(alpha=0.3)
    fig.suptitle(f"sweep {spec.name}: final J* ({len(ok)} of {len(rows)} jobs)")
    fig.savefig(path)
    return path


def summary_text(result: SweepResult) -> str:
    """A few lines for the terminal: counts, best job, failures, files."""
    ok, failed, missing = result.ok, result.failed, result.missing
    lines = [
        f"{len(result.jobs)} jobs ({len(result.ran)} run now in {result.wall_time:.1f} s, {result.backend} backend): "
        f"{len(ok)} ok, {len(failed)} failed, {len(missing)} not run"
    ]
    finals = [(result.records[j]["final_cost"], j) for j in ok if result.records[j]["final_cost"] is not None]
    if finals:
        best_j, best_id = min(finals)
        lines.append(f"best final J {best_j:.4f}: {best_id}")
    lines += [f"failed {jid}: {result.records[jid]['error']}" for jid in failed]
    lines.append("summary: " + ", ".join(str(p) for p in result.summary.values()))
    return "\n".join(lines)
