"""Array backends: the one place that decides which array library runs the numerics.

Physics and operators never import numpy or cupy directly for field arithmetic; they use
``grid.xp`` (the array module of the grid's backend).  Two backends exist:

* ``numpy`` -- CPU, any number of MPI ranks, transforms by mpi4py-fft with FFTW.
* ``cupy``  -- one local GPU, one rank, transforms by cupy.fft (filled in by the GPU issue).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy

try:  # fused element-wise evaluation on the CPU
    import numexpr as _numexpr

    _numexpr.set_num_threads(1)     # one thread per MPI rank; see set_threads
except ImportError:  # pragma: no cover - numexpr is a dependency
    _numexpr = None

DTYPES = {"float64": (numpy.float64, numpy.complex128), "float32": (numpy.float32, numpy.complex64)}


class BackendError(RuntimeError):
    """The requested array backend cannot run here (missing library or device)."""


@dataclass(frozen=True)
class Backend:
    """An array module plus the host transfer it needs."""

    name: str
    xp: ModuleType

    def to_host(self, a):
        """Return ``a`` as a numpy array (a no-op on the numpy backend)."""
        if self.name == "numpy":
            return numpy.asarray(a)
        return self.xp.asnumpy(a)

    def evaluate(self, expr, variables, out=None):
        """Evaluate an element-wise expression of arrays and scalars in one fused pass.

        numpy: numexpr when installed (one pass over memory, no temporaries), else plain numpy;
        cupy: the expression on device arrays.  The physics writes each term once, as text.
        """
        if self.name == "numpy" and _numexpr is not None:
            return _numexpr.evaluate(expr, local_dict=variables, out=out, casting="same_kind")
        result = eval(expr, {"__builtins__": {}}, dict(variables))  # noqa: S307 (our own terms)
        if out is None:
            return result
        out[...] = result
        return out

    def from_host(self, a):
        """Return the numpy array ``a`` on this backend's device."""
        if self.name == "numpy":
            return numpy.asarray(a)
        return self.xp.asarray(a)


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
