"""Sweeps: many co-design, control or RL runs from one file, on a process pool or a Ray cluster.

A sweep file (YAML or TOML) holds a ``base`` config, a ``grid`` (cartesian
product) and/or ``random`` samples, and seeds; :func:`expand` turns it into
jobs, each a complete config with a stable id derived from its contents.  Every
job is validated (``CoDesign(config)`` / ``RLConfig(...)``) before anything runs.

Layout of a sweep directory ``DIR``::

    DIR/sweep.json            the spec, the expanded jobs and the robot files they need (the source of
                              truth on resume; pendular_envs.robot_files: each file's path and SHA-256)
    DIR/jobs.jsonl            one record per finished attempt, appended as jobs finish
    DIR/jobs/<job-id>/        each job's run directory (the co-design format; RL: train_rl's)
    DIR/summary.csv|.md|.png  the table of the latest record of every job, and final J vs each swept parameter

Backends
--------
``local`` (default)
    a ``ProcessPoolExecutor`` with the *forkserver* context (*spawn* where there is
    none): workers are forked from a clean server process that imported torch and
    the runners once, never from the caller; one torch thread per worker.  As with
    any spawn/forkserver pool, a script calling :func:`sweep` needs the
    ``if __name__ == "__main__":`` guard.
``ray``
    each job is one plain Ray task (``@ray.remote(num_cpus=1)``), not a Ray Tune
    trial.  Why tasks: a job is a fixed, independent configuration, so there is no
    search algorithm to drive and no scheduler that would stop trials early (the
    co-design loop reports nothing Tune could act on); Tune would impose its own
    trial directories, experiment state and ``Tuner.restore`` resume next to the
    run-directory format, ``jobs.jsonl`` and resume-by-id that this module must
    keep anyway, and it would add ``ray[tune]``.  Tasks give what is needed: Ray
    packs one job per CPU across the cluster and ``ray.wait`` yields results as
    they finish.  Where the run directories live (``storage``):

    ``copy`` (default)
        the driver owns ``DIR``: a task runs its job in a temporary directory on
        whichever node it lands, and returns the run directory's files (a few kB)
        with its record; the driver writes them to ``DIR/jobs/<id>/``.  No shared
        filesystem is needed, and there is one writer of ``DIR``; but a job's
        checkpoints reach ``DIR`` only when it ends, so a job interrupted on the
        cluster (the driver stopped, say) starts over on resume.
    ``shared``
        ``DIR`` is on a filesystem that every node mounts at the same path (NFS,
        Lustre, ...): a task writes its run directory there directly, as a local
        worker does, so an interrupted job continues from its last checkpoint on
        resume, and a task that Ray retries after losing its node continues too.
        A node that cannot see ``DIR`` fails the job with a message that says so.

Failures: a job's exception is caught in the worker and recorded (status
``failed``, the error, the traceback's tail); the other jobs go on.  Resume runs
every job whose latest record is not ``ok`` (or whose run directory lost its
result): failed jobs start over, jobs that were interrupted mid-run (a co-design
``checkpoint.pt``, an RL run a resume point, but no record; or a record of a lost
worker process or Ray node) continue from their checkpoint.

Determinism: a job's result depends only on its config (seeds are config
fields) and one torch thread, so both backends give the same numbers.

Modules: this one is the driver (the sweep directory, its lock, resume) and the public face
(every name below imports from here); :mod:`train.sweep_spec` the sweep file and its jobs;
:mod:`train.sweep_jobs` one job in a worker; :mod:`train.sweep_backends` the process pool and
Ray; :mod:`train.sweep_records` ``jobs.jsonl``, the pending jobs and the summary files.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .jsonio import strict_dumps, write_atomic
from .rundirs import LOCK, locked, prepare_dir
from .sweep_backends import (
    BACKENDS,
    MAX_LOCAL_WORKERS,
    RAY_CONNECT_TIMEOUT,
    STORAGES,
    _run_local,
    _run_ray,
    _Task,
    check_ray_address,
    check_run_options,
)
from .sweep_jobs import RESULT_FILE, _remove, pack_dir, run_job, unpack_dir
from .sweep_records import (
    SweepResult,
    _Log,
    pending,
    plot_summary,
    read_records,
    summary_rows,
    summary_text,
    write_summary,
)
from .sweep_spec import (
    EXAMPLE_PREFIX,
    KINDS,
    MAX_JOBS,
    NESTED,
    Job,
    RandomParam,
    SweepSpec,
    example_sweeps,
    expand,
    job_id,
    load_sweep,
    parse_sweep,
    validate_job,
)

__all__ = [
    "BACKENDS",
    "EXAMPLE_PREFIX",
    "KINDS",
    "MAX_JOBS",
    "MAX_LOCAL_WORKERS",
    "NESTED",
    "RAY_CONNECT_TIMEOUT",
    "RESULT_FILE",
    "STORAGES",
    "Job",
    "RandomParam",
    "SweepResult",
    "SweepSpec",
    "check_ray_address",
    "check_run_options",
    "create_sweep",
    "example_sweeps",
    "expand",
    "job_id",
    "load_sweep",
    "new_sweep",
    "pack_dir",
    "parse_sweep",
    "pending",
    "plot_summary",
    "read_records",
    "read_sweep",
    "run_job",
    "run_sweep",
    "summary_rows",
    "summary_text",
    "sweep",
    "sweep_lock",
    "unpack_dir",
    "validate_job",
    "write_summary",
]


def create_sweep(spec: SweepSpec, out: str | Path, force: bool = False) -> list[Job]:
    """Expand and validate ``spec``, then write ``out/sweep.json`` (nothing runs yet)."""
    with new_sweep(spec, out, force) as jobs:
        return jobs


@contextlib.contextmanager
def new_sweep(spec: SweepSpec, out: str | Path, force: bool = False) -> Iterator[list[Job]]:
    """:func:`create_sweep` that keeps the directory's lock until the block ends, so that a driver
    which creates a sweep and runs it (``run_sweep(out, held=True)`` inside the block) is never
    joined by another between the two."""
    jobs = expand(spec)  # validates every job before anything is written

    def not_in_use(path: Path) -> None:  # --force never clears a sweep that a driver is running
        with sweep_lock(path):
            pass

    out = prepare_dir(out, "sweep", force, before_clear=not_in_use, resumable=True)
    from pendular_envs.robot_files import records_for

    from .codesign import package_versions

    data = {
        "spec": spec.to_dict(),
        "source": spec.source,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "versions": package_versions(),
        "jobs": [j.to_dict() for j in jobs],
        # the imported robot files (path, SHA-256) of the jobs' envs: the workers and --resume import them
        "robot_files": records_for(j.config.get("env") for j in jobs),
    }
    with sweep_lock(out):
        (out / "jobs").mkdir(parents=True, exist_ok=True)
        _write_json(out / "sweep.json", data)
        yield jobs


def sweep_lock(out: Path) -> contextlib.AbstractContextManager[None]:
    """The sweep directory's lock, held by the driver that creates it and by :func:`run_sweep`
    from reading ``sweep.json`` to the summary: a second driver on the same directory (a
    ``--resume`` while the first still runs) is refused in one line, so that no driver records
    another's finished jobs as failed or clears their run directories."""
    return locked(out, "sweep directory", "another pendular sweep driver is running in it: wait for it or stop it")


def read_sweep(out: str | Path) -> tuple[SweepSpec, list[Job]]:
    """The spec and jobs stored in ``out/sweep.json``."""
    path = Path(out) / "sweep.json"
    if not path.is_file():
        raise ValueError(f"{out} is not a sweep directory (no sweep.json)")
    try:
        data = json.loads(path.read_text())
        spec = parse_sweep(data["spec"], source=data.get("source", str(path)))
        jobs = [Job.from_dict(j) for j in data["jobs"]]
    except (json.JSONDecodeError, KeyError, TypeError, RecursionError) as exc:
        raise ValueError(f"{path} is malformed: {exc}") from None
    return spec, jobs


def run_sweep(
    out: str | Path,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    storage: str = "copy",
    *,
    held: bool = False,
) -> SweepResult:
    """Run every pending job of the sweep in ``out`` (all of them the first time), then summarize.

    ``storage`` (Ray only): ``"copy"`` or ``"shared"``, see the module docstring. The run holds
    the directory's lock (:func:`sweep_lock`) throughout; ``held``: the caller holds it already
    (inside :func:`new_sweep`)."""
    check_run_options(backend, workers, address, storage)
    out = Path(out)
    read_sweep(out)  # a directory that is not a sweep's is refused before the lock creates anything
    with contextlib.nullcontext() if held else sweep_lock(out):
        return _run_locked(out, backend, workers, address, progress, storage)


def _run_locked(
    out: Path, backend: str, workers: int | None, address: str | None, progress: bool, storage: str
) -> SweepResult:
    spec, jobs = read_sweep(out)
    # the robot files the jobs need (a resumed sweep's driver has not imported them), digests checked
    from pendular_envs.robot_files import import_records

    robots = import_records(
        json.loads((out / "sweep.json").read_text()).get("robot_files", []), str(out / "sweep.json")
    )
    for job in jobs:  # configs may have been written by another version: check before running
        try:
            validate_job(job)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{out / 'sweep.json'}: job {job.id}: {exc}") from None
    todo = pending(out, jobs)
    by_id = {j.id: j for j in jobs}
    tasks = []
    for jid, mode in todo.items():
        run_dir = out / "jobs" / jid
        # a worker of a killed driver may still be finishing (it exits within a fraction of
        # a second): wait for it to let go of the run directory before touching it
        _wait_unlocked(run_dir)
        if mode == "fresh" and (run_dir.exists() or run_dir.is_symlink()):
            _remove(run_dir)  # a failed or half-written attempt: start over
        tasks.append(_Task(by_id[jid], mode, run_dir))
    t0 = time.perf_counter()
    log = _Log(out / "jobs.jsonl", total=len(tasks), progress=progress, backend=backend)
    if tasks:
        if backend == "local":
            _run_local(tasks, workers, spec.figures, log.add, robots)
        else:
            _run_ray(tasks, workers, address, spec.figures, log.add, storage, robots)
    wall = time.perf_counter() - t0
    records = read_records(out)
    result = SweepResult(out, jobs, records, [t.job.id for t in tasks], backend, wall)
    result.summary = write_summary(out, spec, jobs, records)
    return result


def sweep(
    spec: SweepSpec | str | Path,
    out: str | Path,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    force: bool = False,
    progress: bool = False,
    storage: str = "copy",
) -> SweepResult:
    """Create the sweep directory ``out`` from a spec (or sweep file) and run every job."""
    check_run_options(backend, workers, address, storage)
    if not isinstance(spec, SweepSpec):
        spec = load_sweep(spec)
    with new_sweep(spec, out, force=force):
        return run_sweep(out, backend, workers, address, progress, storage, held=True)


def _wait_unlocked(run_dir: Path, timeout: float = 30.0) -> None:
    """Return once no process holds ``run_dir``'s lock (``ValueError`` after ``timeout`` s)."""
    deadline = time.monotonic() + timeout
    while run_dir.is_dir() and (run_dir / LOCK).exists():
        try:
            with locked(run_dir, "job directory", "is another sweep running in it?"):
                return
        except ValueError:
            if time.monotonic() > deadline:
                raise
        time.sleep(0.1)


def _write_json(path: Path, data: Any) -> None:
    write_atomic(path, strict_dumps(data, indent=2) + "\n")
