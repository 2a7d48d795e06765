"""A local sweep driver killed with SIGKILL: its pool's workers exit, and an immediate --resume
is clean (no spurious failure) and ends with the uninterrupted sweep's results, bit for bit."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from pendular.train.cli import main
from pendular.train.sweep import parse_sweep, read_records, sweep

SPEC = {
    "base": {"env": "pendulum", "env_kwargs": {"horizon": 49}, "iterations": 12},
    "grid": {"lr": [0.01, 0.02, 0.03, 0.04, 0.05, 0.06]},
}


def _dead(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return True
    return state in ("Z", "X")  # a zombie has exited (its parent has not reaped it yet)


def _running_workers(out: Path) -> set[int]:
    """Pids of the processes that hold a job's run directory (the lock file names them)."""
    pids = set()
    for lock in out.glob("jobs/*/.lock"):
        try:
            text = lock.read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            pids.add(int(text))
    return pids


def test_killed_local_driver_takes_its_workers_along_and_resumes_cleanly(tmp_path):
    full = sweep(parse_sweep(SPEC), tmp_path / "full", workers=2)
    assert not full.failed
    sweep_file = tmp_path / "s.yaml"  # JSON is YAML
    sweep_file.write_text(json.dumps(SPEC))
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    cmd = [sys.executable, "-m", "pendular", "sweep", str(sweep_file), "--out", str(out), "--workers", "2", "--quiet"]
    driver = subprocess.Popen(cmd, env=env, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    workers: set[int] = set()
    while time.time() < deadline and not workers:
        workers = _running_workers(out)
        time.sleep(0.01)
    assert workers, "no job started"
    driver.send_signal(signal.SIGKILL)
    driver.wait()
    done_at_kill = len(read_records(out))
    assert done_at_kill < len(full.jobs), "the kill must land mid-sweep"
    deadline = time.time() + 10
    while time.time() < deadline and not all(_dead(p) for p in workers):
        time.sleep(0.05)
    assert all(_dead(p) for p in workers), "the workers outlived their driver"
    # no job was finished after the kill by an orphaned worker
    assert len(read_records(out)) == done_at_kill
    # an immediate resume: no spurious failure, the uninterrupted results
    assert main(["sweep", "--resume", str(out), "--workers", "2", "--quiet"]) == 0
    records = read_records(out)
    assert all(r["status"] == "ok" for r in records.values())
    assert {j: records[j]["final_cost"] for j in records} == {j.id: full.records[j.id]["final_cost"] for j in full.jobs}
    for job in full.jobs:
        a = json.loads((out / "jobs" / job.id / "result.json").read_text())
        b = json.loads((tmp_path / "full" / "jobs" / job.id / "result.json").read_text())
        for r in (a, b):
            r.pop("wall_time")
        assert a == b
