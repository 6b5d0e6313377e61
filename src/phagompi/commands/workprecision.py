"""Work-precision study of the time schemes (``phagompi bench wp``).

The reference engulfment scene is the built-in ``demo`` (r_c 10 cell, r_p 3 bead, alpha 4, box
32 um) at dx 0.8 (40^3) and dx 0.4 (80^3).  For each grid: a reference solution (ETDRK2 at a
small dt, checked by Richardson against twice that dt), then every scheme over a ladder of dt
(tolerances for ``adaptive``), all run one after the other in this process.  Error = max over
the output times (every OUTPUT_EVERY = 0.08 s, a multiple of every dt of the ladders, so that
every run has the reference's output times) of |A - A_ref| and of |P - P_ref|.  Speed = wall time of the
run (max over ranks), steps and right-hand-side evaluations.  Observed orders come from
successive dt of each fixed-dt ladder.
"""

from __future__ import annotations

import json
import math
import time

from mpi4py import MPI

from phagompi.setup.build import build
from phagompi.physics.observables import Observables
from phagompi.simulation.reference import a_full
from phagompi.setup.scene import load_scene
from phagompi.simulation.callbacks import standard_simulation
from phagompi.simulation.loop import Unstable
from phagompi.core.timesteppers import make_integrator

GRIDS = {0.8: 40, 0.4: 80}
OUTPUT_EVERY = 0.08

FULL = {
    0.8: dict(t_end=4.0, ref_dt=0.00125,
              ladders={"paper": [0.04, 0.02, 0.01, 0.005, 0.0025],
                       "etdrk2": [0.08, 0.04, 0.02, 0.01, 0.005],
                       "adaptive": [1e-2, 1e-3, 1e-4, 1e-5]}),
    0.4: dict(t_end=1.0, ref_dt=0.001,
              ladders={"paper": [0.02, 0.01, 0.001],
                       "etdrk2": [0.04, 0.02, 0.01],
                       "adaptive": [1e-3, 1e-4, 1e-5]}),
}
QUICK = {0.8: dict(t_end=0.4, ref_dt=0.005,
                   ladders={"paper": [0.04, 0.02], "etdrk2": [0.04, 0.02], "adaptive": [1e-3]})}


def scene_for(dx, t_end):
    n = GRIDS[dx]
    return load_scene("demo", [f"grid.n={n}", f"grid.dx={dx}", f"time.t_end={t_end}",
                               f"time.output_every={OUTPUT_EVERY}", "output.checkpoint_every=0"])


def run_case(scene, scheme, dt=None, tol=None, full=None, comm=None):
    comm = MPI.COMM_WORLD if comm is None else comm
    problem = build(scene, comm=comm)
    dt0 = dt if dt is not None else 0.01
    integ = make_integrator(scheme, problem.grid, problem.model.linear_coefficients(), dt0,
                            tol=tol if tol is not None else 1e-4, dt_max=1.0)
    obs = Observables(problem, full or {})
    sim = standard_simulation(problem, integ, scene["time"]["t_end"], scene["time"]["output_every"],
                              obs)
    comm.Barrier()
    t0 = time.perf_counter()
    status = "ok"
    try:
        sim.run()
    except Unstable as exc:
        status = f"unstable: {exc}"
    rows = sim.callback("observables").rows
    wall = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    return dict(scheme=scheme, dt=dt, tol=tol, wall=wall, steps=sim.step,
                rhs=sim.rhs_evaluations, rejected=sim.rejections, status=status,
                t=[r["t"] for r in rows], A=[r["A"] for r in rows], P=[r["P"] for r in rows])


def error(case, ref):
    if case["status"] != "ok":
        return math.inf, math.inf
    ea = max(abs(a - b) for a, b in zip(case["A"], ref["A"]))
    ep = max(abs(a - b) for a, b in zip(case["P"], ref["P"]))
    return ea, ep


def study(quick=False, log=print):
    comm = MPI.COMM_WORLD
    plan = QUICK if quick else FULL
    results = {"grids": {}, "ranks": comm.Get_size(), "quick": quick}
    for dx, cfg in plan.items():
        scene = scene_for(dx, cfg["t_end"])
        full = {0: a_full(scene, 0, comm, log=log)["A_full"]}
        ref = run_case(scene, "etdrk2", dt=cfg["ref_dt"], full=full)
        ref2 = run_case(scene, "etdrk2", dt=2 * cfg["ref_dt"], full=full)
        rich = error(ref2, ref)[0] / 3.0      # second order: error(ref) ~ |ref2 - ref| / 3
        log(f"dx {dx}: reference ETDRK2 dt {cfg['ref_dt']:g}, Richardson estimate of its A error "
            f"{rich:.2e}, {ref['wall']:.1f} s")
        cases = []
        for scheme, ladder in cfg["ladders"].items():
            for v in ladder:
                kw = dict(tol=v, dt=0.01) if scheme == "adaptive" else dict(dt=v)
                c = run_case(scene, scheme, full=full, **kw)
                c["err_A"], c["err_P"] = error(c, ref)
                cases.append(c)
                log(f"  {scheme:8s} {'tol' if scheme == 'adaptive' else 'dt'} {v:<8g} err_A "
                    f"{c['err_A']:.2e} err_P {c['err_P']:.2e} wall {c['wall']:7.2f} s steps "
                    f"{c['steps']:6d} rhs {c['rhs']:6d} {c['status'][:40]}")
        for scheme in ("paper", "etdrk2"):
            fixed = sorted((c for c in cases if c["scheme"] == scheme and math.isfinite(c["err_A"])),
                           key=lambda c: -c["dt"])
            for a, b in zip(fixed, fixed[1:]):
                if b["err_A"] > 0 and a["err_A"] > 0:
                    b["order_A"] = math.log(a["err_A"] / b["err_A"]) / math.log(a["dt"] / b["dt"])
        results["grids"][str(dx)] = dict(n=GRIDS[dx], t_end=cfg["t_end"], ref_dt=cfg["ref_dt"],
                                         richardson_err_A=rich, ref_wall=ref["wall"], cases=[
                                             {k: v for k, v in c.items() if k not in ("t", "A", "P")}
                                             for c in cases], ref_A=ref["A"], ref_t=ref["t"])
    if len(plan) > 1:
        a8, a4 = results["grids"]["0.8"], results["grids"]["0.4"]
        results["space_error_A_dx0.8"] = max(
            abs(a - b) for ta, a in zip(a8["ref_t"], a8["ref_A"])
            for tb, b in zip(a4["ref_t"], a4["ref_A"]) if abs(ta - tb) <= 1e-9)
    return results


def table(results):
    lines = [f"{'dx':>4} {'scheme':>8} {'dt/tol':>8} {'err_A':>9} {'err_P':>9} {'order':>6} "
             f"{'wall s':>8} {'steps':>6} {'rhs':>6} {'rej':>4}"]
    for dx, g in results["grids"].items():
        for c in g["cases"]:
            v = c["tol"] if c["scheme"] == "adaptive" else c["dt"]
            order = f"{c['order_A']:.2f}" if "order_A" in c else ""
            lines.append(f"{dx:>4} {c['scheme']:>8} {v:>8g} {c['err_A']:9.2e} {c['err_P']:9.2e} "
                         f"{order:>6} {c['wall']:8.2f} {c['steps']:6d} {c['rhs']:6d} {c['rejected']:4d}")
    if "space_error_A_dx0.8" in results:
        lines.append(f"space error of A at dx 0.8 (against dx 0.4, t <= 1 s): "
                     f"{results['space_error_A_dx0.8']:.2e}")
    return "\n".join(lines)


def plot(results, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    markers = {"0.8": "o", "0.4": "s"}
    for dx, g in results["grids"].items():
        for scheme in ("paper", "etdrk2", "adaptive"):
            cs = [c for c in g["cases"] if c["scheme"] == scheme and math.isfinite(c["err_A"])
                  and c["err_A"] > 0]
            if cs:
                ax.loglog([c["wall"] for c in cs], [c["err_A"] for c in cs], marker=markers.get(dx, "x"),
                          label=f"{scheme}, dx {dx}")
    ax.set_xlabel("wall time of the run (s)")
    ax.set_ylabel("max |A(t) - A_ref(t)|")
    ax.set_title(f"work-precision, demo scene, {results['ranks']} rank(s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def write_json(results, path):
    with open(path, "w") as f:
        json.dump(results, f, indent=1, default=float)
