"""What a first ``plan()`` compiles (issue 22's compile-footprint target, ``bench/compile_footprint.py``).

Each check runs in a fresh interpreter with an empty private cache (a process keeps the libraries
it loaded, so only a new one shows what a first call builds).  The pendulum's first plan builds
one library (the fused solve, its source under ``ckernels.QUICK_SOURCE``: no -O0 build beside
it), a design variant none (the design is an input of the compiled code).  A cost-weight or
``dt`` variant still recompiles the whole library (the trace prints both as literals): that half
of the target is not met, and the strict xfail says so until it is.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.slow  # a fresh interpreter and a compile per check: 10-30 s each by the load

FOOTPRINT = """
import json, gymnasium as gym, pendular_envs
from pendular.agents import ILQR
from pendular_envs import ckernels

def libraries():
    ckernels.pending_builds()
    return {p.name: p.stat().st_size for p in ckernels.cached_libraries()}

ILQR(gym.make("pendular/Pendulum-v0")).plan()
counts = {"first": libraries()}
for label, kwargs in VARIANTS.items():
    before = libraries()
    ILQR(gym.make("pendular/Pendulum-v0", **kwargs)).plan()
    counts[label] = sorted(set(libraries()) - set(before))
print(json.dumps(counts))
"""


def _footprint(tmp_path, variants: dict) -> dict:
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    env = {**os.environ, "PENDULAR_CACHE_DIR": str(cache), "PENDULAR_KERNELS": "c", "OMP_NUM_THREADS": "1"}
    code = f"VARIANTS = {variants!r}\n" + textwrap.dedent(FOOTPRINT)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_first_plan_compiles_one_library_and_a_design_variant_none(tmp_path):
    counts = _footprint(tmp_path, {"design": {"m": 1.1}, "other design": {"m": 0.9, "l": 1.2}})
    (name, size), *more = counts["first"].items()
    assert more == [], counts["first"]
    assert name.startswith("pendulum_ilqr_fused") and 16_000 < size < 64_000, (name, size)
    assert counts["design"] == [] and counts["other design"] == []


@pytest.mark.xfail(strict=True, reason="dt and the cost weights are literals of the traced source (issue 22)")
def test_a_cost_or_dt_variant_does_not_recompile(tmp_path):
    counts = _footprint(tmp_path, {"cost": {"cost": {"control_weight": 0.5}}, "dt": {"dt": 0.02}})
    assert counts["cost"] == [] and counts["dt"] == []
