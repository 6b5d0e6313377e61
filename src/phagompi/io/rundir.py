"""Reading a run directory back: its observables and its fields, on the global grid.

A run directory (``phagompi run``'s ``OUT``) holds ``observables.csv``, ``scene.toml``,
``checkpoints/ckpt_<step>.h5`` and, with ``output.snapshot_every``, ``snapshots/snap_<k>.h5``.
These readers are serial: they touch no communicator, so call them where the arrays are wanted
(in a script under ``mpirun``, typically on rank 0 only).  A field read assembles the whole grid
in the memory of the calling process.  Only numpy is imported up front (h5py, mpi4py and the
grid when fields are read), so the plots can use the observables reader without MPI.
"""

from __future__ import annotations

import csv
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy

from phagompi.core.errors import InputError


def observables_arrays(directory):
    """``observables.csv`` of a run as ``{column: array}`` in the file's column order.

    Columns that hold only integers (``step``) are int64, the others float64 with the values
    exactly as written (the writer uses ``repr``); an empty cell reads as NaN.  No data rows
    give empty arrays.  ValueError when the file is missing."""
    path = Path(directory) / "observables.csv"
    if not path.is_file():
        raise InputError(f"{directory}: no observables.csv (not a phagompi run directory)")
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        rows = list(reader)
    if not header:
        raise InputError(f"{path}: has no header")
    columns = {}
    for j, name in enumerate(header):
        texts = [r[j] if j < len(r) else "" for r in rows]
        try:
            columns[name] = numpy.array([int(x) for x in texts], dtype=numpy.int64)
        except ValueError:
            columns[name] = numpy.array([float(x) if x != "" else math.nan for x in texts],
                                        dtype=numpy.float64)
    return columns


@dataclass
class Fields:
    """The fields of a run at one time, on the global grid, indexed ``[x, y, z]``.

    ``rho``: (nx, ny, nz); ``p``: (3, nx, ny, nz), the actin polarisation (px, py, pz), or None
    when the run does not evolve it (model.alpha = 0); ``dx``: the spacing per axis, micron;
    ``source``: the snapshot or checkpoint file read; ``kind``: "snapshot" or "checkpoint".
    """

    t: float
    rho: numpy.ndarray
    p: numpy.ndarray | None
    dx: tuple
    source: Path
    kind: str


def field_sources(directory):
    """[(t, kind, path)] of every snapshot and every checkpoint with a valid header, by time
    (a snapshot before a checkpoint of the same time)."""
    import h5py

    from phagompi.io.checkpoint import CheckpointError, list_checkpoints, read_header, validate_header

    d = Path(directory)
    found = []
    for path in sorted((d / "snapshots").glob("snap_*.h5")):
        with h5py.File(path, "r") as f:
            found.append((float(f.attrs["t"]), 0, "snapshot", path))
    for path in list_checkpoints(d / "checkpoints"):
        try:
            header = read_header(path)
            validate_header(path, header)
        except CheckpointError:
            continue
        found.append((float(header["t"]), 1, "checkpoint", path))
    return [(t, kind, path) for t, _, kind, path in sorted(found, key=lambda s: (s[0], s[1]))]


def read_fields(directory, t=None, kind=None):
    """The fields at the snapshot or checkpoint nearest ``t`` (None: the latest) as
    :class:`Fields`; ``kind`` = "snapshot" or "checkpoint" reads only that kind (default: both,
    a snapshot where both hold the time).

    Snapshots hold the real-space fields as written; a checkpoint holds spectral coefficients,
    verified by their checksums and transformed back on one rank.  ValueError when the directory
    holds neither."""
    if kind not in (None, "snapshot", "checkpoint"):
        raise InputError(f"kind = {kind!r}: 'snapshot', 'checkpoint' or None (both)")
    sources = [s for s in field_sources(directory) if kind in (None, s[1])]
    if not sources:
        what = {None: "no snapshots and no valid checkpoint", "snapshot": "no snapshots",
                "checkpoint": "no valid checkpoint"}[kind]
        raise InputError(f"{directory}: {what} to read fields from")
    if t is None:
        t_found, kind, path = max(sources, key=lambda s: s[0])
    else:
        t_found, kind, path = min(sources, key=lambda s: abs(s[0] - float(t)))
    if kind == "snapshot":
        return _from_snapshot(directory, t_found, path)
    return _from_checkpoint(t_found, path)


def _from_snapshot(directory, t, path):
    import h5py

    scene_path = Path(directory) / "scene.toml"
    if not scene_path.is_file():
        raise InputError(f"{directory}: no scene.toml (needed for the grid spacing)")
    scene = tomllib.loads(scene_path.read_text())
    with h5py.File(path, "r") as f:
        rho = numpy.ascontiguousarray(f["rho"][...].T)          # stored [z, y, x]
        p = (numpy.stack([f[c][...].T for c in ("px", "py", "pz")]) if "px" in f else None)
    return Fields(t, rho, p, _spacing(scene["grid"]["dx"]), path, "snapshot")


def _from_checkpoint(t, path):
    from mpi4py import MPI

    from phagompi.core.grid import Grid
    from phagompi.io.checkpoint import load_arrays, read_header

    header = read_header(path)
    scene = json.loads(header["scene"])
    names = json.loads(header["fields"])
    grid = Grid(scene["grid"]["n"], scene["grid"]["dx"], comm=MPI.COMM_SELF, dtype=header["dtype"])
    try:
        state, _ = load_arrays(path, grid, names, [])
        real = [grid.backend.to_host(grid.backward_real(s)) for s in state]
    finally:
        grid.close()
    p = numpy.stack(real[1:4]) if len(real) >= 4 else None
    return Fields(t, real[0], p, _spacing(scene["grid"]["dx"]), path, "checkpoint")


def _spacing(dx):
    return tuple(float(h) for h in dx) if isinstance(dx, (list, tuple)) else (float(dx),) * 3
