"""Where a right-hand side's arrays live, timed (core/placement.py), 1 rank.

  PYTHONPATH=src .venv/bin/python benchmarks/placement.py N [REPEAT]

The sphere scene at N^3 (bench's).  The fused loop of every term (18 arrays read, 5 written)
with its arrays (a) all at one offset modulo the page, as fresh mappings of numpy's put them,
and (b) each in its own slot, as the grid lays them out now; then ETDRK2's predictor update
of one component into (c) a new array each time and (d) a recycled one.  Minimum and maximum
of REPEAT (default 3) in ms; the values of (a) and (b) compared bit for bit.
"""
import sys
import time

import numpy as np

from phagompi.core.placement import PAGE
from phagompi.core.timesteppers import make_integrator
from phagompi.runs.bench import sphere_scene
from phagompi.setup.build import build

n = int(sys.argv[1])
repeat = int(sys.argv[2]) if len(sys.argv) > 2 else 3
pr = build(sphere_scene(n, "etdrk2"))
m, g = pr.model, pr.grid
integ = make_integrator("etdrk2", g, m.linear_coefficients(), 1e-3)
st = integ.step(pr.state, 0.0, m.nonlinear, dt=1e-3).state
m.fields(st, m._work)
v, w = m._variables, m._work


def timed(f, before=None):
    ts = []
    for _ in range(repeat):
        if before is not None:
            before()
        t0 = time.perf_counter()
        f()
        ts.append(1e3 * (time.perf_counter() - t0))
    return min(ts), max(ts)


def one_offset(a):
    """A copy of ``a`` at byte 16 of a page, where glibc's mmap puts a large array."""
    raw = np.empty(a.nbytes + 2 * PAGE, dtype=np.uint8)
    at = (16 - raw.ctypes.data) % PAGE
    out = raw[at:at + a.nbytes].view(a.dtype).reshape(a.shape)
    out[...] = a
    return out


names = [k for k, a in v.items() if isinstance(a, np.ndarray) and a.ndim == 3]
fields = {k: v[k].copy() for k in names}                 # the loop overwrites rho and grad rho
scratch0 = w.scratch.copy()
results = {}
for label, place in (("one page offset", one_offset), ("own slots (the grid's)", None)):
    vv = dict(v)
    if place is None:
        for k in names:
            v[k][...] = fields[k]
        targets = [w.scratch, v["rho"], v["gx"], v["gy"], v["gz"]]
    else:
        vv.update((k, place(fields[k])) for k in names)
        targets = [place(scratch0), vv["rho"], vv["gx"], vv["gy"], vv["gz"]]
    offsets = sorted({vv[k].ctypes.data % PAGE for k in names})

    def restore():
        for k in ("rho", "gx", "gy", "gz"):                   # the inputs it overwrites
            vv[k][...] = fields[k]

    lo, hi = timed(lambda: m._loop(vv, targets), restore)
    results[label] = [t.copy() for t in targets]
    print(f"n={n} fused loop, arrays at {label}: {lo:.1f}-{hi:.1f} ms; "
          f"{len(names)} arrays at {len(offsets)} distinct offsets mod {PAGE}")
same = all(np.array_equal(a, b) for a, b in zip(*results.values()))
print(f"the two placements' outputs the same bits: {same}")

ev = g.backend.evaluate
e, phi1, _ = integ.factors(1)
vars1 = {"e": e, "u": st[1], "dt": 1e-3, "phi1": phi1, "nu": st[2]}
lo, hi = timed(lambda: ev(integ.STAGE, vars1))
print(f"n={n} predictor into a new array: {lo:.1f}-{hi:.1f} ms")
lo, hi = timed(lambda: ev(integ.STAGE, vars1, out=g.recycled_spectral()))
print(f"n={n} predictor into a recycled array: {lo:.1f}-{hi:.1f} ms")
