"""The sweep's back ends: a local process pool and Ray tasks, and the checks of their options.

Each back end runs a list of :class:`_Task` (a job, ``fresh`` or ``continue``, its run directory)
and hands every finished job's record to ``on_done`` as it arrives; a worker process or Ray task
that died is recorded by :func:`_failed_record`. Why a *forkserver* pool and plain Ray tasks (not
Ray Tune), and the two Ray storages: :mod:`train.sweep`'s docstring.
"""

from __future__ import annotations

import os
import shutil
import socket
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .sweep_jobs import _process_token, _ray_job, _ray_job_shared, _remove, _worker_init, pack_dir, run_job, unpack_dir
from .sweep_spec import Job, _is_int

BACKENDS = ("local", "ray")
STORAGES = ("copy", "shared")
#: the most local worker processes (each imports torch and the runners: a co-design run starts
#: at 280 MB peak RSS, measured)
MAX_LOCAL_WORKERS = 256


@dataclass
class _Task:
    job: Job
    mode: str
    run_dir: Path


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


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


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
