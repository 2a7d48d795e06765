"""Several co-design runs in lockstep: their control solves merged into batched iLQR calls.

The points of a Pareto front (:mod:`train.pareto`) are co-design runs of one robot that differ in
the control limit (the planner's box) and the motor's mass (a fixed design field); each run is a
sequence of batched control solves with its own logic in between (trust region, axis sweep,
races).  Here each run is a *task* whose planners are :class:`SharedPlanner` proxies: a task's
``plan()`` call is queued and the task paused; when every unfinished task has queued one, the
queue is solved as one ``ILQR.plan`` call per group of compatible requests (same system, the
same settings but the box, the same kind of starts), the problems of all tasks side by side, each
with its own box (``plan(control_limits=(lo (B, nu), hi (B, nu)))``), and every task resumes with
its rows of the result.  A round is so one batched solve for the outer iterations of all runs.

Every row of a batched iLQR solve is the separate solve's, to the bit (its members are
independent; tests/test_ilqr_box_batch.py), and a task sees exactly the result its own planner
would have returned, so each run, and the front, is the separate runs' to the bit
(tests/test_pareto.py).

The tasks run in threads but one at a time, in a fixed order (task 0 until it queues a request
or ends, then task 1, ...; then the scheduler solves the round): no two run at once, so they
share no state in flight and the outcome does not depend on thread timing.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")


@dataclass
class Request:
    """One queued ``plan()`` call of a task."""

    planner: Any
    """The task's own planner (an :class:`pendular.agents.ILQR`)."""
    kwargs: dict[str, Any]
    """The call's keywords (``x0``, ``design``, ``init``, ``warm_start``; ``None`` left out)."""
    box: tuple[np.ndarray, np.ndarray] | None
    """The call's control box ``(lo (nu,), hi (nu,))`` (the planner's settings' where the call gives none)."""


@dataclass
class Round:
    """What one round of the scheduler solved: requests and the ``plan()`` calls they took."""

    requests: int
    calls: int
    cpu_seconds: float
    """The CPU time of the round's ``plan()`` calls (the scheduler's thread)."""


class Lockstep:
    """Run tasks in lockstep (module docstring); ``planner(inner)`` makes a task's proxy."""

    def __init__(self) -> None:
        # the baton: task i runs while it holds _go[i]; it hands back to the scheduler with _back
        # (one semaphore per thread: a hand-over wakes exactly the thread it names)
        self._go: list[threading.Semaphore] = []
        self._back = threading.Semaphore(0)
        self._requests: dict[int, Request] = {}
        self._results: dict[int, Any] = {}
        self._local = threading.local()
        #: one entry per round solved (the batching's bookkeeping, for reports and tests)
        self.rounds: list[Round] = []

    def planner(self, inner: Any) -> SharedPlanner:
        """A proxy of ``inner`` whose ``plan()`` calls join the round of the task calling it."""
        return SharedPlanner(self, inner)

    def run(self, tasks: Sequence[Callable[[], T]]) -> list[T]:
        """Run every task to its end (module docstring); their return values in order; the first
        task's exception (by index) is raised after all have ended."""
        outcomes: list[tuple[bool, Any]] = [(False, None)] * len(tasks)
        live = set(range(len(tasks)))
        self._go = [threading.Semaphore(0) for _ in tasks]

        def body(i: int) -> None:
            self._go[i].acquire()
            self._local.index = i
            try:
                outcomes[i] = (True, tasks[i]())
            except BaseException as exc:  # noqa: BLE001 - handed to the caller below
                outcomes[i] = (False, exc)
            live.discard(i)
            self._back.release()

        threads = [threading.Thread(target=body, args=(i,), daemon=True) for i in range(len(tasks))]
        for thread in threads:
            thread.start()
        while live:
            for i in sorted(live):  # each task until it queues a request or ends
                self._go[i].release()
                self._back.acquire()
            if self._requests:
                pending, self._requests = self._requests, {}
                self._results.update(self._solve(pending))
        for thread in threads:
            thread.join()
        for ok, value in outcomes:
            if not ok:
                raise value
        return [value for _, value in outcomes]

    def request(self, req: Request) -> Any:
        """Queue ``req`` for the calling task's round and wait for its result (or exception)."""
        i = getattr(self._local, "index", None)
        if i is None:  # not a task of a run: solved alone
            return req.planner.plan(**req.kwargs)
        self._requests[i] = req
        self._back.release()
        self._go[i].acquire()
        ok, value = self._results.pop(i)
        if not ok:
            raise value
        return value

    def _solve(self, pending: dict[int, Request]) -> dict[int, tuple[bool, Any]]:
        """Each group of compatible requests as one batched ``plan()`` call."""
        groups: dict[Any, list[int]] = {}
        for i, req in sorted(pending.items()):
            groups.setdefault(_group_key(req, i), []).append(i)
        out: dict[int, tuple[bool, Any]] = {}
        cpu = time.thread_time()
        for members in groups.values():
            try:
                if len(members) == 1:
                    req = pending[members[0]]
                    out[members[0]] = (True, req.planner.plan(**req.kwargs))
                else:
                    results = merged_plan([pending[i] for i in members])
                    out.update({i: (True, r) for i, r in zip(members, results)})
            except Exception as exc:  # noqa: BLE001 - each task of the group raises it
                out.update({i: (False, exc) for i in members})
        self.rounds.append(Round(requests=len(pending), calls=len(groups), cpu_seconds=time.thread_time() - cpu))
        return out


class SharedPlanner:
    """A task's planner whose ``plan()`` joins the lockstep round (other attributes: the planner's)."""

    def __init__(self, lockstep: Lockstep, inner: Any) -> None:
        self._lockstep = lockstep
        self.inner = inner

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def plan(self, x0: Any = None, design: Any = None, init: Any = None, warm_start: Any = None) -> Any:
        kwargs = {"x0": x0, "design": design, "init": init, "warm_start": warm_start}
        kwargs = {k: v for k, v in kwargs.items() if v is not None}
        return self._lockstep.request(Request(self.inner, kwargs, self.inner._limits()))


def _group_key(req: Request, index: int) -> Any:
    """Requests with one key are solved in one call: the same system and settings (the box
    aside), the same keywords given; a request without a box stays alone (its starts are clipped
    to its env's action space, which the key does not hold)."""
    if req.box is None:
        return ("alone", index)
    settings = dataclasses.replace(req.planner.settings, control_limits=None)
    return (req.planner.system, settings, tuple(sorted(req.kwargs)))


def _rows_of(req: Request) -> tuple[int, bool]:
    """The request's batch size and whether it is batched (``ILQR.plan``'s rule: any batched input)."""
    sizes = []
    x0 = req.kwargs.get("x0")
    if x0 is not None and np.ndim(x0) == 2:
        sizes.append(np.shape(x0)[0])
    for name in ("init", "warm_start"):
        v = req.kwargs.get(name)
        if v is not None and np.ndim(v) == 3:
            sizes.append(np.shape(v)[0])
    for value in _design_fields(req).values():
        if np.ndim(value) == 1:
            sizes.append(np.shape(value)[0])
    return (sizes[0], True) if sizes else (1, False)


def _design_fields(req: Request) -> dict[str, Any]:
    """The request's design as ``{field: float or (n,) array}`` (the planner's design where none)."""
    design = req.kwargs.get("design", req.planner._default_design())
    if isinstance(design, dict):
        return dict(design)
    return {name: getattr(design, name) for name in design.names()}


def merged_plan(requests: list[Request]) -> list[Any]:
    """One ``plan()`` call of the first request's planner for every problem of ``requests`` (one
    group of :func:`_group_key`), each with its box; the results split back, each as its own call's."""
    shapes = [_rows_of(r) for r in requests]
    sizes = [n for n, _ in shapes]
    nu = requests[0].planner.system.nu

    def stacked(name: str, per_row_ndim: int) -> np.ndarray | None:
        if name not in requests[0].kwargs:
            return None
        parts = []
        for r, n in zip(requests, sizes):
            v = np.asarray(r.kwargs[name], dtype=np.float64)
            parts.append(np.broadcast_to(v if v.ndim == per_row_ndim + 1 else v[None], (n, *v.shape[-per_row_ndim:])))
        return np.concatenate(parts)

    fields = [_design_fields(r) for r in requests]
    design = {
        name: np.concatenate(
            [np.broadcast_to(np.asarray(f[name], dtype=np.float64), (n,)) for f, n in zip(fields, sizes)]
        )
        for name in fields[0]
    }
    boxes = [r.box for r in requests]
    assert all(b is not None for b in boxes), "a request without a box is solved alone"
    lo = np.concatenate([np.broadcast_to(b[0], (n, nu)) for b, n in zip(boxes, sizes) if b is not None])
    hi = np.concatenate([np.broadcast_to(b[1], (n, nu)) for b, n in zip(boxes, sizes) if b is not None])
    kwargs: dict[str, Any] = {"design": design, "control_limits": (lo, hi)}
    for name, ndim in (("x0", 1), ("init", 2), ("warm_start", 2)):
        value = stacked(name, ndim)
        if value is not None:
            kwargs[name] = value
    res = requests[0].planner.plan(**kwargs)
    out, start = [], 0
    for req, n, (_, batched) in zip(requests, sizes, shapes):
        rows = result_rows(res, slice(start, start + n), batched)
        rows.info["settings"] = req.planner._settings_as_dict()  # its own planner's (its box setting)
        out.append(rows)
        start += n
    return out


def result_rows(res: Any, rows: slice, batched: bool) -> Any:
    """The :class:`pendular.agents.ilqr_solver.ILQRResult` of the problems ``rows`` of a batched
    ``res``, as a call with those problems alone returns it (``batched=False``: one unbatched
    problem).  Its cost history is as long as its own problems' longest (a problem's history
    holds its initial cost and one entry per iteration)."""
    pick: Callable[[Any], Any] = (lambda a: np.array(a[rows])) if batched else (lambda a: a[rows][0])
    iterations = np.asarray(res.iterations)[rows]
    n_hist = int(iterations.max()) + 1
    history = [np.asarray(h)[rows] for h in res.cost_history[:n_hist]]
    cost = np.asarray(res.cost)
    info = dict(res.info)
    starts = list(info["start"])[rows]
    info.update(
        start=starts if batched else starts[0],
        start_costs=pick(np.asarray(info["start_costs"])),
        regularization=pick(np.asarray(info["regularization"])),
        feedforward=pick(np.asarray(info["feedforward"])),
        settings=dict(info["settings"]),
    )
    return dataclasses.replace(
        res,
        states=pick(np.asarray(res.states)),
        controls=pick(np.asarray(res.controls)),
        cost=pick(cost) if batched else float(cost[rows][0]),
        cost_history=[h.copy() if batched else float(h[0]) for h in history],
        iterations=pick(np.asarray(res.iterations)) if batched else int(iterations[0]),
        converged=pick(np.asarray(res.converged)) if batched else bool(np.asarray(res.converged)[rows][0]),
        gains=None if res.gains is None else pick(np.asarray(res.gains)),
        info=info,
    )


__all__ = ["Lockstep", "Request", "Round", "SharedPlanner", "merged_plan", "result_rows"]
