"""A native vector env: ``N`` sub-envs of one robot stepped as one batch of NumPy arrays.

:class:`PendularVectorEnv` is ``N`` copies of :class:`~pendular_envs.envs.PendularEnv` (same
keywords, same task) in one object: the state is an ``(N, nx)`` array, each sub-env has its own
design (an ``(N,)`` array per design field) and its own random generator, and one call of the
system's traced step (:func:`pendular_envs.kernels.kernels` with the ``"numpy"`` namespace, the
operations of :meth:`System.step <pendular_envs.systems.System.step>` in the same order) advances
all of them.  The traced kernels return the bits of the Python-float kernels that the single env
runs, so sub-env ``i`` gives exactly what a single env gives with the same design, seed and
actions (``tests/test_vector_env.py`` checks observations, rewards and flags for equality).

Conventions (Gymnasium 1.x ``VectorEnv``):

* ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i`` (as ``SyncVectorEnv``), or takes one seed
  per sub-env; ``options``: ``"design"`` (one design or dict for all, a dict whose values are
  ``(N,)`` arrays, or a sequence of ``N`` designs; kept for later episodes), ``"state"``
  (``(nx,)`` or ``(N, nx)``), ``"noise"``, ``"constants"`` (shared by all sub-envs, so only when
  all are reset) and ``"reset_mask"`` (``(N,)`` bools: reset only those sub-envs);
* ``step(actions)`` with ``actions (N, nu)``, clipped to the control limits like the single
  env; reward ``-l(x_t, u_t)``, plus ``-l_f(x_H)`` at the last step, so each sub-env's episode
  return is ``-J``; ``terminated`` is False, ``truncated`` is True at the horizon;
* divergence: a step whose next state or cost is not finite raises ``DivergenceError`` (as the
  single env; no sub-env is stepped), or with ``divergence="end"`` only the sub-envs that
  diverged end their episode there: state and ``t`` unchanged, reward 0, ``terminated`` True,
  ``info["diverged"]`` (for training with many sub-envs, where one exploding episode must not
  stop the others: ``pendular.train.rl_vector``);
* autoreset (``metadata["autoreset_mode"]``): ``NEXT_STEP`` (the default: the step after a
  sub-env's last one resets it, ignores its action and returns reward 0), ``SAME_STEP`` (reset
  at once; the last observation in ``info["final_obs"]``, its info in ``info["final_info"]``) or
  ``DISABLED`` (reset with ``options={"reset_mask": ...}``);
* ``info``: ``"t"`` (steps of the episode), ``"cost"`` and ``"control"`` (the applied, clipped
  controls), each with its ``"_<key>"`` mask (which sub-envs stepped).

``pendular.train.sb3_vector.SB3VecEnv`` adapts it to stable-baselines3's ``VecEnv`` (autoreset in the same step,
``info["terminal_observation"]``, ``info["TimeLimit.truncated"]``, rewards as float32 like
``DummyVecEnv``).

Every registered id names its vector env as its spec's ``vector_entry_point``
(:func:`pendular_envs.register_robot`), so ``gym.make_vec(env_id, num_envs=N, **kwargs)`` makes
one (``vectorization_mode="vector_entry_point"`` is then Gymnasium's default; ``"sync"`` still
gives ``SyncVectorEnv``); :func:`make_vec` is the same call with a short name.  Measured speeds:
``bench/vector_env.py`` and ``bench/RESULTS.md``.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import ckernels
from .ckernels import PRELUDE, c_expression, c_statements, pointers
from .designs import Design
from .envs import PendularEnv, _check_noise, env_class, vector_class_name, vector_entry_point
from .errors import DivergenceError
from .kernels import DesignValues, StepCode, kernels
from .robot import Robot
from .robots import ROBOTS, get_robot

_RESET_OPTIONS = ("state", "design", "constants", "noise", "reset_mask")


class PendularVectorEnv(VectorEnv):
    """``num_envs`` sub-envs of one robot, stepped as one batch (see the module docstring).

    Keywords: those of the robot's single env (:class:`~pendular_envs.envs.PendularEnv`: the
    design fields, the constants, ``horizon``, ``reset_noise``, ...), plus ``designs`` (one
    design per sub-env: a sequence of ``num_envs`` designs or dicts, or a dict of ``(N,)``
    arrays), ``max_episode_steps`` (accepted only as the horizon's value: there is no
    ``TimeLimit`` here, the episode's length is ``horizon``), ``autoreset_mode`` and
    ``divergence`` (``"raise"``, the single env's behaviour, or ``"end"``: see the module
    docstring).
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}
    #: the declaration this class is made from (set by :func:`vector_env_class`)
    declaration: ClassVar[Robot]

    def __init__(
        self,
        num_envs: int = 1,
        *design_args: float,
        designs: Any = None,
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        divergence: str = "raise",
        **kwargs: Any,
    ) -> None:
        robot = type(self).declaration
        if divergence not in ("raise", "end"):
            raise ValueError(f"divergence must be 'raise' or 'end', got {divergence!r}")
        #: "raise": a non-finite step raises DivergenceError (no sub-env stepped); "end": the
        #: sub-envs that diverged keep their last state and end their episode (terminated)
        self.divergence = divergence
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer in [1, inf), got {num_envs!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            allowed = [m.value for m in AutoresetMode]
            raise ValueError(f"autoreset_mode must be one of {allowed}, got {autoreset_mode!r}") from None
        if kwargs.get("render_mode") is not None:
            raise ValueError(f"render_mode must be None for {type(self).__name__} (no rendering), got {kwargs!r}")
        #: a single env with the same keywords: its task, limits and checks serve every sub-env
        self.template: PendularEnv = env_class(robot)(*design_args, **kwargs)
        _check_episode_length(max_episode_steps, self.template.horizon)
        #: the declaration the sub-envs run (a family's variant, e.g. ``links=3``, is its own)
        self.robot = self.template.robot
        self.num_envs = int(num_envs)
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.render_mode = None
        self.single_observation_space = self.template.observation_space
        self.single_action_space = self.template.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        n = self.num_envs
        self._designs: list[Design] = [self.template.design] * n
        self._x = np.tile(np.array(self.template.system.start, dtype=np.float64), (n, 1))
        self._t = np.zeros(n, dtype=np.int64)
        #: sub-envs whose episode ended (the next step resets them, in NEXT_STEP mode)
        self._ended = np.zeros(n, dtype=bool)
        #: each sub-env's generator, or the seed it is made from when first drawn from (None: unseeded)
        self._rngs: list[np.random.Generator | int | None] = [None] * n
        self._batch: BatchStep
        if designs is not None:
            self._designs = self._coerce_designs(designs, np.ones(n, dtype=bool))
        self._bind()

    # ---- designs ------------------------------------------------------------------------------
    @property
    def system(self) -> Any:
        """The :class:`~pendular_envs.systems.System` all sub-envs share (everything but the design)."""
        return self.template.system

    @property
    def designs(self) -> tuple[Design, ...]:
        """The design of each sub-env (frozen dataclasses; change them through ``reset(options=...)``)."""
        return tuple(self._designs)

    def design_arrays(self) -> dict[str, np.ndarray]:
        """The designs as one ``(N,)`` float64 array per field."""
        fields = self.robot.design_cls.names()
        return {f: np.array([getattr(d, f) for d in self._designs], dtype=np.float64) for f in fields}

    def _coerce_designs(self, value: Any, mask: np.ndarray) -> list[Design]:
        """The sub-envs' designs with ``value`` applied where ``mask`` (validated by the design class)."""
        n = self.num_envs
        rows = np.flatnonzero(mask)
        cls = self.robot.design_cls
        if isinstance(value, (Design, dict)) and not _has_arrays(value):
            per_env: list[Any] = [value] * n
        elif isinstance(value, dict):  # field -> (N,) values
            arrays = {}
            for name, v in value.items():
                a = np.asarray(v, dtype=np.float64)
                if a.shape not in ((), (n,)):
                    raise ValueError(f"design field {name} must be one number or {n} (one per sub-env), got {v!r}")
                arrays[name] = np.broadcast_to(a, (n,))
            per_env = [{k: float(a[i]) for k, a in arrays.items()} for i in range(n)]
        elif isinstance(value, Sequence) and not isinstance(value, str) and len(value) == n:
            per_env = list(value)
        else:
            raise ValueError(
                f"design must be a {cls.__name__} or a dict (all sub-envs), a dict of {n} values per field, "
                f"or a sequence of {n} of them (one per sub-env), got {value!r}"
            )
        out = list(self._designs)
        for i in rows:
            d = cls.coerce(per_env[i], out[i])
            out[i] = d.replace(**{f: float(getattr(d, f)) for f in d.names()})
        return out

    def _bind(self) -> None:
        self._batch = batch_step(self.template.system, self._designs)

    # ---- gym API ------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        options = dict(options or {})
        unknown = set(options) - set(_RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: {', '.join(_RESET_OPTIONS)}")
        mask = np.ones(n, dtype=bool)
        if options.get("reset_mask") is not None:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (n,) or mask.dtype != np.bool_:
                raise ValueError(f"reset option 'reset_mask' must be {n} bools (one per sub-env), got {mask!r}")
        # every option is checked before anything changes (as the single env's reset): a failed
        # reset leaves the designs, constants, states, step counts and generators as they were
        seeds = _seeds(seed, n) if seed is not None else None
        designs = self._coerce_designs(options["design"], mask) if "design" in options else None
        if options.get("constants") and not mask.all():
            raise ValueError("reset option 'constants' changes every sub-env (they share one system): reset all")
        if "state" in options:
            given = np.asarray(options["state"], dtype=np.float64)
            nx = self.robot.nx
            if given.shape not in ((nx,), (n, nx)) or not np.all(np.isfinite(given)):
                raise ValueError(
                    f"reset option 'state' must be {nx} finite numbers {self.robot.state_names} "
                    f"or ({n}, {nx}) of them (one row per sub-env), got shape {given.shape}"
                )
            starts = np.broadcast_to(given, (n, nx))
        else:
            starts = None
        noise = _check_noise(options.get("noise", self.template.reset_noise), "reset option 'noise'")
        if options.get("constants"):  # the last check: the template's reset applies all or nothing
            self.template.reset(options={"constants": options["constants"]})
        if seeds is not None:
            for i in np.flatnonzero(mask):
                if seeds[i] is not None:
                    self._rngs[i] = seeds[i]  # 20 us a generator: made when drawn from
        if designs is not None:
            self._designs = designs
        if designs is not None or options.get("constants"):
            self._bind()
        self._restart(mask, starts, noise)
        return self._x.copy(), {"t": self._t.copy(), "_t": mask.copy()}

    def _restart(self, mask: np.ndarray, starts: np.ndarray | None, noise: Any) -> None:
        """Start a new episode in the sub-envs of ``mask`` (the single env's reset, per row)."""
        noise = _check_noise(noise, "reset option 'noise'")
        start = np.array(self.template.system.start, dtype=np.float64)
        self._x[mask] = start if starts is None else starts[mask]
        if noise > 0:  # each sub-env's own generator, as each single env's np_random
            for i in np.flatnonzero(mask):
                rng = self._rngs[i]
                if not isinstance(rng, np.random.Generator):  # as Env.reset(seed) makes np_random
                    rng = self._rngs[i] = seeding.np_random(rng)[0]
                self._x[i] = self._x[i] + rng.uniform(-noise, noise, size=start.shape)
        self._t[mask] = 0
        self._ended[mask] = False

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        n = self.num_envs
        mode = self.metadata["autoreset_mode"]
        restarting = self._ended.copy() if mode == AutoresetMode.NEXT_STEP else np.zeros(n, dtype=bool)
        if mode == AutoresetMode.DISABLED and self._ended.any():
            i = int(np.flatnonzero(self._ended)[0])
            raise RuntimeError(
                f"sub-env {i} ended its episode after horizon={self.system.horizon} steps; "
                "reset it (options={'reset_mask': ...}) before stepping"
            )
        stepping = ~restarting
        u = self._controls(actions, stepping)
        last = self._t + 1 >= self.template.system.horizon
        new_x, cost = self._batch(self._x, u, last & stepping)
        diverged = np.zeros(n, dtype=bool)
        if not (np.isfinite(cost).all() and np.isfinite(new_x).all()):
            bad = stepping & ~(np.isfinite(cost) & np.isfinite(new_x).all(axis=1))
            if bad.any() and self.divergence == "raise":
                raise self._divergence(int(np.flatnonzero(bad)[0]), u)
            diverged = bad  # "end": those sub-envs keep their state and end their episode (terminated)
        moved = stepping & ~diverged
        truncated = moved & last
        self._ended |= truncated | diverged
        if not moved.all():
            self._x[moved] = new_x[moved]
            self._t[moved] += 1
            cost = np.where(moved, cost, 0.0)
            u = np.where(moved[:, None], u, 0.0)
        else:  # the common path: every sub-env steps
            self._x = new_x
            self._t += 1
        info: dict[str, Any] = {
            "t": self._t.copy(),
            "_t": np.ones(n, dtype=bool),
            "cost": cost,
            "_cost": moved,
            "control": u,
            "_control": moved,
        }
        if self.divergence == "end":
            info["diverged"], info["_diverged"] = diverged, np.ones(n, dtype=bool)
        rewards = -cost if moved.all() else np.where(moved, -cost, 0.0)
        if restarting.any():
            self._restart(restarting, None, self.template.reset_noise)
            info["t"] = self._t.copy()
        ending = truncated | diverged
        if mode == AutoresetMode.SAME_STEP and ending.any():
            info["final_obs"] = np.where(ending[:, None], self._x, 0.0)
            info["_final_obs"] = ending.copy()
            final = {k: v for k, v in info.items() if not k.startswith("_")}
            info["final_info"] = {**final, **{f"_{k}": ending.copy() for k in final}}
            info["_final_info"] = ending.copy()
            self._restart(ending, None, self.template.reset_noise)
            info["t"] = self._t.copy()
        obs = self._x.copy()
        return obs, rewards, diverged, truncated, info

    def _controls(self, actions: Any, rows: np.ndarray) -> np.ndarray:
        """``actions (N, nu)`` as float64, clipped to the control limits; only ``rows`` are checked
        for finiteness (the others are being reset and their actions ignored)."""
        n, nu = self.num_envs, self.robot.nu
        try:
            a = np.asarray(actions)
            if a.dtype.kind not in "fiu":
                raise TypeError
            a = a.astype(np.float64, copy=False)
        except (TypeError, ValueError):
            raise ValueError(f"actions must be ({n}, {nu}) real numbers, got {actions!r}") from None
        if a.shape == (n,) and nu == 1:
            a = a[:, None]
        if a.shape != (n, nu):
            raise ValueError(f"actions must have shape ({n}, {nu}) {self.robot.control_names}, got shape {a.shape}")
        if not np.isfinite(a if rows.all() else a[rows]).all():
            i = int(np.flatnonzero(rows & ~np.isfinite(a).all(axis=1))[0])
            raise ValueError(f"actions must be finite (they are then clipped to the control limits), row {i}: {a[i]}")
        limit = self.template.control_limit
        # as the single env's min(max(v, -limit), limit), elementwise
        return np.minimum(np.maximum(a, -limit), limit)

    def _divergence(self, i: int, u: np.ndarray) -> DivergenceError:
        return DivergenceError(
            f"the {self.robot.name} simulation of sub-env {i} diverged at step {int(self._t[i])} (from "
            f"x={tuple(self._x[i].tolist())}, u={tuple(u[i].tolist())}, design={self._designs[i]}); use a smaller dt, "
            "smaller torques or a less extreme design; reset() to go on (no sub-env was stepped)"
        )

    def close_extras(self, **kwargs: Any) -> None:
        self.template.close()

    def __repr__(self) -> str:
        if "template" not in self.__dict__:  # a constructor that raised
            return f"{type(self).__name__}()"
        return f"{type(self).__name__}(num_envs={self.num_envs}, horizon={self.system.horizon})"


class BatchStep:
    """One system's step and costs for ``N`` designs at once: ``step(x (N, nx), u (N, nu), last (N,))
    -> (x_next (N, nx), cost (N,))``, the stage cost ``l(x, u)`` plus, where ``last``, the final cost
    ``l_f(x_next)`` (non-finite values are returned, not raised).

    ``backend``: ``"c"`` (the traced step compiled, :func:`vector_step_c_source`), ``"numpy"`` (the
    traced kernels on arrays) or ``"generic"`` (the system's own functions on arrays, for a system
    that cannot be traced); the same bits as the single env's float kernels in each.
    """

    def __init__(self, system: Any, designs: Sequence[Design]) -> None:
        self.system = system
        fields = {f: np.array([getattr(d, f) for d in designs], dtype=np.float64) for f in designs[0].names()}
        scalar = kernels(system, "math")
        self.kernels = kernels(system, "numpy")
        self.backend = "generic"
        self._lib: Any = None
        if scalar is not None and self.kernels is not None:
            # hoisted per design on floats, as the single env does (one row per sub-env)
            hoisted: dict[Design, tuple[float, ...]] = {}
            rows = [hoisted.setdefault(d, scalar.hoist(d)) for d in designs]
            width = len(self.kernels.step_code.carried)
            self.h = np.array(rows, dtype=np.float64).reshape(len(designs), width)
            self._bind()
            self.backend = "numpy" if self._lib is None else "c"
        else:
            self._design = DesignValues(fields)

    def _bind(self) -> None:
        """The compiled step in use: asked for again when an optimized library has replaced its
        quick build (:func:`~pendular_envs.ckernels.swaps`; the same bits, faster)."""
        self._swaps = ckernels.swaps()
        self._lib = None if self.kernels is None else self.kernels.library("vector_step", vector_step_c_source)
        if self._lib is not None:
            fn = self._lib.vector_step
            fn.argtypes = [ctypes.c_int] + [ctypes.c_void_p] * 6
            fn.restype = None

    def __call__(self, x: np.ndarray, u: np.ndarray, last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = x.shape[0]
        if self._lib is not None and self._swaps != ckernels.swaps():
            self._bind()
        if self._lib is not None:
            out, cost = np.empty_like(x), np.empty(n)
            keep: list[np.ndarray] = []
            flags = last.astype(np.uint8)
            self._lib.vector_step(n, *pointers((x, u, self.h, flags, out, cost), keep))
            return out, cost
        with np.errstate(all="ignore"):  # a diverged row is returned non-finite, as from C
            xs, us = tuple(np.ascontiguousarray(x.T)), tuple(np.ascontiguousarray(u.T))
            if self.kernels is not None:
                nxt, cost = self.kernels.step_cost(xs, us, tuple(self.h.T))
                final = self.kernels.final
            else:
                nxt, cost = self.system.step(xs, us, self._design), self.system.stage_cost(xs, us)
                final = self.system.final_cost
            cost = np.broadcast_to(np.asarray(cost, dtype=np.float64), (n,))
            if last.any():
                cost = np.where(last, cost + final(nxt), cost)
        return np.stack(np.broadcast_arrays(*nxt), axis=1), cost


def batch_step(system: Any, designs: Sequence[Design]) -> BatchStep:
    """The :class:`BatchStep` of ``system`` at ``designs`` (one per sub-env)."""
    return BatchStep(system, designs)


def vector_step_c_source(code: StepCode) -> str:
    """C source of ``vector_step(n, x (n, nx), u (n, nu), h (n, nh), last (n,) uint8, x_out (n, nx),
    cost (n,))``: the traced step and stage cost of every row, plus the final cost of the next
    state where ``last`` (operation for operation the traced Python, so the same bits)."""
    nx, nu, nh = code.nx, code.nu, len(code.carried)
    lines = [PRELUDE, f"#define NX {nx}", f"#define NU {nu}", f"#define NH {max(nh, 1)}", ""]
    lines.append(
        "void vector_step(int n, const double *x, const double *u, const double *h, "
        "const unsigned char *last, double *x_out, double *cost) {"
    )
    lines.append("    for (int r = 0; r < n; r++) {")
    lines += [f"        const double {name} = h[r * NH + {c}];" for c, name in enumerate(code.carried)]
    lines += [f"        const double x{i} = x[r * NX + {i}];" for i in range(nx)]
    lines += [f"        const double u{j} = u[r * NU + {j}];" for j in range(nu)]
    lines += [f"        {st}" for st in c_statements(code.body)]
    lines.append(f"        double total = {c_expression(code.stage)};")
    lines += [f"        x_out[r * NX + {i}] = {c_expression(e)};" for i, e in enumerate(code.next_state)]
    # the final cost of the next state, in a block whose x0, x1, ... are that state
    lines.append("        if (last[r]) {")
    lines += [f"            const double x{i} = x_out[r * NX + {i}];" for i in range(nx)]
    lines += [f"            {st}" for st in c_statements(code.final_body)]
    lines += [f"            total = total + {c_expression(code.final)};", "        }"]
    lines += ["        cost[r] = total;", "    }", "}", ""]
    return "\n".join(lines)


def _has_arrays(value: Any) -> bool:
    return isinstance(value, dict) and any(np.ndim(v) > 0 for v in value.values())


def _seeds(seed: Any, n: int) -> list[int | None]:
    """One seed per sub-env: ``seed + i`` for one integer (``SyncVectorEnv``'s rule), or the given ``n``."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return [int(seed) + i for i in range(n)]
    if isinstance(seed, Sequence) and len(seed) == n:
        return [None if s is None else int(s) for s in seed]
    raise ValueError(f"seed must be an integer, None or a sequence of {n} of them (one per sub-env), got {seed!r}")


def _check_episode_length(max_episode_steps: Any, horizon: int) -> None:
    """``ValueError`` unless Gymnasium's ``max_episode_steps`` is absent (None, -1) or the horizon:
    with no ``TimeLimit`` here, any other value would be silently ignored."""
    if max_episode_steps not in (None, -1, horizon):
        raise ValueError(
            f"max_episode_steps={max_episode_steps!r} is not the horizon ({horizon}): the vector env has no "
            f"TimeLimit; the episode's length is horizon= (give horizon={max_episode_steps!r})"
        )


_CLASSES: dict[str, type[PendularVectorEnv]] = {}


def vector_env_class(robot: Robot | str) -> type[PendularVectorEnv]:
    """The vector env class of ``robot`` (a declaration or a registered name), made once."""
    decl = get_robot(robot) if isinstance(robot, str) else robot
    hit = _CLASSES.get(decl.name)
    if hit is not None and hit.declaration is decl:
        return hit
    name = vector_class_name(decl)
    doc = f"{decl.doc}\n\n{name}: num_envs of them in one batch; see :class:`PendularVectorEnv`."
    cls = type(name, (PendularVectorEnv,), {"declaration": decl, "__doc__": doc, "__module__": __name__})
    cls.__qualname__ = name
    _CLASSES[decl.name] = cls
    return cls


def vector_spec(env_id: str) -> gym.envs.registration.EnvSpec:
    """The registered spec of ``env_id`` (an id or a short name); its ``vector_entry_point`` is
    this module's class of the robot (kept for callers of the time the ids had none)."""
    from . import resolve_env_id

    return gym.spec(resolve_env_id(env_id))


def make_vec(env_id: str, num_envs: int = 1, **kwargs: Any) -> PendularVectorEnv:
    """``gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point", **kwargs)``, with
    ``env_id`` an id or a short name (``"acrobot"``)."""
    from . import resolve_env_id

    env = gym.make_vec(resolve_env_id(env_id), num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    assert isinstance(env, PendularVectorEnv)
    return env


def __getattr__(name: str) -> Any:
    # the vector env classes of registered robots, by name (vector entry points load them so)
    for decl in ROBOTS.values():
        if vector_class_name(decl) == name:
            return vector_env_class(decl)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "PendularVectorEnv",
    "make_vec",
    "vector_class_name",
    "vector_entry_point",
    "vector_env_class",
    "vector_spec",
]
