"""Design parameters and physical constants, declared once with units and bounds.

A design is a frozen dataclass.  Its fields hold Python floats for the envs, or
torch tensors (any shape that broadcasts with the state batch) for the twin, so
that gradients can flow into the design.  Every field carries metadata: a doc
string, its units, the physically valid range (``valid``: an open interval) and
the default box used by co-design (``bounds``: a closed interval).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar

import numpy as np

D = TypeVar("D", bound="Design")


def param(
    default: float,
    doc: str,
    units: str,
    bounds: tuple[float, float] | None = None,
    valid: tuple[float, float] = (0.0, math.inf),
    closed: tuple[bool, bool] = (False, False),
) -> Any:
    """A dataclass field with units, its valid range and its default co-design box.

    ``valid`` is the physically meaningful range (open unless ``closed`` says
    otherwise); ``bounds`` is the closed box co-design keeps the parameter in.
    """
    return field(
        default=default,
        metadata={"doc": doc, "units": units, "valid": valid, "closed": closed, "bounds": bounds},
    )


def describe_range(valid: tuple[float, float], closed: tuple[bool, bool] = (False, False)) -> str:
    return f"{'[' if closed[0] else '('}{valid[0]:g}, {valid[1]:g}{']' if closed[1] else ')'}"


def check_value(
    name: str,
    value: Any,
    valid: tuple[float, float],
    owner: str,
    closed: tuple[bool, bool] = (False, False),
) -> None:
    """Raise ``ValueError`` naming the parameter unless ``value`` lies in ``valid``.

    Works for floats, NumPy arrays and torch tensors (every element is checked).
    """
    lo, hi = valid
    if type(value) is float:  # the common case, without NumPy's per-call overhead (NaN fails both tests)
        if (value >= lo if closed[0] else value > lo) and (value <= hi if closed[1] else value < hi):
            if math.isfinite(value):
                return
        raise ValueError(f"{owner}.{name} must be finite and in {describe_range(valid, closed)}, got {value!r}")
    if hasattr(value, "detach"):  # torch tensor: check without touching autograd
        arr = value.detach().cpu().numpy()
    else:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            rng = describe_range(valid, closed)
            raise ValueError(f"{owner}.{name} must be a real number in {rng}, got {value!r}") from None
    above = arr >= lo if closed[0] else arr > lo
    below = arr <= hi if closed[1] else arr < hi
    if arr.size == 0 or not np.all(np.isfinite(arr)) or not np.all(above & below):
        raise ValueError(f"{owner}.{name} must be finite and in {describe_range(valid, closed)}, got {value!r}")


#: field names of each design class (:meth:`Design.names`)
_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


@dataclass(frozen=True)
class Design:
    """Base class: validation, conversion and introspection shared by all designs."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            # a number, or an array / tensor of them (batched designs); never a string or a bool
            # (np.asarray would read "1" as 1.0 and True as 1.0, and the physics would not)
            if isinstance(value, (str, bytes, bool, np.bool_)):
                raise ValueError(f"{type(self).__name__}.{f.name} must be a real number, got {value!r}")
            if isinstance(value, (int, np.integer, np.floating)):
                object.__setattr__(self, f.name, float(value))
            elif isinstance(value, (list, tuple)):
                object.__setattr__(self, f.name, np.asarray(value, dtype=np.float64))
            check_value(
                f.name,
                getattr(self, f.name),
                f.metadata["valid"],
                type(self).__name__,
                f.metadata["closed"],
            )

    @classmethod
    def from_valid(cls: type[D], values: dict[str, Any]) -> D:
        """A design of ``values`` (every field: a float or a float64 array) known to be valid, unchecked.

        For internal constructions whose values are valid by construction, such as a co-design
        space's designs (clamped into the co-design box, which lies inside each field's valid
        range): they skip the per-field checks of ``__post_init__``.  Never for user input.
        """
        design = object.__new__(cls)
        for name in cls.names():
            object.__setattr__(design, name, values[name])
        return design

    @classmethod
    def names(cls) -> tuple[str, ...]:
        names = _FIELD_NAMES.get(cls)
        if names is None:  # dataclasses.fields() walks the class on every call: once per class
            names = _FIELD_NAMES[cls] = tuple(f.name for f in dataclasses.fields(cls))
        return names

    @classmethod
    def field_info(cls, name: str) -> dict[str, Any]:
        for f in dataclasses.fields(cls):
            if f.name == name:
                return dict(f.metadata, default=f.default)
        raise ValueError(f"{cls.__name__} has no parameter {name!r}; known: {cls.names()}")

    @classmethod
    def default_bounds(cls) -> dict[str, tuple[float, float]]:
        return {f.name: f.metadata["bounds"] for f in dataclasses.fields(cls)}

    @classmethod
    def from_dict(cls: type[D], values: dict[str, Any], base: D | None = None) -> D:
        """Build a design from a mapping; missing fields come from ``base`` or defaults."""
        if not isinstance(values, dict):
            raise ValueError(f"a {cls.__name__} must be given as a dict, got {values!r}")
        unknown = set(values) - set(cls.names())
        if unknown:
            raise ValueError(f"unknown {cls.__name__} parameter(s) {sorted(unknown)}; known: {list(cls.names())}")
        if base is not None:
            return dataclasses.replace(base, **values)
        return cls(**values)

    @classmethod
    def coerce(cls: type[D], design: Any, base: D | None = None) -> D:
        """Accept a design of this class, a dict, or ``None`` (then ``base``)."""
        if design is None:
            if base is None:
                return cls()
            return base
        if isinstance(design, cls):
            return design
        if isinstance(design, dict):
            return cls.from_dict(design, base)
        raise ValueError(f"expected a {cls.__name__} or a dict, got {type(design).__name__}")

    def to_dict(self) -> dict[str, Any]:
        """Plain floats (tensors of one element are converted; others kept)."""
        out = {}
        for name in self.names():
            v = getattr(self, name)
            if hasattr(v, "detach") and v.numel() == 1:
                v = float(v.detach())
            out[name] = v
        return out

    def replace(self: D, **changes: Any) -> D:
        return dataclasses.replace(self, **changes)

    def map(self: D, fn: Any) -> D:
        """Apply ``fn`` to every field (e.g. to convert to tensors or reshape)."""
        return dataclasses.replace(self, **{n: fn(getattr(self, n)) for n in self.names()})


@dataclass(frozen=True)
class Constants:
    """Physical constants that are not design parameters (validated like designs)."""

    NAMES: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise ValueError(f"{type(self).__name__}.{f.name} must be a real number, got {value!r}")
            check_value(f.name, value, f.metadata["valid"], type(self).__name__, f.metadata["closed"])
            object.__setattr__(self, f.name, float(value))

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)
