"""One sweep job in a worker process: run it into its run directory and return its record.

The worker side of both back ends (:mod:`train.sweep_backends`): the pool's initializer
(:func:`_worker_init`: one torch thread, the runners imported once, the sweep's robot files
imported, a watch on the driver), :func:`run_job` for co-design, control and RL jobs, and the
bodies of the Ray tasks (:func:`_ray_job` in a node-local directory, :func:`_ray_job_shared` in
the shared sweep directory). A job's own exception is recorded, never raised.
"""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: the file in a job's run directory that says the job finished
RESULT_FILE = {"codesign": "result.json", "control": "result.json", "rl": "evaluation.json"}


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


def _resumable(kind: str, run_dir: Path) -> bool:
    """Whether an interrupted job's run directory holds a point to continue from."""
    from .rl import RESUME_FILE

    return (run_dir / (RESUME_FILE if kind == "rl" else "config.json")).is_file()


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


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()
