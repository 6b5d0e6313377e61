"""The one place that reads phagompi's environment switches (the bottom layer: no imports).

Every switch is read when asked, not at import, so a test may set it with ``monkeypatch.setenv``
and a process may change it between runs.

* ``PHAGOMPI_THREADS`` -- FFTW and numexpr threads per rank when neither the scene
  (``numerics.threads``) nor the caller names them; default 1.
* ``PHAGOMPI_JIT`` -- ``0`` turns the compiled (numba) loops off; default on.
* ``PHAGOMPI_CACHE`` -- the cache directory: the A_full reference results (``a_full.json``),
  the compiled kernels (``kernels/``), the relaxed static fields (``static/``) and FFTW's
  wisdom (``fftw/``); default ``~/.cache/phagompi``.
* ``PHAGOMPI_PLANNER`` -- FFTW's planner effort for the grids that do not name one:
  ``FFTW_ESTIMATE`` (default: repeatable plans, what the bitwise tests assume) or
  ``FFTW_MEASURE`` / ``FFTW_PATIENT``, planned once and kept as wisdom in the cache.
* ``PHAGOMPI_TRANSFER`` -- how a distributed transform redistributes between its stages:
  ``packed`` (contiguous blocks by one ``Alltoallv``), ``alltoallw`` (mpi4py-fft's subarray
  datatypes) or ``auto`` (default: ``alltoallw`` under Open MPI, else ``packed``); the same
  bytes either way.
* ``PHAGOMPI_PLAIN_EXIT`` -- ``1``: a multi-rank run stopped by a signal exits with status 4
  on every rank instead of through ``MPI_Abort(4)`` (srun returns the ranks' status, but 137
  after an abort); ``jobs/launch.sh`` sets it for srun.
"""

from __future__ import annotations

import os
from pathlib import Path


def threads():
    """FFTW and numexpr threads per rank: ``$PHAGOMPI_THREADS``, else 1."""
    text = os.environ.get("PHAGOMPI_THREADS", "1")
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"PHAGOMPI_THREADS = {text!r}: must be an integer >= 1") from None


def jit_enabled():
    """False when ``PHAGOMPI_JIT=0`` (the compiled loops off); whether numba is installed is
    :func:`phagompi.core.kernels.jit.enabled`'s business."""
    return os.environ.get("PHAGOMPI_JIT", "1") != "0"


def cache_dir():
    """``$PHAGOMPI_CACHE``, else ``~/.cache/phagompi``."""
    return Path(os.environ.get("PHAGOMPI_CACHE", Path.home() / ".cache" / "phagompi"))


def planner():
    """FFTW's planner effort for a grid that names none: ``$PHAGOMPI_PLANNER``, else
    ``FFTW_ESTIMATE`` (checked by the grid)."""
    return os.environ.get("PHAGOMPI_PLANNER", "FFTW_ESTIMATE")


def transfer():
    """The redistribution of the distributed transforms: ``$PHAGOMPI_TRANSFER``, else
    ``auto`` (checked and resolved by :func:`phagompi.core.fft.transfer_method`)."""
    return os.environ.get("PHAGOMPI_TRANSFER", "auto")


def plain_exit():
    """True when ``PHAGOMPI_PLAIN_EXIT=1``: exit status 4 by a plain exit on every rank, not
    through ``MPI_Abort`` (what srun needs; ``jobs/launch.sh`` sets it)."""
    return os.environ.get("PHAGOMPI_PLAIN_EXIT") == "1"
