"""Where arrays live (core/placement.py): each in its own cache slot, large ones recycled, and
neither changes a bit of a run."""

import numpy as np
import pytest

from phagompi.core import placement
from phagompi.core.placement import ALIGN, PAGE, Recycler, aligned_like, staggered_empty


def test_successive_arrays_take_every_slot_of_the_page_once():
    arrays = [staggered_empty((1000,), np.float64, address=16) for _ in range(PAGE // ALIGN)]
    offsets = [a.ctypes.data % PAGE for a in arrays]
    assert all(o % ALIGN == 16 for o in offsets)          # FFTW's rule: the plan's offset
    assert len(set(offsets)) == PAGE // ALIGN             # 64 arrays, 64 distinct slots
    # what numpy gives a large array: a fresh mapping, the same offset every time
    big = [np.empty(5_000_000) for _ in range(3)]
    assert len({a.ctypes.data % PAGE for a in big}) == 1


def test_aligned_like_keeps_the_reference_offset_and_the_values_zero():
    ref = np.empty((7, 5, 3), np.complex128)
    a = aligned_like(ref)
    assert a.shape == ref.shape and a.dtype == ref.dtype and a.flags.c_contiguous
    assert (a.ctypes.data - ref.ctypes.data) % ALIGN == 0 and not a.any()


def test_the_interpreter_counts_references_as_the_recycler_assumes():
    assert placement.COUNTING


def test_a_dropped_array_is_handed_out_again_and_a_held_one_never():
    r = Recycler(lambda: staggered_empty((16,), np.complex128), limit=3)
    a, b = r.take(), r.take()
    assert a is not b and (r.made, r.reused) == (2, 0)
    first = id(a)
    del a
    c = r.take()
    assert id(c) == first and r.reused == 1               # the dropped one came back
    views = {"real view": lambda x: x.real, "slice": lambda x: x[2:5],
             "memoryview": memoryview, "reshape": lambda x: x.reshape(4, 4)}
    for why, view in views.items():
        ref = view(c)
        del c                                             # only the view holds it now
        d = r.take()
        assert id(d) not in (first, id(b)), f"handed out while a {why} of it is alive"
        del d, ref
        c = r.take()
        assert id(c) == first                             # free again once the view went
    del c
    kept = [r.take() for _ in range(5)]
    assert r.held() == 3 and len({id(k) for k in kept}) == 5   # beyond the limit: plain new ones


@pytest.mark.parametrize("scheme", ["adaptive", "paper"])
def test_a_run_is_the_same_bits_with_and_without_recycling(monkeypatch, scheme):
    """Six steps of the demo model, once recycling (the arrays of earlier steps reused) and
    once making every array anew: every element of every field the same."""
    from phagompi.core.timesteppers import make_integrator
    from phagompi.setup.build import build
    from phagompi.setup.scene import load_scene

    def run():
        scene = load_scene("demo", ["grid.n=16", "grid.dx=2.5", "numerics.reference=none",
                                    "model.static_relax_time=0.1", f"time.scheme={scheme}"])
        pr = build(scene)
        integ = make_integrator(scheme, pr.grid, pr.model.linear_coefficients(), 0.02, tol=1e-4)
        st = pr.state
        for _ in range(6):
            st = integ.step(st, 0.0, pr.model.nonlinear).state
        return [s.copy() for s in st], pr.grid._recycler

    recycled, rec = run()
    assert rec.reused > 0                                 # it did recycle
    monkeypatch.setattr(placement, "COUNTING", False)
    plain, rec0 = run()
    assert rec0.reused == 0
    compared = 0
    for a, b in zip(recycled, plain):
        assert np.array_equal(a, b)
        compared += a.size
    assert compared == sum(a.size for a in plain) > 0


def test_the_model_streams_only_arrays_in_their_own_slots():
    """Every array the fused loop reads or writes was laid out by the grid (the bound fields
    were adopted; numpy's own arrays would have no page of slack behind them)."""
    from phagompi.setup.build import build
    from phagompi.setup.scene import load_scene

    pr = build(load_scene("demo", ["grid.n=16", "grid.dx=2.5", "numerics.reference=none",
                                   "model.static_relax_time=0.1"]))
    v = pr.model._variables
    arrays = list({id(a): a for a in v.values()
                   if isinstance(a, np.ndarray) and a.ndim == 3}.values())   # s0 is rho's array
    assert len(arrays) >= 14
    for a in arrays:
        assert a.base is not None and a.base.nbytes == a.nbytes + PAGE
    assert len({a.ctypes.data % PAGE for a in arrays}) == len(arrays)


def test_a_dropped_grid_is_freed_at_once_not_by_the_collector():
    """The recycler must not close a reference cycle through the grid: a grid in a cycle is
    freed by the garbage collector, at a different moment on each rank, and its plans'
    communicators with it (a 4-rank suite hung with one rank in MPI_Comm_free inside a
    collection).  Would fail with the recycler made from the bound method grid.empty_spectral."""
    import gc
    import weakref

    from phagompi.core.grid import Grid

    gc.collect()
    gc.disable()
    try:
        g = Grid(16, 1.0)
        a = g.recycled_spectral()
        del a
        alive = weakref.ref(g)
        del g
        assert alive() is None
    finally:
        gc.enable()
