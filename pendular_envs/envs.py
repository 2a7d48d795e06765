"""Gymnasium envs of the paper's pendulum and acrobot, with design parameters.

Reward and cost: at every step the reward is ``-l(x_t, u_t)`` with ``u_t`` the
applied (clipped) torque; the last step of the horizon also pays the final cost,
``-l_f(x_H)``.  The sum of rewards of an episode is therefore exactly ``-J``, the
paper's total cost of the applied controls.

The physics runs on Python floats through :class:`~pendular_envs.systems.System`
(the same functions the torch twin runs), which is what makes the env fast.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit

from .designs import AcrobotConstants, AcrobotDesign, Design, PendulumConstants, PendulumDesign
from .kernels import bind, kernels
from .systems import ACROBOT, PENDULUM, QuadraticCost, Robot, System
from .twin import Twin

DEFAULT_MAX_TORQUE = 50.0
#: the paper's horizon N (control steps per episode), registered as ``max_episode_steps``
DEFAULT_HORIZON = 50


class PendularEnv(gym.Env[np.ndarray, np.ndarray]):
    """Base env: one robot, one design at a time, the paper's task.

    Observation: the raw state ``x`` (float64, angles not wrapped).
    Action: torque in ``[-max_torque, max_torque]``; actions outside are clipped
    (the clipped torque is what the physics and the cost see, reported in
    ``info["torque"]``).  ``terminated`` is always False; the episode is truncated
    after ``horizon`` steps.

    ``reset(options=...)`` accepts ``"state"`` (a start state for this episode),
    ``"design"`` (a design or dict of fields, kept for later episodes) and
    ``"noise"`` (uniform start-state noise half-width for this episode).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        robot: Robot,
        design: Design,
        constants: Any,
        *,
        dt: float,
        integrator: str | None,
        horizon: int,
        max_torque: float,
        start: Any = None,
        reset_noise: float = 0.0,
        cost: Any = None,
        render_mode: str | None = None,
    ) -> None:
        if isinstance(cost, dict):  # some of the paper's cost fields changed
            cost = QuadraticCost.coerce(cost, robot.cost)
        elif cost is not None and not isinstance(cost, QuadraticCost):
            missing = [a for a in ("stage", "final", "target") if not hasattr(cost, a)]
            if missing:
                raise ValueError(
                    "cost must be a QuadraticCost, a dict of its fields, or an object with stage(x, u), "
                    f"final(x) and target; got {cost!r} (missing {missing})"
                )
        if cost is not None and len(cost.target) != robot.nx:
            raise ValueError(
                f"cost target must have {robot.nx} entries {robot.state_names}, got {tuple(cost.target)!r}"
            )
        self.system = System(
            robot=robot,
            constants=constants,
            dt=dt,
            integrator=integrator or "",
            horizon=horizon,
            start=tuple(start) if start is not None else (),
            cost=cost,
        )
        self.robot = robot
        self._design = design
        self._state: tuple[float, ...] = self.system.start
        self._t = 0
        self.max_torque = max_torque
        self.reset_noise = _check_noise(reset_noise)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(robot.nx,), dtype=np.float64)
        self._renderer: Any = None

    # ---- design --------------------------------------------------------------------------
    @property
    def design(self) -> Design:
        """The current design (a frozen dataclass); assign a design or a dict to change it."""
        return self._design

    @design.setter
    def design(self, value: Any) -> None:
        d = self.robot.design_cls.coerce(value, self._design)
        for name in d.names():
            if not isinstance(getattr(d, name), float):
                raise ValueError(f"env design field {name} must be a float, got {getattr(d, name)!r}")
        self._design = d

    def set_design(self, design: Any = None, **fields: float) -> None:
        """Change the design (all fields or some of them); works through ``env.call``."""
        if design is not None and fields:
            raise ValueError("give either a design or keyword fields, not both")
        self.design = design if design is not None else fields

    @property
    def twin(self) -> Twin:
        """The differentiable torch twin of this env, with its current design."""
        return Twin(self.system, self._design)

    # ---- task settings: changed between episodes only ----------------------------------------
    def _between_episodes(self, name: str) -> None:
        if 0 < self._t < self.system.horizon:
            raise RuntimeError(
                f"cannot change {name} during an episode (step {self._t} of {self.system.horizon}): "
                "change it before reset() or after the episode's last step"
            )

    def _change_system(self, name: str, **changes: Any) -> None:
        self._between_episodes(name)
        # System validates (and names) the new value; the kernels follow the new system
        self.system = dataclasses.replace(self.system, **changes)

    def _set_constant(self, name: str, value: Any) -> None:
        constants = self.system.constants
        self._change_system(name, constants=dataclasses.replace(constants, **{name: value}))

    @property
    def horizon(self) -> int:
        """Control steps per episode (``max_episode_steps`` of ``gym.make``; read-only)."""
        return self.system.horizon

    @horizon.setter
    def horizon(self, value: Any) -> None:
        raise AttributeError(
            f"horizon is fixed when the env is made (it is Gymnasium's max_episode_steps too): "
            f"gym.make(id, max_episode_steps={value!r}) or gym.make(id, horizon={value!r})"
        )

    def _set_horizon(self, horizon: int) -> None:
        # for one_horizon only: the TimeLimit of gym.make is rebuilt beside it
        self._change_system("horizon", horizon=horizon)

    @property
    def dt(self) -> float:
        """Control (and integration) step [s]; assign between episodes."""
        return self.system.dt

    @dt.setter
    def dt(self, value: Any) -> None:
        self._change_system("dt", dt=value)

    @property
    def integrator(self) -> str:
        """ "euler" or "rk4"; assign between episodes."""
        return self.system.integrator

    @integrator.setter
    def integrator(self, value: Any) -> None:
        if not value:  # System reads "" as the robot's default
            raise ValueError(f"integrator must be one of ['euler', 'rk4'], got {value!r}")
        self._change_system("integrator", integrator=value)

    @property
    def max_torque(self) -> float:
        """Torque limit [N m] (actions are clipped to it); assign between episodes."""
        return self._max_torque

    @max_torque.setter
    def max_torque(self, value: Any) -> None:
        if isinstance(value, bool) or not (isinstance(value, (int, float)) and value > 0 and not math.isnan(value)):
            raise ValueError(f"max_torque must be a number in (0, inf], got {value!r}")
        self._between_episodes("max_torque")
        self._max_torque = float(value)
        high = np.full(self.robot.nu, self._max_torque, dtype=np.float64)
        self.action_space = spaces.Box(-high, high, dtype=np.float64)

    @property
    def state(self) -> np.ndarray:
        return np.array(self._state, dtype=np.float64)

    @property
    def elapsed_steps(self) -> int:
        return self._t

    # ---- gym API ------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"state", "design", "noise"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: state, design, noise")
        if "design" in options:
            self.design = options["design"]
        if "state" in options:
            x0 = np.asarray(options["state"], dtype=np.float64)
            if x0.shape != (self.robot.nx,) or not np.all(np.isfinite(x0)):
                raise ValueError(
                    f"reset option 'state' must be {self.robot.nx} finite numbers "
                    f"{self.robot.state_names}, got {options['state']!r}"
                )
        else:
            x0 = np.array(self.system.start, dtype=np.float64)
        noise = _check_noise(options.get("noise", self.reset_noise))
        if noise > 0:
            x0 = x0 + self.np_random.uniform(-noise, noise, size=x0.shape)
        self._state = tuple(float(v) for v in x0)
        self._t = 0
        if self.render_mode == "human":
            self.render()
        return self.state, {"t": 0}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._t >= self.system.horizon:
            raise RuntimeError(f"the episode ended after horizon={self.system.horizon} steps; call reset()")
        u = self._torque(action)
        x = self._state
        fast = self._fast
        if fast is None or fast[0] is not self.system or fast[1] is not self._design:
            # the system's float kernel for this design: the same bits, fewer operations
            fast = self._fast = (
                self.system,
                self._design,
                bind(self.system, kernels(self.system, "math"), self._design),
            )
        bound = fast[2]
        nxt, cost = bound.step_cost(x, u, bound.h)
        # a sum is finite only if every term is: one check on the common path
        if not math.isfinite(sum(nxt)) and not all(math.isfinite(v) for v in nxt):
            raise FloatingPointError(
                f"the {self.robot.name} state became non-finite at step {self._t} "
                f"(from x={x}, u={u}, design={self._design}); the {self.system.integrator} "
                f"integrator diverged at dt={self.system.dt}: use a smaller dt"
                + (" or integrator='rk4'" if self.system.integrator != "rk4" else "")
                + " (or smaller torques)"
            )
        self._state = nxt
        self._t += 1
        truncated = self._t >= self.system.horizon
        if truncated:
            cost = cost + self.system.final_cost(nxt)
        if self.render_mode == "human":
            self.render()
        return (
            self.state,
            -float(cost),
            False,
            truncated,
            {"t": self._t, "torque": np.array(u), "cost": float(cost)},
        )

    _fast: tuple[Any, ...] | None = None  # (system, design, its kernels.Bound), per process

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("_fast", None)  # compiled code: looked up again after unpickling
        return state

    def _torque(self, action: Any) -> tuple[float, ...]:
        # Hot path (runs every step): one conversion, then plain floats; no NumPy
        # reductions, which cost more than the pendulum's whole physics step.
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be {self.robot.nu} number(s), got {action!r}") from None
        if a.size != self.robot.nu:
            raise ValueError(
                f"action must have shape ({self.robot.nu},) {self.robot.control_names}, got shape {np.shape(action)}"
            )
        values = a.reshape(-1).tolist()
        hi = self.max_torque
        for v in values:
            if not math.isfinite(v):
                raise ValueError(f"action must be finite (it is then clipped to [-{hi:g}, {hi:g}] N m), got {action!r}")
        return tuple(min(max(v, -hi), hi) for v in values)

    # ---- rendering ----------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to gym.make")
            return None
        from .rendering import Renderer

        if self._renderer is None:
            self._renderer = Renderer(
                self.robot.name, human=self.render_mode == "human", fps=self.metadata["render_fps"]
            )
        image = self._renderer.draw(self._state, self._design, self.system.target)
        # Gymnasium's convention: "human" shows the frame in a window and returns None
        return None if self.render_mode == "human" else image

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def unwrap(env: Any, purpose: str = "this") -> PendularEnv:
    """The :class:`PendularEnv` beneath any wrappers of ``env`` (``env`` itself if it is one).

    ``ValueError`` naming ``purpose`` (who needs it) if ``env`` is not an env of this package.
    """
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, PendularEnv):
        kind = f"{type(base).__module__}.{type(base).__qualname__}"
        raise ValueError(f"{purpose} needs an env of pendular_envs (gym.make('pendular/...')), got {kind}")
    return base


def _check_noise(value: Any) -> float:
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ValueError(f"reset noise must be a finite number in [0, inf), got {value!r}")
    return float(value)


def _constant_property(name: str) -> property:
    def get(self: PendularEnv) -> float:
        return getattr(self.system.constants, name)

    def set_(self: PendularEnv, value: float) -> None:
        self._set_constant(name, value)

    return property(get, set_, doc=f"physical constant {name}; assign between episodes (see the constants dataclass)")


def _design_property(name: str) -> property:
    def get(self: PendularEnv) -> float:
        return getattr(self._design, name)

    def set_(self: PendularEnv, value: float) -> None:
        self.design = {name: value}

    return property(get, set_, doc=f"design parameter {name} (see the design dataclass)")


class PendulumEnv(PendularEnv):
    """The paper's pendulum: swing up from (0, 0) to (pi, 0) in ``horizon`` steps.

    Keyword arguments: design ``m`` [kg], ``l`` [m]; ``g`` [m/s^2], ``damping``
    b [N m s], ``dt`` [s], ``integrator`` ("euler" or "rk4"), ``horizon``
    (control steps per episode), ``max_torque`` [N m], ``start``, ``reset_noise``,
    ``cost`` (a :class:`~pendular_envs.systems.QuadraticCost`, a dict of some of its
    fields, or any object with ``stage(x, u)``, ``final(x)`` and ``target``; it is
    traced into the system's kernels once, so it must not change afterwards).
    """

    m = _design_property("m")
    l = _design_property("l")  # noqa: E741
    g = _constant_property("g")
    damping = _constant_property("damping")

    def __init__(
        self,
        m: float = 1.0,
        l: float = 2.0,  # noqa: E741
        *,
        g: float = 9.81,
        damping: float = 1.0,
        dt: float = 0.1,
        integrator: str = "euler",
        horizon: int = DEFAULT_HORIZON,
        max_torque: float = DEFAULT_MAX_TORQUE,
        start: Any = None,
        reset_noise: float = 0.0,
        cost: Any = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(
            PENDULUM,
            PendulumDesign(m=m, l=l),
            PendulumConstants(g=g, damping=damping),
            dt=dt,
            integrator=integrator,
            horizon=horizon,
            max_torque=max_torque,
            start=start,
            reset_noise=reset_noise,
            cost=cost,
            render_mode=render_mode,
        )


#: Acrobot presets.  "paper": the paper as printed (kappa = 1/2, design (1, 2, 1, 2)).
#: "authors-code": the setting of the authors' released code, which produced the
#: paper's acrobot numbers: kappa = 1 (I = m l^2) and, through its constant-inertia
#: reparameterization m_i = 4 / l_i^2, the design (4, 1, 1, 2).
ACROBOT_PRESETS: dict[str, dict[str, float]] = {
    "paper": {"m1": 1.0, "m2": 2.0, "l1": 1.0, "l2": 2.0, "inertia_coeff": 0.5},
    "authors-code": {"m1": 4.0, "m2": 1.0, "l1": 1.0, "l2": 2.0, "inertia_coeff": 1.0},
}


class AcrobotEnv(PendularEnv):
    """The paper's acrobot: balance from (0.95 pi, 0, 0, 0) at (pi, 0, 0, 0).

    Keyword arguments: design ``m1``, ``m2`` [kg], ``l1``, ``l2`` [m];
    ``inertia_coeff`` kappa (pivot inertia ``I_i = kappa m_i l_i^2``); ``preset``
    ("paper" or "authors-code", see :data:`ACROBOT_PRESETS`; explicit keywords
    override it); ``g``, ``dt``, ``integrator`` ("rk4" or "euler"), ``horizon``,
    ``max_torque``, ``start``, ``reset_noise``, ``cost`` (as for the pendulum).
    """

    m1 = _design_property("m1")
    m2 = _design_property("m2")
    l1 = _design_property("l1")
    l2 = _design_property("l2")
    g = _constant_property("g")
    inertia_coeff = _constant_property("inertia_coeff")

    def __init__(
        self,
        m1: float | None = None,
        m2: float | None = None,
        l1: float | None = None,
        l2: float | None = None,
        *,
        inertia_coeff: float | None = None,
        preset: str = "paper",
        g: float = 9.81,
        dt: float = 0.1,
        integrator: str = "rk4",
        horizon: int = DEFAULT_HORIZON,
        max_torque: float = DEFAULT_MAX_TORQUE,
        start: Any = None,
        reset_noise: float = 0.0,
        cost: Any = None,
        render_mode: str | None = None,
    ) -> None:
        if preset not in ACROBOT_PRESETS:
            raise ValueError(f"preset must be one of {sorted(ACROBOT_PRESETS)}, got {preset!r}")
        p = ACROBOT_PRESETS[preset]
        given = {"m1": m1, "m2": m2, "l1": l1, "l2": l2, "inertia_coeff": inertia_coeff}
        v = {k: (p[k] if val is None else val) for k, val in given.items()}
        self.preset = preset
        super().__init__(
            ACROBOT,
            AcrobotDesign(m1=v["m1"], m2=v["m2"], l1=v["l1"], l2=v["l2"]),
            AcrobotConstants(g=g, inertia_coeff=v["inertia_coeff"]),
            dt=dt,
            integrator=integrator,
            horizon=horizon,
            max_torque=max_torque,
            start=start,
            reset_noise=reset_noise,
            cost=cost,
            render_mode=render_mode,
        )


def one_horizon(env: gym.Env) -> gym.Env:
    """Make ``horizon`` and Gymnasium's ``max_episode_steps`` one value.

    Registered as the ids' last wrapper: ``gym.make`` calls it on its ``TimeLimit``.
    An explicit ``horizon=`` keyword sets the ``TimeLimit``; otherwise the
    ``TimeLimit`` (the registered 50 or ``max_episode_steps=``) sets the env's
    horizon, so the final cost is always paid at the step the episode ends and the
    return is ``-J``.  Recorded in the env's spec, so ``gym.make(env.spec)`` is the
    same env.  Without a ``TimeLimit`` (``max_episode_steps=-1``) the env ends its
    episodes at its own horizon.
    """
    if not isinstance(env, TimeLimit):
        return env
    base = unwrap(env, "one_horizon")
    spec = base.spec
    steps = env.spec.max_episode_steps if env.spec is not None else None
    assert spec is not None and isinstance(steps, int)  # gym.make sets both
    given = spec.kwargs.get("horizon")
    if given is not None:
        registered = gym.spec(spec.id).max_episode_steps if spec.id in gym.registry else None
        if steps not in (given, registered):
            raise ValueError(
                f"horizon={given!r} and max_episode_steps={steps!r} disagree: they are one value "
                "(the episode's length, the final cost paid at its last step); give one of them"
            )
        steps = base.horizon
    elif steps != base.horizon:
        base._set_horizon(steps)
    return OneHorizonTimeLimit(env.env, steps)


class OneHorizonTimeLimit(TimeLimit):
    """Gymnasium's ``TimeLimit`` whose spec records :func:`one_horizon`, so that
    ``gym.make(env.spec)`` runs it again."""

    @property
    def spec(self) -> gym.envs.registration.EnvSpec | None:  # type: ignore[override]
        spec = super().spec
        if spec is not None and ONE_HORIZON not in spec.additional_wrappers:
            spec.additional_wrappers = (*spec.additional_wrappers, ONE_HORIZON)
        return spec


#: the registry entry of :func:`one_horizon` (a function: no wrapper layer at run time)
ONE_HORIZON = gym.envs.registration.WrapperSpec("one_horizon", "pendular_envs.envs:one_horizon", {})
