"""The relaxed static fields, cached (``$PHAGOMPI_CACHE/static/``).

:func:`static_field` is a body's field as a run builds it: from the cache where it holds it,
else computed by :func:`phagompi.physics.static_fields.relaxed_field` and kept.

A body's static field (its relaxation: 200 steps of two transforms at the defaults) cost a
256^3 run as much as 50 steps before the first one.  It depends only on what
:func:`parameters` lists: the body's shape and placement (the shape object, its centre
included), D, the shift, the relaxation's keys, the grid (size, spacing, dtype, dealias,
backend, decomposition, process grid, ranks: the relaxation's sums are reduced over the ranks,
so its round-off depends on them) and the source of the modules that compute it
(:data:`SOURCES`: this one, which passes the scene's keys, and those below it) and the
versions of the libraries.  Each rank keeps its own part, ``<key>.<ranks>.<rank>.npy``, beside
``.json`` holding the parameters and the SHA-256 of the part's bytes.  A part is used only
when the directory is private (:mod:`phagompi.core.kernels.cachedir`), its parameters are the
key's and its bytes match their checksum, on every rank (one reduction: all ranks compute, or
none); else the field is computed again and the entry replaced (one log line saying why).
At most :data:`KEEP` entries are kept, the least recently used removed first.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import logging
import os
from importlib import metadata
from pathlib import Path

import numpy

from phagompi import config
from phagompi.core.comm import LAND
from phagompi.core.kernels import cachedir
from phagompi.physics.static_fields import relaxed_field

_log = logging.getLogger("phagompi.static_cache")

KEEP = 16     # entries (a field at 256^3 float64 is 128 MB over all ranks)
SOURCES = ("physics/static_fields.py", "physics/geometry.py", "physics/terms.py",
           "core/grid.py", "core/basis.py", "core/fft.py", "core/mirror.py",
           "core/kernels/r2r.py", "core/reductions.py", "core/operators.py",
           "setup/static_cache.py")


def static_field(scene, grid, ops, shape, D, shift=None, poll=None):
    """A body's static field (``numerics.static_init``, ``model.static_relax_time``,
    ``model.static_dt``: :func:`~phagompi.physics.static_fields.relaxed_field`), from the cache
    where it holds this one, else computed and kept.  ``shift``: whole grid points by which
    the body is moved from ``shape.center``; ``poll``: a collective callable called after
    every relaxation step (it may raise to stop: a signal)."""
    m = scene["model"]
    parts = parameters(scene, grid, shape, D, shift)
    field = load(grid, parts)                   # computed before with the same parameters
    if field is not None:
        return field
    field = relaxed_field(grid, ops, shape, D, scene["numerics"]["static_init"],
                          m["static_relax_time"], m["static_dt"], shift, poll)
    store(grid, parts, field)
    return field


@functools.cache
def _code():
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for name in SOURCES:
        h.update((root / name).read_bytes())
    libs = {}
    for lib in ("numpy", "mpi4py-fft", "mpi4py"):
        try:
            libs[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            libs[lib] = None
    return h.hexdigest(), libs


def _value(v):
    """A JSON value holding every bit of ``v`` (arrays as lists: a repr would round them)."""
    if isinstance(v, (numpy.ndarray, numpy.generic)):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [_value(x) for x in v]
    return v if isinstance(v, (str, int, float, bool, type(None))) else repr(v)


def _describe(shape):
    return {"type": type(shape).__name__,
            **{f.name: _value(getattr(shape, f.name)) for f in dataclasses.fields(shape)}}


def parameters(scene, grid, shape, D, shift):
    """Everything a static field depends on, as JSON values (the key's content)."""
    m, nu = scene["model"], scene["numerics"]
    code, libs = _code()
    parts = {"shape": _describe(shape), "D": float(D), "shift": _value(shift),
             "static_init": nu["static_init"], "static_relax_time": m["static_relax_time"],
             "static_dt": m["static_dt"], "grid": list(grid.shape), "dx": list(grid.dx),
             "dtype": nu["dtype"], "dealias": nu["dealias"], "backend": nu["backend"],
             "decomposition": repr(nu["decomposition"]), "process_grid": list(grid.process_grid),
             "ranks": grid.size, "code": code, "libraries": libs}
    if grid.basis.mirrored:
        parts["symmetry"] = grid.basis.name
    return json.loads(json.dumps(parts))


def _paths(grid, parts):
    key = hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:32]
    d = config.cache_dir() / "static"
    stem = f"{key}.{grid.size}.{grid.rank}"
    return d, d / f"{stem}.npy", d / f"{stem}.json"


def _digest(a):
    return hashlib.sha256(numpy.ascontiguousarray(a).view(numpy.uint8)).hexdigest()


def _read(grid, parts):
    """(this rank's part or None, why not in one phrase or None)."""
    d, npy, meta = _paths(grid, parts)
    _, why = cachedir.private(d)
    why = why or cachedir.refusal(d, files=[npy.name, meta.name])
    if why:
        return None, f"not private ({why})"
    if not (npy.exists() and meta.exists()):
        return None, None
    try:
        head = json.loads(meta.read_text())
        a = numpy.load(npy, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        return None, f"unreadable ({exc})"
    if not isinstance(head, dict) or head.get("parameters") != parts:
        return None, "foreign (its parameters are not this field's)"
    if (a.shape != tuple(grid.physical.shape) or a.dtype != numpy.dtype(grid.real_dtype)
            or head.get("sha256") != _digest(a)):
        return None, "damaged (its bytes do not match their checksum)"
    os.utime(meta)                       # recently used
    return a, None


def load(grid, parts):
    """The cached field of ``parts`` (on the grid's backend), or None on every rank where one
    rank has none or refuses its part."""
    a, why = _read(grid, parts)
    if grid.comm.allreduce(a is not None, op=LAND):
        # into one of the grid's own (aligned) arrays: numpy.load's array is not aligned for
        # FFTW and the compiled loops, which made every later step slower (measured: the demo's
        # run loop 8 % slower with the fields from the cache than with them computed)
        field = grid.empty()
        field[...] = grid.backend.from_host(a)
        return field
    if why:
        _log.warning("static field cache: a part is %s: not used, the field is computed again",
                     why)
    return None


def store(grid, parts, field):
    """Keep this rank's part of ``field`` (written atomically, 0600), then trim to KEEP; a
    cache that cannot be written (full, read-only) costs only the next run's relaxation."""
    try:
        _store(grid, parts, field)
    except OSError as exc:
        _log.warning("static field cache: not written (%s)", exc)


def _store(grid, parts, field):
    d, npy, meta = _paths(grid, parts)
    if cachedir.private(d)[1] or cachedir.refusal(d):
        return
    host = numpy.ascontiguousarray(grid.backend.to_host(field))
    cachedir.write_private(npy, lambda f: numpy.save(f, host, allow_pickle=False), binary=True)
    cachedir.write_private(meta, lambda f: json.dump({"parameters": parts,
                                                      "sha256": _digest(host)}, f))
    if grid.rank == 0:
        _trim(d)


def _trim(d):
    entries = {}
    for meta in d.glob("*.json"):
        entries.setdefault(meta.name.split(".")[0], []).append(meta)
    old = sorted(entries, key=lambda k: max(m.stat().st_mtime for m in entries[k]))[:-KEEP]
    for key in old:
        for f in d.glob(f"{key}.*"):
            f.unlink(missing_ok=True)
