"""Design spaces for co-design: free parameters, constraint presets and bounds.

A :class:`DesignSpace` maps a vector of free parameters ``phi`` (shape
``(..., k)``) to a full design ``theta(phi)`` that satisfies the preset's
constraints by construction (reparameterization), and keeps every design
parameter inside its closed bounds.  Presets (paper section VI-C):

``paper``
    pendulum: ``m l^2`` constant, free parameter ``m`` (``l = sqrt(c / m)``);
    acrobot: each link's pivot inertia ``kappa m_i l_i^2`` constant and
    ``l1 + l2`` constant, free parameter ``l1`` (``l2 = L - l1``,
    ``m_i = c_i / l_i^2``).
``none``
    every design parameter is free.

The free box is the exact preimage of the design bounds, so projecting ``phi``
onto it (a clamp) keeps every derived parameter inside its bounds; derived
values are additionally clamped to absorb floating-point rounding.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from pendular_envs import AcrobotDesign, Design, PendulumDesign

Bounds = dict[str, tuple[float, float]]
PRESETS = ("paper", "none")


def check_bounds(design_cls: type[Design], bounds: dict[str, Any] | None) -> Bounds:
    """Merge user bounds over the dataclass defaults; validate names and values."""
    merged: Bounds = dict(design_cls.default_bounds())
    if bounds is None:
        return merged
    if not isinstance(bounds, dict):
        raise ValueError(f"bounds must be a JSON object {{name: [low, high]}}, got {bounds!r}")
    for name, value in bounds.items():
        if name not in merged:
            raise ValueError(f"bounds: unknown design parameter {name!r}; known: {list(design_cls.names())}")
        info = design_cls.field_info(name)
        ok = isinstance(value, (list, tuple)) and len(value) == 2
        lo, hi = (float(value[0]), float(value[1])) if ok else (math.nan, math.nan)
        vlo, vhi = info["valid"]
        if not (ok and vlo < lo < hi < vhi and math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(
                f"bounds for {name} must be [low, high] with {vlo:g} < low < high < {vhi:g} "
                f"({info['units']}), got {value!r}"
            )
        merged[name] = (lo, hi)
    return merged


@dataclass(frozen=True)
class DesignSpace:
    """Free parameters -> constrained, bounded designs (see module docstring)."""

    design_cls: type[Design]
    preset: str
    free_names: tuple[str, ...]
    bounds: Bounds
    invariants: dict[str, float]
    _to_fields: Callable[[torch.Tensor, dict[str, float]], dict[str, torch.Tensor]] = field(repr=False)
    free_lower: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    free_upper: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    @property
    def dim(self) -> int:
        return len(self.free_names)

    def to_design(self, phi: torch.Tensor) -> Design:
        """Design with tensor fields of shape ``phi.shape[:-1]`` (differentiable in ``phi``)."""
        fields = self._to_fields(phi, self.invariants)
        clamped = {}
        for name, value in fields.items():
            lo, hi = self.bounds[name]
            # Rounding can put a derived value one ulp outside its bound: clamp it
            # with a straight-through gradient so the optimizer still sees d theta/d phi.
            clamped[name] = value + (value.clamp(lo, hi) - value).detach()
        return self.design_cls(**clamped)

    def numpy_design(self, phi: np.ndarray) -> Design:
        """Design with NumPy fields of shape ``(N,)`` for the rows of ``phi (N, k)`` (no gradient)."""
        with torch.no_grad():
            d = self.to_design(torch.as_tensor(phi, dtype=torch.float64))
        return self.design_cls(**{n: getattr(d, n).numpy().copy() for n in d.names()})

    def designs(self, phi: np.ndarray) -> list[Design]:
        """Float designs, one per row of ``phi (N, k)``."""
        batch = self.numpy_design(phi)
        return [self.design_cls(**{n: float(getattr(batch, n)[i]) for n in batch.names()}) for i in range(len(phi))]

    def from_design(self, design: Design) -> np.ndarray:
        """Free parameters of a (float) design, shape ``(k,)``."""
        return np.array([float(getattr(design, n)) for n in self.free_names], dtype=np.float64)

    def project(self, phi: torch.Tensor) -> torch.Tensor:
        """Clamp ``phi`` onto the free box (in place, no gradient)."""
        with torch.no_grad():
            lo = torch.as_tensor(self.free_lower, dtype=phi.dtype)
            hi = torch.as_tensor(self.free_upper, dtype=phi.dtype)
            phi.copy_(torch.maximum(torch.minimum(phi, hi), lo))
        return phi

    def contains(self, design: Design, rtol: float = 1e-9) -> bool:
        return self.max_violation(design) <= rtol

    def max_violation(self, design: Design) -> float:
        """Largest relative constraint residual of a float design (0 for ``none``)."""
        res = self.residuals(design)
        return max((abs(v) for v in res.values()), default=0.0)

    def residuals(self, design: Design) -> dict[str, float]:
        """Relative residuals of each invariant of the preset."""
        d = {n: float(getattr(design, n)) for n in design.names()}
        out = {}
        for key, target in self.invariants.items():
            out[key] = (_INVARIANT_FNS[key](d) - target) / target
        return out

    def active_bounds(self, design: Design, rtol: float = 1e-9) -> list[str]:
        """Names like ``"m>=0.05"`` / ``"l<=10"`` for parameters at a bound."""
        active = []
        for name, (lo, hi) in self.bounds.items():
            v = float(getattr(design, name))
            scale = max(abs(lo), abs(hi), 1.0)
            if v <= lo + rtol * scale:
                active.append(f"{name}>={lo:g}")
            elif v >= hi - rtol * scale:
                active.append(f"{name}<={hi:g}")
        return active

    def grid(self, points: int) -> np.ndarray:
        """A grid over the free box: ``(points**k, k)``.

        Axes spanning more than a factor 10 (with a positive lower end) are spaced
        geometrically, so that small designs get as many points as large ones.
        """
        axes = [
            np.geomspace(lo, hi, points) if lo > 0 and hi / lo > 10 else np.linspace(lo, hi, points)
            for lo, hi in zip(self.free_lower, self.free_upper)
        ]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.reshape(-1) for m in mesh], axis=-1)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` free vectors uniform in the free box: ``(n, k)``."""
        return rng.uniform(self.free_lower, self.free_upper, size=(n, self.dim))

    def to_dict(self) -> dict[str, Any]:
        return {
            "preset": self.preset,
            "free": list(self.free_names),
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "invariants": dict(self.invariants),
            "free_box": [list(map(float, self.free_lower)), list(map(float, self.free_upper))],
        }


_INVARIANT_FNS: dict[str, Callable[[dict[str, float]], float]] = {
    "m*l^2": lambda d: d["m"] * d["l"] ** 2,
    "m1*l1^2": lambda d: d["m1"] * d["l1"] ** 2,
    "m2*l2^2": lambda d: d["m2"] * d["l2"] ** 2,
    "l1+l2": lambda d: d["l1"] + d["l2"],
}


def _interval(*pairs: tuple[float, float]) -> tuple[float, float]:
    lo = max(p[0] for p in pairs)
    hi = min(p[1] for p in pairs)
    return lo, hi


def make_design_space(
    design_cls: type[Design],
    initial: Design,
    preset: str = "paper",
    bounds: dict[str, Any] | None = None,
) -> DesignSpace:
    """Build the design space of ``preset`` around the float design ``initial``."""
    if preset not in PRESETS:
        raise ValueError(f"constraint must be one of {list(PRESETS)}, got {preset!r}")
    if not isinstance(initial, design_cls):
        raise ValueError(f"the initial design must be a {design_cls.__name__}, got {initial!r}")
    b = check_bounds(design_cls, bounds)
    for name in design_cls.names():
        v = float(getattr(initial, name))
        lo, hi = b[name]
        if not lo <= v <= hi:
            raise ValueError(
                f"initial design {name} = {v:g} is outside its bounds [{lo:g}, {hi:g}]; "
                f"pass wider --bounds or another initial design"
            )
    if preset == "none":
        names = design_cls.names()
        lower = np.array([b[n][0] for n in names])
        upper = np.array([b[n][1] for n in names])

        def fields_none(phi: torch.Tensor, inv: dict[str, float]) -> dict[str, torch.Tensor]:
            return {n: phi[..., i] for i, n in enumerate(names)}

        return DesignSpace(design_cls, preset, names, b, {}, fields_none, lower, upper)

    if design_cls is PendulumDesign:
        assert isinstance(initial, PendulumDesign)  # checked above
        c = float(initial.m) * float(initial.l) ** 2
        (m_lo, m_hi), (l_lo, l_hi) = b["m"], b["l"]
        lo, hi = _interval((m_lo, m_hi), (c / l_hi**2, c / l_lo**2))

        def fields_pend(phi: torch.Tensor, inv: dict[str, float]) -> dict[str, torch.Tensor]:
            m = phi[..., 0]
            return {"m": m, "l": torch.sqrt(inv["m*l^2"] / m)}

        space = DesignSpace(design_cls, preset, ("m",), b, {"m*l^2": c}, fields_pend, np.array([lo]), np.array([hi]))
    elif design_cls is AcrobotDesign:
        assert isinstance(initial, AcrobotDesign)  # checked above
        c1 = float(initial.m1) * float(initial.l1) ** 2
        c2 = float(initial.m2) * float(initial.l2) ** 2
        total = float(initial.l1) + float(initial.l2)
        lo, hi = _interval(
            b["l1"],
            (total - b["l2"][1], total - b["l2"][0]),
            (math.sqrt(c1 / b["m1"][1]), math.sqrt(c1 / b["m1"][0])),
            (total - math.sqrt(c2 / b["m2"][0]), total - math.sqrt(c2 / b["m2"][1])),
        )

        def fields_acro(phi: torch.Tensor, inv: dict[str, float]) -> dict[str, torch.Tensor]:
            l1 = phi[..., 0]
            l2 = inv["l1+l2"] - l1
            return {"m1": inv["m1*l1^2"] / l1**2, "m2": inv["m2*l2^2"] / l2**2, "l1": l1, "l2": l2}

        space = DesignSpace(
            design_cls,
            preset,
            ("l1",),
            b,
            {"m1*l1^2": c1, "m2*l2^2": c2, "l1+l2": total},
            fields_acro,
            np.array([lo]),
            np.array([hi]),
        )
    else:  # pragma: no cover - new robots must declare their presets
        raise ValueError(f"constraint preset {preset!r} is not defined for {design_cls.__name__}")
    if not space.free_lower[0] < space.free_upper[0]:
        raise ValueError(
            f"the bounds {b} leave no feasible design under constraint {preset!r} "
            f"(free {space.free_names[0]} interval [{lo:g}, {hi:g}] is empty)"
        )
    return space
