"""The Python printer of the intermediate form (:mod:`pendular_envs.ir`).

A constant prints as ``(repr)`` (``repr`` round-trips a float exactly, and the parentheses keep a
negative one an atom), a name as itself or as the register :func:`reuse_names` gave it.

:func:`reuse_names` prints straight-line statements with every target renamed to a register
``r<k>`` that is reused once its value is dead.  Rebinding a register releases the array it held,
so NumPy can recycle hot memory instead of keeping every intermediate of the step alive (at K =
1000 samples the acrobot's 250 live arrays overflowed the cache: 10% slower than the generic
functions; nothing changes for Python floats).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from .ir import Assign, Expr, refs, render


def constant(value: int | float) -> str:
    """A traced constant in Python: ``(repr)``."""
    return f"({value!r})"


def python(expr: Expr, names: Callable[[str], str] | None = None) -> str:
    """``expr`` as Python source, each name written as ``names(name)`` (default: itself)."""
    return render(expr, names or _same, constant)


def _same(name: str) -> str:
    return name


def tup(items: Sequence[str]) -> str:
    """Source of a tuple of ``items`` (one-element tuples included)."""
    return "(" + ", ".join(items) + ("," if items else "") + ")"


@dataclass(frozen=True)
class Registers:
    """Statements printed with registers (:func:`reuse_names`)."""

    #: the statements' lines, indented
    lines: list[str]
    #: target name -> register, for the values read after the statements
    mapping: dict[str, str]

    def name(self, name: str) -> str:
        """The name that holds ``name``'s value after the statements."""
        return self.mapping.get(name, name)

    def python(self, expr: Expr) -> str:
        """``expr`` (read after the statements) as Python source, its names renamed."""
        return python(expr, self.name)


def _template(st: Assign) -> tuple[str, tuple[str, ...]]:
    """``st``'s value printed with a slot ``{}`` per name, and the names in slot order (made once
    per statement, kept in :attr:`~pendular_envs.ir.Assign.template`)."""
    if st.template is None:
        order: list[str] = []

        def slot(name: str) -> str:
            order.append(name)
            return "{}"

        st.template = (render(st.value, slot, constant), tuple(order))
    return st.template


def reuse_names(statements: Iterable[Assign], reads: Iterable[Expr], indent: str = "    ") -> Registers:
    """``statements`` (straight-line) printed with every target renamed to a register ``r<k>``
    that is reused once its value is dead; ``reads``: the expressions the code after them
    evaluates (their values stay live to the end; print them with :meth:`Registers.python`)."""
    statements = list(statements)
    last: dict[str, float] = {}
    for i, st in enumerate(statements):
        for name in st.reads:
            last[name] = i
    for expr in reads:
        for name in refs(expr):
            last[name] = float("inf")  # read after the statements
    mapping: dict[str, str] = {}
    free: list[str] = []
    n_registers = 0
    out = []
    for i, st in enumerate(statements):
        text, order = _template(st)
        text = text.format(*[mapping.get(n, n) for n in order])
        for name in st.reads:
            if last[name] == i and name in mapping:
                free.append(mapping.pop(name))
        if free:
            register = free.pop()
        else:
            register = f"r{n_registers}"
            n_registers += 1
        mapping[st.target] = register
        out.append(f"{indent}{register} = {text}")
    return Registers(out, mapping)


__all__ = ["Registers", "constant", "python", "reuse_names", "tup"]
