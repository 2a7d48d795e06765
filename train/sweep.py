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
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import shutil
import socket
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .jsonio import strict_dumps, write_atomic
from .rundirs import LOCK, locked, prepare_dir
from .sweep_spec import (
    EXAMPLE_PREFIX,
    KINDS,
    MAX_JOBS,
    NESTED,
    Job,
    RandomParam,
    SweepSpec,
    _fmt_params,
    _fmt_value,
    _is_int,
    _is_number,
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

BACKENDS = ("local", "ray")
STORAGES = ("copy", "shared")
#: the most local worker processes (each imports torch and the runners: a co-design run starts
#: at 280 MB peak RSS, measured)
MAX_LOCAL_WORKERS = 256
#: the file in a job's run directory that says the job finished
RESULT_FILE = {"codesign": "result.json", "control": "result.json", "rl": "evaluation.json"}


# ---------------------------------------------------------------------------------------------
# Running one job (in a worker process)
# ---------------------------------------------------------------------------------------------
def run_job(job: dict[str, Any], run_dir: str, mode: str = "fresh", figures: bool = False) -> dict[str, Any]:
    """Run one job into ``run_dir`` and return its record; never raises for the job's own errors.

    ``mode``: ``fresh`` (the directory is new or empty) or ``continue`` (a co-design or
    RL run interrupted mid-run: resume from its checkpoint).
    """
    t0 = time.perf_counter()
    record: dict[str, Any] = {"id": job["id"], "params": job["params"], "status": "ok", "error": None}
    record.update(initial_cost=None, final_cost=None, final_design=None, stop_reason=None, run_time=None)
    out = Path(run_dir)
    try:
        if job["kind"] == "rl":
            record.update(_run_rl(job, out, mode))
        else:
            record.update(_run_codesign(job, out, mode, figures))
    except Exception as exc:  # a job's failure is data, the other jobs go on
        record["status"] = "failed"
        record["error"] = f"{type(exc).__name__}: {exc}"
        record["traceback"] = traceback.format_exc()[-3000:]
    record.update(
        wall_time=time.perf_counter() - t0,
        host=socket.gethostname(),
        pid=os.getpid(),
        mode=mode,
        finished_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    )
    return record


def _run_codesign(job: dict[str, Any], out: Path, mode: str, figures: bool) -> dict[str, Any]:
    from .codesign import CoDesign, CodesignConfig, RunStore, global_check, resume, write_figures

    if mode == "continue" and (out / "config.json").exists():
        cd, result = resume(out, progress=False)
    else:
        out.mkdir(parents=True, exist_ok=True)
        cd = CoDesign(CodesignConfig.from_dict(job["config"]))
        result = cd.run(out, progress=False)
    if result.final_cost is None:  # the run ended without a finite cost: a failed job, not an ok one
        raise RuntimeError(f"no finite cost: {result.stop_reason}")
    if cd.config.check_global:  # as `pendular codesign --check-global` does
        result.global_check = global_check(cd, result)
        RunStore(out).write_result(result)
    if figures:
        write_figures(cd, result, out, gif=False)
    return {
        "initial_cost": result.initial_cost,
        "final_cost": result.final_cost,
        "final_design": result.final_design,
        "stop_reason": result.stop_reason,
        "run_time": result.wall_time,
    }


def _run_rl(job: dict[str, Any], out: Path, mode: str) -> dict[str, Any]:
    from .rl import RLConfig, resume_rl, train_rl

    if mode == "continue" and _resumable("rl", out):
        result = resume_rl(out, progress=False, threads=1)
    else:
        result = train_rl(RLConfig(**job["config"]), out, progress=False, threads=1)
    design = result.design_search.design if result.design_search is not None else result.final.design
    return {
        "final_cost": float(result.final.J[0]),
        "final_design": dict(design),
        "stop_reason": "timesteps",
        "run_time": result.train_time,
    }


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


def _process_token(pid: int) -> str | None:
    """``pid``'s start time (Linux ``/proc``), so that a reused pid is not taken for the process."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _alive(pid: int, token: str | None) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        pass
    return token is None or _process_token(pid) == token


def _watch_driver(pid: int, token: str | None, every: float = 0.2) -> None:
    """Exit this worker as soon as the sweep driver ``pid`` is gone (killed with SIGKILL, say):
    the pool's workers are the forkserver's children, not the driver's, so nothing else would
    stop them, and they would go on running queued jobs into directories a resumed sweep
    is about to use. The job in progress keeps its checkpoint; ``--resume`` continues it."""
    import threading

    def watch() -> None:
        while _alive(pid, token):
            time.sleep(every)
        os._exit(70)

    threading.Thread(target=watch, name="pendular-driver-watch", daemon=True).start()


def _worker_init(driver: tuple[int, str | None] | None = None, robots: Sequence[tuple[str, str, bytes]] = ()) -> None:
    if driver is not None:
        _watch_driver(*driver)
    # Sweep workers are processes this module owns: one job per core, so torch's
    # intra-op threads would only oversubscribe the cores (and change nothing in
    # the results, which are computed with one thread on every backend).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    # Import the runners once per worker, so that a job's wall time is its own work.
    import pendular.agents  # noqa: F401

    from pendular_envs.robot_files import import_contents

    from . import codesign  # noqa: F401

    # the sweep's robot files (sweep.json), as the driver read and checked them: the workers know
    # the robots the driver imported (--robot-file), and never read the files themselves
    import_contents(robots)


def _ray_job(
    job: dict[str, Any],
    mode: str,
    figures: bool,
    partial: dict[str, bytes],
    robots: Sequence[tuple[str, str, bytes]] = (),
) -> dict[str, Any]:
    """Body of the Ray task: run in a node-local temporary directory, return record + files."""
    _worker_init(None, robots)
    with tempfile.TemporaryDirectory(prefix=f"pendular-{job['id'][:40]}-") as tmp:
        run_dir = Path(tmp) / "run"
        unpack_dir(partial, run_dir)
        record = run_job(job, str(run_dir), mode, figures)
        return {"record": record, "files": pack_dir(run_dir)}


def _ray_job_shared(
    job: dict[str, Any], mode: str, figures: bool, run_dir: str, robots: Sequence[tuple[str, str, bytes]] = ()
) -> dict[str, Any]:
    """Body of the Ray task with ``storage="shared"``: run in ``run_dir`` itself, return the record."""
    _worker_init(None, robots)
    path = Path(run_dir)
    if not path.parent.is_dir():
        raise RuntimeError(
            f"storage 'shared': {path.parent} does not exist on {socket.gethostname()}; the sweep directory "
            "must be on a filesystem that every Ray node mounts at the same path (or use storage 'copy')"
        )
    if mode == "fresh" and (path.exists() or path.is_symlink()):
        # the driver cleared it before submitting: this is Ray's retry of a task whose node was lost
        if _resumable(job["kind"], path):
            mode = "continue"
        else:
            _remove(path)
    return run_job(job, run_dir, mode, figures)


def pack_dir(path: Path) -> dict[str, bytes]:
    """Every file under ``path`` as ``{relative posix path: bytes}`` (empty if missing)."""
    if not path.is_dir():
        return {}
    return {p.relative_to(path).as_posix(): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def unpack_dir(files: dict[str, bytes], path: Path) -> None:
    path.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        target = path / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)


# ---------------------------------------------------------------------------------------------
# The sweep directory
# ---------------------------------------------------------------------------------------------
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


def check_run_options(backend: str, workers: int | None, address: str | None, storage: str) -> None:
    """The checks of :func:`run_sweep`'s options, for callers that create the sweep directory first."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if storage not in STORAGES:
        raise ValueError(f"storage must be one of {list(STORAGES)}, got {storage!r}")
    if storage != "copy" and backend != "ray":
        raise ValueError("storage says where Ray tasks write their run directories: use it with backend 'ray'")
    if workers is not None and (not _is_int(workers) or workers < 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if backend == "local" and workers is not None and workers > MAX_LOCAL_WORKERS:
        raise ValueError(
            f"workers must be at most {MAX_LOCAL_WORKERS} with backend 'local' (MAX_LOCAL_WORKERS: each is a "
            f"process that imports torch, about 300 MB), got {workers:,}"
        )
    if address is not None and backend != "ray":
        raise ValueError("address is a Ray cluster address: use it with backend 'ray'")
    if address is not None:
        check_ray_address(address)  # nothing listening: refused now, before anything is written


def _resumable(kind: str, run_dir: Path) -> bool:
    """Whether an interrupted job's run directory holds a point to continue from."""
    from .rl import RESUME_FILE

    return (run_dir / (RESUME_FILE if kind == "rl" else "config.json")).is_file()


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


@dataclass
class _Task:
    job: Job
    mode: str
    run_dir: Path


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


def _failed_record(task: _Task, error: str, lost: bool = True) -> dict[str, Any]:
    """The record of a job whose worker process or Ray task died (``lost``: resume continues it)."""
    return {
        "id": task.job.id,
        "params": task.job.params,
        "status": "failed",
        "error": error,
        "initial_cost": None,
        "final_cost": None,
        "final_design": None,
        "stop_reason": None,
        "run_time": None,
        "wall_time": 0.0,
        "mode": task.mode,
        "lost": lost,
    }


def _run_local(
    tasks: list[_Task],
    workers: int | None,
    figures: bool,
    on_done: Callable[[dict], None],
    robots: Sequence[tuple[str, str, bytes]] = (),
) -> None:
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    n = min(workers or _cpu_count(), len(tasks))
    driver = (os.getpid(), _process_token(os.getpid()))
    pool = ProcessPoolExecutor(
        max_workers=n, mp_context=_pool_context(), initializer=_worker_init, initargs=(driver, robots)
    )
    try:
        futures = {
            pool.submit(run_job, t.job.to_dict(), str(t.run_dir), t.mode, figures): t
            for t in tasks  # submitted in job order; the pool hands them out as workers free up
        }
        for fut in as_completed(futures):
            task = futures[fut]
            try:
                on_done(fut.result())
            except BrokenProcessPool as exc:
                # A worker died hard (killed, out of memory): the pool cannot say which job
                # did it, so every unfinished job is recorded as failed; --resume reruns them.
                on_done(_failed_record(task, f"worker process died: {exc}"))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _pool_context() -> Any:
    import multiprocessing as mp

    if "forkserver" not in mp.get_all_start_methods():  # Windows
        return mp.get_context("spawn")
    # Never fork the caller (it may hold threads, locks or a Ray connection); fork a
    # server that imported torch and the runners once instead, so that each worker
    # starts in milliseconds rather than re-importing everything (spawn).
    ctx = mp.get_context("forkserver")
    # (torch._dynamo: the first torch.optim optimizer imports it, 1-2 s per process.)
    ctx.set_forkserver_preload(["pendular.train.sweep", "pendular.train.codesign", "pendular.agents", "torch._dynamo"])
    return ctx


def _run_ray(
    tasks: list[_Task],
    workers: int | None,
    address: str | None,
    figures: bool,
    on_done: Callable[[dict], None],
    storage: str = "copy",
    robots: Sequence[tuple[str, str, bytes]] = (),
) -> None:
    try:
        import ray
    except ImportError:
        raise ValueError(
            "the ray backend needs Ray: pip install 'pendular-codesign[ray]' (or pip install 'ray[default]')"
        ) from None
    started = False
    if not ray.is_initialized():
        if address is None:
            ray.init(num_cpus=workers or _cpu_count(), include_dashboard=False, log_to_driver=False)
        else:
            _join_ray(ray, address)
        started = True
    try:
        # One CPU per job; a worker lost with its node is retried once, a job's own
        # exception is caught inside run_job and never retried.
        shared = storage == "shared"
        remote = ray.remote(num_cpus=1, max_retries=1)(_ray_job_shared if shared else _ray_job)
        limit = workers or len(tasks)  # default: let Ray's scheduler fill the cluster
        queue = list(tasks)
        running: dict[Any, _Task] = {}
        while queue or running:
            while queue and len(running) < limit:
                t = queue.pop(0)
                if shared:
                    where: Any = str(t.run_dir.resolve())
                else:
                    where = pack_dir(t.run_dir) if t.mode == "continue" else {}
                running[remote.remote(t.job.to_dict(), t.mode, figures, where, robots)] = t
            ready, _ = ray.wait(list(running), num_returns=1)
            task = running.pop(ready[0])
            try:
                reply = ray.get(ready[0])
            except Exception as exc:  # the task's process or node died (RayError and subclasses)
                # an exception of the task body itself (RayTaskError) is the job's failure;
                # anything else lost the worker or the node under the job
                lost = not isinstance(exc, ray.exceptions.RayTaskError)
                on_done(_failed_record(task, f"ray task failed: {type(exc).__name__}: {exc}", lost=lost))
                continue
            if shared:
                on_done(reply)
            else:
                _replace_dir(task.run_dir, reply["files"])
                on_done(reply["record"])
    finally:
        if started:
            ray.shutdown()


#: seconds that joining a Ray cluster (``--address``) may take: a TCP connection to the address
#: first, then ``ray.init`` itself (which otherwise retries for ever where something else listens)
RAY_CONNECT_TIMEOUT = 30.0


def check_ray_address(address: str, timeout: float = RAY_CONNECT_TIMEOUT) -> None:
    """``ValueError`` in one line unless a TCP connection to the Ray address ``HOST:PORT`` (or
    ``ray://HOST:PORT``) opens within ``timeout`` s: nothing listening is then refused at once
    (``ray.init`` would wait for it without end). ``auto`` and ``local`` are Ray's to resolve."""
    if address in ("auto", "local"):
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    host = host.strip("[]")  # an IPv6 literal
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"address must be auto, local, HOST:PORT or ray://HOST:PORT (port 1-65535), got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        reason = "timed out" if isinstance(exc, TimeoutError) else exc.strerror or str(exc)
        raise ValueError(
            f"cannot reach a Ray cluster at {address}: {reason} (TCP connection, {timeout:g} s); "
            "start one there with `ray start --head`, or leave out --address for a local Ray"
        ) from None


def _join_ray(ray: Any, address: str, timeout: float = RAY_CONNECT_TIMEOUT) -> None:
    """``ray.init(address=...)`` within ``timeout`` s (checked address first), else a one-line
    ``ValueError``. ``ray.init`` cannot be interrupted, so it runs in a daemon thread that is
    left behind when it does not return in time (the process can still exit)."""
    import threading

    check_ray_address(address, timeout)
    failure: list[BaseException] = []

    def join() -> None:
        try:
            ray.init(address=address, log_to_driver=False)
        except BaseException as exc:  # handed to the caller below
            failure.append(exc)

    thread = threading.Thread(target=join, name="pendular-ray-init", daemon=True)
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        raise ValueError(
            f"no Ray cluster answered at {address} within {timeout:g} s (something listens there, but "
            "ray.init did not connect): check the address (`ray status` on the head node)"
        )
    if failure:
        raise failure[0]


def _replace_dir(path: Path, files: dict[str, bytes]) -> None:
    """Write a job's returned run directory next to ``path``, then swap it in."""
    tmp = path.with_name(f".{path.name}.incoming")
    if tmp.exists():
        shutil.rmtree(tmp)
    unpack_dir(files, tmp)
    if path.exists():
        _remove(path)
    os.replace(tmp, path)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _write_json(path: Path, data: Any) -> None:
    write_atomic(path, strict_dumps(data, indent=2) + "\n")


# ---------------------------------------------------------------------------------------------
# Summary
# ---------------------------------------------------------------------------------------------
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
