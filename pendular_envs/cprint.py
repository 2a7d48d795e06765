"""The C printer of the intermediate form (:mod:`pendular_envs.ir`).

Operation for operation what the Python printer (:mod:`pendular_envs.pyprint`) writes: the same
tree in the same infix syntax (:func:`pendular_envs.ir.render`), so a compiled kernel performs the
Python kernel's floating-point operations in the same order (``-ffp-contract=off``: no fused
multiply-adds, :mod:`pendular_envs.ckernels`).  Two differences of the languages only:

* an ``int`` constant is written as the ``double`` Python makes of it in mixed arithmetic
  (``(2)`` -> ``(2.0)``: C's ``2 / x`` would be the same, ``1 / 2`` would not);
* tangents (``arrays``: the names that hold all input directions at once in Python) are indexed
  ``[k]``: C computes one direction per pass of a loop over ``k``.
"""

from __future__ import annotations

from collections.abc import Iterable

from .ir import Assign, Expr, render


def constant(value: int | float) -> str:
    """A traced constant in C: a float's ``repr`` (exact), an ``int`` as a ``double``."""
    return f"({value}.0)" if isinstance(value, int) else f"({value!r})"


def c_expression(expr: Expr, arrays: frozenset[str] = frozenset(), index: str = "k") -> str:
    """``expr`` in C, the names in ``arrays`` indexed by ``index``."""
    if isinstance(expr, str):
        raise TypeError("c_expression: expr must be an expression of pendular_envs.ir (Const, Ref, Apply), got a str")
    return render(expr, lambda name: f"{name}[{index}]" if name in arrays else name, constant)


def c_statements(statements: Iterable[Assign], arrays: frozenset[str] = frozenset()) -> list[str]:
    """The statements as C declarations ``const double name = expr;``.

    ``arrays``: names of tangents (all directions at once): a statement assigning one becomes a
    loop over the directions ``k < ND`` (the C source defines ``ND``), and every tangent it reads
    is indexed ``[k]``.
    """
    out = []
    for st in statements:
        if not isinstance(st, Assign):
            raise TypeError(f"c_statements: statements must be pendular_envs.ir.Assign, got {type(st).__name__}")
        if st.target in arrays:
            indexed = c_expression(st.value, arrays)
            out.append(f"double {st.target}[ND]; for (int k = 0; k < ND; k++) {st.target}[k] = {indexed};")
        else:
            out.append(f"const double {st.target} = {c_expression(st.value)};")
    return out


__all__ = ["c_expression", "c_statements", "constant"]
