"""Sweeps: expansion, validation, local and Ray backends, resume after failures."""

from __future__ import annotations

import itertools
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from pendular.train.cli import main
from pendular.train.sweep import (
    create_sweep,
    expand,
    load_sweep,
    parse_sweep,
    pending,
    read_records,
    run_sweep,
    sweep,
)
from pendular.train.sweep_jobs import _ray_job_shared

# A tiny co-design whose results depend on the seed (MPPI's noise): 2 solves each.
MPPI = {"num_samples": 100, "mode": "open-loop", "iterations": 20}
TINY = {
    "name": "tiny",
    "base": {"env": "pendulum", "iterations": 2, "controller": "mppi", "controller_kwargs": MPPI},
    "grid": {"lr": [0.01, 0.1]},
    "seeds": [0, 1],
}


def _history_costs(run_dir: Path) -> list[float]:
    return [json.loads(line)["cost"] for line in (run_dir / "history.jsonl").read_text().splitlines()]


# ---- expansion ----------------------------------------------------------------------------------
def test_grid_expansion_is_the_cartesian_product_with_nested_keys_and_seeds():
    spec = parse_sweep(
        {
            "base": {"env": "pendulum", "iterations": 3, "env_kwargs": {"dt": 0.1}},
            "grid": {"lr": [0.01, 0.03], "env_kwargs.horizon": [20, 30, 40]},
            "repeats": 2,
        }
    )
    jobs = expand(spec)
    expected = list(itertools.product([0.01, 0.03], [20, 30, 40], [0, 1]))
    assert [(j.config["lr"], j.config["env_kwargs"]["horizon"], j.config["seed"]) for j in jobs] == expected
    assert all(j.config["env_kwargs"]["dt"] == 0.1 and j.config["iterations"] == 3 for j in jobs)
    assert spec.base["env_kwargs"] == {"dt": 0.1}  # the base is not mutated by expansion
    assert jobs[0].params == {"lr": 0.01, "env_kwargs.horizon": 20, "seed": 0}
    ids = [j.id for j in jobs]
    assert len(set(ids)) == len(ids)
    assert ids == [j.id for j in expand(spec)]  # stable
    assert ids[0].startswith("lr=0.01_horizon=20_seed=0-")
    # the id is derived from the whole config: a different base gives different ids
    other = parse_sweep({**spec.to_dict(), "base": {"env": "pendulum", "iterations": 4}})
    assert not set(ids) & {j.id for j in expand(other)}


def test_random_samples_are_seeded_and_within_their_ranges():
    data = {
        "base": {"env": "pendulum", "iterations": 2},
        "grid": {"gradient": ["envelope", "closed-loop"]},
        "random": {
            "samples": 5,
            "seed": 3,
            "params": {"lr": {"loguniform": [1e-3, 1e-1]}, "env_kwargs.horizon": {"choice": [20, 30]}},
        },
    }
    jobs = expand(parse_sweep(data))
    assert len(jobs) == 2 * 5
    lrs = [j.config["lr"] for j in jobs[:5]]
    assert [j.config["lr"] for j in jobs[5:]] == lrs  # the same samples under every grid point
    assert all(1e-3 <= v <= 1e-1 for v in lrs) and len(set(lrs)) == 5
    assert {j.config["env_kwargs"]["horizon"] for j in jobs} <= {20, 30}
    # independent oracle: numpy's generator with the same seed, parameters drawn in file order
    rng = np.random.default_rng(3)
    assert np.allclose(lrs, np.exp(rng.uniform(math.log(1e-3), math.log(1e-1), size=5)))
    assert [j.id for j in jobs] == [j.id for j in expand(parse_sweep(data))]
    data["random"]["seed"] = 4
    assert [j.config["lr"] for j in expand(parse_sweep(data))][:5] != lrs


def test_control_kind_solves_once_per_design():
    spec = parse_sweep({"kind": "control", "base": {"env": "pendulum"}, "grid": {"initial_design.m": [0.5, 1.0]}})
    jobs = expand(spec)
    assert [j.config["initial_design"] for j in jobs] == [{"m": 0.5}, {"m": 1.0}]
    assert all(j.config["iterations"] == 1 for j in jobs)
    with pytest.raises(ValueError, match="lr: a control sweep"):
        parse_sweep({"kind": "control", "grid": {"lr": [0.1]}})


# ---- malformed files ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"grdi": {"lr": [0.1]}}, r"unknown key\(s\) \['grdi'\]"),
        ({"kind": "tune"}, "kind must be one of"),
        ({"base": {"lrr": 0.1}}, "base.lrr: unknown codesign option"),
        ({"grid": {"lr": 0.1}}, "grid.lr must be a non-empty list"),
        ({"grid": {"learning_rate": [0.1]}}, "grid.learning_rate: unknown codesign option 'learning_rate'"),
        ({"grid": {"lr.x": [0.1]}}, "grid.lr.x: 'lr' is not a mapping"),
        ({"grid": {"lr": [0.01, -1.0]}}, r"job lr=-1-\w+ \(lr=-1\): lr must be a finite number > 0"),
        ({"grid": {"env_kwargs.horizon": [0]}}, "horizon must be a positive integer"),
        ({"grid": {"controller": ["ilqr", "lqr"]}}, "controller must be one of"),
        ({"grid": {"controller_kwargs.max_iter": [5]}}, "unknown ILQR setting"),
        ({"random": {"samples": 2, "params": {"lr": {"loguniform": [0, 1]}}}}, r"random.params.lr.loguniform"),
        ({"random": {"samples": 2, "params": {"lr": {"normal": [0, 1]}}}}, "random.params.lr must be one of"),
        ({"random": {"samples": 0, "params": {"lr": {"uniform": [0, 1]}}}}, "random.samples must be"),
        ({"seeds": [0, 1], "repeats": 2}, "seeds and repeats"),
        ({"grid": {"seed": [0, 1]}, "repeats": 2}, "seed is also swept"),
        ({"grid": {"lr": [0.1, 0.1]}}, "have the same config"),
    ],
)
def test_malformed_sweep_names_the_bad_key(data, message):
    with pytest.raises(ValueError, match=message):
        expand(parse_sweep({"base": {"env": "pendulum", "iterations": 2, **data.pop("base", {})}, **data}))


def test_sweep_files_yaml_toml_and_cli_errors(tmp_path, capsys):
    toml = tmp_path / "s.toml"
    toml.write_text('kind = "codesign"\n[base]\nenv = "pendulum"\niterations = 2\n[grid]\nlr = [0.01, 0.03]\n')
    spec = load_sweep(toml)
    assert spec.name == "s" and [j.config["lr"] for j in expand(spec)] == [0.01, 0.03]
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: {env: pendulum}\ngrid:\n  lr: [0.01]\n  optimiser: [Adam]\n")
    assert main(["sweep", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "grid.optimiser: unknown codesign option 'optimiser'" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()  # nothing written before validation passes
    assert main(["sweep", "--resume", str(tmp_path / "nowhere")]) == 2
    for path in Path(__file__).parents[1].glob("sweeps/*.yaml"):  # the shipped examples are valid
        assert expand(load_sweep(path))


# ---- backends -----------------------------------------------------------------------------------
def test_local_and_ray_backends_give_identical_results(tmp_path):
    ray = pytest.importorskip("ray", reason="Ray backend: pip install 'pendular-codesign[ray]'")
    spec = parse_sweep(TINY)
    local = sweep(spec, tmp_path / "local", backend="local", workers=2)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = sweep(spec, tmp_path / "ray", backend="ray")
    finally:
        ray.shutdown()
    assert len(local.ok) == len(remote.ok) == 4
    for job in local.jobs:
        a, b = local.records[job.id], remote.records[job.id]
        assert a["final_cost"] == b["final_cost"] and a["final_design"] == b["final_design"]
        assert b["backend"] == "ray"
        run_a, run_b = tmp_path / "local" / "jobs" / job.id, tmp_path / "ray" / "jobs" / job.id
        assert sorted(p.name for p in run_b.iterdir()) == sorted(p.name for p in run_a.iterdir())
        assert _history_costs(run_a) == _history_costs(run_b)
        assert json.loads((run_b / "result.json").read_text())["final_cost"] == b["final_cost"]
    finals = {tuple(j.params.values()): local.records[j.id]["final_cost"] for j in local.jobs}
    assert finals[(0.01, 0)] != finals[(0.01, 1)]  # the seed matters, so the equality above means something


def test_failing_job_is_recorded_and_resume_runs_only_missing_and_failed(tmp_path):
    # A valid config that fails at run time: a time step of 1.5e100 s overflows every rollout, so
    # no iteration has a finite cost. (It was an MPPI batch of 10^12 samples, which cannot be
    # allocated; num_samples is now bounded up front, MAX_SAMPLES, and refused at validation.)
    data = {
        "base": {"env": "pendulum", "iterations": 3, "controller": "mppi", "controller_kwargs": {"num_samples": 16}},
        "grid": {"env_kwargs.dt": [0.1, 1.5e100, 0.05]},
    }
    (tmp_path / "s.yaml").write_text(json.dumps(data))  # JSON is YAML
    out = tmp_path / "out"
    assert main(["sweep", str(tmp_path / "s.yaml"), "--out", str(out), "--workers", "2", "--quiet"]) == 1
    names = {0.1: "small", 1.5e100: "huge", 0.05: "medium"}
    jobs = {names[j.params["env_kwargs.dt"]]: j.id for j in expand(parse_sweep(data))}
    records = read_records(out)
    assert records[jobs["small"]]["status"] == records[jobs["medium"]]["status"] == "ok"
    assert records[jobs["huge"]]["status"] == "failed"
    assert "no finite cost" in records[jobs["huge"]]["error"].lower()
    summary = (out / "summary.csv").read_text()
    assert summary.count("\n") == 4 and ",failed," in summary
    assert (out / "summary.md").exists() and (out / "summary.png").exists()
    sgd_cost = records[jobs["medium"]]["final_cost"]

    # Simulate a kill during the SGD job: its record and result were never written,
    # its config and checkpoint were (the co-design store writes them as it goes).
    lines = (out / "jobs.jsonl").read_text().splitlines()
    keep = [line for line in lines if json.loads(line)["id"] != jobs["medium"]]
    (out / "jobs.jsonl").write_text("\n".join(keep) + "\n" + '{"id": "torn')  # and a torn last line
    (out / "jobs" / jobs["medium"] / "result.json").unlink()
    adam_result = out / "jobs" / jobs["small"] / "result.json"
    adam_mtime = os.stat(adam_result).st_mtime_ns

    result = run_sweep(out, workers=2, progress=False)
    assert sorted(result.ran) == sorted([jobs["huge"], jobs["medium"]])
    assert os.stat(adam_result).st_mtime_ns == adam_mtime  # the finished job was not touched
    records = read_records(out)
    assert records[jobs["medium"]]["status"] == "ok" and records[jobs["medium"]]["mode"] == "continue"
    assert records[jobs["medium"]]["final_cost"] == sgd_cost  # continued from its checkpoint, same result
    assert records[jobs["huge"]]["attempt"] == 2 and records[jobs["huge"]]["mode"] == "fresh"
    assert result.failed == [jobs["huge"]] and result.ok == [jobs["small"], jobs["medium"]]


def _forget(out: Path, job_id: str) -> None:
    """Simulate a job killed with its worker: no record, no result (its checkpoint stays)."""
    lines = (out / "jobs.jsonl").read_text().splitlines()
    (out / "jobs.jsonl").write_text("".join(line + "\n" for line in lines if json.loads(line)["id"] != job_id))
    (out / "jobs" / job_id / "result.json").unlink()


def test_jobs_lost_with_their_worker_continue_from_their_checkpoint(tmp_path):
    spec = parse_sweep(TINY)
    out = tmp_path / "out"
    first = sweep(spec, out, workers=2)
    a, b = first.jobs[0].id, first.jobs[1].id
    costs = {j: first.records[j]["final_cost"] for j in (a, b)}
    # a: killed with the sweep (no record); b: its worker process or Ray node died (a "lost" record)
    _forget(out, a)
    lost = {**first.records[b], "status": "failed", "error": "worker process died", "lost": True}
    (out / "jobs" / b / "result.json").unlink()
    with open(out / "jobs.jsonl", "a") as f:
        f.write(json.dumps(lost) + "\n")
    assert pending(out, first.jobs) == {a: "continue", b: "continue"}
    again = run_sweep(out, workers=2, progress=False)
    assert sorted(again.ran) == sorted([a, b])
    for j in (a, b):
        assert again.records[j]["mode"] == "continue" and again.records[j]["final_cost"] == costs[j]
    # a job's own failure is not a lost worker: it starts over
    own = {**again.records[a], "status": "failed", "error": "ValueError: bad", "lost": False}
    with open(out / "jobs.jsonl", "a") as f:
        f.write(json.dumps(own) + "\n")
    assert pending(out, first.jobs) == {a: "fresh"}


def test_shared_storage_task_runs_in_place_and_continues_a_retried_job(tmp_path):
    spec = parse_sweep(TINY)
    out = tmp_path / "out"
    done = sweep(spec, out, workers=1)
    job = done.jobs[0]
    run_dir = out / "jobs" / job.id
    (run_dir / "result.json").unlink()
    # Ray retries a task whose node died with mode "fresh" (the driver's): the task finds the
    # lost attempt's checkpoint in the shared directory and continues it
    record = _ray_job_shared(job.to_dict(), "fresh", False, str(run_dir))
    assert record["status"] == "ok" and record["mode"] == "continue"
    assert record["final_cost"] == done.records[job.id]["final_cost"] and (run_dir / "result.json").is_file()
    with pytest.raises(RuntimeError, match="every Ray node mounts"):
        _ray_job_shared(job.to_dict(), "fresh", False, str(tmp_path / "not-mounted" / "jobs" / job.id))


def test_storage_option_is_checked_before_anything_is_written(tmp_path, capsys):
    with pytest.raises(ValueError, match="storage must be one of"):
        sweep(parse_sweep(TINY), tmp_path / "a", backend="ray", storage="nfs")
    with pytest.raises(ValueError, match="use it with backend 'ray'"):
        sweep(parse_sweep(TINY), tmp_path / "b", storage="shared")
    (tmp_path / "s.yaml").write_text(json.dumps(TINY))
    assert main(["sweep", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "c"), "--storage", "shared"]) == 2
    assert "use it with backend 'ray'" in capsys.readouterr().err
    assert not any((tmp_path / d).exists() for d in "abc")


def test_ray_shared_storage_gives_the_local_results_and_resumes_in_place(tmp_path):
    ray = pytest.importorskip("ray", reason="Ray backend: pip install 'pendular-codesign[ray]'")
    spec = parse_sweep(TINY)
    local = sweep(spec, tmp_path / "local", workers=2)
    out = tmp_path / "shared"
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        shared = sweep(spec, out, backend="ray", storage="shared")
        assert len(shared.ok) == 4
        for job in local.jobs:
            assert shared.records[job.id]["final_cost"] == local.records[job.id]["final_cost"]
            assert _history_costs(out / "jobs" / job.id) == _history_costs(tmp_path / "local" / "jobs" / job.id)
        victim = shared.jobs[2].id
        _forget(out, victim)
        again = run_sweep(out, backend="ray", storage="shared", progress=False)
    finally:
        ray.shutdown()
    assert again.ran == [victim]
    rec = again.records[victim]
    assert rec["mode"] == "continue" and rec["backend"] == "ray"
    assert rec["final_cost"] == local.records[victim]["final_cost"]


def test_create_refuses_an_existing_directory(tmp_path):
    spec = parse_sweep({"base": {"env": "pendulum", "iterations": 2}})
    create_sweep(spec, tmp_path / "s")
    with pytest.raises(ValueError, match="--resume"):
        create_sweep(spec, tmp_path / "s")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x").write_text("")
    with pytest.raises(ValueError, match="not a sweep directory"):
        create_sweep(spec, tmp_path / "other", force=True)


def test_rl_kind_expands_nested_options_and_validates():
    spec = parse_sweep(
        {
            "kind": "rl",
            "base": {"env": "pendulum", "algo": "sac", "timesteps": 1000},
            "grid": {"hparams.learning_rate": [1e-3, 3e-4], "wrappers.reward_scale": [0.1]},
            "seeds": [0, 1],
        }
    )
    jobs = expand(spec)
    assert len(jobs) == 4
    assert jobs[1].config["hparams"] == {"learning_rate": 1e-3} and jobs[1].config["seed"] == 1
    assert jobs[0].config["wrappers"] == {"reward_scale": 0.1}
    with pytest.raises(ValueError, match="algo must be one of"):
        expand(parse_sweep({"kind": "rl", "grid": {"algo": ["sac", "dqn"]}}))
    with pytest.raises(ValueError, match="grid.controller: unknown rl option"):
        parse_sweep({"kind": "rl", "grid": {"controller": ["ilqr"]}})


def test_interrupted_rl_job_continues_from_its_resume_point(tmp_path):
    hp = {"learning_starts": 50, "batch_size": 32, "policy_kwargs": {"net_arch": [16, 16]}}
    base = {"env": "pendulum", "algo": "sac", "timesteps": 200, "hparams": hp, "checkpoints": 2}
    spec = parse_sweep({"kind": "rl", "base": base})
    out = tmp_path / "out"
    jobs = create_sweep(spec, out)
    run_dir = out / "jobs" / jobs[0].id
    assert pending(out, jobs) == {jobs[0].id: "fresh"}
    # a run killed before its first checkpoint has nothing to continue from
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_text("{}")
    assert pending(out, jobs) == {jobs[0].id: "fresh"}
    # one killed after a checkpoint continues from it: train it halfway, as a kill would leave it
    from pendular.train.rl import RLConfig, resume_rl, train_rl

    config = RLConfig(**{**jobs[0].config, "timesteps": 100})
    (run_dir / "config.json").unlink()
    train_rl(config, run_dir, progress=False)
    saved = json.loads((run_dir / "config.json").read_text())
    (run_dir / "config.json").write_text(json.dumps({**saved, "timesteps": 200}))
    (run_dir / "evaluation.json").unlink()
    assert pending(out, jobs) == {jobs[0].id: "continue"}
    result = run_sweep(out, workers=1, progress=False)
    rec = result.records[jobs[0].id]
    assert rec["status"] == "ok" and rec["mode"] == "continue"
    assert json.loads((run_dir / "evaluation.json").read_text())["steps"] == 200
    with pytest.raises(ValueError, match="is complete"):
        resume_rl(run_dir, progress=False)
