"""Reduced-model scene files (TOML): the scaled parameters of appendix B, numerics, times.

Same conventions as the 3D scenes (``phagompi.setup.scene``): defaults filled, ``--set key=value``
overrides, each bad field refused with one line naming it and its allowed range.  Built-ins
live in ``phagompi/reduced/scenes/*.toml`` (``fig5``: the parameters of the paper's Fig. 5).
All lengths are in the scaled units of the reduced model (cell radius R0 ~ 1-10), times in
its slow time t~ = eps^2 t.
"""

from __future__ import annotations

from phagompi.setup.scene import SceneError, apply_override, check_value, read_toml, toml_names

INF = float("inf")

SCHEMA = {
    "geometry": {
        "R0": ("num", 5.0, 1e-3, 1e4, "initial cell radius (scaled)"),
        "r0": ("num", None, 1e-4, 1e4, "bead radius (scaled); or lambda_r"),
        "lambda_r": ("num", None, 1e-4, 1e3, "bead radius relative to R0 (r0 = lambda_r R0)"),
    },
    "model": {
        "epsilon": ("num", 0.1, 1e-4, 1.0, "interface width / cell radius (reports alpha, t)"),
        "beta": ("num", 25.0, 0.0, 1e5, "actin polymerisation rate"),
        "alpha_tilde": ("num", 50.0, 0.0, 1e6, "rescaled ratcheting, alpha = eps alpha~"),
        "mu_tilde": ("num", 8.0, 0.0, 1e6, "rescaled volume stiffness"),
        "kappa": ("num", 12.0, 0.0, 1e5, "adhesion strength"),
        "D_rho": ("num", 0.5, 1e-6, 1e3, "phase-field diffusion"),
        "D_p": ("num", 0.2, 1e-6, 1e3, "actin diffusion"),
        "tau": ("num", 10.0, 1e-6, 1e6, "actin turnover time"),
    },
    "numerics": {
        "n": ("int", 384, 8, 2048, "cosine modes on [0, pi] (n + 1 nodes)"),
        "method": ("choice", "BDF", ("BDF", "Radau", "LSODA", "RK45"), None, "scipy integrator"),
        "rtol": ("num", 1e-7, 1e-13, 1e-2, "relative tolerance of the integrator"),
        "atol": ("num", 1e-9, 1e-15, 1e-2, "absolute tolerance of the integrator"),
        "filter_order": ("int", 16, 0, 64, "order of the exponential filter (0: none)"),
    },
    "time": {
        "t_end": ("num", 0.01, 0.0, 1e6, "end time (slow time t~)"),
        "output_every": ("num", 1e-4, 1e-12, 1e6, "interval of the output times"),
        "output_times": ("list", None, None, None, "explicit output times (instead of output_every)"),
        "stages": ("list", [0.0, 3e-4, "max"], None, None,
                   "times of the Fig. 5B/C stages; \"max\" = maximum engulfment"),
    },
    "limits": {
        "lambda_min": ("num", 0.1, 1e-6, 0.99, "smallest Lambda = cos(normal, r^) accepted"),
        "penetration": ("num", 2.0, 0.0, 1e3, "deepest run into the bead, units sqrt(D_rho)"),
        "R_min_fraction": ("num", 0.1, 0.0, 0.99, "smallest R accepted, fraction of R0"),
    },
}


def builtin_names():
    return toml_names("phagompi.reduced", "scenes")


def load_reduced_scene(source="fig5", overrides=()):
    """Load a reduced scene (a path or a built-in name), apply overrides, validate."""
    raw, origin, name, _ = read_toml(source, "reduced scene", "phagompi.reduced", "scenes")
    for item in overrides:
        apply_override(raw, item)
    scene = resolve(raw)
    scene["name"], scene["origin"] = raw.get("name", name), origin
    return scene


def resolve(raw):
    out = {"description": str(raw.get("description", ""))}
    for key in raw:
        if key not in SCHEMA and key not in ("description", "name"):
            raise SceneError(f"unknown section {key!r} (allowed: {', '.join(SCHEMA)})")
    for sec, fields in SCHEMA.items():
        given = raw.get(sec, {})
        if not isinstance(given, dict):
            raise SceneError(f"[{sec}] must be a table")
        for k in given:
            if k not in fields:
                raise SceneError(f"{sec}.{k}: unknown key (allowed: {', '.join(fields)})")
        out[sec] = {}
        for k, spec in fields.items():
            if k == "stages":
                out[sec][k] = _stages(f"{sec}.{k}", given.get(k, spec[1]))
            elif k == "output_times":
                out[sec][k] = _times(f"{sec}.{k}", given.get(k))
            else:
                out[sec][k] = check_value(f"{sec}.{k}", spec, given.get(k))
    g = out["geometry"]
    if g["r0"] is not None and g["lambda_r"] is not None:
        raise SceneError("geometry.r0 and geometry.lambda_r: give one of them, not both")
    if g["r0"] is None:
        g["r0"] = (g["lambda_r"] if g["lambda_r"] is not None else 0.2) * g["R0"]
    g["lambda_r"] = g["r0"] / g["R0"]
    t = out["time"]
    if t["output_every"] > t["t_end"] > 0:
        raise SceneError(f"time.output_every = {t['output_every']:g}: must be at most "
                         f"time.t_end = {t['t_end']:g}")
    return out


def _stages(name, value):
    if not isinstance(value, list) or not value:
        raise SceneError(f"{name} = {value!r}: expected a list of times or \"max\"")
    for v in value:
        if not (v == "max" or (isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0)):
            raise SceneError(f"{name}: {v!r} is neither a time >= 0 nor \"max\"")
    return list(value)


def _times(name, value):
    if value is None:
        return None
    if (not isinstance(value, list) or not value or
            any(isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0 for v in value)):
        raise SceneError(f"{name} = {value!r}: expected a non-empty list of times >= 0")
    return sorted(float(v) for v in value)
