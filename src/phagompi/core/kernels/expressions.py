"""Element-wise expressions in numexpr syntax, and their translation to CUDA C.

The physics writes each term once, as text (:mod:`phagompi.physics.terms`, the integrators'
updates).  On the CPU numexpr evaluates that text; :func:`to_cuda` turns the same text into the
expression of a CuPy ``ElementwiseKernel``.  The subset understood (and checked, so that an
expression the GPU cannot run fails on the CPU too):

* numbers, variable names, ``+ - * /``, unary ``-``, ``**`` (small integer powers become
  products, by squaring as numexpr does; ``**0.5`` is ``sqrt``; anything else ``pow``);
* comparisons ``< <= > >= == !=``, ``&``, ``|``, ``~`` on comparisons, ``where(c, a, b)``
  (a C ternary);
* the functions of :data:`FUNCTIONS`, on real arguments.

Variables become ``v_<name>`` in C, so that no name can collide with a CUDA function or with
CuPy's reserved kernel names (``i``, ``_ind``...).  Literals take the kernel's real type
(``1.0f`` in float32 kernels), so a float32 kernel never computes in double.
"""

from __future__ import annotations

import ast
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

#: numexpr function -> CUDA C function (real arguments)
FUNCTIONS = {"sqrt": "sqrt", "exp": "exp", "expm1": "expm1", "log": "log", "log1p": "log1p",
             "sin": "sin", "cos": "cos", "tan": "tan", "tanh": "tanh", "arctan": "atan",
             "abs": "fabs"}

_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
_COMPARE = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
_LOGIC = {ast.BitAnd: "&&", ast.BitOr: "||"}
MAX_INTEGER_POWER = 16


class ExpressionError(ValueError):
    """An expression outside the subset that both numexpr and the CUDA translation support."""


@lru_cache(maxsize=None)
def parse(expr):
    """The checked syntax tree of ``expr``."""
    try:
        tree = ast.parse(expr.strip(), mode="eval").body
    except SyntaxError as exc:
        raise ExpressionError(f"cannot parse {expr!r}: {exc.msg}") from None
    _check(tree, expr)
    return tree


def _check(node, expr):
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise ExpressionError(f"{expr!r}: only real number literals are allowed")
    elif isinstance(node, ast.Name):
        if node.id in FUNCTIONS or node.id == "where":
            raise ExpressionError(f"{expr!r}: {node.id} is a function, not a variable")
    elif isinstance(node, ast.BinOp):
        if type(node.op) not in _BINARY and type(node.op) not in _LOGIC \
                and not isinstance(node.op, ast.Pow):
            raise ExpressionError(f"{expr!r}: operator {type(node.op).__name__} is not supported")
        _check(node.left, expr)
        _check(node.right, expr)
    elif isinstance(node, ast.UnaryOp):
        if not isinstance(node.op, (ast.USub, ast.UAdd, ast.Invert)):
            raise ExpressionError(f"{expr!r}: operator {type(node.op).__name__} is not supported")
        _check(node.operand, expr)
    elif isinstance(node, ast.Compare):
        if len(node.ops) != 1 or type(node.ops[0]) not in _COMPARE:
            raise ExpressionError(f"{expr!r}: use one comparison at a time")
        _check(node.left, expr)
        _check(node.comparators[0], expr)
    elif isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.keywords:
            raise ExpressionError(f"{expr!r}: only plain calls of known functions are allowed")
        name, nargs = node.func.id, len(node.args)
        if name == "where":
            if nargs != 3:
                raise ExpressionError(f"{expr!r}: where takes three arguments")
        elif name in FUNCTIONS:
            if nargs != 1:
                raise ExpressionError(f"{expr!r}: {name} takes one argument")
        else:
            raise ExpressionError(f"{expr!r}: unknown function {name}")
        for a in node.args:
            _check(a, expr)
    else:
        raise ExpressionError(f"{expr!r}: {type(node).__name__} is not supported")


@lru_cache(maxsize=None)
def variables(expr):
    """The variable names of ``expr``, in order of first appearance (a tuple; cached, since the
    time step asks for the same few expressions every step)."""
    seen = []

    def walk(node):
        if isinstance(node, ast.Name) and node.id not in seen:
            seen.append(node.id)
        for child in ast.iter_child_nodes(node):
            if not (isinstance(node, ast.Call) and child is node.func):
                walk(child)

    walk(parse(expr))
    return tuple(seen)


def _literal(value, real):
    text = repr(float(value))
    if "e" not in text and "." not in text and "inf" not in text and "nan" not in text:
        text += ".0"
    return text + ("f" if real == "float" else "")


def _power(base, exponent, real):
    """``base ** exponent`` for an integer exponent: numexpr's square-and-multiply order."""
    n = abs(exponent)
    if n == 0:
        return _literal(1, real)
    result, square = None, base
    while True:
        if n & 1:
            result = square if result is None else f"({result} * {square})"
        n >>= 1
        if not n:
            break
        square = f"({square} * {square})"
    return f"({_literal(1, real)} / {result})" if exponent < 0 else result


def _exponent(node):
    """The number of a literal exponent (``2``, ``-1``, ``0.5``), else None."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub) \
            and isinstance(node.operand, ast.Constant):
        return -node.operand.value
    if isinstance(node, ast.Constant):
        return node.value
    return None


@dataclass(frozen=True)
class _Dialect:
    """How one target language writes the pieces of an expression (see :func:`_translate`)."""

    literal: Callable            # float -> text
    name: Callable               # variable name -> text
    functions: dict              # numexpr function -> target function
    logic: dict                  # ast.BitAnd / ast.BitOr -> operator text
    invert: str                  # the prefix of a logical not
    sqrt: str
    power: str                   # general power, with {0} base and {1} exponent
    where: str                   # with {0} condition, {1} if true, {2} if false
    real: str = "double"         # literal type of the integer-power products
    nonpositive_powers: bool = True


def _translate(expr, d):
    """``expr`` written in dialect ``d``: integer powers as products in numexpr's order,
    everything else node by node.  One walker for every target, so they cannot drift apart."""

    def w(node):
        if isinstance(node, ast.Constant):
            return d.literal(node.value)
        if isinstance(node, ast.Name):
            return d.name(node.id)
        if isinstance(node, ast.UnaryOp):
            inner = w(node.operand)
            if isinstance(node.op, ast.USub):
                return f"(-{inner})"
            if isinstance(node.op, ast.Invert):
                return f"({d.invert}{inner})"
            return inner
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, ast.Pow):
                value = _exponent(node.right)
                if value is not None and float(value).is_integer() \
                        and abs(value) <= MAX_INTEGER_POWER:
                    if value <= 0 and not d.nonpositive_powers:
                        raise ExpressionError(f"{expr!r}: no single-precision loop for ** {value}")
                    return _power(w(node.left), int(value), d.real)
                if value == 0.5:
                    return f"{d.sqrt}({w(node.left)})"
                return d.power.format(w(node.left), w(node.right))
            op = _BINARY.get(type(node.op)) or d.logic[type(node.op)]
            return f"({w(node.left)} {op} {w(node.right)})"
        if isinstance(node, ast.Compare):
            return f"({w(node.left)} {_COMPARE[type(node.ops[0])]} {w(node.comparators[0])})"
        if isinstance(node, ast.Call):
            args = [w(a) for a in node.args]
            if node.func.id == "where":
                return d.where.format(*args)
            return f"{d.functions[node.func.id]}({args[0]})"
        raise ExpressionError(f"{expr!r}: cannot translate {type(node).__name__}")  # pragma: no cover

    return w(parse(expr))


def to_cuda(expr, real="double"):
    """The CUDA C expression of ``expr``; ``real`` ('double' or 'float') types its literals."""
    if real not in ("double", "float"):
        raise ValueError(f"real = {real!r}: 'double' or 'float'")
    return _translate(expr, _Dialect(
        literal=lambda v: _literal(v, real), name=lambda n: f"v_{n}", functions=FUNCTIONS,
        logic=_LOGIC, invert="!", sqrt="sqrt", power="pow({0}, {1})",
        where="({0} ? {1} : {2})", real=real))


def _without_sign(node):
    """``X`` when ``node`` is ``-X`` (a leading unary minus, possibly as the first factor of a
    product or quotient), else None.  Exact: IEEE sign flips are."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return node.operand
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Mult, ast.Div)):
        left = _without_sign(node.left)
        if left is not None:
            return ast.BinOp(left=left, op=node.op, right=node.right)
    return None


@lru_cache(maxsize=256)
def fused_sum(terms):
    """One expression for the sum of the expressions ``terms`` (a tuple), with each negated
    term after the first subtracted instead of negated and added: bit-for-bit the same sum,
    one operation fewer per such term."""
    if not terms:
        raise ExpressionError("fused_sum of no terms")
    text = f"({ast.unparse(parse(terms[0]))})"
    for term in terms[1:]:
        stripped = _without_sign(parse(term))
        if stripped is None:
            text += f" + ({ast.unparse(parse(term))})"
        else:
            text += f" - ({ast.unparse(stripped)})"
    parse(text)
    return text


#: numexpr function -> Python (numba-compilable) function
PY_FUNCTIONS = {"sqrt": "math.sqrt", "exp": "math.exp", "expm1": "math.expm1", "log": "math.log",
                "log1p": "math.log1p", "sin": "math.sin", "cos": "math.cos", "tan": "math.tan",
                "tanh": "math.tanh", "arctan": "math.atan", "abs": "abs"}


def to_python(expr, arrays, single=False):
    """The scalar Python expression of ``expr`` at element ``i`` (for a compiled loop): a name
    in ``arrays`` becomes ``a_<name>[i]``, any other ``s_<name>``; ``single``: literals are
    float32 (``np.float32(...)``), so a float32 loop never computes in double.  Integer powers become
    products in numexpr's order, so the loop computes the same operations as numexpr."""

    return _translate(expr, _Dialect(
        literal=(lambda v: f"np.float32({float(v)!r})") if single else (lambda v: repr(float(v))),
        name=lambda n: f"a_{n}[i]" if n in arrays else f"s_{n}", functions=PY_FUNCTIONS,
        logic={ast.BitAnd: "and", ast.BitOr: "or"}, invert="not ", sqrt="math.sqrt",
        power="({0} ** {1})", where="({1} if {0} else {2})", nonpositive_powers=not single))
