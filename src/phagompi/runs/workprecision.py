"""Work-precision study of the time schemes on whole runs (``phagompi bench wp``).

Scenes: the built-in ``demo`` (r_c 10 cell, r_p 3 bead, alpha 4, box 32 um) to
t = 30 s at dx 0.8 (40^3), and an r_c 14 / r_p 10 engulfment (the ``sphere`` scene in a
56x56x72 box at dx 0.8, cell centre [22.4, 22.4, 18.4]) to t = 100 s.  For each: a reference
(the demo's: ETDRK2 at a small dt, its own error estimated by Richardson against twice that dt,
which is also a case of the ladder; the sphere's: ``adaptive`` at tol 1e-6, ``ref_tol``), then
every case, all run one after the other in this process:
``paper``, ``etdrk2`` (dt ladders), ``adaptive``, ``sbdf2`` and ``hybrid`` (tolerance
ladders; :data:`TOLERANCE_SCHEMES`), all with the linearly implicit volume constraint,
``paper`` with ``numerics.constraint = "explicit"`` (the old
scheme) at its stable dt, and one ``float32`` run.  Every dt divides OUTPUT_EVERY, so every run
has the reference's output times.

Errors: max over the outputs of |A - A_ref| (``err_A``) and |P - P_ref| (``err_P``), and
|A - A_ref| at t_end (``err_A_end``).  A is normalised by one A_full per grid (computed once,
ETDRK2 at ``numerics.reference_dt`` = REF_FULL_DT, and passed to every case, the float32 one
included), so the normalisation cancels out of the comparison.  Speed: wall time of the time
loop (max over ranks), steps, right-hand-side evaluations, rejected steps.  Observed orders come
from successive dt of each fixed-dt ladder.

Space error (the ``space`` section): the demo with ``adaptive`` at tol 1e-4 at dx 0.8 (40^3),
0.5714 (56^3) and 0.4 (80^3), max over the run of |A_dx - A_0.4|.

The paper's own setting (``paper``, explicit constraint, dt 1e-3, dx 0.4) is too long to run
whole here (30000 steps of 80^3): the ``paper_setting`` section measures its cost per step and
its first-order error constant over a 1 s window at dx 0.4 and dx 0.8 against ETDRK2 references
of that window, so that the error of a whole run can be scaled from the dx 0.8 ladder.
"""

from __future__ import annotations

import json
import math
import time

from mpi4py import MPI

from phagompi.setup.build import build
from phagompi.physics.observables import Observables
from phagompi.runs.reference import a_full
from phagompi.setup.scene import load_scene
from phagompi.simulation.callbacks import standard_simulation
from phagompi.simulation.loop import Unstable
from phagompi.core.timesteppers import make_integrator

REF_FULL_DT = 0.1      # s: A_full's reference run (a normalisation, the same for every case)
TARGET_ERR = 1e-4      # target 1: max |A - A_ref| over the whole demo run

DEMO = ["cell.center=[16.0,16.0,12.8]"]
SPHERE = ["grid.n=[56,56,72]", "grid.dx=0.8", "cell.center=[22.4,22.4,18.4]"]


def _demo_grid(n):
    return DEMO + [f"grid.n={n}", f"grid.dx={32.0 / n:.10g}"]


#: schemes whose case value is a tolerance (``time.tol``), not a step
TOLERANCE_SCHEMES = ("adaptive", "sbdf2", "hybrid")


# One case: (scheme, dt or tol, constraint, dtype).
def _cases(paper, etdrk2, adaptive, explicit=(), float32=(), sbdf2=(), hybrid=()):
    return ([("paper", v, "implicit", "float64") for v in paper]
            + [("etdrk2", v, "implicit", "float64") for v in etdrk2]
            + [("adaptive", v, "implicit", "float64") for v in adaptive]
            + [("sbdf2", v, "implicit", "float64") for v in sbdf2]
            + [("hybrid", v, "implicit", "float64") for v in hybrid]
            + [("paper", v, "explicit", "float64") for v in explicit]
            + [("etdrk2", v, "implicit", "float32") for v in float32])


FULL = {
    "scenes": {
        "demo dx 0.8": dict(
            scene="demo", over=_demo_grid(40), t_end=30.0, output_every=0.2, ref_dt=0.0125,
            cases=_cases(paper=[0.2, 0.1, 0.05, 0.025, 0.0125],
                         etdrk2=[0.2, 0.1, 0.05, 0.025], adaptive=[1e-2, 1e-3, 1e-4, 1e-5],
                         explicit=[0.04, 0.02], float32=[0.05], sbdf2=[1e-3, 1e-4, 1e-5],
                         hybrid=[1e-3, 1e-4, 1e-5])),
        "sphere dx 0.8": dict(
            # the reference: `adaptive` at tol 1e-6 (ETDRK2 at dt 0.05 resolved A only to
            # 1.4e-4 by Richardson here, above the errors of the cases it judged; tol 1e-6 is
            # within 1.7e-6 of ETDRK2 at dt 0.0125 over 0-50 s: docs/benchmarks.md, "`sbdf2`,
            # the integrator")
            scene="sphere", over=SPHERE, t_end=100.0, output_every=0.4, ref_tol=1e-6,
            # A_full of this box, given (its own reference run blows up at dt 0.1 and 0.05):
            # 863.122 +- 0.0094 (the cached A_full of docs/benchmarks.md, "Whole runs against
            # the paper's setting"; 865.256 by an earlier version); a normalisation, common to
            # every case
            A_full=863.122,
            cases=_cases(paper=[0.1], etdrk2=[0.1], adaptive=[1e-4], explicit=[0.04],
                         sbdf2=[1e-4], hybrid=[1e-4])),
    },
    # the demo at three dx, the whole run, adaptive at tol 1e-4 (time error ~5e-5, far below
    # the space error; ETDRK2 at dt 0.1 blows up at dx 0.57 and 0.4, measured)
    "space": dict(scene="demo", n=[40, 56, 80], t_end=30.0, output_every=0.2, scheme="adaptive",
                  tol=1e-4),
    # the paper's setting, a 1 s window: (dx, n) -> explicit paper dts, ETDRK2 reference dt
    "paper_setting": dict(t_end=1.0, output_every=0.04, grids={0.8: 40, 0.4: 80},
                          dts=[0.008, 0.004], ref_dt=0.01),
}
QUICK = {
    "scenes": {
        "demo dx 0.8": dict(
            scene="demo", over=_demo_grid(40), t_end=1.6, output_every=0.2, ref_dt=0.0125,
            cases=_cases(paper=[0.1, 0.05], etdrk2=[0.1, 0.05], adaptive=[1e-3],
                         explicit=[0.04], float32=[0.05], sbdf2=[1e-3], hybrid=[1e-3])),
    },
}


def make_scene(name, over, t_end, output_every, extra=()):
    return load_scene(name, list(over) + [f"time.t_end={t_end}",
                                          f"time.output_every={output_every}",
                                          "output.checkpoint_every=0", *extra])


def run_case(scene, scheme, dt=None, tol=None, full=None, comm=None):
    comm = MPI.COMM_WORLD if comm is None else comm
    problem = build(scene, comm=comm)
    dt0 = dt if dt is not None else 0.01
    integ = make_integrator(scheme, problem.grid, problem.model.linear_coefficients(), dt0,
                            tol=tol if tol is not None else 1e-4, dt_max=1.0,
                            split=problem.model.split_drift)
    problem.model.split_drift(getattr(integ, "implicit", False))     # sbdf2's implicit drift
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
    if status == "ok" and not all(math.isfinite(r["A"]) for r in rows):
        status = "non-finite A"
    return dict(scheme=scheme, dt=dt, tol=tol, wall=wall, steps=sim.step,
                rhs=sim.rhs_evaluations, rejected=sim.rejections,
                products=getattr(integ, "products", 0), status=status,
                t=[r["t"] for r in rows], A=[r["A"] for r in rows], P=[r["P"] for r in rows])


def error(case, ref):
    """(max |A - A_ref|, max |P - P_ref|, |A - A_ref| at the end) over the common output times."""
    if case["status"] != "ok":
        return math.inf, math.inf, math.inf
    r = {round(t, 6): (a, p) for t, a, p in zip(ref["t"], ref["A"], ref["P"])}
    pairs = [(a, p, r[round(t, 6)]) for t, a, p in zip(case["t"], case["A"], case["P"])
             if round(t, 6) in r]
    if len(pairs) < len(ref["t"]):
        return math.inf, math.inf, math.inf
    ea = max(abs(a - ra) for a, _, (ra, _) in pairs)
    ep = max(abs(p - rp) for _, p, (_, rp) in pairs)
    return ea, ep, abs(pairs[-1][0] - pairs[-1][2][0])


def _full(scene, comm, log):
    return {0: a_full(dict(scene, numerics=dict(scene["numerics"], reference_dt=REF_FULL_DT)),
                      0, comm, log=log)["A_full"]}


def _strip(c):
    return {k: v for k, v in c.items() if k not in ("t", "A", "P")}


def _value(c):
    return c["tol"] if c["scheme"] in TOLERANCE_SCHEMES else c["dt"]


def _label(c):
    s = c["scheme"]
    if c.get("constraint") == "explicit":
        s += "-expl"
    if c.get("dtype") == "float32":
        s += "-f32"
    return s


def _orders(cases):
    for key in {(c["scheme"], c["constraint"], c["dtype"]) for c in cases
                if c["scheme"] not in TOLERANCE_SCHEMES}:
        fixed = sorted((c for c in cases if (c["scheme"], c["constraint"], c["dtype"]) == key
                        and math.isfinite(c["err_A"]) and c["err_A"] > 0), key=lambda c: -c["dt"])
        for a, b in zip(fixed, fixed[1:]):
            b["order_A"] = math.log(a["err_A"] / b["err_A"]) / math.log(a["dt"] / b["dt"])


def study_scene(cfg, log, comm):
    base = make_scene(cfg["scene"], cfg["over"], cfg["t_end"], cfg["output_every"])
    full = {0: cfg["A_full"]} if "A_full" in cfg else _full(base, comm, log)
    if "ref_tol" in cfg:         # adaptive at a tight tol; no Richardson estimate of its error
        ref = run_case(base, "adaptive", tol=cfg["ref_tol"], full=full)
        what = f"adaptive tol {cfg['ref_tol']:g}"
    else:
        ref = run_case(base, "etdrk2", dt=cfg["ref_dt"], full=full)
        what = f"ETDRK2 dt {cfg['ref_dt']:g}"
    log(f"  reference {what}: {ref['wall']:.1f} s, {ref['steps']} steps, {ref['status']}")
    cases = []
    for scheme, v, constraint, dtype in cfg["cases"]:
        scene = make_scene(cfg["scene"], cfg["over"], cfg["t_end"], cfg["output_every"],
                           [f"numerics.constraint={constraint}", f"numerics.dtype={dtype}"])
        tolerance = scheme in TOLERANCE_SCHEMES
        kw = dict(tol=v, dt=0.01) if tolerance else dict(dt=v)
        c = run_case(scene, scheme, full=full, **kw)
        c.update(constraint=constraint, dtype=dtype)
        c["err_A"], c["err_P"], c["err_A_end"] = error(c, ref)
        cases.append(c)
        log(f"  {_label(c):13s} {'tol' if tolerance else 'dt'} {v:<8g} err_A "
            f"{c['err_A']:.2e} err_P {c['err_P']:.2e} end {c['err_A_end']:.2e} wall "
            f"{c['wall']:7.2f} s steps {c['steps']:6d} rhs {c['rhs']:6d} krylov "
            f"{c['products']:6d} {c['status'][:40]}")
    ref2 = [c for c in cases if c["scheme"] == "etdrk2" and c["dtype"] == "float64"
            and "ref_dt" in cfg and c["dt"] == 2 * cfg["ref_dt"]]
    rich = ref2[0]["err_A"] / 3.0 if ref2 else None   # second order: err(ref) ~ |ref2 - ref| / 3
    if rich is not None:
        log(f"  Richardson estimate of the reference's A error: {rich:.2e}")
    _orders(cases)
    # float32 against float64 at the same scheme and dt
    for c in cases:
        if c["dtype"] == "float32":
            twin = [d for d in cases if d["dtype"] == "float64" and d["scheme"] == c["scheme"]
                    and d["dt"] == c["dt"] and d["constraint"] == c["constraint"]]
            c["f32_minus_f64_A"] = error(c, twin[0])[0] if twin else None
    return dict(t_end=cfg["t_end"], output_every=cfg["output_every"], ref_dt=cfg.get("ref_dt"),
                ref_tol=cfg.get("ref_tol"),
                A_full=full[0], n=base["grid"]["n"], dx=base["grid"]["dx"],
                richardson_err_A=rich, ref_wall=ref["wall"], ref_steps=ref["steps"],
                ref_t=ref["t"], ref_A=ref["A"], ref_P=ref["P"], cases=[_strip(c) for c in cases])


def study_space(cfg, log, comm):
    runs = {}
    for n in cfg["n"]:
        scene = make_scene(cfg["scene"], _demo_grid(n), cfg["t_end"], cfg["output_every"])
        c = run_case(scene, cfg["scheme"], dt=cfg.get("dt", 0.01), tol=cfg.get("tol"),
                     full=_full(scene, comm, log))
        runs[n] = c
        log(f"  space: n {n} dx {32.0 / n:.4g}: {c['wall']:.1f} s, {c['steps']} steps, "
            f"{c['wall'] / max(c['steps'], 1):.3f} s/step, A(end) {c['A'][-1]:.5f} {c['status']}")
    finest = runs[max(cfg["n"])]
    out = dict(scheme=cfg["scheme"], tol=cfg.get("tol"), dt=cfg.get("dt"), t_end=cfg["t_end"],
               runs=[])
    for n, c in runs.items():
        ea, ep, ee = error(c, finest)
        out["runs"].append(dict(n=n, dx=32.0 / n, wall=c["wall"], steps=c["steps"], status=c["status"],
                                A_end=c["A"][-1], P_end=c["P"][-1], diff_A=ea, diff_P=ep,
                                diff_A_end=ee, t=c["t"], A=c["A"]))
    return out


def study_paper_setting(cfg, log, comm):
    out = dict(t_end=cfg["t_end"], ref_dt=cfg["ref_dt"], grids={})
    for dx, n in cfg["grids"].items():
        base = make_scene("demo", _demo_grid(n), cfg["t_end"], cfg["output_every"])
        full = _full(base, comm, log)
        ref = run_case(base, "etdrk2", dt=cfg["ref_dt"], full=full)
        expl = make_scene("demo", _demo_grid(n), cfg["t_end"], cfg["output_every"],
                          ["numerics.constraint=explicit"])
        g = dict(n=n, ref_wall=ref["wall"], ref_steps=ref["steps"], cases=[])
        for dt in cfg["dts"]:
            c = run_case(expl, "paper", dt=dt, full=full)
            c["err_A"], c["err_P"], c["err_A_end"] = error(c, ref)
            c["wall_per_step"] = c["wall"] / max(c["steps"], 1)
            g["cases"].append(_strip(c))
            log(f"  paper-expl 1 s window dx {dx}: dt {dt:g} err_A {c['err_A']:.2e} "
                f"wall {c['wall']:.1f} s ({c['wall_per_step'] * 1e3:.1f} ms/step)")
        out["grids"][str(dx)] = g
    return out


def study(quick=False, log=print, partial=None):
    """The whole study (QUICK: the demo's first 1.6 s, a few cases).  ``partial``: a JSON path
    rewritten after every section, so that an interrupted study keeps what it measured."""
    comm = MPI.COMM_WORLD
    plan = QUICK if quick else FULL
    results = {"ranks": comm.Get_size(), "quick": quick, "scenes": {}}

    def checkpoint():
        results["targets"] = targets(results)
        if partial and comm.Get_rank() == 0:
            write_json(results, partial)

    sections = [(f"{name}: t_end {cfg['t_end']:g} s", results["scenes"], name, study_scene, cfg)
                for name, cfg in plan["scenes"].items() if name.startswith("demo")]
    if "paper_setting" in plan:
        sections.append(("paper's setting (paper, explicit constraint), 1 s windows", results,
                         "paper_setting", study_paper_setting, plan["paper_setting"]))
    if "space" in plan:
        sections.append(("space error, demo", results, "space", study_space, plan["space"]))
    sections += [(f"{name}: t_end {cfg['t_end']:g} s", results["scenes"], name, study_scene, cfg)
                 for name, cfg in plan["scenes"].items() if not name.startswith("demo")]
    for title, where, key, fn, cfg in sections:
        log(title)
        where[key] = fn(cfg, log, comm)
        checkpoint()
    return results


def _wall_at(cases, err):
    """Wall time of a fixed-dt ladder at error ``err``: log-log interpolation between the two
    neighbouring dt (first-order extrapolation beyond the finest); (wall, how)."""
    ok = sorted((c for c in cases if math.isfinite(c["err_A"]) and c["err_A"] > 0),
                key=lambda c: c["err_A"])
    if not ok:
        return None, "none"
    above = [c for c in ok if c["err_A"] > err]
    below = [c for c in ok if c["err_A"] <= err]
    if not above:
        best = min(below, key=lambda c: c["wall"])
        return best["wall"], f"measured, dt {best['dt']:g}"
    if below:
        a, b = above[0], below[-1]
        x = math.log(err / a["err_A"]) / math.log(b["err_A"] / a["err_A"])
        w = math.exp(math.log(a["wall"]) + x * math.log(b["wall"] / a["wall"]))
        return w, f"interpolated between dt {a['dt']:g} and {b['dt']:g}"
    c = ok[0]
    order = c.get("order_A", 1.0)
    factor = (c["err_A"] / err) ** (1.0 / max(order, 0.5))
    return c["wall"] * factor, (f"extrapolated from dt {c['dt']:g} at order {order:.2f} to "
                                f"dt {c['dt'] / factor:.3g}")


def targets(results):
    out = {}
    demo = results["scenes"].get("demo dx 0.8")
    if demo is None:
        return out
    cases = demo["cases"]
    sel = lambda s, con="implicit": [c for c in cases if c["scheme"] == s and c["constraint"] == con  # noqa: E731
                                     and c["dtype"] == "float64"]
    meet = [c for c in cases if c["dtype"] == "float64" and c["err_A"] <= TARGET_ERR]
    if meet:
        best = min(meet, key=lambda c: c["wall"])
        t1 = dict(best=f"{_label(best)} {_value(best):g}", best_wall=best["wall"],
                  best_err_A=best["err_A"])
        for key, ladder in (("paper", sel("paper")), ("paper-expl", sel("paper", "explicit"))):
            w, how = _wall_at(ladder, TARGET_ERR)
            t1[key] = dict(wall=w, how=how, ratio=None if w is None else w / best["wall"])
        out["1"] = t1
    t3 = []
    et = sel("etdrk2")
    for c in sel("adaptive"):
        w, how = _wall_at(et, c["err_A"])
        t3.append(dict(tol=c["tol"], err_A=c["err_A"], err_over_tol=c["err_A"] / c["tol"],
                       wall=c["wall"], etdrk2_wall=w, how=how,
                       cost_ratio=None if w is None else c["wall"] / w))
    out["3"] = t3
    return out


def table(results):
    lines = [f"{'scene':>14} {'scheme':>13} {'dt/tol':>8} {'err_A':>9} {'err_P':>9} {'A_end':>9} "
             f"{'order':>6} {'wall s':>8} {'steps':>6} {'rhs':>6} {'rej':>4} {'krylov':>6}"]
    for name, g in results["scenes"].items():
        ref = g["ref_dt"] if g.get("ref_dt") is not None else g["ref_tol"]
        kind = "(Richardson)" if g.get("ref_dt") is not None else "(adaptive)"
        lines.append(f"{name:>14} {'reference':>13} {ref:>8g} "
                     f"{g['richardson_err_A'] or float('nan'):9.2e} {kind:>26} "
                     f"{g['ref_wall']:8.2f} {g['ref_steps']:6d}")
        for c in g["cases"]:
            order = f"{c['order_A']:.2f}" if "order_A" in c else ""
            lines.append(f"{name:>14} {_label(c):>13} {_value(c):>8g} {c['err_A']:9.2e} "
                         f"{c['err_P']:9.2e} {c['err_A_end']:9.2e} {order:>6} {c['wall']:8.2f} "
                         f"{c['steps']:6d} {c['rhs']:6d} {c['rejected']:4d}"
                         + (f" {c['products']:6d}" if c.get("products") else ""))
            if c.get("f32_minus_f64_A") is not None:
                lines.append(f"{'':>14} {'':>13} float32 - float64 (same dt): max |dA| "
                             f"{c['f32_minus_f64_A']:.2e}")
    if "space" in results:
        s = results["space"]
        lines.append(f"space (demo, {s['scheme']} {s['tol'] or s['dt']:g}, t <= {s['t_end']:g} s): "
                     f"max |A_dx - A_0.4|")
        for r in s["runs"]:
            lines.append(f"  dx {r['dx']:.4g} (n {r['n']}): {r['diff_A']:.2e} (end {r['diff_A_end']:.2e}),"
                         f" A(end) {r['A_end']:.5f}, wall {r['wall']:.1f} s for {r['steps']} steps")
    if "paper_setting" in results:
        for dx, g in results["paper_setting"]["grids"].items():
            for c in g["cases"]:
                lines.append(f"paper-expl, 1 s window, dx {dx}: dt {c['dt']:g} err_A {c['err_A']:.2e} "
                             f"{c['wall_per_step'] * 1e3:.1f} ms/step")
    t = results.get("targets", {})
    if "1" in t:
        t1 = t["1"]
        lines.append(f"target 1 (err_A <= {TARGET_ERR:g}, demo): best {t1['best']} "
                     f"({t1['best_err_A']:.2e}, {t1['best_wall']:.2f} s)")
        for k in ("paper", "paper-expl"):
            if t1[k]["wall"] is not None:
                lines.append(f"  {k}: {t1[k]['wall']:.1f} s ({t1[k]['how']}): {t1[k]['ratio']:.1f}x")
    for a in t.get("3", []):
        if a["etdrk2_wall"] is not None:
            lines.append(f"target 3: adaptive tol {a['tol']:g}: err {a['err_A']:.2e} "
                         f"({a['err_over_tol']:.2f} tol), {a['wall']:.2f} s = {a['cost_ratio']:.2f}x "
                         f"etdrk2 at that error ({a['how']})")
    return "\n".join(lines)


def plot(results, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results["scenes"])
    fig, axes = plt.subplots(1, len(names), figsize=(6.0 * len(names), 4.8), squeeze=False)
    for ax, name in zip(axes[0], names):
        g = results["scenes"][name]
        for key in sorted({_label(c) for c in g["cases"]}):
            cs = sorted((c for c in g["cases"] if _label(c) == key and math.isfinite(c["err_A"])
                         and c["err_A"] > 0), key=lambda c: -_value(c))
            if cs:
                ax.loglog([c["wall"] for c in cs], [c["err_A"] for c in cs], marker="o", label=key)
                for c in cs:
                    ax.annotate(f"{_value(c):g}", (c["wall"], c["err_A"]), fontsize=6)
        if name.startswith("demo") and "space" in results:
            for r in results["space"]["runs"]:
                if r["diff_A"] > 0:
                    ax.axhline(r["diff_A"], ls=":", color="grey")
                    ax.annotate(f"space: dx {r['dx']:.2g} vs 0.4", (ax.get_xlim()[0], r["diff_A"]),
                                fontsize=7, color="grey")
        ax.set_xlabel("wall time of the run (s)")
        ax.set_ylabel("max over the run of |A(t) - A_ref(t)|")
        ax.set_title(f"{name}, t <= {g['t_end']:g} s, {results['ranks']} rank(s)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def write_json(results, path):
    with open(path, "w") as f:
        json.dump(results, f, indent=1, default=float)
