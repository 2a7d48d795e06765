"""train_rl's user callbacks and the evaluation J / success in SB3's logger (CSV, TensorBoard)."""

from __future__ import annotations

import csv
import json

import pytest
from pendular.train.rl import RLConfig, train_rl
from stable_baselines3.common.callbacks import BaseCallback

TINY = {"learning_starts": 50, "batch_size": 32, "policy_kwargs": {"net_arch": [16, 16]}}


class CountSteps(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.steps = 0
        self.started = False

    def _on_training_start(self) -> None:
        self.started = True

    def _on_step(self) -> bool:
        self.steps += 1
        return True


def test_user_callbacks_run_and_the_evaluation_is_logged(tmp_path):
    counter = CountSteps()
    config = RLConfig(timesteps=64, hparams=TINY, eval_every=32)
    result = train_rl(config, tmp_path / "run", progress=False, callbacks=[counter])
    assert counter.started and counter.steps == 64
    # progress.csv has the periodic deterministic J of the curve, at the same steps
    with open(tmp_path / "run" / "logs" / "progress.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("eval/J")]
    assert [int(r["time/total_timesteps"]) for r in rows] == [c["step"] for c in result.curve] == [32, 64]
    assert [float(r["eval/J"]) for r in rows] == pytest.approx([c["J"] for c in result.curve], rel=1e-6)
    assert all(float(r["eval/success"]) in (0.0, 1.0) for r in rows)
    best = min(c["J"] for c in result.curve)
    assert float(rows[-1]["eval/best_J"]) == pytest.approx(best, rel=1e-6)
    # and in TensorBoard's event file (tensorboard is in the dev extra)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "run" / "logs"))
    events.Reload()
    scalars = events.Scalars("eval/J")
    assert [s.step for s in scalars] == [32, 64]
    assert [s.value for s in scalars] == pytest.approx([c["J"] for c in result.curve], rel=1e-6)


def test_codesign_iterations_in_tensorboard(tmp_path):
    from pendular.train.cli import main
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = tmp_path / "run"
    argv = ["codesign", "--iterations", "3", "--env-kwargs", '{"horizon": 20}', "--tensorboard", "--no-plots"]
    assert main([*argv, "--quiet", "--out", str(out)]) == 0
    history = [json.loads(line) for line in (out / "history.jsonl").read_text().splitlines()]
    events = EventAccumulator(str(out / "tensorboard"))
    events.Reload()
    j = events.Scalars("codesign/J")
    assert [s.step for s in j] == [0, 1, 2]
    assert [s.value for s in j] == pytest.approx([h["cost"] for h in history], rel=1e-6)
    m = events.Scalars("codesign/design/m")
    assert [s.value for s in m] == pytest.approx([h["design"]["m"] for h in history], rel=1e-6)
    g = events.Scalars("codesign/grad_norm")
    assert [s.value for s in g] == pytest.approx([h["projected_grad_norm"] for h in history], rel=1e-6)
