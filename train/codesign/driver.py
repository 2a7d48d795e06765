"""The co-design loop, written once for every method: the run directory (lock, ``config.json``,
``history.jsonl``, checkpoints, resuming, ``result.json``), progress and TensorBoard around the
method's :class:`~train.codesign.step.Step` (the loop is drawn in :mod:`train.codesign.step`).

Objectives that bring their own run (``roa``, ``closed-loop``, ..., :mod:`train.objectives`)
are handed the run directory instead and keep no checkpoint.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import objectives
from .records import CodesignResult
from .store import Checkpoint, RunStore

if TYPE_CHECKING:
    from .problem import CoDesign


def run(
    cd: CoDesign,
    out: str | Path | None = None,
    *,
    resume: bool = False,
    progress: bool = True,
    tensorboard: str | Path | None = None,
) -> CodesignResult:
    """Run (or resume) ``cd``'s co-design; see :meth:`train.codesign.CoDesign.run`."""
    store = RunStore(Path(out)) if out is not None else None
    if store is not None and not resume:
        RunStore.prepare(store.path, force=False)  # never overwrite a run
    with store.locked() if store is not None else contextlib.nullcontext():
        # opened after the run directory is prepared: the log may live inside it
        writer = tensorboard_writer(tensorboard) if tensorboard is not None else None
        try:
            objective = objectives.get_objective(cd.config.objective)
            if objective.run is not None:
                if resume:
                    raise ValueError(f"objective {objective.name!r} runs keep no checkpoint: start the run again")
                settings = objectives.resolve(dataclasses.replace(cd.config), cd.base.robot)
                return objective.run(cd, store, settings, progress=progress)
            return _loop(cd, store, resume=resume, progress=progress, writer=writer)
        finally:
            if writer is not None:
                writer.close()


def checkpoint_to_resume(cd: CoDesign, store: RunStore | None) -> tuple[RunStore, Checkpoint | None]:
    """The run directory's checkpoint (``None`` before the first iteration), checked against the config."""
    if store is None:
        raise ValueError("resume needs a run directory")
    ckpt = store.load_checkpoint()
    if ckpt is not None:
        ckpt.check_config(cd.config, store.path)
        cd.check_checkpoint(ckpt, store.path)
    return store, ckpt


def _loop(cd: CoDesign, store: RunStore | None, *, resume: bool, progress: bool, writer: Any) -> CodesignResult:
    step = cd.step_cls(cd)
    wall0 = time.perf_counter()
    ckpt: Checkpoint | None = None
    history: list[dict[str, Any]] = []
    if resume:
        store, ckpt = checkpoint_to_resume(cd, store)
        history = store.restore_history(ckpt)
    elif store is not None:
        store.write_config(cd)
    if ckpt is not None and store is not None and step.keeps_search and ckpt.search is None:
        raise ValueError(f"{store.path}: the checkpoint is not one of a {cd.config.method!r} run")
    it = step.begin(ckpt, history)
    wall0 -= step.wall_before
    bar = _progress(step.total(), it, progress, cd.env_id)

    def save() -> None:
        state = step.checkpoint(it, history, time.perf_counter() - wall0)
        if store is not None and state is not None:
            store.save_checkpoint(state)

    while True:
        while not step.finished(it):
            lines = step.iterate(it)
            it += 1
            history.extend(lines)
            if store is not None:
                store.append_history(lines)
                save()
            if writer is not None:
                log_iteration(writer, lines)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(step.postfix(lines[0]))
        note = step.probe(it)
        if note is None:
            break
        if store is not None:
            save()
        if bar is not None:
            bar.total = step.total()
            bar.set_postfix_str(note)
            bar.refresh()
    if bar is not None:
        bar.close()
    result = step.result(history, time.perf_counter() - wall0)
    if store is not None:
        store.write_result(result)
    return result


def tensorboard_writer(logdir: str | Path) -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # torch's writer needs the tensorboard package
        raise ValueError('TensorBoard logging needs the tensorboard package: pip install -e ".[tensorboard]"') from None
    return SummaryWriter(str(logdir))


def log_iteration(writer: Any, lines: list[dict[str, Any]]) -> None:
    """One co-design iteration's J*, projected gradient norm and design, per start."""
    for line in lines:
        suffix = "" if line["start"] == 0 else f"/start{line['start']}"
        step = line["iteration"]
        if line["cost"] is not None:
            writer.add_scalar("codesign/J" + suffix, line["cost"], step)
        writer.add_scalar("codesign/grad_norm" + suffix, line["projected_grad_norm"], step)
        for name, value in line["design"].items():
            writer.add_scalar(f"codesign/design/{name}" + suffix, float(value), step)
    writer.flush()


def _progress(total: int, initial: int, enabled: bool, label: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=f"co-design {label}", unit="it", dynamic_ncols=True)
