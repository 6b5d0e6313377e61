#!/usr/bin/env python
# Run: OMP_NUM_THREADS=1 PYTHONPATH=src .venv/bin/python benchmarks/wp_step_costs.py
# side-by-side cost per step (one process, one after the other, each after a warm-up run)
import json
from phagompi.runs import workprecision as wp
out = {}
def cost(label, scene, over, t_end, dt, extra=(), scheme="paper", reps=2):
    sc = wp.make_scene(scene, over, t_end, t_end, ["numerics.reference=none", *extra])
    wp.run_case(sc, scheme, dt=dt)          # warm-up: compile, plans
    best = None
    for _ in range(reps):
        c = wp.run_case(sc, scheme, dt=dt)
        w = c["wall"] / c["steps"]
        best = w if best is None else min(best, w)
    out[label] = dict(s_per_step=best, rhs_per_step=c["rhs"] / c["steps"], status=c["status"])
    print(f"{label:40s} {best * 1e3:8.1f} ms/step  ({c['rhs'] / c['steps']:.0f} rhs/step) {c['status'][:30]}", flush=True)
d40, d80 = wp._demo_grid(40), wp._demo_grid(80)
cost("demo 40^3 paper implicit", "demo", d40, 2.0, 0.02)
cost("demo 40^3 paper explicit", "demo", d40, 2.0, 0.02, ["numerics.constraint=explicit"])
cost("demo 40^3 etdrk2", "demo", d40, 2.0, 0.02, scheme="etdrk2")
cost("demo 80^3 paper explicit", "demo", d80, 0.4, 0.02, ["numerics.constraint=explicit"])
cost("demo 80^3 paper implicit", "demo", d80, 0.4, 0.02)
cost("demo 80^3 etdrk2", "demo", d80, 0.4, 0.02, scheme="etdrk2")
s4 = ["grid.n=[112,112,144]", "grid.dx=0.4", "cell.center=[22.4,22.4,18.4]"]
cost("sphere 112x112x144 dx 0.4 paper", "sphere", s4, 0.1, 0.02, reps=1)
cost("sphere 112x112x144 dx 0.4 etdrk2", "sphere", s4, 0.1, 0.02, scheme="etdrk2", reps=1)
print(json.dumps(out, indent=1))
