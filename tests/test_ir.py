"""The intermediate form of the traced kernels (pendular_envs.ir) and its two printers.

Oracles: an independent evaluator of the expression trees (the printed Python must give its bits,
so the printer's parentheses keep the tree's grouping); the previous text-to-C rule (regular
expressions over the Python text, kept here only as an independent translation) for every
statement of the six robots' traces; executing the statements (dead-code elimination and register
allocation must not change a value, and every kept statement must be needed).
"""

from __future__ import annotations

import hashlib
import itertools
import math
import os
import re
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from pendular_envs import ROBOTS, System
from pendular_envs.cprint import c_expression, c_statements
from pendular_envs.ir import Apply, Assign, Const, Expr, Ref, refs, statements_for
from pendular_envs.kernels import kernels
from pendular_envs.pyprint import python, reuse_names

SIX = ("pendulum", "acrobot", "pendubot", "cartpole", "double_pendulum", "furuta")


def _evaluate(expr: Expr, env: dict[str, float]) -> float:
    """The tree's value, operation by operation (no printing involved)."""
    if isinstance(expr, Const):
        return float(expr.value)
    if isinstance(expr, Ref):
        return env[expr.name]
    args = [_evaluate(a, env) for a in expr.args]
    ops = {
        "+": lambda a, b: a + b,
        "-": lambda a, b: a - b,
        "*": lambda a, b: a * b,
        "/": lambda a, b: a / b,
        "neg": lambda a: -a,
        "sin": math.sin,
        "cos": math.cos,
        "ramp": lambda a: max(a, 0.0),
        "zero": lambda a: 0.0 * a,
    }
    return ops[expr.op](*args)


def _bits(value: float) -> bytes:
    return struct.pack("<d", value)


def _trees(depth: int) -> list[Expr]:
    """Every tree of ``+ - * /`` and unary minus over ``a``, ``b``, ``c`` up to ``depth``."""
    leaves: list[Expr] = [Ref("a"), Ref("b"), Ref("c"), Const(3)]
    if depth == 0:
        return leaves
    smaller = _trees(depth - 1)
    out = list(leaves) + [Apply("neg", (t,)) for t in smaller[:8]]
    for op in "+-*/":
        out += [Apply(op, (x, y)) for x, y in itertools.product(smaller[:10], repeat=2)]
    return out


def test_printed_python_keeps_the_trees_grouping() -> None:
    # floating point is not associative: a - (b - c), a / (b * c), -(a * b) / c must print with
    # the parentheses that give the tree's own order of operations, bit for bit
    env = {"a": 0.1, "b": 0.7, "c": 1.0 / 3.0}
    trees = _trees(2)
    assert len(trees) > 400
    for tree in trees:
        text = python(tree)
        got = eval(text, {}, dict(env))  # noqa: S307 - our own printed expression
        assert _bits(got) == _bits(_evaluate(tree, env)), text
    sub = Apply("-", (Ref("a"), Apply("-", (Ref("b"), Ref("c")))))
    assert python(sub) == "a - (b - c)" and python(Apply("-", (sub.args[1], Ref("a")))) == "b - c - a"
    assert python(Apply("/", (Apply("neg", (Apply("*", (Ref("a"), Ref("b"))),)), Ref("c")))) == "-(a * b) / c"
    assert c_expression(Apply("neg", (Apply("neg", (Ref("a"),)),))) == "-(-a)"  # not C's decrement --a


def test_c_printer_writes_the_python_printers_operations() -> None:
    # C's precedence of + - * / and unary minus is Python's: the same text but for the constants
    # (an int as the double Python makes of it) and the indexed tangents
    tree = Apply("+", (Apply("*", (Ref("dv1"), Const(2))), Apply("/", (Ref("v0"), Const(-0.5)))))
    assert python(tree) == "dv1 * (2) + v0 / (-0.5)"
    assert c_expression(tree) == "dv1 * (2.0) + v0 / (-0.5)"
    assert c_expression(tree, frozenset({"dv1"})) == "dv1[k] * (2.0) + v0 / (-0.5)"
    assert c_expression(Apply("zero", (Ref("dx0"),)), frozenset({"dx0"})) == "(0.0 * dx0[k])"
    st = Assign("dv2", tree, tangent=True)
    assert c_statements([st], frozenset({"dv1", "dv2"})) == [
        "double dv2[ND]; for (int k = 0; k < ND; k++) dv2[k] = dv1[k] * (2.0) + v0 / (-0.5);"
    ]
    assert c_statements([Assign("v3", Apply("sin", (Ref("x0"),)))]) == ["const double v3 = sin(x0);"]


def test_printers_refuse_text_and_unknown_operations() -> None:
    with pytest.raises(TypeError, match="expr must be an expression"):
        c_expression("v0 * (2)")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="statements must be pendular_envs.ir.Assign, got str"):
        c_statements(["v0 = x0 * (2)"])  # type: ignore[list-item]
    with pytest.raises(ValueError, match=r"op must be one of .*, got 'pow'"):
        Apply("pow", (Ref("a"), Const(2)))
    with pytest.raises(ValueError, match="'sin' takes 1 argument"):
        Apply("sin", (Ref("a"), Ref("b")))


_IDENTIFIER = re.compile(r"[A-Za-z_]\w*")
_INTEGER = re.compile(r"\((-?\d+)\)")


def _c_from_text(text: str, arrays: frozenset[str] = frozenset()) -> str:
    """The previous generator's rule, text to text: an independent translation to compare with."""
    text = _INTEGER.sub(r"(\1.0)", text)
    return _IDENTIFIER.sub(lambda m: f"{m.group(0)}[k]" if m.group(0) in arrays else m.group(0), text)


@pytest.mark.parametrize("robot", SIX)
def test_c_printed_from_the_nodes_is_the_python_text_translated(robot: str) -> None:
    code = kernels(System(ROBOTS[robot], ROBOTS[robot].constants_cls()), "math").step_code  # type: ignore[union-attr]
    statements = [*code.body, *code.final_body, *code.jvp_body, *code.final_jvp_body]
    assert len(statements) > 20 and any(st.tangent for st in statements)
    for st in statements:
        arrays = code.tangents if st.tangent else frozenset()
        assert c_expression(st.value, arrays) == _c_from_text(python(st.value), arrays), st
    outputs = [*code.next_state, code.stage, code.final, *code.jvp_next_state, code.jvp_stage, code.final_jvp]
    for e in outputs:
        assert c_expression(e, code.tangents) == _c_from_text(python(e), code.tangents)


def _run(lines: list[str], env: dict[str, float]) -> dict[str, float]:
    scope = {"sin": math.sin, "cos": math.cos, **env}
    exec("\n".join(line.strip() for line in lines), {}, scope)  # noqa: S102 - our own printed statements
    return scope


def test_statements_for_keeps_exactly_what_the_outputs_need() -> None:
    code = kernels(System(ROBOTS["acrobot"], ROBOTS["acrobot"].constants_cls()), "math").step_code  # type: ignore[union-attr]
    kept = statements_for(code.body, code.next_state)
    assert 0 < len(kept) < len(code.body)  # the stage cost's statements are dropped
    assert [st.target for st in kept] == [st.target for st in code.body if st in kept]  # in order
    env = {"x0": 0.3, "x1": -1.2, "x2": 0.5, "x3": 2.0, "u0": 0.7}
    h = kernels(System(ROBOTS["acrobot"], ROBOTS["acrobot"].constants_cls()), "math")  # type: ignore[union-attr]
    assert h is not None
    env |= dict(zip(code.carried, h.hoist(ROBOTS["acrobot"].design_cls())))
    full, lean = _run([str(st) for st in code.body], env), _run([str(st) for st in kept], env)
    for e in code.next_state:
        assert _bits(_evaluate(e, lean)) == _bits(_evaluate(e, full))
    # each kept statement is needed: without it a later statement or an output reads an unknown name
    reads = {name for e in code.next_state for name in refs(e)}
    for i, st in enumerate(kept):
        later = {name for other in kept[i + 1 :] for name in refs(other.value)} | reads
        assert st.target in later, st


def test_registers_reuse_dead_values_only() -> None:
    # the register-allocated statements compute what the statements with their own names compute
    system = System(ROBOTS["furuta"], ROBOTS["furuta"].constants_cls())
    k = kernels(system, "math")
    assert k is not None
    code = k.step_code
    env = {f"x{i}": 0.1 * (i + 1) for i in range(code.nx)} | {"u0": 0.4}
    env |= dict(zip(code.carried, k.hoist(ROBOTS["furuta"].design_cls())))
    # the outputs, and early values read after the statements too (their registers must not be reused)
    reads = (code.stage, *code.next_state, Ref(code.body[3].target), Ref(code.body[len(code.body) // 2].target))
    regs = reuse_names(code.body, reads)
    registers = {line.split(" = ", 1)[0].strip() for line in regs.lines}
    assert len(registers) < len(code.body) / 10
    named, renamed = _run([str(st) for st in code.body], env), _run(regs.lines, env)
    for e in reads:
        assert _bits(eval(regs.python(e), {}, renamed)) == _bits(_evaluate(e, named))  # noqa: S307


def test_the_generator_reads_no_text() -> None:
    # the tracer, the intermediate form and its printers work on nodes: no regular expressions
    root = Path(__file__).resolve().parents[1] / "pendular_envs"
    for name in ("kernels", "ir", "tape", "tangents", "pyprint", "cprint", "cost_hessians"):
        source = (root / f"{name}.py").read_text()
        assert not re.search(r"^\s*(import re|from re import)", source, re.M), name
        assert len(source.splitlines()) < 800, name


def test_the_printed_python_is_the_same_in_every_process() -> None:
    # the register allocator frees registers in the statements' own order (the previous one used a
    # set's order, so the numbering changed with PYTHONHASHSEED)
    script = (
        "import hashlib; from pendular_envs import ROBOTS, System; from pendular_envs.kernels import trace_source;"
        "_, v, j = trace_source(System(ROBOTS['acrobot'], ROBOTS['acrobot'].constants_cls()));"
        "print(hashlib.sha256((v + j).encode()).hexdigest())"
    )
    digests = set()
    for seed in ("0", "1", "2"):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
        digests.add(proc.stdout.strip())
    assert len(digests) == 1 and len(next(iter(digests))) == len(hashlib.sha256().hexdigest())
