"""The safe template evaluator of sweep specs: ``{2 * lambda}`` to a TOML literal.

Templates in ``set`` and ``overrides`` entries hold arithmetic expressions
(``+ - * / ** // %``, ``sqrt sin cos tan radians degrees abs min max round``,
``pi``) of named values; :func:`render_template` evaluates each ``{expr}`` on the
parsed syntax tree (no attribute access, no builtins) and inserts the value as
a TOML literal. Every intermediate value is bounded (integers to
:data:`_MAX_INT_BITS` bits, strings to :data:`_MAX_TEXT` characters, floats
finite) and a power is refused before it is computed when its result would
exceed the bound, so a template such as ``{9**9**9**9}`` is one error line,
not a hang.
"""

from __future__ import annotations

import ast
import json
import math
import operator
import re
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

__all__ = ["as_tuples", "clean_float", "render_template"]

_TEMPLATE_RE = re.compile(r"\{([^{}]*)\}")

#: Largest integer (in bits) and string (in characters) an expression may produce.
_MAX_INT_BITS = 256
_MAX_TEXT = 1000
#: Longest expression between braces.
_MAX_EXPR = 500


def _power(base: Any, exponent: Any) -> Any:
    """``base ** exponent``, refused before computing when the result would be too large."""
    if isinstance(base, int) and isinstance(exponent, int) and exponent > 0 and abs(base) > 1:
        if exponent * math.log2(abs(base)) > _MAX_INT_BITS:
            raise ValueError(f"{base}**{exponent} is too large (more than {_MAX_INT_BITS} bits)")
    try:
        return operator.pow(base, exponent)
    except OverflowError:
        raise ValueError(f"{base}**{exponent} overflows") from None


def _bounded(value: Any) -> Any:
    """``value`` if it is within the evaluator's bounds."""
    if isinstance(value, bool):
        return value
    if isinstance(value, int) and value.bit_length() > _MAX_INT_BITS:
        raise ValueError(f"an integer of {value.bit_length()} bits is too large "
                         f"(at most {_MAX_INT_BITS})")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"the value {value} is not finite")
    if isinstance(value, complex):
        raise ValueError(f"the value {value} is not a real number")
    if isinstance(value, str) and len(value) > _MAX_TEXT:
        raise ValueError(f"a text of {len(value)} characters is too long (at most {_MAX_TEXT})")
    if isinstance(value, list) and len(value) > _MAX_TEXT:
        raise ValueError(f"a list of {len(value)} items is too long (at most {_MAX_TEXT})")
    return value


def _times(a: Any, b: Any) -> Any:
    """``a * b``; a text or list repeated is bounded before it is built."""
    for seq, n in ((a, b), (b, a)):
        if isinstance(seq, str | list) and isinstance(n, int) and len(seq) * n > _MAX_TEXT:
            raise ValueError(f"repeating {type(seq).__name__} {n} times is too long")
    return operator.mul(a, b)


_BINOPS: dict[type[ast.operator], Callable[[Any, Any], Any]] = {
    ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: _times,
    ast.Div: operator.truediv, ast.Pow: _power, ast.FloorDiv: operator.floordiv,
    ast.Mod: operator.mod,
}
_FUNCS: dict[str, Callable[..., Any]] = {
    "sqrt": math.sqrt, "sin": math.sin, "cos": math.cos, "tan": math.tan,
    "radians": math.radians, "degrees": math.degrees, "abs": abs, "min": min, "max": max,
    "round": round,
}


def _eval_node(node: ast.AST, names: Mapping[str, Any]) -> Any:
    if isinstance(node, ast.Expression):
        return _eval_node(node.body, names)
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float | str):
        return node.value
    if isinstance(node, ast.Name):
        if node.id not in names:
            raise ValueError(f"unknown name {node.id!r} (known: {', '.join(sorted(names))})")
        return names[node.id]
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        left, right = _eval_node(node.left, names), _eval_node(node.right, names)
        try:
            return _bounded(_BINOPS[type(node.op)](left, right))
        except (TypeError, ZeroDivisionError, OverflowError) as exc:
            raise ValueError(f"cannot compute {left!r} {type(node.op).__name__} {right!r}: "
                             f"{exc}") from None
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        value = _eval_node(node.operand, names)
        if isinstance(value, str):
            raise ValueError(f"cannot negate the text {value!r}")
        return -value if isinstance(node.op, ast.USub) else +value
    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id in _FUNCS and not node.keywords):
        args = [_eval_node(a, names) for a in node.args]
        try:
            return _bounded(_FUNCS[node.func.id](*args))
        except (TypeError, ValueError, OverflowError) as exc:
            raise ValueError(f"{node.func.id}({', '.join(map(repr, args))}): {exc}") from None
    if isinstance(node, ast.List | ast.Tuple):
        return [_eval_node(e, names) for e in node.elts]
    raise ValueError(f"unsupported expression element {ast.dump(node)[:40]}")


def _evaluate(expr: str, names: Mapping[str, Any]) -> Any:
    """Value of an arithmetic template expression (no attribute access, no builtins)."""
    if len(expr) > _MAX_EXPR:
        raise ValueError(f"expression of {len(expr)} characters is too long "
                         f"(at most {_MAX_EXPR})")
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except (SyntaxError, RecursionError, MemoryError):
        raise ValueError(f"invalid expression {{{expr}}}") from None
    return _eval_node(tree, {**names, "pi": math.pi})


def _toml_literal(value: Any) -> str:
    """``value`` as a TOML literal (floats to 12 significant digits)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return format(float(value), ".12g")
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_literal(v) for v in value) + "]"
    raise ValueError(f"value {value!r} ({type(value).__name__}): not a number, string or list")


def render_template(template: str, names: Mapping[str, Any]) -> str:
    def repl(match: re.Match[str]) -> str:
        return _toml_literal(_evaluate(match.group(1), names))

    return _TEMPLATE_RE.sub(repl, template)


def as_tuples(value: Any) -> Any:
    """Lists (TOML arrays) to tuples, recursively (the settings want tuples)."""
    if isinstance(value, list | tuple):
        return tuple(as_tuples(v) for v in value)
    return value


def clean_float(value: Any) -> Any:
    if isinstance(value, float | np.floating):
        return float(format(float(value), ".12g"))
    if isinstance(value, np.integer):
        return int(value)
    return value
