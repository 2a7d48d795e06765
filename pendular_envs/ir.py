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


class Const:
    """A numeric constant of the physics (an ``int`` or a finite ``float``, as traced)."""

    __slots__ = ("value",)

    def __init__(self, value: int | float) -> None:
        self.value = value

    def __eq__(self, other: object) -> bool:  # 2 and 2.0, 0.0 and -0.0 are different constants
        return isinstance(other, Const) and repr(self.value) == repr(other.value)

    def __hash__(self) -> int:
        return hash(repr(self.value))

    def __repr__(self) -> str:
        return f"Const({self.value!r})"


class Ref:
    """The value named ``name`` (an input or the target of an earlier :class:`Assign`)."""

    __slots__ = ("name",)

    def __init__(self, name: str) -> None:
        self.name = name

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Ref) and self.name == other.name

    def __hash__(self) -> int:
        return hash(("ref", self.name))

    def __repr__(self) -> str:
        return f"Ref({self.name!r})"


class Apply:
    """The operation ``op`` (one of :data:`OPS`) applied to ``args``."""

    __slots__ = ("op", "args")

    def __init__(self, op: str, args: tuple[Expr, ...]) -> None:
        arity = OPS.get(op)
        if arity is None:
            raise ValueError(f"op must be one of {sorted(OPS)}, got {op!r}")
        if len(args) != arity:
            raise ValueError(f"{op!r} takes {arity} argument(s), got {len(args)}")
        self.op = op
        self.args = args

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Apply) and self.op == other.op and self.args == other.args

    def __hash__(self) -> int:
        return hash((self.op, self.args))

    def __repr__(self) -> str:
        return f"Apply({self.op!r}, {self.args!r})"


Expr = Const | Ref | Apply


class Assign:
    """The statement ``target = value``.  ``tangent``: the target holds a derivative (all input
    directions at once in the Python kernels, one direction per loop pass in C).  ``reads``: the
    names ``value`` reads (:func:`refs`).  Statements are not changed once made: the Python
    printer keeps its form of one in ``template`` (:func:`pendular_envs.pyprint.reuse_names`
    prints a statement in several functions, each with its own registers)."""

    __slots__ = ("target", "value", "tangent", "reads", "template")

    def __init__(self, target: str, value: Expr, tangent: bool = False) -> None:
        self.target = target
        self.value = value
        self.tangent = tangent
        self.reads: tuple[str, ...] = tuple(refs(value))
        self.template: tuple[str, tuple[str, ...]] | None = None

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Assign)
            and (self.target, self.tangent) == (other.target, other.tangent)
            and self.value == other.value
        )

    def __hash__(self) -> int:
        return hash((self.target, self.value))

    def __repr__(self) -> str:
        return f"Assign({self.target!r}, {self.value!r}, tangent={self.tangent})"

    def __str__(self) -> str:  # for reading and debugging: the Python form
        from .pyprint import python

        return f"{self.target} = {python(self.value)}"


def refs(expr: Expr) -> list[str]:
    """The names ``expr`` reads, each once, in the order they first appear when printed."""
    if isinstance(expr, Ref):
        return [expr.name]
    if isinstance(expr, Const):
        return []
    out: list[str] = []
    for arg in expr.args:  # a few names at most: a list is the fastest set
        for name in [arg.name] if isinstance(arg, Ref) else refs(arg):
            if name not in out:
                out.append(name)
    return out


def statements_for(statements: Iterable[Assign], outputs: Iterable[Expr]) -> list[Assign]:
    """The ``statements`` (straight-line) that the expressions ``outputs`` need, in their order
    (the traced step's body computes the stage cost too; a caller of the next state alone
    evaluates only these)."""
    needed = {name for e in outputs for name in refs(e)}
    kept = []
    for statement in reversed(list(statements)):
        if statement.target in needed:
            kept.append(statement)
            needed.update(statement.reads)
    return kept[::-1]


def render(expr: Expr, name: Callable[[str], str], constant: Callable[[int | float], str]) -> str:
    """``expr`` in the infix syntax that Python and C share: ``name(n)`` writes a :class:`Ref`,
    ``constant(v)`` a :class:`Const` (each printer's own), calls as ``f(a)``, the ``zero`` tangent
    as ``(0.0 * seed)``, and parentheses only where the tree's grouping needs them."""
    return _render(expr, name, constant)[0]


def _render(e: Expr, name: Callable[[str], str], constant: Callable[[int | float], str]) -> tuple[str, int]:
    """:func:`render` and the binding strength of the printed form's outermost operation."""
    if isinstance(e, Ref):
        return name(e.name), _ATOM
    if isinstance(e, Const):
        return constant(e.value), _ATOM
    op, args = e.op, e.args
    if op == "zero":
        return f"(0.0 * {_render(args[0], name, constant)[0]})", _ATOM
    if op == "neg":
        text, level = _render(args[0], name, constant)
        # an atom bare, anything else in parentheses: ``-(-a)``, as ``--a`` is C's decrement
        return "-" + (text if level == _ATOM else f"({text})"), _PRECEDENCE["neg"]
    mine = _PRECEDENCE.get(op)
    if mine is None:  # a call
        return f"{op}({_render(args[0], name, constant)[0]})", _ATOM
    (left, lp), (right, rp) = _render(args[0], name, constant), _render(args[1], name, constant)
    # left-associative: a left operand of the same strength needs no parentheses, a right one does
    left = left if lp >= mine else f"({left})"
    right = right if rp > mine else f"({right})"
    return f"{left} {op} {right}", mine


__all__ = ["OPS", "Apply", "Assign", "Const", "Expr", "Ref", "refs", "render", "statements_for"]
