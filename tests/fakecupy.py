"""A stand-in for the part of CuPy that phagompi uses, built on numpy, for machines without a GPU.

* "Device" arrays are :class:`DeviceArray`, a numpy subclass; ``asarray`` of a host array and
  ``asnumpy`` count the transfers (:data:`TRANSFERS`), so a test can check that fields stay on
  the device while a run steps.
* ``ElementwiseKernel`` does not run the expression phagompi translated from: it parses the
  generated CUDA C operation (a small C-expression grammar, :func:`c_to_numpy`) and evaluates
  that with numpy.  That is an independent reading of the generated source, so the tests that
  compare it with numexpr check the translation.  Array arguments must be device arrays of
  exactly the declared dtype, as a real kernel requires.
* ``fft`` is numpy.fft on device arrays, ``cuda.runtime.getDeviceCount`` reports one device,
  ``get_default_memory_pool`` has the three methods phagompi calls.

Use :func:`install` (a pytest ``monkeypatch``) to make ``import cupy`` return this module.
"""

from __future__ import annotations

import re
import sys
import types

import numpy

TRANSFERS = {"to_device": 0, "to_host": 0}


class DeviceArray(numpy.ndarray):
    """A numpy array that stands for device memory."""


def _dev(a):
    return a.view(DeviceArray) if isinstance(a, numpy.ndarray) else a


def _require_device(a, what):
    if isinstance(a, numpy.ndarray) and not isinstance(a, DeviceArray):
        raise TypeError(f"{what}: a host numpy array was passed where CuPy needs a device array")


# ---------------------------------------------------------------------------- the module
def asarray(a, dtype=None):
    if not isinstance(a, DeviceArray):
        TRANSFERS["to_device"] += 1
    return _dev(numpy.array(a, dtype=dtype, copy=not isinstance(a, DeviceArray) or None))


def asnumpy(a):
    TRANSFERS["to_host"] += 1
    return numpy.array(a).view(numpy.ndarray)


def ascontiguousarray(a, dtype=None):
    _require_device(a, "ascontiguousarray")
    return _dev(numpy.ascontiguousarray(a, dtype=dtype))


def _creator(f):
    return lambda *args, **kw: _dev(f(*args, **kw))


class _FFT:
    @staticmethod
    def rfftn(a, s=None, axes=None, norm=None):
        _require_device(a, "fft.rfftn")
        return _dev(numpy.fft.rfftn(a, s=s, axes=axes, norm=norm))

    @staticmethod
    def irfftn(a, s=None, axes=None, norm=None):
        _require_device(a, "fft.irfftn")
        return _dev(numpy.fft.irfftn(a, s=s, axes=axes, norm=norm))


class CUDARuntimeError(RuntimeError):
    pass


class _Runtime:
    CUDARuntimeError = CUDARuntimeError

    FREE, TOTAL = 16 * 2 ** 30, 16 * 2 ** 30     # bytes (a test may set FREE smaller)

    @staticmethod
    def getDeviceCount():  # noqa: N802
        return 1

    def memGetInfo(self):  # noqa: N802
        return self.FREE, self.TOTAL


class _Device:
    def __init__(self, index=0):
        self.id = index

    def synchronize(self):
        pass


class _MemoryPool:
    def used_bytes(self):
        return 0

    def total_bytes(self):
        return 0

    def free_all_blocks(self):
        pass


_POOL = _MemoryPool()


def get_default_memory_pool():
    return _POOL


# ---------------------------------------------------------------------------- C expressions
_TOKEN = re.compile(r"\s*(?:(?P<num>\d+\.\d*(?:[eE][-+]?\d+)?f?|\d+(?:[eE][-+]?\d+)f?|\d+)"
                    r"|(?P<name>[A-Za-z_]\w*)|(?P<op>&&|\|\||<=|>=|==|!=|[-+*/()<>!?:,]))")

_C_FUNCTIONS = {"sqrt": numpy.sqrt, "exp": numpy.exp, "expm1": numpy.expm1, "log": numpy.log,
                "log1p": numpy.log1p, "sin": numpy.sin, "cos": numpy.cos, "tan": numpy.tan,
                "tanh": numpy.tanh, "atan": numpy.arctan, "fabs": numpy.abs, "pow": numpy.power}
_BINARY = {"||": (1, numpy.logical_or), "&&": (2, numpy.logical_and),
           "==": (3, numpy.equal), "!=": (3, numpy.not_equal),
           "<": (4, numpy.less), "<=": (4, numpy.less_equal), ">": (4, numpy.greater),
           ">=": (4, numpy.greater_equal),
           "+": (5, numpy.add), "-": (5, numpy.subtract),
           "*": (6, numpy.multiply), "/": (6, numpy.divide)}


def _tokens(src):
    pos, out = 0, []
    src = src.rstrip()
    while pos < len(src):
        m = _TOKEN.match(src, pos)
        if not m or m.end() == pos:
            raise SyntaxError(f"cannot read C at {src[pos:pos + 20]!r}")
        out.append((m.lastgroup, m.group(m.lastgroup)))
        pos = m.end()
    return out


def c_to_numpy(src, env):
    """Evaluate the C expression ``src`` with numpy, names looked up in ``env``.

    Literals: ``1.0f`` is a float32 scalar, ``1.0`` a float64 one (C's promotion rules then
    follow from numpy's for non-weak scalars)."""
    toks = _tokens(src)
    pos = [0]

    def peek():
        return toks[pos[0]] if pos[0] < len(toks) else (None, None)

    def take(expected=None):
        tok = peek()
        if expected is not None and tok[1] != expected:
            raise SyntaxError(f"expected {expected!r}, found {tok[1]!r} in {src!r}")
        pos[0] += 1
        return tok

    def primary():
        kind, text = take()
        if kind == "num":
            if text.endswith("f"):
                return numpy.float32(text[:-1])
            return numpy.float64(text)
        if kind == "name":
            if peek()[1] == "(":
                take("(")
                args = [ternary()]
                while peek()[1] == ",":
                    take(",")
                    args.append(ternary())
                take(")")
                return _C_FUNCTIONS[text](*args)
            return env[text]
        if text == "(":
            value = ternary()
            take(")")
            return value
        if text == "-":
            return numpy.negative(unary_operand())
        if text == "!":
            return numpy.logical_not(unary_operand())
        raise SyntaxError(f"unexpected {text!r} in {src!r}")

    def unary_operand():
        return primary()

    def binary(min_prec):
        left = primary()
        while True:
            op = peek()[1]
            if op not in _BINARY or _BINARY[op][0] < min_prec:
                return left
            prec, f = _BINARY[op]
            take()
            right = binary(prec + 1)
            left = f(left, right)

    def ternary():
        cond = binary(1)
        if peek()[1] != "?":
            return cond
        take("?")
        a = ternary()
        take(":")
        b = ternary()
        return numpy.where(cond, a, b)

    value = ternary()
    if pos[0] != len(toks):
        raise SyntaxError(f"trailing input in {src!r}")
    return value


def _params(text):
    out = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        dtype, name = part.split()
        out.append((numpy.dtype(dtype), name))
    return out


class ElementwiseKernel:
    """Evaluates the generated operation ``r_out = <C expression>;`` with numpy."""

    def __init__(self, in_params, out_params, operation, name="kernel"):
        self.inputs = _params(in_params)
        (self.out_dtype, self.out_name), = _params(out_params)
        m = re.fullmatch(rf"\s*{self.out_name}\s*=\s*(.*);\s*", operation, re.S)
        if not m:
            raise SyntaxError(f"{name}: operation must be '{self.out_name} = ...;'")
        self.expression = m.group(1)
        self.name = name
        _tokens(self.expression)   # fail at construction on text a compiler would refuse

    def __call__(self, *args):
        n = len(self.inputs)
        if len(args) not in (n, n + 1):
            raise TypeError(f"{self.name}: {n} inputs (and an optional output), got {len(args)}")
        env = {}
        for (dtype, pname), value in zip(self.inputs, args[:n]):
            if isinstance(value, numpy.ndarray):
                _require_device(value, f"{self.name}({pname})")
                if value.dtype != dtype:
                    raise TypeError(f"{self.name}: {pname} is {value.dtype}, declared {dtype}")
                env[pname] = value.view(numpy.ndarray)
            else:
                env[pname] = dtype.type(value)
        result = c_to_numpy(self.expression, env)
        if len(args) == n + 1:
            out = args[n]
            _require_device(out, f"{self.name}(out)")
            if out.dtype != self.out_dtype:
                raise TypeError(f"{self.name}: out is {out.dtype}, declared {self.out_dtype}")
            out[...] = result
            return out
        shape = numpy.broadcast_shapes(*[numpy.shape(v) for v in env.values()])
        out = numpy.empty(shape, dtype=self.out_dtype)
        out[...] = result
        return _dev(out)


def module():
    """A fresh module object named ``cupy`` with numpy's functions and the overrides above."""
    m = types.ModuleType("cupy")
    for k in dir(numpy):
        if not k.startswith("_"):
            setattr(m, k, getattr(numpy, k))
    for k in ("zeros", "empty", "ones", "zeros_like", "empty_like", "arange", "full", "where",
              "broadcast_to", "copy", "array"):
        setattr(m, k, _creator(getattr(numpy, k)))
    m.asarray, m.asnumpy, m.ascontiguousarray = asarray, asnumpy, ascontiguousarray
    m.fft = _FFT()
    m.ElementwiseKernel = ElementwiseKernel
    m.cuda = types.SimpleNamespace(runtime=_Runtime(), Device=_Device)
    m.get_default_memory_pool = get_default_memory_pool
    m.FAKE = True
    m.__version__ = "fake"
    return m


def install(monkeypatch):
    """Make ``import cupy`` give a fresh fake for the rest of the test; returns it."""
    fake = module()
    monkeypatch.setitem(sys.modules, "cupy", fake)
    TRANSFERS.update(to_device=0, to_host=0)
    return fake
