"""The intermediate form of the traced kernels: expressions and straight-line statements.

The tracer (:mod:`pendular_envs.tape`) records a system's physics as a sequence of nodes, one
operation each; the forward-mode derivatives (:mod:`pendular_envs.tangents`) add statements of
their own.  Both are made of the objects below, and every generated function (Python,
:mod:`pendular_envs.pyprint`; C, :mod:`pendular_envs.cprint`) is printed from them: no printer
reads another's text.

* an expression (:data:`Expr`) is a :class:`Const` (a Python ``int`` or ``float``), a
  :class:`Ref` (a named value: a state component ``x0``, a control ``u0``, a design field ``p0``,
  a tape value ``v12``, a tangent ``dv12``, a seed ``dx0``) or an :class:`Apply` of one of
  :data:`OPS` to argument expressions;
* a statement is an :class:`Assign` ``target = value``, straight-line: each target is assigned
  once, and reads only inputs and earlier targets;
* :func:`statements_for` walks the statements backwards from the expressions a caller needs
  (dead-code elimination on the nodes); :func:`refs` lists the names an expression reads.

Both targets share the syntax of these operators (C's precedence and associativity of ``+ - *
/`` and unary minus are Python's), so :func:`render` writes the infix form once, with the fewest
parentheses that keep the tree's own grouping (``a - (b - c)`` keeps its parentheses: floating
point is not associative), and a target's printer only says how to write a name and a constant.
So the two targets perform the same operations in the same order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

#: the operations of :class:`Apply` and their arity: the binary arithmetic, unary minus, the
#: calls (``ramp`` is the positive part, :func:`pendular_envs.physics.ramp`; ``ramp_slope`` its
#: derivative, 0 at 0) and ``zero``: the zero tangent ``0.0 * seed`` (an array of the seeds'
#: shape, all directions at once, for an output that does not depend on the inputs)
OPS: dict[str, int] = {"+": 2, "-": 2, "*": 2, "/": 2} | dict.fromkeys(
    ("neg", "sin", "cos", "ramp", "ramp_slope", "zero"), 1
)
#: binding strength of each operation in the printed infix form (higher binds tighter)
_PRECEDENCE = {"+": 1, "-": 1, "*": 2, "/": 2, "neg": 3}
_ATOM = 4


@dataclass(frozen=True, slots=True)
class Const:
    """A numeric constant of the physics (an ``int`` or a finite ``float``, as traced)."""

    value: int | float


@dataclass(frozen=True, slots=True)
class Ref:
    """The value named ``name`` (an input or the target of an earlier :class:`Assign`)."""

    name: str


@dataclass(frozen=True, slots=True)
class Apply:
    """The operation ``op`` (one of :data:`OPS`) applied to ``args``."""

    op: str
    args: tuple[Expr, ...]

    def __post_init__(self) -> None:
        arity = OPS.get(self.op)
        if arity is None:
            raise ValueError(f"op must be one of {sorted(OPS)}, got {self.op!r}")
        if len(self.args) != arity:
            raise ValueError(f"{self.op!r} takes {arity} argument(s), got {len(self.args)}")


Expr = Const | Ref | Apply


@dataclass(frozen=True, slots=True)
class Assign:
    """The statement ``target = value``.  ``tangent``: the target holds a derivative (all input
    directions at once in the Python kernels, one direction per loop pass in C)."""

    target: str
    value: Expr
    tangent: bool = False

    def __str__(self) -> str:  # for reading and debugging: the Python form
        from .pyprint import python

        return f"{self.target} = {python(self.value)}"


def refs(expr: Expr) -> list[str]:
    """The names ``expr`` reads, each once, in the order they first appear when printed."""
    out: dict[str, None] = {}
    todo = [expr]
    while todo:
        e = todo.pop()
        if isinstance(e, Ref):
            out.setdefault(e.name)
        elif isinstance(e, Apply):
            todo.extend(reversed(e.args))
    return list(out)


def statements_for(statements: Iterable[Assign], outputs: Iterable[Expr]) -> list[Assign]:
    """The ``statements`` (straight-line) that the expressions ``outputs`` need, in their order
    (the traced step's body computes the stage cost too; a caller of the next state alone
    evaluates only these)."""
    needed = {name for e in outputs for name in refs(e)}
    kept = []
    for statement in reversed(list(statements)):
        if statement.target in needed:
            kept.append(statement)
            needed.update(refs(statement.value))
    return kept[::-1]


def render(expr: Expr, name: Callable[[str], str], constant: Callable[[int | float], str]) -> str:
    """``expr`` in the infix syntax that Python and C share: ``name(n)`` writes a :class:`Ref`,
    ``constant(v)`` a :class:`Const` (each printer's own), calls as ``f(a)``, the ``zero`` tangent
    as ``(0.0 * seed)``, and parentheses only where the tree's grouping needs them."""

    def go(e: Expr) -> tuple[str, int]:
        if isinstance(e, Ref):
            return name(e.name), _ATOM
        if isinstance(e, Const):
            return constant(e.value), _ATOM
        op, args = e.op, e.args
        if op == "zero":
            return f"(0.0 * {go(args[0])[0]})", _ATOM
        if op == "neg":
            text, level = go(args[0])
            return "-" + (text if level >= _PRECEDENCE["neg"] else f"({text})"), _PRECEDENCE["neg"]
        if op in _PRECEDENCE:
            mine = _PRECEDENCE[op]
            (left, lp), (right, rp) = go(args[0]), go(args[1])
            # left-associative: a left operand of the same strength needs none, a right one does
            left = left if lp >= mine else f"({left})"
            right = right if rp > mine else f"({right})"
            return f"{left} {op} {right}", mine
        return f"{op}({go(args[0])[0]})", _ATOM

    return go(expr)[0]


__all__ = ["OPS", "Apply", "Assign", "Const", "Expr", "Ref", "refs", "render", "statements_for"]
