"""The memory traffic of a step's passes outside the transforms, and its speed.

  PYTHONPATH=src .venv/bin/python benchmarks/step_traffic.py N [REPEAT]

The sphere scene at N^3 (bench's), `etdrk2`, 1 rank.  Each pass that a right-hand side or the
step makes besides the transforms is run alone on the step's own arrays, REPEAT times (default
5; the minimum is kept), with the bytes it must read and write (each distinct array once; a
cache line that the processor reads before writing it is not counted): the fused loop of
every term, rho's copy (FFTW's complex-to-real destroys its input) and its three i k rho_hat
in one pass, the copies of p before their backward transforms (none where the one-rank
backward keeps its input, FFTWEngine's two plans), ETDRK2's predictor and
corrector (rho's, and the three p components' in one pass each), and the finite check.  Then a plain copy of a
spectral array, the machine's rate for a pass that moves the same bytes.  Printed per
right-hand side (a step's passes halved), with the FFT floor of bench's time_steps.
"""
import sys
import time

import numpy as np

from phagompi.core.kernels import jit
from phagompi.core.timesteppers import make_integrator
from phagompi.runs.bench import count_transforms, sphere_scene, transform_floor
from phagompi.setup.build import build
from phagompi.simulation.callbacks import nonfinite_fields

n = int(sys.argv[1])
repeat = int(sys.argv[2]) if len(sys.argv) > 2 else 5
pr = build(sphere_scene(n, "etdrk2"))
m, g = pr.model, pr.grid
integ = make_integrator("etdrk2", g, m.linear_coefficients(), 1e-3)
st = integ.step(pr.state, 0.0, m.nonlinear, dt=1e-3).state
nb, nf, _ = count_transforms(g, lambda: integ.step(st, 0.0, m.nonlinear, dt=1e-3))
m.fields(st, m._work)
v, w = m._variables, m._work
P = g.empty().nbytes                       # a physical array
C = g.empty_spectral().nbytes              # a spectral array
R = C // 2                                 # a real spectral-shaped factor


def best(f, before=None):
    ts = []
    for _ in range(repeat):
        if before is not None:
            before()
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return 1e3 * min(ts)


rows = []   # (pass, ms per RHS, MB per RHS)
fields = {k: v[k].copy() for k in ("rho", "gx", "gy", "gz")}
loop_arrays = {id(a) for a in v.values() if isinstance(a, np.ndarray) and a.ndim == 3}
targets = [w.scratch, v["rho"], v["gx"], v["gy"], v["gz"]]
reads = len(loop_arrays)                   # rho, gx, gy, gz are read, then written
t = best(lambda: m._loop(v, targets), lambda: [v[k].__setitem__(..., a) for k, a in fields.items()])
rows.append(("fused loop of every term", t, (reads + len(targets)) * P))

spec = g.empty_spectral()
t = best(lambda: np.copyto(spec, st[0]))
copy_rate = 2 * C / (t / 1e3)              # read + write
four = m.ops._four_scratch()
t = best(lambda: jit.values_and_gradient(st[0], m.ops.ik, four))
rows.append(("rho's copy and its 3 products i k rho_hat, one pass", t, 5 * C))
if getattr(g._fft, "_keep", None) is None:   # else the backward keeps its input: no copy
    rows.append(("3 copies before the backward transforms of p",
                 3 * best(lambda: np.copyto(spec, st[1])), 3 * 2 * C))

be = g.backend
n0 = [s.copy() for s in st]
a = [g.empty_spectral() for _ in st]
out = [s.copy() for s in n0]
e, phi1, phi2 = integ.factors(1)
sh_p = {"e": e, "dt": 1e-3, "phi1": phi1}
each_p = [{"u": st[i], "nu": n0[i]} for i in range(1, len(st))]
pred = best(lambda: be.evaluate_each(integ.STAGE, sh_p, each_p, a[1:]))
sh_c = {"dt": 1e-3, "phi2": phi2}
each_c = [{"ai": a[i], "n1i": out[i], "n0i": n0[i]} for i in range(1, len(st))]
corr = best(lambda: be.evaluate_each(integ.CORRECT, sh_c, each_c, out[1:]))
e0, phi10, phi20 = integ.factors(0)        # rho's (its coupled texts read two more arrays)
pred += best(lambda: be.evaluate(integ.STAGE, {"e": e0, "u": st[0], "dt": 1e-3, "phi1": phi10,
                                                "nu": n0[0]}, out=a[0]))
corr += best(lambda: be.evaluate(integ.CORRECT, {"ai": a[0], "dt": 1e-3, "phi2": phi20,
                                                  "n1i": out[0], "n0i": n0[0]}, out=out[0]))
p = len(st) - 1
rows.append(("predictors: rho's, and p's in one pass (per step / 2)", pred / 2,
             (2 * R + 3 * C + 2 * R + p * 3 * C) / 2))
rows.append(("correctors: rho's, and p's in one pass (per step / 2)", corr / 2,
             (R + 4 * C + R + p * 4 * C) / 2))
t = best(lambda: nonfinite_fields(g, st))
rows.append(("finite check (per step / 2)", t / 2, len(st) * C / 2))

floor = transform_floor(g, nb, nf, repeat=repeat) / integ.stages
total_ms = sum(r[1] for r in rows)
total_mb = sum(r[2] for r in rows) / 1e6
print(f"n={n}: a spectral array {C / 1e6:.1f} MB, a physical one {P / 1e6:.1f} MB; "
      f"a plain copy moves {copy_rate / 1e9:.1f} GB/s")
print("| pass | ms per RHS | MB per RHS | GB/s |")
print("| --- | --- | --- | --- |")
for name, ms, b in rows:
    print(f"| {name} | {ms:.2f} | {b / 1e6:.0f} | {b / 1e6 / ms:.1f} |")
print(f"| all | {total_ms:.2f} | {total_mb:.0f} | {total_mb / total_ms:.1f} |")
print(f"FFT floor per RHS {floor:.1f} ms: these passes alone make {1 + total_ms / floor:.2f}x "
      f"the floor; at the copy's rate their bytes take {total_mb / (copy_rate / 1e9) :.1f} ms "
      f"({1 + total_mb / (copy_rate / 1e9) / floor:.2f}x); the target 1.2x leaves {0.2 * floor:.1f} ms")
