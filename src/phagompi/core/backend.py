"""Array backends: the one place that decides which array library runs the numerics.

Physics and operators never import numpy or cupy directly for field arithmetic; they use
``grid.xp`` (the array module of the grid's backend).  Two backends exist:

* ``numpy`` -- CPU, any number of MPI ranks, transforms by mpi4py-fft with FFTW, element-wise
  expressions run as compiled loops (numba, :mod:`.kernels.jit`), else by numexpr.
* ``cupy``  -- one local GPU, one rank, transforms by cupy.fft (cuFFT), each element-wise
  expression compiled once into a CuPy ``ElementwiseKernel`` from the same text
  (:mod:`.expressions` translates it to CUDA C).  Fields live on the device; ``to_host`` is
  for output and checkpoints only.

How element-wise expressions run (the backend's :attr:`Backend.engine`) is chosen once, when
the backend is made (:func:`choose_engine`); :meth:`Backend.describe` says which and why, and
every fall-back to a lesser engine is logged (logger ``phagompi.kernels``).
"""

from __future__ import annotations

import hashlib
import logging
import re
from dataclasses import dataclass, field
from types import ModuleType

import numpy

from phagompi.core.errors import InputError
from phagompi.core.kernels import expressions
from phagompi.core.kernels import jit

try:  # fused element-wise evaluation on the CPU
    import numexpr as _numexpr

    _numexpr.set_num_threads(1)     # one thread per MPI rank; see set_threads
except ImportError:  # pragma: no cover - numexpr is a dependency
    _numexpr = None

BACKENDS = ("numpy", "cupy")
DTYPES = {"float64": (numpy.float64, numpy.complex128), "float32": (numpy.float32, numpy.complex64)}


class BackendError(InputError, RuntimeError):
    """The requested array backend cannot run here (missing library or device): bad input,
    reported in one line with exit status 2."""


#: the engines that evaluate element-wise expressions, best first
ENGINES = {
    "cuda": "CuPy ElementwiseKernels (generated CUDA C, one per expression and argument types)",
    "numba": "compiled loops",
    "numexpr": "numexpr's virtual machine",
    "eval": "plain array arithmetic, one temporary per operation",
}

log = logging.getLogger("phagompi.kernels")
_told = set()          # the fall-backs already logged (once each)


def choose_engine(name):
    """(engine, why) for the backend ``name``: the one choice of how element-wise expressions
    run (cupy: CUDA kernels; numpy: compiled loops where numba is there and ``PHAGOMPI_JIT``
    is not 0, else numexpr, else plain numpy)."""
    if name == "cupy":
        return "cuda", ""
    why = jit.why_disabled()
    if why is None:
        refused = jit.cache_refusal()
        if refused:
            raise BackendError(f"{refused}: compiled kernels are loaded only from a cache no one "
                               "else can write; set PHAGOMPI_CACHE to a directory of your own "
                               "(or PHAGOMPI_JIT=0)")
        return "numba", ""
    if _numexpr is not None:
        return "numexpr", why
    return "eval", f"{why}, numexpr is not installed"


def _tell(key, message, *args):
    if key not in _told:
        _told.add(key)
        log.warning(message, *args)


@dataclass(frozen=True)
class Backend:
    """An array module plus the host transfer it needs, and the engine (:data:`ENGINES`)
    that evaluates element-wise expressions, chosen once when the backend is made."""

    name: str
    xp: ModuleType
    _kernels: dict = field(default_factory=dict, compare=False, repr=False)
    _loops: dict = field(default_factory=dict, compare=False, repr=False)   # evaluate_each's
    engine: str = ""
    why: str = ""           # why not a better engine ("" where none was passed over)

    def __post_init__(self):
        if not self.engine:
            engine, why = choose_engine(self.name)
            object.__setattr__(self, "engine", engine)
            object.__setattr__(self, "why", why)

    def describe(self):
        """One line: the engine, what it is, and why a better one was not taken."""
        text = f"{self.engine} ({ENGINES[self.engine]}"
        if self.engine == "numba":
            text += f", cache {jit.kernel_dir()}"
        return text + (f"; {self.why})" if self.why else ")")

    def to_host(self, a):
        """Return ``a`` as a numpy array (a no-op on the numpy backend)."""
        if self.name == "numpy":
            return numpy.asarray(a)
        return self.xp.asnumpy(a)

    def evaluate(self, expr, variables, out=None):
        """Evaluate an element-wise expression of arrays and scalars in one fused pass.

        By :attr:`engine`: cuda, one generated ElementwiseKernel per expression and argument
        types (cached); numba, a compiled loop, or numexpr where none applies to these
        arguments (logged once per expression, with the reason); numexpr, one pass over memory
        without temporaries; eval, plain numpy.  The physics writes each term once, as text
        (:mod:`phagompi.physics.terms`).  ``out`` may be one of the inputs.
        """
        if self.engine == "cuda":
            kernel, names = self.kernel(expr, variables, out)
            args = [variables[n] for n in names]
            return kernel(*args) if out is None else kernel(*args, out)
        if self.engine == "numba":
            result = jit.evaluate(expr, variables, out)
            if result is not None:
                return result
            outs = () if out is None else (out,)
            why = jit.why_not(expressions.variables(expr), variables, outs)
            if why is not None:    # else the loop failed, and jit said so
                _tell(("numba", expr, why), "kernels: no compiled loop for %r (%s); numexpr "
                      "evaluates it", expr, why)
        if self.engine in ("numba", "numexpr") and _numexpr is not None:
            return _numexpr.evaluate(expr, local_dict=variables, out=out, casting="same_kind")
        result = eval(expr, {"__builtins__": {}}, dict(variables))  # noqa: S307 (our own terms)
        if out is None:
            return result
        out[...] = result
        return out

    def evaluate_each(self, expr, shared, each, outs):
        """``outs[k] = expr`` with the variables ``shared`` and ``each[k]`` (dicts; the same
        names in every ``each[k]``), for every k: with compiled loops one pass over all of
        them (:class:`jit.FusedLoop`, the per-k names suffixed), so the shared arrays are read
        once instead of once per k, each element computed as :meth:`evaluate` computes it (the
        same bits: ``tests/test_jit.py``); otherwise, or where the loop does not apply, one
        :meth:`evaluate` per k.  Returns ``outs``."""
        if self.engine == "numba" and len(each) > 1:
            names = sorted(each[0])
            key = ("each", expr, tuple(names), len(each))
            loop = self._loops.get(key)
            if loop is None:
                texts = [_suffixed(expr, names, k) for k in range(len(each))]
                loop = self._loops[key] = jit.FusedLoop((), texts)
            v = dict(shared)
            for k, e in enumerate(each):
                v.update((f"{n}_{k}", a) for n, a in e.items())
            if loop(v, outs):
                return outs
        for e, o in zip(each, outs):
            self.evaluate(expr, {**shared, **e}, out=o)
        return outs

    @property
    def kernels_compiled(self):
        """How many ElementwiseKernels this backend has generated (cupy; 0 on numpy)."""
        return len(self._kernels)

    def kernel(self, expr, variables, out=None):
        """(the cached ElementwiseKernel for ``expr`` with these argument types, its argument
        names in call order)."""
        names = expressions.variables(expr)
        missing = [n for n in names if n not in variables]
        if missing:
            raise KeyError(f"{expr!r}: no value for {', '.join(missing)}")
        tags = tuple(_type_tag(variables[n]) for n in names)
        key = (expr, tags, None if out is None else numpy.dtype(out.dtype).name)
        if key not in self._kernels:
            in_params, out_param, body = kernel_source(expr, names, tags, key[2])
            name = "phagompi_" + hashlib.sha1(repr(key).encode()).hexdigest()[:12]
            self._kernels[key] = self.xp.ElementwiseKernel(in_params, out_param, body, name)
        return self._kernels[key], names

    def from_host(self, a):
        """Return the numpy array ``a`` on this backend's device."""
        if self.name == "numpy":
            return numpy.asarray(a)
        return self.xp.asarray(a)


def _type_tag(value):
    """'scalar' / 'complex scalar' for host numbers, else the array's dtype name."""
    if isinstance(value, (bool, numpy.bool_)):
        raise TypeError("boolean scalars are not supported in element-wise expressions")
    if isinstance(value, (int, float, numpy.integer, numpy.floating)):
        return "scalar"
    if isinstance(value, (complex, numpy.complexfloating)):
        return "complex scalar"
    return numpy.dtype(value.dtype).name


_REAL_OF = {"float32": "float32", "complex64": "float32", "float64": "float64",
            "complex128": "float64"}


def kernel_source(expr, names, tags, out_dtype=None):
    """(in_params, out_params, operation) of the ElementwiseKernel evaluating ``expr``.

    Precision: the output's, else float32 when every array argument is single precision,
    else float64; host scalars take that real type, so a float32 kernel never runs in double.
    Without ``out`` the result is complex when an argument is."""
    array_reals = [_REAL_OF.get(t) for t in tags if "scalar" not in t]
    if out_dtype is not None:
        real = _REAL_OF[out_dtype]
    else:
        real = "float32" if array_reals and all(r == "float32" for r in array_reals) else "float64"
    cplx = "complex64" if real == "float32" else "complex128"
    params = []
    for n, t in zip(names, tags):
        params.append(f"{real if t == 'scalar' else cplx if t == 'complex scalar' else t} v_{n}")
    if out_dtype is None:
        out_dtype = cplx if any(t.startswith("complex") for t in tags) else real
    cexpr = expressions.to_cuda(expr, "float" if real == "float32" else "double")
    return ", ".join(params), f"{out_dtype} r_out", f"r_out = {cexpr};"


def get_backend(name: str = "numpy") -> Backend:
    """Return the backend called ``name`` ('numpy' or 'cupy'), or raise BackendError."""
    if name == "numpy":
        return Backend("numpy", numpy)
    if name == "cupy":
        try:
            import cupy  # noqa: PLC0415 (optional dependency)
        except ImportError as exc:  # pragma: no cover - depends on the machine
            raise BackendError("numerics.backend = 'cupy' needs CuPy, which is not installed "
                               "(pip install cupy-cuda12x)") from exc
        try:
            if cupy.cuda.runtime.getDeviceCount() < 1:
                raise BackendError("numerics.backend = 'cupy' needs a CUDA GPU; none was found")
        except cupy.cuda.runtime.CUDARuntimeError as exc:  # pragma: no cover
            raise BackendError(f"numerics.backend = 'cupy': no usable CUDA device ({exc})") from exc
        return Backend("cupy", cupy)
    raise BackendError(f"numerics.backend = {name!r}: allowed values are {', '.join(BACKENDS)}")


def real_and_complex(dtype: str):
    """Map 'float64'/'float32' to the (real, complex) numpy dtypes."""
    try:
        return DTYPES[dtype]
    except KeyError:
        raise ValueError(f"numerics.dtype = {dtype!r}: allowed values are 'float64', 'float32'") from None


def set_threads(n):
    """Threads for the fused element-wise kernels on the CPU (default 1 per rank)."""
    if _numexpr is not None:
        _numexpr.set_num_threads(int(n))


def _suffixed(expr, names, k):
    """``expr`` with each of ``names`` renamed ``name_k`` (whole words)."""
    pattern = re.compile(r"\b(" + "|".join(re.escape(n) for n in names) + r")\b")
    return pattern.sub(lambda m: f"{m.group(1)}_{k}", expr)
