"""Forward-mode derivatives of traced nodes, as statements of the intermediate form.

Every node is followed by the statement of its tangent, by the plain chain rule:
``d(a b) = da b + a db``, ``d(a / b) = (da - (a / b) db) / b``, ``d sin a = cos a da``,
``d cos a = -(sin a) da``, ``d ramp(a) = [a > 0] da``.  Tangents carry every input direction at
once (a leading axis in the Python kernels; one pass of a loop over the directions in C), so
each statement costs a few array operations whatever the number of directions.

Structural zeros: a value with no entry in the ``tangents`` map (a design-only value, a constant)
has a zero tangent, and no statement is written for it or for the terms it would contribute
(``d(a b)`` with ``db`` zero is ``da b``); a tangent equal to one operand's (``d(a + c)`` with
``c`` constant) is that operand's name, with no statement.  An output that does not depend on
the inputs at all gets the explicit zero tangent :func:`tangent_of` writes (``0.0 * dx0``, an
array of the seeds' shape).
"""

from __future__ import annotations

from typing import Any

from .ir import Apply, Assign, Const, Expr, Ref
from .tape import Node, Symbol, Tape


def _mul(a: Expr, b: Expr) -> Apply:
    return Apply("*", (a, b))


def _chain_rule(ln: Node, da: Ref | None, db: Ref | None, helper: str) -> Expr:
    """The tangent of node ``ln`` from its operands' tangents ``da``, ``db`` (``None``: zero, not
    both) and, for ``sin``/``cos``/``ramp``, the name of the helper value it multiplies by."""
    a = ln.args[0]
    k = ln.op
    if k in ("+", "-"):
        if da is not None and db is not None:
            return Apply(k, (da, db))
        if da is not None:
            return da
        assert db is not None
        return db if k == "+" else Apply("neg", (db,))
    if k == "*":
        b = ln.args[1]
        if da is not None and db is not None:
            return Apply("+", (_mul(da, b), _mul(a, db)))
        return _mul(da, b) if da is not None else _mul(a, _known(db))
    if k == "/":
        b, quotient = ln.args[1], Ref(ln.name)
        if da is not None and db is not None:
            return Apply("/", (Apply("-", (da, _mul(quotient, db))), b))
        if da is not None:
            return Apply("/", (da, b))
        return Apply("/", (Apply("neg", (_mul(quotient, _known(db)),)), b))
    if k == "neg":
        return Apply("neg", (_known(da),))
    if k in ("ramp", "sin"):  # [a > 0] da, cos(a) da
        return _mul(Ref(helper), _known(da))
    return Apply("neg", (_mul(Ref(helper), _known(da)),))  # cos: -(sin(a) da)


def _tangent(arg: Ref | Const, tangents: dict[str, str]) -> Ref | None:
    """The tangent of an operand (``None``: zero, a constant or a value with no tangent)."""
    return Ref(tangents[arg.name]) if isinstance(arg, Ref) and arg.name in tangents else None


def _known(tangent: Ref | None) -> Ref:
    assert tangent is not None, "a unary operation's tangent needs its operand's"
    return tangent


def tangent_statements(nodes: list[Node], tangents: dict[str, str], tape: Tape) -> list[Assign]:
    """The statements of ``nodes`` interleaved with those of their tangents.

    ``tangents`` maps a value's name to its tangent's (the seeds of the inputs on entry; values
    missing from it have zero tangent) and is updated.  The value statements (``tangent`` false)
    never read a tangent; helper values (``cos_v3`` for ``d sin v3``, ``pos_v3`` for ``d ramp``)
    are value statements too.
    """
    out: list[Assign] = []
    done = set(tangents)
    for ln in nodes:
        out.append(ln.assign)
        done.add(ln.name)
        da = _tangent(ln.args[0], tangents)
        db = _tangent(ln.args[1], tangents) if len(ln.args) > 1 else None
        if da is None and db is None:
            continue
        helper = ""
        a = ln.args[0]
        if ln.op == "ramp":
            helper = f"pos_{ln.name}"
            out.append(Assign(helper, Apply("ramp_slope", (a,))))
        elif ln.op in ("sin", "cos"):  # reuse the other function's value where the trace computed it already
            other = "cos" if ln.op == "sin" else "sin"
            hit = tape.find(other, (a,))
            if hit is not None and hit.name in done:
                helper = hit.name
            else:
                helper = f"{other}_{ln.name}"
                out.append(Assign(helper, Apply(other, (a,))))
        expr = _chain_rule(ln, da, db, helper)
        if isinstance(expr, Ref):  # the tangent of one operand: no statement
            tangents[ln.name] = expr.name
        else:
            tangents[ln.name] = f"d{ln.name}"
            out.append(Assign(f"d{ln.name}", expr, tangent=True))
    return out


def tangent_of(value: Any, tangents: dict[str, str], seed: str = "dx0") -> Expr:
    """The tangent of a traced output: its tangent's name, or the zero tangent ``0.0 * seed``
    for a value that does not depend on the inputs."""
    if isinstance(value, Symbol) and value.name in tangents:
        return Ref(tangents[value.name])
    return Apply("zero", (Ref(seed),))


__all__ = ["tangent_of", "tangent_statements"]
