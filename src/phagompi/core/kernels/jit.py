"""Element-wise expressions compiled to loops with numba (optional, CPU, float64/complex128).

numexpr runs a fused expression through its virtual machine; on this project's 2-core test
machine a compiled loop over the same expression was 2.2x faster for the rho terms at 128^3
(18 against 39 ms, one thread) and gave the same bits: the loop performs numexpr's operations
in numexpr's order, without fast-math, so nothing is reassociated or contracted into FMAs
(``tests/test_jit.py`` checks, bit for bit against numexpr, the model's element-wise terms,
each and fused, and every update and error text of the integrators, the volume constraint's
coupled ones included; and the fused right-hand side against the unfused one on two scenes).

Each kernel is generated as Python source from the expression text
(:func:`phagompi.core.kernels.expressions.to_python`), written to the kernel cache
(``$PHAGOMPI_CACHE/kernels``, default ``~/.cache/phagompi/kernels``) and compiled by numba
with ``cache=True``, so later processes load numba's machine code instead of compiling it
(about 1 s each).  The cache runs code, so it is trusted only when private
(:mod:`phagompi.core.kernels.cachedir`: created 0700; :func:`cache_refusal` names a directory
that another user owns or that group or others may write, and then no kernel is loaded from
it); a kernel file whose text is not the one generated for its expression (the name is its
digest) is written again, and what runs is always the generated text, compiled here (no
``.pyc`` is read).
float32/complex64 loops compute in single precision (float32 literals and scalars); they agree
with numexpr to round-off, not bit for bit.  ``PHAGOMPI_JIT=0`` turns it off (the backend
reads :func:`enabled` once, when it is made); for mixed precisions, shapes that differ or arrays
that are not contiguous, :func:`evaluate` returns None (:func:`why_not` says why) and the caller
uses numexpr.
"""

from __future__ import annotations

import hashlib
import importlib.util
import logging
import os
import sys
import types

import numpy

from phagompi import config
from phagompi.core.kernels import cachedir, expressions

_DOUBLE = (numpy.dtype(numpy.float64), numpy.dtype(numpy.complex128))
_SINGLE = (numpy.dtype(numpy.float32), numpy.dtype(numpy.complex64))
_DTYPES = _DOUBLE + _SINGLE
_kernels = {}
_failed = {}          # key -> why its kernel failed (then numexpr evaluates it)
log = logging.getLogger("phagompi.kernels")


_HAVE_NUMBA = importlib.util.find_spec("numba") is not None   # imported on first use (0.5 s)


def enabled():
    return _HAVE_NUMBA and config.jit_enabled()


def why_disabled():
    """Why compiled loops are off (one phrase), or None where :func:`enabled`."""
    if not _HAVE_NUMBA:
        return "numba is not installed"
    return None if enabled() else "PHAGOMPI_JIT=0"


def kernel_dir():
    return config.cache_dir() / "kernels"


class UnsafeCache(RuntimeError):
    """The kernel cache is not private (:func:`cache_refusal`): nothing is loaded from it."""


def cache_refusal():
    """Why the kernel cache may not be used (one line), or None: the cache directory, its
    ``kernels/`` and numba's ``kernels/__pycache__`` (each created 0700 where missing), and
    every file in the latter, must belong to this user and not be writable by group or
    others."""
    dirs = (config.cache_dir(), kernel_dir(), kernel_dir() / "__pycache__")
    for d in dirs:
        _, why = cachedir.private(d)
        if why:
            return f"the kernel cache {why}"
    if cachedir.closed(dirs):        # others cannot reach the files: their modes do not matter
        return None
    why = cachedir.refusal(dirs[-1], files=sorted(os.listdir(dirs[-1])))
    return None if why is None else f"the kernel cache {why}"


def source(expr, names, arrays, single=False):
    """The Python source of the loop kernel for ``expr`` (``names`` in call order)."""
    args = ", ".join(f"a_{n}" if n in arrays else f"s_{n}" for n in names)
    flat = "".join(f"    a_{n} = a_{n}.reshape(-1)\n" for n in names if n in arrays)
    return ("import math\n\nimport numba\nimport numpy as np\n\n\n"
            f"# {expr}\n"
            "@numba.njit(cache=True, nogil=True)\n"
            f"def kernel(out, {args}):\n"
            "    o = out.reshape(-1)\n"
            f"{flat}"
            "    for i in range(o.size):\n"
            f"        o[i] = {expressions.to_python(expr, arrays, single)}\n")


def _load(key, expr, names, arrays, single):
    if key not in _kernels:
        _kernels[key] = _compile(source(expr, names, arrays, single))
    return _kernels[key]


def _precision(dtypes):
    """True for single, False for double, None for a mixture (not compiled)."""
    if all(d in _DOUBLE for d in dtypes):
        return False
    if all(d in _SINGLE for d in dtypes):
        return True
    return None


def evaluate(expr, variables, out=None):
    """``expr`` evaluated by a compiled loop, or None where this path does not apply (then
    :func:`why_not` says why).  Whether to use compiled loops at all is the backend's choice
    (:attr:`phagompi.core.backend.Backend.engine`), made once."""
    names = expressions.variables(expr)
    found = _classify(names, variables)
    if found is None:
        return None
    arrays, shape, dtypes = found
    if out is None:
        out = numpy.empty(shape, dtype=numpy.result_type(*dtypes))
    elif out.shape != shape or out.dtype not in _DTYPES or not out.flags.c_contiguous:
        return None
    single = _precision(dtypes + [out.dtype])
    if single is None:
        return None
    args = [variables[n] if n in arrays else _scalar(variables[n], single) for n in names]
    key = (expr, tuple(names), tuple(sorted(arrays)), single)
    if key in _failed:
        return None
    try:
        _load(key, expr, names, arrays, single)(out, *args)
    except Exception as exc:  # a broken kernel cache or numba install: numexpr does the work
        _failed[key] = f"{type(exc).__name__}: {exc}"
        log.warning("kernels: the compiled loop for %r failed (%s); numexpr evaluates it",
                    expr, _failed[key])
        return None
    return out


def why_not(names, variables, outs=()):
    """Why no compiled loop applies to arrays ``variables`` (the ``names`` read) and ``outs``
    (one line), or None where one does."""
    for n in names:
        v = variables[n]
        if isinstance(v, numpy.ndarray) and v.ndim > 0:
            if v.dtype not in _DTYPES:
                return f"{n} is {v.dtype}"
            if not v.flags.c_contiguous:
                return f"{n} is not C-contiguous"
        elif not isinstance(v, (int, float, complex, numpy.number)) or isinstance(v, bool):
            return f"{n} is a {type(v).__name__}, neither a numpy array nor a number"
    found = _classify(names, variables)
    if found is None:
        return "the arrays' shapes differ" if any(
            isinstance(variables[n], numpy.ndarray) and variables[n].ndim > 0 for n in names) \
            else "no array argument"
    arrays, shape, dtypes = found
    for o in outs:
        if o.shape != shape or o.dtype not in _DTYPES or not o.flags.c_contiguous:
            return f"an output of shape {o.shape}, {o.dtype}, is not a contiguous {shape} array"
    if _precision(dtypes + [o.dtype for o in outs]) is None:
        return "single and double precision mixed"
    return None


def _classify(names, variables):
    """(array names, their common shape, their dtypes), or None where a loop does not apply:
    an array of another dtype, layout or shape, a value neither array nor number, no array."""
    arrays, shape, dtypes = set(), None, []
    for n in names:
        v = variables[n]
        if isinstance(v, numpy.ndarray) and v.ndim > 0:
            if v.dtype not in _DTYPES or not v.flags.c_contiguous or (shape is not None and v.shape != shape):
                return None
            shape = v.shape
            arrays.add(n)
            dtypes.append(v.dtype)
        elif not isinstance(v, (int, float, complex, numpy.number)) or isinstance(v, bool):
            return None
    return None if shape is None else (arrays, shape, dtypes)


def _scalar(v, single=False):
    if isinstance(v, (complex, numpy.complexfloating)):
        return numpy.complex64(v) if single else complex(v)
    return numpy.float32(v) if single else float(v)


class FusedLoop:
    """One compiled loop for several expressions, prepared once: ``temps`` (name, expr) pairs
    computed first (per element, as locals: later expressions may use their names), then
    ``results`` (exprs) stored into the outputs.  Every read of an element happens before any
    write to it, so an output may be one of the inputs.  Calling it returns False (nothing
    done) where :func:`evaluate` would not apply (:attr:`refused` then says why)."""

    def __init__(self, temps, results):
        self.temps, self.results = tuple(temps), tuple(results)
        local = [n for n, _ in self.temps]
        names = []
        for e in [e for _, e in self.temps] + list(self.results):
            names += [n for n in expressions.variables(e) if n not in names and n not in local]
        self.names = tuple(names)
        self.refused = None
        self._ready = {}       # (array names, single) -> the kernel's key, built once

    def __call__(self, variables, outs):
        found = _classify(self.names, variables)
        single = None if found is None else _precision(found[2] + [o.dtype for o in outs])
        if found is None or single is None or any(
                o.shape != found[1] or o.dtype not in _DTYPES or not o.flags.c_contiguous
                for o in outs):
            self.refused = why_not(self.names, variables, outs)
            return False
        arrays = found[0]
        tag = (tuple(sorted(arrays)), single)
        key = self._ready.get(tag) or ("many", self.temps, self.results, self.names) + tag
        if key in _failed:
            self.refused = _failed[key]
            return False
        try:       # numba compiles at the first call (or loads its cache)
            kern = _load_many(key, self.temps, self.results, self.names, arrays, single)
            kern(*outs, *[variables[n] if n in arrays else _scalar(variables[n], single)
                          for n in self.names])
        except Exception as exc:  # as in evaluate: numexpr does the work instead
            _failed[key] = self.refused = f"{type(exc).__name__}: {exc}"
            log.warning("kernels: the fused loop failed (%s); separate passes instead",
                        self.refused)
            return False
        self._ready[tag] = key
        return True


def _load_many(key, temps, results, names, arrays, single):
    if key in _kernels:
        return _kernels[key]
    local = {n for n, _ in temps}

    def py(e):
        text = expressions.to_python(e, arrays | local, single)
        for n in local:                       # temporaries are scalars of this element
            text = text.replace(f"a_{n}[i]", f"t_{n}")
        return text

    outs = ", ".join(f"out{k}" for k in range(len(results)))
    args = ", ".join(f"a_{n}" if n in arrays else f"s_{n}" for n in names)
    lines = ["import math", "", "import numba", "import numpy as np", "", ""]
    lines += [f"# {n} = {e}" for n, e in temps] + [f"# out{k} = {e}" for k, e in enumerate(results)]
    lines += ["@numba.njit(cache=True, nogil=True)", f"def kernel({outs}, {args}):"]
    lines += [f"    o{k} = out{k}.reshape(-1)" for k in range(len(results))]
    lines += [f"    a_{n} = a_{n}.reshape(-1)" for n in names if n in arrays]
    lines += ["    for i in range(o0.size):"]
    lines += [f"        t_{n} = {py(e)}" for n, e in temps]
    lines += [f"        r{k} = {py(e)}" for k, e in enumerate(results)]
    lines += [f"        o{k}[i] = r{k}" for k in range(len(results))]
    _kernels[key] = _compile("\n".join(lines) + "\n")
    return _kernels[key]


SUM_SQUARES = """import numba


# sum over (i, j, k) of w[k] |u[i, j, k]|^2, in C order, one accumulator
@numba.njit(cache=True, nogil=True)
def kernel(u, w):
    s = 0.0
    for i in range(u.shape[0]):
        for j in range(u.shape[1]):
            for k in range(u.shape[2]):
                v = u[i, j, k]
                s += w[k] * (v.real * v.real + v.imag * v.imag)
    return s
"""


def weighted_sum_squares(u, w):
    """The sum over all elements of ``w[k] |u[i, j, k]|^2`` (``u`` a C-contiguous complex128
    3D array, ``w`` float64 of its last axis' length) by one compiled loop that reads ``u``
    once and allocates nothing; None where it does not apply or fails (the caller then sums by
    numpy).  The order differs from numpy's pairwise sum: the same value to round-off (about
    n 1e-16 relative), not the same bits."""
    if (u.dtype != numpy.complex128 or u.ndim != 3 or not u.flags.c_contiguous
            or w.dtype != numpy.float64 or w.shape != (u.shape[2],)):
        return None
    s = run_fixed("sum of squares'", SUM_SQUARES, (u, w), "numpy sums instead")
    return None if s is FAILED else float(s)


VALUES_AND_GRADIENT = """import numba


# c = u and g_j = (i k_j) u, each product as numpy's complex multiply, one read of u
@numba.njit(cache=True, nogil=True)
def kernel(u, ikx, iky, ikz, c, gx, gy, gz):
    for i in range(u.shape[0]):
        a = ikx[i]
        for j in range(u.shape[1]):
            b = iky[j]
            for k in range(u.shape[2]):
                v = u[i, j, k]
                c[i, j, k] = v
                gx[i, j, k] = a * v
                gy[i, j, k] = b * v
                gz[i, j, k] = ikz[k] * v
"""


def values_and_gradient(u, ik, outs):
    """``outs = (u, i kx u, i ky u, i kz u)`` in one compiled loop that reads ``u`` once (a
    copy and the three products of a spectral gradient: three passes fewer than copy and
    products one by one, the same bits: ``tests/test_jit.py``); ``ik`` the three broadcastable
    factors (shapes ``(n0, 1, 1)``, ``(1, n1, 1)``, ``(1, 1, n2)``).  False where it does not
    apply (not complex128, not C-contiguous 3D, other shapes) or fails; then nothing was
    written and the caller does the passes one by one."""
    shape = u.shape
    if (u.dtype != numpy.complex128 or u.ndim != 3 or not u.flags.c_contiguous
            or any(o.shape != shape or o.dtype != u.dtype or not o.flags.c_contiguous
                   for o in outs)
            or [f.dtype for f in ik] != [u.dtype] * 3
            or [f.size for f in ik] != list(shape)
            or any(f.shape[a] != shape[a] for a, f in enumerate(ik))):
        return False
    return run_fixed("values-and-gradient", VALUES_AND_GRADIENT,
                      (u, *(f.reshape(-1) for f in ik), *outs),
                      "separate passes instead") is not FAILED


FAILED = object()


def run_fixed(name, text, args, instead):
    """The hand-written kernel ``text`` (compiled once) called on ``args``: its result, or
    :data:`FAILED` where it fails now or failed before (logged once, with what does the work
    ``instead``: as in evaluate, the caller's numpy does it)."""
    key = (name,)
    if key in _failed:
        return FAILED
    try:
        if key not in _kernels:
            _kernels[key] = _compile(text)
        return _kernels[key](*args)
    except Exception as exc:  # noqa: BLE001 (any failure: the caller's numpy does the work)
        _failed[key] = f"{type(exc).__name__}: {exc}"
        log.warning("kernels: the %s loop failed (%s); %s", name, _failed[key], instead)
        return FAILED


def _compile(text):
    """Write ``text`` to the kernel cache where its file is missing or differs, and return the
    ``kernel`` of ``text`` itself, compiled from it (the file is only numba's cache key)."""
    why = cache_refusal()
    if why:
        raise UnsafeCache(why)
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    d = kernel_dir()
    path = d / f"k_{digest}.py"
    try:
        held = path.read_text()
    except (OSError, UnicodeDecodeError):
        held = None
    if held != text:
        if held is not None:
            log.warning("kernels: %s does not hold the kernel its name is the digest of; "
                        "written again", path)
        tmp = d / f".k_{digest}.{os.getpid()}.tmp"
        tmp.write_text(text)
        os.replace(tmp, path)
    module = types.ModuleType(f"phagompi_kernel_{digest}")
    module.__file__ = str(path)
    sys.modules[module.__name__] = module
    exec(compile(text, str(path), "exec"), module.__dict__)  # noqa: S102 (our own text)
    return module.kernel
