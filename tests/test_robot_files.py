"""Robot files given as ``--robot-file x.urdf``, recorded (path, SHA-256) and imported again:
``pendular codesign --resume`` without ``--robot-file`` continues to the uninterrupted run's
result, a sweep's workers run jobs on the imported robot, and a file changed since it was
recorded is refused in one line naming the file and both digests, with nothing written."""

from __future__ import annotations

import contextlib
import hashlib
import json
import re
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import pytest
from interrupt import solve_interrupted_at
from pendular.train.cli import main
from pendular.train.codesign import CoDesign

import pendular_envs
from pendular_envs.model_files import ModelFileError, parse_urdf
from pendular_envs.robot_files import RobotFile, import_robot_file, read_robot_file

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "robots" / "three_link_arm.urdf"
NAME, ENV_ID = "arm", "pendular/Arm-v0"
CODESIGN = ["--env", ENV_ID, "--method", "paper", "--iterations", "3", "--quiet", "--no-plots"]


def forget_robot() -> None:
    """Undo what importing ``arm.urdf`` registered in this process (a new process knows nothing)."""
    pendular_envs.ROBOTS.pop(NAME, None)
    pendular_envs.ENV_IDS.pop(NAME, None)
    gym.registry.pop(ENV_ID, None)


@contextlib.contextmanager
def fresh_registry() -> Iterator[None]:
    forget_robot()
    try:
        yield
    finally:
        forget_robot()


@pytest.fixture
def urdf(tmp_path: Path) -> Iterator[Path]:
    path = tmp_path / "robots" / "arm.urdf"
    path.parent.mkdir()
    path.write_bytes(EXAMPLE.read_bytes())
    with fresh_registry():
        yield path


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def interrupted_codesign(monkeypatch: pytest.MonkeyPatch, argv: list[str], iteration: int) -> None:
    """``main(argv)`` stopped by Ctrl-C in the control solve of ``iteration`` (exit status 130)."""
    with solve_interrupted_at(monkeypatch, iteration):
        assert main(argv) == 130


def test_the_run_records_the_file_and_resumes_without_robot_file(tmp_path, urdf, monkeypatch):
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    assert main(["codesign", "--robot-file", str(urdf), *CODESIGN, "--out", str(whole)]) == 0
    forget_robot()
    interrupted_codesign(monkeypatch, ["codesign", "--robot-file", str(urdf), *CODESIGN, "--out", str(parts)], 2)
    saved = json.loads((parts / "config.json").read_text())
    digest = hashlib.sha256(urdf.read_bytes()).hexdigest()
    assert saved["system"]["robot_file"] == {"path": str(urdf.absolute()), "sha256": digest}
    assert len((parts / "history.jsonl").read_text().splitlines()) == 2  # iterations 0 and 1 saved
    forget_robot()  # as a new process: nothing registered, and no --robot-file
    assert main(["codesign", "--resume", str(parts), "--quiet", "--no-plots"]) == 0
    a, b = (json.loads((run / "result.json").read_text()) for run in (whole, parts))
    assert b["final_cost"] == a["final_cost"] and b["final_design"] == a["final_design"]
    assert b["initial_cost"] == a["initial_cost"] and b["final_cost"] < b["initial_cost"]
    history = [json.loads(line)["cost"] for line in (parts / "history.jsonl").read_text().splitlines()]
    assert history == [json.loads(line)["cost"] for line in (whole / "history.jsonl").read_text().splitlines()]


def test_a_changed_robot_file_is_refused_and_nothing_is_written(tmp_path, urdf, monkeypatch, capsys):
    run = tmp_path / "run"
    interrupted_codesign(monkeypatch, ["codesign", "--robot-file", str(urdf), *CODESIGN, "--out", str(run)], 1)
    recorded = hashlib.sha256(urdf.read_bytes()).hexdigest()
    urdf.write_text(urdf.read_text().replace('value="0.8"', 'value="0.9"', 1))  # a heavier forearm
    changed = hashlib.sha256(urdf.read_bytes()).hexdigest()
    assert changed != recorded
    before = snapshot(run)
    forget_robot()
    capsys.readouterr()
    assert main(["codesign", "--resume", str(run), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pendular codesign: error: robot file")
    assert str(urdf.absolute()) in err[0] and recorded in err[0] and changed in err[0]
    assert snapshot(run) == before and NAME not in pendular_envs.ROBOTS  # nothing written, nothing imported
    # the same robot name from other content is refused too (given again with --robot-file, edited)
    assert main(["codesign", "--robot-file", str(urdf), "--resume", str(run), "--quiet"]) == 2
    assert recorded in capsys.readouterr().err and snapshot(run) == before


def test_records_are_checked_when_read_back(urdf):
    env_id = import_robot_file(urdf)
    assert env_id == ENV_ID and pendular_envs.robot_of(ENV_ID).source == RobotFile(
        str(urdf.absolute()), hashlib.sha256(urdf.read_bytes()).hexdigest()
    )
    assert import_robot_file(urdf, pendular_envs.robot_of(ENV_ID).source.sha256) == ENV_ID  # the same: kept
    for bad in ({"path": "arm.urdf", "sha256": "0" * 64}, {"path": str(urdf), "sha256": "x"}, ["a"]):
        with pytest.raises(ValueError, match=r"run/config.json: robot_file must be \{'path': an absolute path"):
            RobotFile.from_dict(bad, "run/config.json")
    with pytest.raises(ValueError, match=r"robot file .*arm.urdf' changed since it was recorded: its SHA-256 is"):
        import_robot_file(urdf, expected="0" * 64)


def _sweep_file(tmp_path: Path) -> Path:
    path = tmp_path / "arm.yaml"
    path.write_text(
        f"kind: codesign\nbase: {{env: {ENV_ID}, method: paper, iterations: 2}}\ngrid: {{lr: [0.01, 0.03]}}\n"
    )
    return path


def test_sweep_workers_run_jobs_on_an_imported_robot_also_on_resume(tmp_path, urdf, capsys):
    from pendular.train.codesign import CodesignConfig

    out = tmp_path / "sweep"
    argv = ["sweep", str(_sweep_file(tmp_path)), "--out", str(out), "--workers", "2", "--quiet", "--json"]
    assert main([*argv[:1], "--robot-file", str(urdf), *argv[1:]]) == 0
    records = json.loads(capsys.readouterr().out)["jobs"]
    assert [r["status"] for r in records] == ["ok", "ok"], [r["error"] for r in records]
    assert len({r["pid"] for r in records}) >= 1 and all(r["pid"] != __import__("os").getpid() for r in records)
    saved = json.loads((out / "sweep.json").read_text())
    assert saved["robot_files"] == [pendular_envs.robot_of(ENV_ID).source.to_dict()]
    # each worker's result is the run of its config here, in this process
    configs = {j["id"]: j["config"] for j in saved["jobs"]}
    direct = {r["id"]: CoDesign(CodesignConfig.from_dict(configs[r["id"]])).run(progress=False) for r in records}
    assert all(r["final_cost"] == direct[r["id"]].final_cost for r in records)
    # resumed in a process that knows no robot, without --robot-file: the lost job runs again on a worker
    first = records[0]["id"]
    (out / "jobs" / first / "result.json").unlink()
    forget_robot()
    assert main(["sweep", "--resume", str(out), "--quiet", "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["ran"] == [first] and again["jobs"][0]["final_cost"] == direct[first].final_cost
    # and a robot file changed since: refused before anything is written
    urdf.write_text(urdf.read_text().replace('value="0.8"', 'value="0.9"', 1))
    (out / "jobs" / first / "result.json").unlink()
    before = snapshot(out)
    forget_robot()
    assert main(["sweep", "--resume", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "changed since it was recorded" in err[0] and saved["robot_files"][0]["sha256"] in err[0]
    assert snapshot(out) == before


def test_a_robot_file_that_cannot_be_read_is_one_line_naming_it(tmp_path):
    missing = tmp_path / "gone.urdf"
    message = f"cannot read robot file {str(missing)!r}: No such file or directory"
    with pytest.raises(ModelFileError, match=f"^{re.escape(message)}$"):
        read_robot_file(missing)  # what --robot-file and the records' re-import read through
    with pytest.raises(ModelFileError, match=f"^{re.escape(message)}$"):
        parse_urdf(missing)  # robot_from_urdf's reading
