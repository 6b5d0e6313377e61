"""Scene files: TOML in, a validated, fully resolved dictionary out.

A scene holds everything a run needs (grid, time, model parameters, the cell, the particles,
an optional substrate, output and numerics).  Loading applies the defaults (the paper's
table 1), the ``--set key=value`` overrides, and checks every field: a bad one raises
:class:`SceneError` with one line naming the field, the value and the allowed range, before
any heavy work starts.  Built-in scenes live in ``phagompi/scenes/*.toml``.
"""

from __future__ import annotations

import copy
import math
import numbers
import tomllib
from importlib import resources
from pathlib import Path

from phagompi.core.errors import InputError
from phagompi.core.backend import BACKENDS, DTYPES
from phagompi.core.basis import SYMMETRIES
from phagompi.core.fft import DECOMPOSITIONS
from phagompi.core.grid import DEALIAS_MODES
from phagompi.core.resolution import TAIL_THRESHOLD
from phagompi.core.timesteppers import SCHEMES
from phagompi.physics.parameters import TABLE_1
from phagompi.physics.static_fields import STATIC_INITS


class SceneError(InputError):
    """A scene field is missing, unknown, or out of range (one line, names the field)."""


INF = math.inf

# key: (type, default, low, high, help). type "num" = int or float; ranges inclusive.
SECTIONS = {
    "grid": {
        "n": ("ints3", 64, 8, 4096, "points per axis (one int or three)"),
        "dx": ("num", 0.8, 1e-3, 100.0, "grid spacing, micron"),
        "symmetry": ("choice", "none", (*SYMMETRIES, "auto"), None, "mirror planes x,y = 0, L/2"),
    },
    "time": {
        "t_end": ("num", 50.0, 0.0, 1e7, "end time, s"),
        "dt": ("num", 0.05, 1e-7, 10.0, "time step, s (the first step with adaptive)"),
        "scheme": ("choice", "etdrk2", tuple(SCHEMES), None, "time integrator"),
        "tol": ("num", 1e-4, 1e-12, 1.0, "adaptive: error per step (RMS, relative to rho)"),
        "dt_max": ("num", 1.0, 1e-7, 1e3, "adaptive: largest step, s"),
        "dt_min": ("num", 1e-8, 1e-12, 1.0, "adaptive: smallest step before giving up, s"),
        "krylov_rtol": ("num", 1e-2, 1e-10, 0.5, "sbdf2, hybrid: residual reduction of each step's solve"),
        "output_every": ("num", 1.0, 1e-6, 1e7, "observables interval, s"),
        "progress_every": ("num", 5.0, 1e-6, 1e7, "progress line interval, s of simulated time"),
        "settle_err": ("num", 0.0, 0.0, 1.0, "stop once the extrapolated A(t -> inf) has an "
                       "error bar within this (0: off; run to t_end)"),
        "settle_after": ("num", 400.0, 0.0, 1e7, "the settled stop is tried from this time on, s"),
        "settle_every": ("num", 10.0, 1e-6, 1e7, "the settled stop is tried every this, s"),
    },
    "model": {
        "alpha": ("num", TABLE_1["alpha"], 0.0, 1e3, "actin ratcheting velocity, micron/s"),
        "beta": ("num", None, 0.0, 1e4, "actin polymerisation rate, 1/s (default 3 alpha)"),
        "kappa": ("num", TABLE_1["kappa"], 0.0, 1e4, "adhesion strength, micron^2/s"),
        "lambda": ("num", TABLE_1["lambda"], 0.0, 1e4, "excluded-volume strength, 1/s"),
        "tau": ("num", TABLE_1["tau"], 1e-6, 1e9, "actin turnover time, s"),
        "mu": ("num", TABLE_1["mu"], 0.0, 1e3, "volume-constraint stiffness, 1/micron^3"),
        "D_rho": ("num", TABLE_1["D_rho"], 1e-6, 1e3, "phase-field diffusion, micron^2/s"),
        "D_p": ("num", TABLE_1["D_p"], 0.0, 1e3, "actin diffusion, micron^2/s"),
        "D_phi": ("num", TABLE_1["D_phi"], 1e-6, 1e3, "diffusion of the static-field relaxation, micron^2/s"),
        "surface_tension_correction": ("bool", False, None, None, "add + D_rho c |grad rho|"),
        "projector_eps": ("num", TABLE_1["projector_eps"], 1e-12, 1.0, "regularisation of n, relative to max |grad Phi|"),
        "static_relax_time": ("num", 2.0, 0.0, 1e3, "relaxation time of the static fields, s"),
        "static_dt": ("num", 0.01, 1e-6, 1.0, "time step of the static-field relaxation, s"),
    },
    "cell": {
        "radius": ("num", TABLE_1["r_c"], 0.5, 1e4, "initial cell radius r_c, micron"),
        "center": ("vec3", None, -1e6, 1e6, "cell centre, micron (default: box centre)"),
    },
    "substrate": {
        "enabled": ("bool", False, None, None, "flat substrate below the cell"),
        "height": ("num", 4.0, 0.0, 1e6, "z of the substrate surface, micron"),
        "kappa": ("num", 5.0, 0.0, 1e4, "adhesion strength kappa_s"),
        "beta": ("num", 6.0, 0.0, 1e4, "actin polymerisation rate beta_s"),
        "lambda": ("num", None, 0.0, 1e4, "excluded-volume strength (default model.lambda)"),
    },
    "output": {
        "checkpoint_every": ("num", 25.0, 0.0, 1e7, "checkpoint interval, s of simulated time (0: off)"),
        "checkpoint_wall": ("num", 30.0, 0.0, 1e6, "checkpoint interval, minutes of wall time (0: off)"),
        "checkpoint_keep": ("int", 2, 1, 1000, "how many of the newest checkpoints to keep"),
        "snapshot_every": ("num", 0.0, 0.0, 1e7, "ParaView snapshot interval, s (0: off)"),
        "tail_threshold": ("num", TAIL_THRESHOLD, 0.0, 1.0, "resolution monitor: warn when a field's "
                           "energy fraction above 2/3 of the Nyquist wavenumber exceeds this"),
        "tail_stop": ("bool", False, None, None, "stop the run at the first row above "
                      "tail_threshold (sweep --refine sets it: a finer grid goes on from there)"),
    },
    "numerics": {
        "dtype": ("choice", "float64", tuple(DTYPES), None, "real precision"),
        "backend": ("choice", "numpy", BACKENDS, None, "array backend"),
        "dealias": ("choice", "none", DEALIAS_MODES, None, "dealiasing"),
        "decomposition": ("choice", "pencil", DECOMPOSITIONS, None, "MPI decomposition"),
        "threads": ("int", None, 1, 1024, "FFTW and numexpr threads per rank "
                    "(default $PHAGOMPI_THREADS, else 1)"),
        "constraint": ("choice", "implicit", ("implicit", "explicit"), None,
                       "volume constraint: linearly implicit (no step limit) or explicit"),
        "static_init": ("choice", "smooth", STATIC_INITS, None, "how the static fields start: "
                        "the continuum body (smooth) or the paper's step function (pixel)"),
        "reference": ("choice", "auto", ("auto", "none"), None, "A_full reference run"),
        "reference_t_max": ("num", 200.0, 0.0, 1e5, "longest reference run, s"),
        "reference_dt": ("num", 0.02, 1e-6, 10.0, "time step of the reference run (ETDRK2), s"),
    },
}

PARTICLE = {
    "shape": ("choice", "sphere", ("sphere", "spheroid", "spherocylinder"), None, "particle shape"),
    "radius": ("num", 4.0, 0.1, 1e4, "sphere radius, equal-volume radius, or cylinder radius"),
    "semi_axes": ("vec2", None, 0.05, 1e4, "spheroid [a, c]: equatorial, polar semi-axis"),
    "aspect": ("num", None, 1e-3, 1e3, "spheroid c/a (with radius; <1 oblate, >1 prolate)"),
    "equal_volume": ("bool", True, None, None, "with aspect: keep the volume of the sphere of radius"),
    "length": ("num", None, 0.0, 1e4, "spherocylinder: length of the cylinder part"),
    "axis": ("vec3", None, -1e6, 1e6, "symmetry axis (spheroid, spherocylinder)"),
    "center": ("vec3", None, -1e6, 1e6, "particle centre, micron (or use theta)"),
    "theta": ("num", 0.0, -360.0, 360.0, "placement: polar angle from +z of the contact, degrees"),
    "phi": ("num", 0.0, -360.0, 360.0, "placement: azimuth of the contact, degrees"),
    "contact": ("choice", "tip", ("tip", "side", "rim", "bottom"), None,
                "which part touches the cell (tip/bottom: along the axis; side/rim: across)"),
    "gap": ("num", 0.0, -1e3, 1e3, "placement: surface gap to the cell, micron"),
    "kappa": ("num", None, 0.0, 1e4, "adhesion strength (default model.kappa)"),
    "beta": ("num", None, 0.0, 1e4, "actin polymerisation rate (default model.beta)"),
    "D_psi": ("num", None, 1e-6, 1e3, "own relaxation diffusion of Psi (default: Psi = Phi)"),
    "appear_time": ("num", 0.0, 0.0, 1e7, "time the particle is presented, s"),
}

TOP_LEVEL = set(SECTIONS) | {"particles", "name", "description"}

#: Keys that were once in the schema and never did anything: accepted and dropped, so that the
#: scene files and checkpoints that hold them still load.
RETIRED = frozenset({("output", "observables")})

#: Keys added to the schema with a default unlike what the program did before them: the value
#: that runs stored without the key were made with.  A scene the program wrote (a checkpoint's,
#: a run directory's scene.toml) holds every key of its day, so a missing one means "before".
BEFORE_KEY = {("numerics", "static_init"): "pixel"}

#: The keys a resume may change (the one list; every message and check is derived from it).
RESUMABLE = ({("time", "t_end"), ("time", "progress_every"), ("numerics", "threads"),
              ("time", "settle_err"), ("time", "settle_after"), ("time", "settle_every")}
             | {("output", k) for k in SECTIONS["output"]})
RESUMABLE_KEYS = frozenset(f"{s}.{k}" for s, k in RESUMABLE)
RESUMABLE_TEXT = ", ".join(sorted(k for k in RESUMABLE_KEYS if not k.startswith("output.")))
RESUMABLE_TEXT += " and output.*"


def first_difference(a, b, ignore=RESUMABLE, unplaced=False):
    """The first key (``section.key`` or ``particles.i.key``) whose value differs between the
    resolved scenes ``a`` and ``b``, with both values, or None; keys in ``ignore`` (pairs
    (section, key)) do not count.  With ``unplaced``, a particle's centre or axis that ``b``
    leaves to the run (None, presented later) does not count either: ``a`` may be the same run
    after the particle was placed."""
    for section in SECTIONS:
        for key in SECTIONS[section]:
            va, vb = a[section].get(key), b[section].get(key)
            if (section, key) not in ignore and va != vb:
                return f"{section}.{key}", va, vb
    pa, pb = a["particles"], b["particles"]
    if len(pa) != len(pb):
        return "particles", f"{len(pa)} particle(s)", f"{len(pb)} particle(s)"
    for i, (p, q) in enumerate(zip(pa, pb)):
        for key in PARTICLE:
            if unplaced and key in ("center", "axis") and q.get(key) is None and q["appear_time"] > 0:
                continue
            if p.get(key) != q.get(key):
                return f"particles.{i}.{key}", p.get(key), q.get(key)
    return None


def format_value(v):
    """A scene value for a message: numbers rounded to 10 digits (38.4, not 38.400000000000006),
    lists alike."""
    if isinstance(v, bool) or not isinstance(v, (numbers.Real, list, tuple)):
        return repr(v)
    if isinstance(v, numbers.Real):
        return f"{v:.10g}"
    return "[" + ", ".join(format_value(x) for x in v) + "]"


def toml_names(package, folder):
    """Names of the ``folder/*.toml`` files shipped in ``package`` (the built-ins of a kind)."""
    try:
        root = resources.files(package) / folder
        return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))
    except OSError:
        return []


def read_toml(source, what, package, folder, error=SceneError):
    """(raw dict, origin, default name, path or None) of ``source``: a TOML file, or the name of
    a built-in ``package/folder/<name>.toml``.  ``what`` names the kind in error messages; a
    file that cannot be read, is not TOML or holds no keys is refused in one line."""
    source = str(source)
    path = Path(source)
    builtins = toml_names(package, folder)
    if path.suffix == ".toml" or (path.exists() and not (path.is_dir() and source in builtins)):
        text, origin, name = read_text(path, f"{what} file", error), str(path), path.stem
    elif source in builtins:
        text = (resources.files(package) / folder / f"{source}.toml").read_text()
        origin, name, path = f"built-in:{source}", source, None
    else:
        raise error(f"{what} {source!r} is neither a file nor a built-in {what} "
                    f"(built-ins: {', '.join(builtins)})")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{origin}: not valid TOML ({exc})") from None
    if not raw:
        raise error(f"{what} file {source!r} holds no keys: an empty file says nothing to run "
                    f"(give a built-in name, or the keys; built-ins: {', '.join(builtins)})")
    return raw, origin, name, path


def read_text(path, what, error=SceneError):
    """The text of the file ``path`` (``what`` names it), or one line saying why it cannot be
    read: missing, a directory, not readable, not UTF-8 text."""
    path = Path(path)
    if not path.exists():
        raise error(f"{what} {str(path)!r} does not exist")
    if path.is_dir():
        raise error(f"{what} {str(path)!r} is a directory, not a file")
    try:
        return path.read_text()
    except UnicodeDecodeError:
        raise error(f"{what} {str(path)!r} is not a text file (not UTF-8)") from None
    except OSError as exc:
        raise error(f"{what} {str(path)!r} cannot be read ({exc.strerror or exc})") from None


def builtin_names():
    """Names of the built-in scenes."""
    return toml_names("phagompi", "scenes")


def builtin_text(name):
    return (resources.files("phagompi") / "scenes" / f"{name}.toml").read_text()


def load_scene(source=None, overrides=()):
    """Load a scene from a file path, a built-in name (None: 'demo') or a scene dict (raw or
    resolved; copied, checked again), apply overrides, validate."""
    if isinstance(source, dict):
        raw = {k: v for k, v in copy.deepcopy(source).items() if k != "origin"}
        origin = source.get("origin", "python")
    else:
        raw, origin, name, _ = read_toml("demo" if source is None else source, "scene",
                                         "phagompi", "scenes")
        raw.setdefault("name", name)
    for item in overrides:
        apply_override(raw, item)
    scene = resolve(raw)
    scene["origin"] = origin
    return scene


def stored(raw):
    """A scene the program wrote, with the keys added since filled as they were then
    (:data:`BEFORE_KEY`): a run made before ``numerics.static_init`` used pixel fields, and a
    resume must say so (its static fields come from the checkpoint)."""
    raw = copy.deepcopy(raw)
    for (section, key), value in BEFORE_KEY.items():
        if isinstance(raw.get(section), dict):
            raw[section].setdefault(key, value)
    return raw


def parse_value(text):
    """The value of an override's text: a TOML value, else the bare word as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string


def apply_override(raw, item):
    """Apply one ``key=value`` override (``particles.0.radius=3``) to the raw scene dict."""
    if "=" not in item:
        raise SceneError(f"--set {item!r}: expected key=value")
    key, text = item.split("=", 1)
    parts = key.strip().split(".")
    value = parse_value(text.strip())
    node = raw
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            idx = _index(part, node, ".".join(parts[: i + 1]))
            node = node[idx]
        else:
            if part == "particles":
                node = node.setdefault(part, [])
            else:
                node = node.setdefault(part, {})
    last = parts[-1]
    if isinstance(node, list):
        node[_index(last, node, key)] = value
    else:
        node[last] = value


def _index(part, node, key):
    try:
        idx = int(part)
    except ValueError:
        raise SceneError(f"--set {key}: {part!r} is not a particle index") from None
    if idx == len(node):
        node.append({})
    if not 0 <= idx < len(node):
        raise SceneError(f"--set {key}: particle index {idx} out of range 0..{len(node)}")
    return idx


def check_value(name, spec, value):
    """``value`` checked against ``spec`` = (type, default, low, high, help); the default when
    None.  Raises :class:`SceneError` naming ``name``."""
    kind, default, lo, hi, _ = spec
    if value is None:
        return default
    if kind == "bool":
        if not isinstance(value, bool):
            raise SceneError(f"{name} = {value!r}: must be true or false")
        return value
    if kind == "choice":
        if value not in lo:
            raise SceneError(f"{name} = {value!r}: allowed values are {', '.join(map(str, lo))}")
        return value
    if kind == "num":
        return _num(name, value, lo, hi)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise SceneError(f"{name} = {value!r}: must be an integer in [{lo}, {hi}]")
        return value
    if kind in ("vec3", "vec2", "ints3"):
        size = 2 if kind == "vec2" else 3
        vals = value if isinstance(value, list) else ([value] if kind == "ints3" else None)
        if vals is None or len(vals) not in ((1, size) if kind == "ints3" else (size,)):
            raise SceneError(f"{name} = {value!r}: expected {'one or ' if kind == 'ints3' else ''}"
                             f"{size} numbers")
        if kind == "ints3":
            out = []
            for v in vals:
                if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
                    raise SceneError(f"{name} = {value!r}: each must be an integer in [{lo}, {hi}]")
                if v % 2:
                    raise SceneError(f"{name} = {value!r}: each must be even")
                out.append(v)
            return out * 3 if len(out) == 1 else out
        return [_num(name, v, lo, hi) for v in vals]
    raise AssertionError(kind)


def _num(name, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f"{name} = {value!r}: must be a number in [{lo:g}, {hi:g}]")
    value = float(value)
    if not (math.isfinite(value) and lo <= value <= hi):
        raise SceneError(f"{name} = {value!r}: must be in [{lo:g}, {hi:g}]")
    return value


def resolve(raw):
    """Validate a raw scene dict and fill every default; returns a new dict."""
    raw = copy.deepcopy(raw)
    unknown = set(raw) - TOP_LEVEL
    if unknown:
        raise SceneError(f"unknown section {sorted(unknown)[0]!r}; allowed: {', '.join(sorted(TOP_LEVEL))}")
    scene = {"name": str(raw.get("name", "scene")), "description": str(raw.get("description", ""))}
    for section, specs in SECTIONS.items():
        given = raw.get(section, {})
        if not isinstance(given, dict):
            raise SceneError(f"{section}: must be a table")
        given = {k: v for k, v in given.items() if (section, k) not in RETIRED}
        extra = set(given) - set(specs)
        if extra:
            key = sorted(extra)[0]
            raise SceneError(f"unknown key {section}.{key}; allowed: {', '.join(specs)}")
        scene[section] = {k: check_value(f"{section}.{k}", spec, given.get(k)) for k, spec in specs.items()}
    m = scene["model"]
    if m["beta"] is None:
        m["beta"] = TABLE_1["beta_per_alpha"] * m["alpha"]
    if scene["substrate"]["lambda"] is None:
        scene["substrate"]["lambda"] = m["lambda"]
    particles = raw.get("particles", [])
    if not isinstance(particles, list):
        raise SceneError("particles: must be an array of tables ([[particles]])")
    scene["particles"] = [_resolve_particle(i, p, m) for i, p in enumerate(particles)]
    t = scene["time"]
    if t["output_every"] < t["dt"]:
        raise SceneError(f"time.output_every = {t['output_every']:g}: must be >= time.dt = {t['dt']:g}")
    return scene


def _resolve_particle(i, given, model):
    if not isinstance(given, dict):
        raise SceneError(f"particles.{i}: must be a table")
    extra = set(given) - set(PARTICLE)
    if extra:
        raise SceneError(f"unknown key particles.{i}.{sorted(extra)[0]}; allowed: {', '.join(PARTICLE)}")
    p = {k: check_value(f"particles.{i}.{k}", spec, given.get(k)) for k, spec in PARTICLE.items()}
    if p["kappa"] is None:
        p["kappa"] = model["kappa"]
    if p["beta"] is None:
        p["beta"] = model["beta"]
    if p["shape"] == "spheroid":
        if p["semi_axes"] is None:
            if p["aspect"] is None:
                raise SceneError(f"particles.{i}: a spheroid needs semi_axes = [a, c] or aspect")
            r, s = p["radius"], p["aspect"]
            if p["equal_volume"]:
                a = r * s ** (-1.0 / 3.0)
                p["semi_axes"] = [a, a * s]
            else:
                p["semi_axes"] = [r, r * s]
    if p["shape"] == "spherocylinder" and p["length"] is None:
        raise SceneError(f"particles.{i}: a spherocylinder needs length (of its cylinder part)")
    if p["axis"] is not None and math.hypot(*p["axis"]) == 0:
        raise SceneError(f"particles.{i}.axis = {p['axis']}: must not be the zero vector")
    return p


def to_toml(scene):
    """The resolved scene as TOML text (written next to the outputs; loads back to the same)."""
    lines = [f"name = {toml_value(scene['name'])}",
             f"description = {toml_value(scene.get('description', ''))}"]
    for section in SECTIONS:
        lines.append(f"\n[{section}]")
        for k, v in scene[section].items():
            if v is not None:
                lines.append(f"{k} = {toml_value(v)}")
    for p in scene["particles"]:
        lines.append("\n[[particles]]")
        for k, v in p.items():
            if v is not None:
                lines.append(f"{k} = {toml_value(v)}")
    return "\n".join(lines) + "\n"


def toml_value(v):
    """``v`` as a TOML value (floats by repr, so they load back to the same bits)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, numbers.Real):
        return repr(float(v))
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'
