"""Energy-pumping initial controls: swing-up guesses for any robot of this package.

A swing-up's cost landscape has one local minimum per swing strategy (how many swings, which
way round), and a multi-start iLQR finds the best one only from a start near it.  Zero
controls, an LQR stabilizer's and one random sequence (``FAST_STARTS``) missed the best known
cost on 35 of bench/ilqr_robustness.py's 192 problems; with the two pumping starts of this module
beside them (``ROBUST_STARTS``, the planner's default), 28 (on a fresh set, 14 and 7 of 96;
bench/RESULTS.md).  The module rolls out the classic
energy-pumping law

    u_j = L sat(gain (E* - E) / |E* - E_0|) sign(qdot_j)       (after a kick of +-L)

on the model: each actuated joint pushes along its own velocity while the mechanical energy
``E`` (:func:`pendular_envs.kinematics.energy` of the body tree, every ``ENERGY_STRIDE`` steps) is below the
target state's ``E*`` and brakes above it, so the swing grows to the target's energy level and
stays there.  (Tracking ``E`` by the controls' work instead is cheaper but wrong for the
paper's explicit-Euler pendulum, whose integrator adds energy every step.)  The energy is the
body tree's kinematics traced once like the step (:meth:`pendular_envs.kernels.Kernels.state_function`,
design-only terms hoisted; the same bits, 1.6 instead of 49 us per pendulum call on floats, 6.5
instead of 45 us for the acrobot).  The rollout runs in C (:func:`pump_c_source`: the traced
step and energy in one loop, every problem in one call) where compiled kernels are on, else on
Python floats or, for larger batches, NumPy arrays with the traced kernels: the same bits on
every path.  A robot whose energy cannot be traced keeps the generic kinematics.
The initial kick's sign picks the
direction of the first swing; both signs are separate starts.  Where the push is far above the
robot's gravity torque (a light, short pendulum against 50 N m) the kick alone overshoots the
target energy and the law does not settle; the start is still a swing for the iLQR to refine.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from pendular_envs import kinematics
from pendular_envs.kernels import FunctionCode, StateFunction, StepCode, bind, kernels, statements_for

#: steps of the initial full push that picks the swing direction
KICK_STEPS = 3
#: the push is full until the energy is within 1 / GAIN of its initial deficit from the target,
#: proportional to the deficit inside that band (a saturation: plain arithmetic, so the float
#: and the array rollouts give the same bits, and batched solves equal individual ones)
GAIN = 5.0
#: the energy (the costly part: the body tree's kinematics) is evaluated every this many steps
#: and the push's size held in between; its direction follows the joint velocity every step
ENERGY_STRIDE = 3


def supports_pumping(system: Any) -> bool:
    """Whether ``system`` declares what the law needs: a robot with bodies (for the energy)
    and controls on named joints."""
    robot = getattr(system, "robot", None)
    return bool(getattr(robot, "bodies", None)) and bool(getattr(robot, "controls", None))


def pumping_controls(
    system: Any,
    x0: np.ndarray,
    designs: list[Any],
    limit: np.ndarray,
    direction: float,
    horizon: int,
    design_arrays: Any = None,
) -> np.ndarray:
    """Controls ``(B, horizon, nu)`` of the energy-pumping law from each ``x0[b]`` at ``designs[b]``.

    ``limit (nu,)``: the push ``L`` of each control (positive), or ``(B, nu)`` one per problem (the
    problems of each push rolled out together); ``direction``: the sign of the
    initial kick.  ``design_arrays``: the same designs as one object of ``(B,)`` arrays; given
    and ``B > FLOAT_MAX``, all problems are rolled out at once on NumPy arrays (the same
    operations in the same order as the float path: the same bits).  A rollout that leaves the finite numbers keeps
    zero controls from there on.
    """
    if np.ndim(limit) == 2:
        out = np.zeros((x0.shape[0], horizon, np.shape(limit)[1]))
        for value in np.unique(np.asarray(limit, dtype=np.float64), axis=0):
            rows = np.flatnonzero(np.all(limit == value, axis=1))
            out[rows] = pumping_controls(system, x0[rows], [designs[b] for b in rows], value, direction, horizon)
        return out
    push = np.broadcast_to(np.asarray(limit, dtype=np.float64), (len(system.robot.controls),))
    compiled = _pump_c(system, x0, designs, push, direction, horizon)
    if compiled is not None:
        return compiled
    if design_arrays is not None and x0.shape[0] > FLOAT_MAX:
        return _pump_arrays(system, x0, design_arrays, push, direction, horizon)
    return np.stack([_pump_floats(system, x0[b], d, push, direction, horizon) for b, d in enumerate(designs)])


#: batches up to this size are rolled out problem by problem on Python floats
FLOAT_MAX = 4


def _pump_floats(system: Any, x0: np.ndarray, design: Any, push: np.ndarray, direction: float, horizon: int) -> Any:
    robot = system.robot
    nq = x0.shape[-1] // 2
    joints = [nq + c.joint for c in robot.controls]
    pushes = [float(p) for p in push]
    out = np.zeros((horizon, len(joints)))
    x = tuple(float(v) for v in x0)
    energy = _energy_function(system, "math", design)
    e_target = float(energy(tuple(float(v) for v in system.target)))
    scale = max(abs(e_target - float(energy(x))), 1e-9)
    bound = bind(system, kernels(system, "math"), design)
    for t in range(horizon):
        if t < KICK_STEPS:
            u = tuple(direction * p for p in pushes)
        else:
            if (t - KICK_STEPS) % ENERGY_STRIDE == 0:
                e = float(energy(x))
                drive = min(max(GAIN * (e_target - e) / scale, -1.0), 1.0)
            u = tuple(p * drive * _sign(x[j]) for p, j in zip(pushes, joints))
        try:
            xn = tuple(bound.step(x, u, bound.h))
        except (OverflowError, ValueError, ZeroDivisionError):
            break
        if not all(math.isfinite(v) for v in xn):
            break
        out[t] = u
        x = xn
    return out


def pump_c_source(step: StepCode, energy: FunctionCode, joints: tuple[int, ...]) -> str:
    """C source of :func:`_pump_floats`, operation for operation (the same bits): ``pump(n, H,
    x0 (n, nx), h (n, len(step.carried)), he (n, len(energy.carried)), target (nx,), push (nu,),
    direction, kick, stride, gain, out (n, H, nu))``, ``out`` zero-filled by the caller.  A
    rollout stops where the Python step would raise (the division-by-zero and invalid flags) or
    leaves the finite numbers."""
    from pendular_envs.ckernels import PRELUDE, c_expression, c_statements

    nx, nu = step.nx, step.nu
    # the step's statements only (the Python rollout's ``step`` does not evaluate the stage cost)
    body = statements_for(step.body, step.next_state)
    lines = [PRELUDE, ""]
    lines.append("static double energy(const double *x, const double *he) {")
    lines += [f"    const double x{i} = x[{i}];" for i in range(nx)]
    lines += [f"    const double {name} = he[{c}];" for c, name in enumerate(energy.carried)]
    lines += [f"    {st}" for st in c_statements(energy.body)]
    lines += [f"    return {c_expression(energy.outputs[0])};", "}", ""]
    lines.append("static double sgn(double v) { return v > 0 ? 1.0 : v < 0 ? -1.0 : 0.0; }")
    lines.append(
        "void pump(int n, int H, const double *x0, const double *h, const double *he, const double *target, "
        "const double *push, double direction, int kick, int stride, double gain, double *out) {"
    )
    nh, ne = len(step.carried), len(energy.carried)
    lines += ["    for (int i = 0; i < n; i++) {", f"        const double *hi = h + i * {nh}, *hei = he + i * {ne};"]
    lines += [f"        double x[{nx}], u[{nu}];", f"        for (int c = 0; c < {nx}; c++) x[c] = x0[i * {nx} + c];"]
    lines.append(f"        double *us = out + (long)i * H * {nu};")
    lines.append("        const double e_target = energy(target, hei);")
    lines.append("        const double deficit = fabs(e_target - energy(x, hei));")
    lines.append("        const double scale = 1e-9 > deficit ? 1e-9 : deficit;  /* Python's max(deficit, 1e-9) */")
    lines += ["        double drive = 0.0;", "        for (int t = 0; t < H; t++) {", "            if (t < kick) {"]
    lines += [f"                u[{j}] = direction * push[{j}];" for j in range(nu)]
    lines += ["            } else {", "                if ((t - kick) % stride == 0) {"]
    lines.append("                    double d = gain * (e_target - energy(x, hei)) / scale;")
    lines.append("                    d = -1.0 > d ? -1.0 : d; d = 1.0 < d ? 1.0 : d;  /* min(max(d, -1), 1) */")
    lines += ["                    drive = d;", "                }"]
    lines += [f"                u[{j}] = push[{j}] * drive * sgn(x[{q}]);" for j, q in enumerate(joints)]
    lines += ["            }", "            feclearexcept(FE_DIVBYZERO | FE_INVALID);", "            {"]
    lines += [f"                const double x{i} = x[{i}];" for i in range(nx)]
    lines += [f"                const double u{j} = u[{j}];" for j in range(nu)]
    lines += [f"                const double {name} = hi[{c}];" for c, name in enumerate(step.carried)]
    lines += [f"                {st}" for st in c_statements(body)]
    lines += [f"                x[{i}] = {c_expression(e)};" for i, e in enumerate(step.next_state)]
    lines += ["            }", "            int finite = !fetestexcept(FE_DIVBYZERO | FE_INVALID);"]
    lines += [f"            for (int c = 0; c < {nx}; c++) finite = finite && isfinite(x[c]);"]
    lines += ["            if (!finite) break;", f"            for (int j = 0; j < {nu}; j++) us[t * {nu} + j] = u[j];"]
    lines += ["        }", "    }", "    feclearexcept(FE_ALL_EXCEPT);", "}", ""]
    return "\n".join(lines)


def _pump_c(system: Any, x0: np.ndarray, designs: list[Any], push: np.ndarray, direction: float, horizon: int) -> Any:
    """:func:`_pump_floats` of every problem in one C call, or ``None`` where compiled kernels
    are off or failed, or the step or the energy cannot be traced for these designs."""
    import ctypes

    from pendular_envs import ckernels

    if ckernels.backend() != "c":
        return None
    kern = kernels(system, "math")
    traced = None if kern is None else pump_pieces(system, kern)
    if kern is None or traced is None:
        return None
    energy, code, joints = traced
    try:
        h = np.array([kern.hoist(d) for d in designs], dtype=np.float64).reshape(
            len(designs), len(kern.step_code.carried)
        )
        he = np.array([energy.hoist(d) for d in designs], dtype=np.float64).reshape(len(designs), len(code.carried))
    except (AttributeError, TypeError, ValueError):
        return None
    key = f"pump {'_'.join(map(str, joints))}"
    lib = kern.library(key, lambda step: pump_c_source(step, code, joints))
    if lib is None:
        return None
    fn_c = getattr(lib, "_pendular_pump", None)
    if fn_c is None:
        fn_c = lib._pendular_pump = lib.pump
        p, i, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
        fn_c.argtypes = [i, i, p, p, p, p, p, d, i, i, d, p]
        fn_c.restype = None
    out = np.zeros((len(designs), horizon, len(joints)))
    target = np.asarray(system.target, dtype=np.float64)
    keep: list[np.ndarray] = []
    arrays = (np.asarray(x0, dtype=np.float64), h, he, target, np.asarray(push, dtype=np.float64), out)
    p_x0, p_h, p_he, p_target, p_push, p_out = ckernels.pointers(arrays, keep)
    fn_c(len(designs), horizon, p_x0, p_h, p_he, p_target, p_push, direction, KICK_STEPS, ENERGY_STRIDE, GAIN, p_out)
    return out


def pump_pieces(system: Any, kern: Any) -> tuple[StateFunction, FunctionCode, tuple[int, ...]] | None:
    """What :func:`pump_c_source` needs of ``system`` (its ``"math"`` kernels ``kern``): the traced
    energy (to hoist designs), its source pieces and the state index of each control's joint
    velocity; ``None`` where the energy cannot be traced."""
    fn = mechanical_energy(system)
    energy = kern.state_function("mechanical_energy", fn)
    code = kern.state_function_code("mechanical_energy", fn)
    if energy is None or code is None:
        return None
    nq = system.robot.nx // 2
    return energy, code, tuple(nq + c.joint for c in system.robot.controls)


def _pump_arrays(system: Any, x0: np.ndarray, design: Any, push: np.ndarray, direction: float, horizon: int) -> Any:
    robot = system.robot
    n, nx = x0.shape
    nq = nx // 2
    joints = [nq + c.joint for c in robot.controls]
    out = np.zeros((n, horizon, len(joints)))
    x = tuple(x0[:, i].copy() for i in range(nx))
    target = tuple(np.full(n, float(v)) for v in system.target)
    energy = _energy_function(system, "numpy", design)
    e_target = _broadcast(energy(target), n)
    scale = np.maximum(np.abs(e_target - _broadcast(energy(x), n)), 1e-9)
    bound = bind(system, kernels(system, "numpy"), design)
    alive = np.ones(n, dtype=bool)
    with np.errstate(all="ignore"):
        for t in range(horizon):
            if t < KICK_STEPS:
                u = tuple(np.full(n, direction * p) for p in push)
            else:
                if (t - KICK_STEPS) % ENERGY_STRIDE == 0:
                    e = _broadcast(energy(x), n)
                    drive = np.minimum(np.maximum(GAIN * (e_target - e) / scale, -1.0), 1.0)
                u = tuple(p * drive * np.sign(x[j]) for p, j in zip(push, joints))
            xn = tuple(np.broadcast_to(v, (n,)) for v in bound.step(x, u, bound.h))
            alive &= np.all(np.isfinite(np.stack(xn)), axis=0) & np.all(np.isfinite(np.stack(u)), axis=0)
            out[:, t] = np.where(alive[:, None], np.stack(u, axis=-1), 0.0)
            # a diverged problem keeps a finite state (its controls are zero from here on)
            x = tuple(np.where(alive, v, 0.0) for v in xn)
    return out


def mechanical_energy(system: Any) -> Callable[[Any, Any], tuple[Any]]:
    """``fn(x, design) -> (E,)``: the body tree's kinetic plus potential energy of ``system``'s
    robot (:func:`pendular_envs.kinematics.energy`), the function that the kernels trace."""
    robot, constants = system.robot, system.constants

    def fn(x: Any, design: Any) -> tuple[Any]:
        e = kinematics.energy(robot, x, design, constants)
        return (e.kinetic + e.potential,)

    return fn


def _energy_function(system: Any, namespace: str, design: Any) -> Callable[[Any], Any]:
    """``E(x)`` at ``design``: the traced kernel where the system and its energy can be traced
    and ``design`` has the traced fields, else the generic kinematics (the same bits)."""
    fn = mechanical_energy(system)
    kern = kernels(system, namespace)
    traced = None if kern is None else kern.state_function("mechanical_energy", fn)
    h = None
    if traced is not None:
        try:
            h = traced.hoist(design)
        except AttributeError:  # a design object without the traced fields
            h = None
    if traced is None or h is None:
        return lambda x: fn(x, design)[0]
    evaluate = traced.evaluate
    return lambda x: evaluate(x, h)[0]


def _broadcast(e: Any, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(e, dtype=np.float64), (n,))


def _sign(v: float) -> float:
    return 1.0 if v > 0 else -1.0 if v < 0 else 0.0


__all__ = [
    "ENERGY_STRIDE",
    "FLOAT_MAX",
    "GAIN",
    "KICK_STEPS",
    "mechanical_energy",
    "pump_c_source",
    "pump_pieces",
    "pumping_controls",
    "supports_pumping",
]
