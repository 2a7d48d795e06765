"""The tracer: a system's physics run once on symbolic scalars, recorded as nodes.

Calling ``system.step(x, u, design)`` with :class:`Symbol` inputs runs the generic physics
unchanged; every ``+ - * /``, unary minus, ``sin``, ``cos`` and ``ramp`` it performs on a symbol
appends one :class:`Node` to the :class:`Tape` (its operation, its operands as
:mod:`pendular_envs.ir` expressions: a :class:`~pendular_envs.ir.Ref` to an input or an earlier
node, or a :class:`~pendular_envs.ir.Const`) and returns a new symbol.  Arithmetic on plain
numbers stays plain numbers (a design-free constant is folded by Python itself).

While recording, the tape only

* reuses the node of an identical operation on identical operands (common subexpressions);
* moves negations outward and cancels them (:meth:`Tape.binary`), and drops ``x - 0.0``,
  ``1.0 * x``, ``x * 1.0`` and ``x / 1.0``: identities exact for every float, signed zeros,
  infinities and NaN included, so nothing changes a result's bits;
* tags each node with its dependency level: :data:`DESIGN` (on the design only: the kernels
  evaluate it once per design, "hoisted") or :data:`STATE` (on the state or control too).

A branch or a comparison on a symbol raises :class:`TraceError`: the physics must be
straight-line arithmetic.
"""

from __future__ import annotations

import math
from typing import Any

from .ir import Apply, Assign, Const, Expr, Ref

#: dependency levels of a traced value: the design only, or the state/control too
DESIGN, STATE = 1, 2


class TraceError(TypeError):
    """The system's functions did something a trace cannot record."""


class Symbol:
    """A symbolic scalar: the name of a value on its :class:`Tape` (``ref``: as an expression)
    and its dependency level."""

    __slots__ = ("tape", "name", "level", "ref")

    def __init__(self, tape: Tape, name: str, level: int) -> None:
        self.tape = tape
        self.name = name
        self.level = level
        self.ref = Ref(name)

    # arithmetic records an operation (``other`` may be a Python number)
    def __add__(self, other: Any) -> Symbol:
        return self.tape.binary("+", self, other)

    def __radd__(self, other: Any) -> Symbol:
        return self.tape.binary("+", other, self)

    def __sub__(self, other: Any) -> Symbol:
        return self.tape.binary("-", self, other)

    def __rsub__(self, other: Any) -> Symbol:
        return self.tape.binary("-", other, self)

    def __mul__(self, other: Any) -> Symbol:
        return self.tape.binary("*", self, other)

    def __rmul__(self, other: Any) -> Symbol:
        return self.tape.binary("*", other, self)

    def __truediv__(self, other: Any) -> Symbol:
        return self.tape.binary("/", self, other)

    def __rtruediv__(self, other: Any) -> Symbol:
        return self.tape.binary("/", other, self)

    def __neg__(self) -> Symbol:
        return self.tape.negate(self)

    # physics.trig() falls back to ``type(value).sin`` / ``.cos`` for non-float inputs
    def sin(self) -> Symbol:
        return self.tape.op("sin", (self,))

    def cos(self) -> Symbol:
        return self.tape.op("cos", (self,))

    # physics.ramp() (the positive part) falls back to ``type(value).relu`` like torch's
    def relu(self) -> Symbol:
        return self.tape.op("ramp", (self,))

    def __bool__(self) -> bool:
        raise TraceError("a branch on a traced value (the physics must be straight-line arithmetic)")

    def _compare(self, other: Any) -> bool:
        raise TraceError("a comparison of a traced value (a branch: the physics must be straight-line arithmetic)")

    __lt__ = __le__ = __gt__ = __ge__ = __eq__ = __ne__ = _compare
    __hash__ = object.__hash__

    def __repr__(self) -> str:
        return f"Symbol({self.name})"


def constant(value: Any) -> Const:
    """A number of the physics as a :class:`~pendular_envs.ir.Const` (a finite float or an int)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TraceError(f"cannot trace an operation with a constant of type {type(value).__name__}")
    value = float(value) if isinstance(value, float) else int(value)
    if isinstance(value, float) and not math.isfinite(value):
        raise TraceError(f"cannot trace the non-finite constant {value!r}")
    return Const(value)


def expr(value: Any) -> Expr:
    """A traced output (a :class:`Symbol` or a number) as an expression."""
    return value.ref if isinstance(value, Symbol) else constant(value)


def _is(value: Any, target: float) -> bool:
    return isinstance(value, float) and value == target and math.copysign(1.0, value) == 1.0


class Node:
    """One recorded operation: the value ``name`` is ``op`` (see :data:`pendular_envs.ir.OPS`)
    applied to ``args`` (:class:`~pendular_envs.ir.Ref` or :class:`~pendular_envs.ir.Const`),
    with the dependency ``level`` of its operands' highest."""

    __slots__ = ("name", "op", "args", "level", "operands", "_assign")

    def __init__(self, name: str, op: str, args: tuple[Ref | Const, ...], level: int) -> None:
        self.name = name
        self.op = op
        self.args = args
        self.level = level
        #: the names of the traced values it reads
        self.operands = tuple(a.name for a in args if isinstance(a, Ref))
        self._assign: Assign | None = None

    @property
    def kind(self) -> str:
        """The operation (``"+"``, ``"-"``, ``"*"``, ``"/"``, ``"neg"``, ``"sin"``, ``"cos"``, ``"ramp"``)."""
        return self.op

    @property
    def value(self) -> Apply:
        """Its operation as an expression."""
        value = self.assign.value
        assert isinstance(value, Apply)
        return value

    @property
    def assign(self) -> Assign:
        """The statement ``name = op(args)`` (one object per node, so its printed forms are kept)."""
        if self._assign is None:
            self._assign = Assign(self.name, Apply(self.op, self.args))
        return self._assign

    @property
    def expr(self) -> str:
        """Its operation as Python source (for reading and debugging)."""
        from .pyprint import python

        return python(self.value)


def _key(arg: Ref | Const) -> str:
    # a constant keyed by its repr: 2 and 2.0, 0.0 and -0.0 are different operands
    return arg.name if isinstance(arg, Ref) else repr(arg.value)


class Tape:
    """The nodes of one trace, in order, one per distinct operation."""

    def __init__(self) -> None:
        self.lines: list[Node] = []
        #: (op, operand keys...) -> the value of that operation
        self.memo: dict[tuple[str, ...], Symbol] = {}
        #: name of a negation's value -> the value negated
        self.negated: dict[str, Symbol] = {}

    def input(self, name: str, level: int) -> Symbol:
        """A symbolic input named ``name`` (``x0``, ``u0``, ``p0``, ...) at ``level``."""
        return Symbol(self, name, level)

    def find(self, op: str, args: tuple[Ref | Const, ...]) -> Symbol | None:
        """The value of ``op(args)`` if the tape recorded it already."""
        return self.memo.get((op, *[_key(a) for a in args]))

    def op(self, op: str, values: tuple[Any, ...]) -> Symbol:
        """Record ``op`` of ``values`` (symbols or numbers), or return the identical node's value."""
        args: list[Ref | Const] = []
        key = [op]
        level = 0
        for v in values:
            if isinstance(v, Symbol):
                if v.tape is not self:
                    raise TraceError("values of two different traces were mixed")
                args.append(v.ref)
                key.append(v.name)
                level = max(level, v.level)
            else:
                c = constant(v)
                args.append(c)
                key.append(repr(c.value))
        memo_key = tuple(key)  # as _key writes them
        hit = self.memo.get(memo_key)
        if hit is not None:
            return hit
        var = Symbol(self, f"v{len(self.lines)}", level)
        self.lines.append(Node(var.name, op, tuple(args), level))
        self.memo[memo_key] = var
        return var

    def negate(self, a: Symbol) -> Symbol:
        """``-a``, or the value ``a`` negates (``-(-x)`` is ``x``)."""
        inner = self.negated.get(a.name)
        if inner is not None:
            return inner
        var = self.op("neg", (a,))
        self.negated[var.name] = a
        return var

    def _inner(self, value: Any) -> Symbol | None:
        return self.negated.get(value.name) if isinstance(value, Symbol) else None

    def binary(self, symbol: str, a: Any, b: Any) -> Any:
        """Record ``a symbol b`` (``symbol`` one of ``+ - * /``), simplified by exact identities only."""
        # negations move outward and cancel, by identities exact in IEEE arithmetic (signed
        # zeros included; ``x - y`` is defined as ``x + (-y)``): x + (-y) = x - y,
        # (-x) + y = y - x, x - (-y) = x + y, (-x) - (-y) = y - x, (-x) * y = -(x * y),
        # (-x) * (-y) = x * y, and the same for ``/``; a chain's signs (the planar robots'
        # joint axis is -y) then cost no operations
        na, nb = self._inner(a), self._inner(b)
        if na is not None or nb is not None:
            if symbol == "+" and nb is not None:
                return self.binary("-", a, nb)
            if symbol == "+" and na is not None:
                return self.binary("-", b, na)
            if symbol == "-" and nb is not None:
                return self.binary("+", a, nb) if na is None else self.binary("-", nb, na)
            if symbol in "*/":
                if na is not None and nb is not None:
                    return self.binary(symbol, na, nb)
                return self.negate(self.binary(symbol, a if na is None else na, b if nb is None else nb))
        # identities that hold exactly in IEEE arithmetic for every x (signed zeros,
        # infinities and NaN included): x - (+0.0), 1.0 * x, x * 1.0, x / 1.0
        if isinstance(a, Symbol) and not isinstance(b, Symbol) and _is(b, 1.0) and symbol in "*/":
            return a
        if isinstance(a, Symbol) and not isinstance(b, Symbol) and _is(b, 0.0) and symbol == "-":
            return a
        if isinstance(b, Symbol) and not isinstance(a, Symbol) and _is(a, 1.0) and symbol == "*":
            return b
        return self.op(symbol, (a, b))

    def needed(self, outputs: list[Any]) -> list[Node]:
        """The nodes that ``outputs`` (symbols or numbers) depend on, in tape order."""
        deps = {ln.name: ln.operands for ln in self.lines}
        seen: set[str] = set()
        todo = [v.name for v in outputs if isinstance(v, Symbol) and v.name in deps]
        while todo:
            name = todo.pop()
            if name not in seen:
                seen.add(name)
                todo.extend(o for o in deps[name] if o in deps)
        return [ln for ln in self.lines if ln.name in seen]


__all__ = ["DESIGN", "STATE", "Node", "Symbol", "Tape", "TraceError", "constant", "expr"]
