"""Model-file peers: MuJoCo (the exported MJCF) and pinocchio (the exported URDF) against the twin.

    .venv/bin/python -m pip install -c constraints.txt -e ".[bench]"    # mujoco, pin (pinocchio)
    .venv/bin/python bench/model_peers.py [--designs 5] [--states 20] [--out bench/model_peers.json]

For every registered robot, at ``--designs`` random designs (uniform in the design dataclass's
default bounds) and ``--states`` random states and controls each (angles and velocities uniform in
[-3, 3], controls in the action space), the accelerations of

- *MuJoCo*: ``mj_forward`` on ``pendular_envs.to_mjcf(env, design)`` (composite-rigid-body mass
  matrix, recursive Newton-Euler bias, its own LDL solve);
- *pinocchio*: ``aba`` (articulated-body algorithm) on the model that ``buildModelFromXML`` reads
  from ``pendular_envs.to_urdf(env, design)``, with the env's gravity, the joint torques ``B u - D q'``
  (pinocchio's ``aba`` leaves the URDF's damping out, so it is applied here);

are compared with ``env.twin.xdot`` (the package's hand-written manipulator equations): the largest
``|a - a_twin| / |a_twin|`` over all samples.  Also timed: one evaluation of each (median of the
samples; the twin at batch size 1, so this is mostly torch's per-call overhead, not its arithmetic).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def compare(env_id: str, designs: int, states: int, seed: int) -> dict[str, Any]:
    import gymnasium as gym
    import mujoco
    import pinocchio as pin
    import torch

    import pendular_envs

    env = pendular_envs.unwrap(gym.make(env_id))
    rng = np.random.default_rng(seed)
    bounds = env.robot.design_cls.default_bounds()
    errors: dict[str, float] = {"mujoco": 0.0, "pinocchio": 0.0}
    seconds: dict[str, list[float]] = {"twin": [], "mujoco": [], "pinocchio": []}
    for _ in range(designs):
        design = env.robot.design_cls(**{k: rng.uniform(*b) for k, b in bounds.items()})
        tree = pendular_envs.body_tree(env, design)
        mj_model = mujoco.MjModel.from_xml_string(pendular_envs.to_mjcf(env, design))
        mj_data = mujoco.MjData(mj_model)
        pin_model = pin.buildModelFromXML(pendular_envs.to_urdf(env, design))
        pin_model.gravity.linear = np.asarray(tree.gravity)
        pin_data = pin_model.createData()
        joint_names = [pin_model.names[i] for i in range(1, pin_model.njoints)]
        if joint_names != list(tree.joint_names):
            raise RuntimeError(f"pinocchio read joints {joint_names}, the tree has {tree.joint_names}")
        damping = np.array([b.joint.damping for b in tree.bodies])
        nq = len(tree.bodies)
        for _ in range(states):
            x = rng.uniform(-3.0, 3.0, env.robot.nx)
            u = rng.uniform(env.action_space.low, env.action_space.high)
            t0 = time.perf_counter()
            want = env.twin.xdot(torch.as_tensor(x), torch.as_tensor(u), design).numpy()[nq:]
            t1 = time.perf_counter()
            mj_data.qpos[:], mj_data.qvel[:], mj_data.ctrl[:] = x[:nq], x[nq:], u
            mujoco.mj_forward(mj_model, mj_data)
            t2 = time.perf_counter()
            q = np.concatenate(
                [[np.cos(x[i]), np.sin(x[i])] if pin_model.joints[i + 1].nq == 2 else [x[i]] for i in range(nq)]
            )
            tau = -damping * x[nq:]
            for k, name in enumerate(tree.actuated):
                tau[tree.joint_names.index(name)] += u[k]
            t3 = time.perf_counter()
            pin_acc = pin.aba(pin_model, pin_data, q, x[nq:], tau)
            t4 = time.perf_counter()
            norm = float(np.linalg.norm(want))
            errors["mujoco"] = max(errors["mujoco"], float(np.linalg.norm(mj_data.qacc - want)) / norm)
            errors["pinocchio"] = max(errors["pinocchio"], float(np.linalg.norm(pin_acc - want)) / norm)
            seconds["twin"].append(t1 - t0)
            seconds["mujoco"].append(t2 - t1)
            seconds["pinocchio"].append(t4 - t3)
    return {
        "samples": designs * states,
        "max_relative_error": errors,
        "median_us": {k: 1e6 * statistics.median(v) for k, v in seconds.items()},
    }


def versions() -> dict[str, str]:
    import mujoco
    import pinocchio
    import torch

    return {"mujoco": mujoco.__version__, "pinocchio": pinocchio.__version__, "torch": torch.__version__}


def table(results: dict[str, Any]) -> list[str]:
    lines = [
        "| robot | samples | MuJoCo max rel. error | pinocchio max rel. error | twin us | MuJoCo us | pinocchio us |",
        "|---|---|---|---|---|---|---|",
    ]
    for env_id, r in results["robots"].items():
        e, t = r["max_relative_error"], r["median_us"]
        lines.append(
            f"| {env_id} | {r['samples']} | {e['mujoco']:.1e} | {e['pinocchio']:.1e} | "
            f"{t['twin']:.0f} | {t['mujoco']:.1f} | {t['pinocchio']:.1f} |"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--designs", type=int, default=5, help="random designs per robot")
    parser.add_argument("--states", type=int, default=20, help="random states and controls per design")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("model_peers.json"))
    args = parser.parse_args()
    if args.designs < 1 or args.states < 1:
        parser.error(f"--designs and --states must be >= 1, got {args.designs} and {args.states}")
    try:
        import mujoco  # noqa: F401
        import pinocchio  # noqa: F401
    except ImportError:
        sys.exit('model_peers.py needs mujoco and pinocchio: .venv/bin/python -m pip install -e ".[bench]"')
    import torch

    import pendular_envs

    torch.set_num_threads(1)
    results: dict[str, Any] = {
        "command": " ".join(["bench/model_peers.py", *sys.argv[1:]]),
        "machine": f"{platform.processor() or platform.machine()}, Python {platform.python_version()}",
        "versions": versions(),
        "robots": {},
    }
    for i, env_id in enumerate(sorted(pendular_envs.ENV_IDS.values())):
        print(f"model_peers: {env_id} ...", file=sys.stderr, flush=True)
        results["robots"][env_id] = compare(env_id, args.designs, args.states, args.seed + i)
        args.out.write_text(json.dumps(results, indent=1) + "\n")  # saved as it goes
    print("\n".join(table(results)))
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
