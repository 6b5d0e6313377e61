"""Where the grid's CPU arrays live in memory (numpy arrays only; CuPy keeps its own pool).

Two rules, both measured at 256^3 on one rank (docs/benchmarks.md, "The step at 256^3"), and
neither changes a single number of a run: they move arrays, not arithmetic.

* **Each array in its own cache slot** (:func:`staggered_empty`).  Arrays that one loop
  streams together must not all start at one offset modulo :data:`PAGE`, or element i of
  each falls into the same set of the L1 and L2 caches and they evict each other.  A large
  array comes from its own ``mmap``, page-aligned, so without care every one does: the fused
  loop of a right-hand side (18 arrays read, 5 written) took 830 ms with its arrays at
  offsets 16 and 32, and 103 ms with each at its own offset.
* **A large array is handed out again rather than made anew** (:class:`Recycler`).  Every
  right-hand side and every step produces new spectral arrays; above glibc's mmap threshold
  (32 MB at most) each one is a fresh mapping whose pages the kernel faults in and zeroes on
  first touch (10 ms per 135 MB array on this machine, and 150 ms in a process holding 9.5 GB:
  pages the virtual machine's host had taken back, by our reading, not tested).  The recycler keeps the arrays it made and gives one out
  again once nothing else references it (reference counts: the array itself and its owner,
  so that a view of it also keeps it).
"""

from __future__ import annotations

import itertools
import sys

import numpy

from phagompi.core.transfer import ALIGN

#: bytes: the period of the cache sets that :func:`staggered_empty` spreads arrays over
PAGE = 4096
_SLOTS = PAGE // ALIGN
_slot = itertools.count()


def staggered_empty(shape, dtype, zero=False, address=0):
    """A new C-contiguous numpy array at ``address`` modulo :data:`ALIGN` (FFTW's and the
    packed transfers' rule for arrays that share a plan) and, modulo :data:`PAGE`, in the next
    of its 64 slots (successive arrays spread over the cache sets)."""
    dtype = numpy.dtype(dtype)
    nbytes = int(numpy.prod(shape, dtype=numpy.int64)) * dtype.itemsize
    raw = (numpy.zeros if zero else numpy.empty)(nbytes + PAGE, dtype=numpy.uint8)
    want = address % ALIGN + ALIGN * ((next(_slot) * 37) % _SLOTS)   # 37: spread neighbours
    shift = (want - raw.ctypes.data) % PAGE
    return raw[shift:shift + nbytes].view(dtype).reshape(shape)


def aligned_like(ref, zero=True):
    """A new array of ``ref``'s shape and dtype at ``ref``'s address modulo :data:`ALIGN`, in
    its own slot modulo :data:`PAGE` (:func:`staggered_empty`)."""
    return staggered_empty(ref.shape, ref.dtype, zero, ref.ctypes.data)


def _unreferenced(a):
    """True when only the caller's list and loop variable reference ``a`` and its memory:
    the array (the list, the loop variable, this parameter, getrefcount's argument) and its
    owner (``a.base``, the local name, the argument); a view of ``a`` references the owner, so
    it counts."""
    if sys.getrefcount(a) > 4:
        return False
    owner = a.base
    return owner is None or sys.getrefcount(owner) <= 3


def _counting_works():
    """Does :func:`_unreferenced` see a reference and a view on this interpreter?  (Checked
    once; where it does not, nothing is recycled.)"""
    held = [staggered_empty((4,), numpy.complex128)]
    for a in held:
        free = _unreferenced(a)
    extra = held[0]
    for a in held:
        seen_extra = not _unreferenced(a)
    del extra
    view = held[0].real
    for a in held:
        seen_view = not _unreferenced(a)
    del view
    for a in held:
        free_again = _unreferenced(a)
    return free and seen_extra and seen_view and free_again


COUNTING = _counting_works()


class Recycler:
    """Arrays made by ``make()`` (one shape and dtype), each handed out again by :meth:`take`
    once nothing references it; at most ``limit`` are kept (beyond that :meth:`take` makes
    plain new ones).  The arrays are uninitialised, as ``numpy.empty``'s."""

    def __init__(self, make, limit=32):
        self._make, self.limit = make, int(limit)
        self._held = []
        self.made = self.reused = 0

    def take(self):
        if COUNTING:
            for a in self._held:
                if _unreferenced(a):
                    self.reused += 1
                    return a
        a = self._make()
        self.made += 1
        if COUNTING and len(self._held) < self.limit:
            self._held.append(a)
        return a

    def held(self):
        """How many arrays the recycler keeps (for the memory estimate's checks)."""
        return len(self._held)
