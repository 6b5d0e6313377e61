"""The passes of a step, per right-hand side (cProfile tottime / RHS), 1 rank.

  PYTHONPATH=TREE/src .venv/bin/python benchmarks/step_profile.py N SCHEME STEPS

The sphere scene (box 102.4 um, static relaxation 0.05 s) at N^3; each step followed by the
finite check, as in a run; the 16 costliest functions, a generated kernel named by its first
text.  Runs on the frozen base too (the API both share)."""
import cProfile, pstats, sys, time
from phagompi.runs.bench import sphere_scene
from phagompi.setup.build import build
from phagompi.core.timesteppers import make_integrator
from phagompi.simulation.callbacks import nonfinite_fields
n = int(sys.argv[1]); scheme = sys.argv[2]; steps = int(sys.argv[3])
scene = sphere_scene(n, scheme); scene["model"]["static_relax_time"] = 0.05
problem = build(scene); m = problem.model; g = problem.grid
t = scene["time"]
integ = make_integrator(scheme, g, m.linear_coefficients(), 1e-3, tol=t["tol"], norm=m.error_norm)
st = problem.state
for _ in range(2):
    st = integ.step(st, 0.0, m.nonlinear, dt=1e-3).state
integ.dt_next = 1e-3
pr = cProfile.Profile(); rhs = [0]
def N(s, t):
    rhs[0] += 1; return m.nonlinear(s, t)
t0 = time.perf_counter(); pr.enable()
for k in range(steps):
    r = integ.step(st, 0.0, N, dt=(None if integ.adaptive else 1e-3)); st = r.state
    nonfinite_fields(g, st)
pr.disable(); el = time.perf_counter() - t0
s = pstats.Stats(pr); R = rhs[0]
rows = []
for (f, line, fn), (cc, nc, tt, ct, callers) in s.stats.items():
    name = f.split("/")[-1] + ":" + fn
    if "kernels/k_" in f:
        src = open(f).read().split("\n")
        name = "kernel " + next((l[2:70] for l in src if l.startswith("# ")), "?")
    rows.append((tt, nc, name))
rows.sort(reverse=True)
print(f"## {scheme} n={n}: {1e3*el/R:.1f} ms/RHS (profiled), {R} RHS in {steps} steps")
for tt, nc, name in rows[:16]:
    print(f"{1e3*tt/R:8.2f} ms/RHS  {nc/R:5.1f} calls/RHS  {name}")
