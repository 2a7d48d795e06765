"""The compiled energy-pumping rollout of one system (C), and the system's mechanical energy
traced like its step.

The pumping law itself (its kick, gain and energy stride) is :mod:`pendular.agents.pumping`'s;
this module owns what is generated: the traced energy (:func:`mechanical_energy` of the body
tree, :func:`energy_function`) and the rollout of the law around the traced step and energy
(:func:`pump_c_source`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pendular_envs import kinematics
from pendular_envs.ckernels import PRELUDE, c_expression, c_statements
from pendular_envs.kernels import FunctionCode, StateFunction, StepCode, kernels, statements_for


def mechanical_energy(system: Any) -> Callable[[Any, Any], tuple[Any]]:
    """``fn(x, design) -> (E,)``: the body tree's kinetic plus potential energy of ``system``'s
    robot (:func:`pendular_envs.kinematics.energy`), the function that the kernels trace."""
    robot, constants = system.robot, system.constants

    def fn(x: Any, design: Any) -> tuple[Any]:
        e = kinematics.energy(robot, x, design, constants)
        return (e.kinetic + e.potential,)

    return fn


def energy_function(system: Any, namespace: str, design: Any) -> Callable[[Any], Any]:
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


def pump_c_source(step: StepCode, energy: FunctionCode, joints: tuple[int, ...]) -> str:
    """C source of the energy-pumping rollout (:func:`pendular.agents.pumping.pumping_controls`'s
    Python reference), operation for operation (the same bits): ``pump(n, H,
    x0 (n, nx), h (n, len(step.carried)), he (n, len(energy.carried)), target (nx,), push (nu,),
    direction, kick, stride, gain, out (n, H, nu))``, ``out`` zero-filled by the caller.  A
    rollout stops where the Python step would raise (the division-by-zero and invalid flags) or
    leaves the finite numbers."""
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


__all__ = ["energy_function", "mechanical_energy", "pump_c_source", "pump_pieces"]
