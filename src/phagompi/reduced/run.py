"""``phagompi reduced SCENE``: solve the reduced model and write its outputs into one directory.

OUT (default ``out/reduced/<name>``): ``reduced.toml`` (the resolved scene), ``shape.h5``
(theta, t, R[t, theta] and every parameter as attributes), ``R.csv`` (the same table: one
row per output time), ``observables.csv`` (engulfed angle, cap fraction, volume, range
margins per output time), ``summary.json`` and the pictures ``fig5b.png``/``fig5c.png``.
An OUT that already holds a run is refused unless ``overwrite``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from phagompi.setup.scene import SceneError, toml_value
from phagompi.reduced.scene import load_reduced_scene
from phagompi.reduced.solver import Limits, ReducedModel, ReducedParameters

OUTPUTS = ("reduced.toml", "shape.h5", "R.csv", "observables.csv", "summary.json")


def model_of(scene):
    g, m, n, lim = scene["geometry"], scene["model"], scene["numerics"], scene["limits"]
    params = ReducedParameters(R0=g["R0"], r0=g["r0"], **m)
    return ReducedModel(params, n=n["n"], limits=Limits(**lim), filter_order=n["filter_order"])


def solve_scene(scene):
    model = model_of(scene)
    t = scene["time"]
    if t["output_times"] is not None:
        times = t["output_times"]
    else:
        times = np.arange(0.0, t["t_end"] * (1 + 1e-12), t["output_every"]) if t["t_end"] > 0 else [0.0]
    stage_times = [s for s in t["stages"] if s != "max"]
    n = scene["numerics"]
    return model.solve(t["t_end"], list(times) + stage_times, method=n["method"], rtol=n["rtol"],
                       atol=n["atol"])


def stages_of(result, stages):
    """(label, t, R) per requested stage; "max": the output time of largest engulfed angle."""
    chi = [result.contact(R)[0] for R in result.R]
    out = []
    for s in stages:
        if s == "max":
            i = int(np.argmax(chi))
            out.append(("maximum engulfment", float(result.t[i]), result.R[i]))
        else:
            if s > result.t[-1] + 1e-15:
                continue          # past the end of the run (it left the model's range before)
            i = int(np.argmin(np.abs(result.t - s)))
            label = "initial condition" if s == 0 else "early pedestal" if not out[1:] else "stage"
            out.append((label, float(result.t[i]), result.R[i]))
    return out


def run_reduced(source="fig5", overrides=(), out=None, overwrite=False, figures=True, log=print):
    scene = load_reduced_scene(source, overrides)
    out = Path(out) if out is not None else Path("out") / "reduced" / scene["name"]
    held = [f for f in OUTPUTS if (out / f).exists()]
    if held and not overwrite:
        raise SceneError(f"{out} already holds a reduced run ({', '.join(held)}); "
                         f"pass --overwrite or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    (out / "reduced.toml").write_text(_to_toml(scene))
    p = scene["model"]
    log(f"reduced model {scene['name']}: R0 {scene['geometry']['R0']:g}, r0 {scene['geometry']['r0']:g}, "
        f"beta {p['beta']:g}, alpha~ {p['alpha_tilde']:g} (alpha = {p['epsilon'] * p['alpha_tilde']:g}), "
        f"mu~ {p['mu_tilde']:g}, n {scene['numerics']['n']}")
    result = solve_scene(scene)
    rows = result.table()
    eps = p["epsilon"]
    for r in rows:
        r["t_unscaled"] = r["t"] / eps ** 2
    i_max = int(np.argmax([r["chi_deg"] for r in rows]))
    summary = {
        "scene": scene["name"], "stop": result.stop, "left_range": not result.ok and
        "range" in result.stop, "t_stop": result.t_stop, "wall_s": result.wall_s,
        "rhs_evaluations": int(result.nfev), "jacobians": int(result.njev),
        "pushing_integral_I_p": result.model.I_p,
        "max_engulfed_angle_deg": rows[i_max]["chi_deg"], "t_max_engulfment": rows[i_max]["t"],
        "A_cap_max": rows[i_max]["A_cap"], "volume_rel_final": rows[-1]["volume_rel"],
    }
    _write_h5(out / "shape.h5", scene, result)
    _write_csv(out / "observables.csv", rows)
    with open(out / "R.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t"] + [f"{x:.12g}" for x in result.theta])
        for t, R in zip(result.t, result.R):
            w.writerow([repr(float(t))] + [repr(float(x)) for x in R])
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    log(f"  {result.stop}; wall {result.wall_s:.2f} s, {result.nfev} right-hand sides")
    log(f"  maximum engulfment: chi = {summary['max_engulfed_angle_deg']:.1f} deg "
        f"(cap fraction {summary['A_cap_max']:.3f}) at t = {summary['t_max_engulfment']:.4g} "
        f"(unscaled {summary['t_max_engulfment'] / eps ** 2:.4g})")
    if figures:
        from phagompi.reduced.figures import cross_sections, surfaces
        st = stages_of(result, scene["time"]["stages"])
        for path in (surfaces(result, st, out / "fig5b.png"), cross_sections(result, st, out / "fig5c.png")):
            log(f"  wrote {path}")
    log(f"  outputs in {out}")
    return result, summary


def _write_csv(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: repr(float(v)) for k, v in r.items()})


def _write_h5(path, scene, result):
    import h5py
    with h5py.File(path, "w") as f:
        f["theta"] = result.theta
        f["t"] = result.t
        f["R"] = result.R
        f["R"].attrs["layout"] = "R[time index, theta index], scaled length"
        f.attrs["stop"] = result.stop
        f.attrs["t_stop"] = result.t_stop
        for sec in ("geometry", "model", "numerics", "limits"):
            for k, v in scene[sec].items():
                f.attrs[f"{sec}.{k}"] = v


def _to_toml(scene):
    lines = [f"description = {toml_value(scene['description'])}", ""]
    for sec in ("geometry", "model", "numerics", "time", "limits"):
        lines.append(f"[{sec}]")
        for k, v in scene[sec].items():
            if v is None or (sec, k) == ("geometry", "lambda_r"):   # lambda_r = r0 / R0
                continue
            lines.append(f"{k} = {toml_value(v)}")
        lines.append("")
    return "\n".join(lines)
