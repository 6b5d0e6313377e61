"""Array backends: the one place that decides which array library runs the numerics.

Physics and operators never import numpy or cupy directly for field arithmetic; they use
``grid.xp`` (the array module of the grid's backend).  Two backends exist:

* ``numpy`` -- CPU, any number of MPI ranks, transforms by mpi4py-fft with FFTW, element-wise
  expressions fused by numexpr.
* ``cupy``  -- one local GPU, one rank, transforms by cupy.fft (cuFFT), each element-wise
  expression compiled once into a CuPy ``ElementwiseKernel`` from the same text
  (:mod:`.expressions` translates it to CUDA C).  Fields live on the device; ``to_host`` is
  for output and checkpoints only.
"""

from __future__ import annotations

import hashlib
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

DTYPES = {"float64": (numpy.float64, numpy.complex128), "float32": (numpy.float32, numpy.complex64)}


class BackendError(InputError, RuntimeError):
    """The requested array backend cannot run here (missing library or device): bad input,
    reported in one line with exit status 2."""


@dataclass(frozen=True)
class Backend:
    """An array module plus the host transfer it needs."""

    name: str
    xp: ModuleType
    _kernels: dict = field(default_factory=dict, compare=False, repr=False)

    def to_host(self, a):
        """Return ``a`` as a numpy array (a no-op on the numpy backend)."""
        if self.name == "numpy":
            return numpy.asarray(a)
        return self.xp.asnumpy(a)

    def evaluate(self, expr, variables, out=None):
        """Evaluate an element-wise expression of arrays and scalars in one fused pass.

        numpy: numexpr when installed (one pass over memory, no temporaries), else plain numpy;
        cupy: one generated ElementwiseKernel per expression and argument types (cached).
        The physics writes each term once, as text.  ``out`` may be one of the inputs.
        """
        if self.name == "cupy":
            kernel, names = self.kernel(expr, variables, out)
            args = [variables[n] for n in names]
            return kernel(*args) if out is None else kernel(*args, out)
        if self.name == "numpy":
            result = jit.evaluate(expr, variables, out)
            if result is not None:
                return result
        if self.name == "numpy" and _numexpr is not None:
            return _numexpr.evaluate(expr, local_dict=variables, out=out, casting="same_kind")
        result = eval(expr, {"__builtins__": {}}, dict(variables))  # noqa: S307 (our own terms)
        if out is None:
            return result
        out[...] = result
        return out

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
    raise BackendError(f"numerics.backend = {name!r}: allowed values are 'numpy', 'cupy'")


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
