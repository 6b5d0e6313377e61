"""The run directory: the one owner of its names and formats, for writing and for reading.

A run directory (``phagompi run``'s ``OUT``) holds ``scene.toml`` (the resolved scene),
``observables.csv`` (one row per output time), ``run.log`` (what the run printed),
``run.status`` (one word: running, done, interrupted or unstable; for job scripts),
``checkpoints/ckpt_<step>.h5`` and, with ``output.snapshot_every``, ``snapshots/snap_<k>.h5``
and ``fields.xdmf``.  :class:`RunDirectory` names every one of them; nobody else spells them.

The readers are serial: they touch no communicator, so call them where the arrays are wanted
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

#: The line prefix of a run's stop reason in run.log (written and read only here).
STOP_PREFIX = "phagompi: "

#: The snapshot files of a run's snapshots/ folder (written by :mod:`phagompi.io.snapshots`).
SNAPSHOT_GLOB = "snap_*.h5"


def snapshot_name(index):
    """The file name of snapshot ``index``: ``snap_<index>.h5``, six digits."""
    return f"snap_{index:06d}.h5"


def snapshot_index(path):
    """The index ``k`` of a snapshot file ``snap_<k>.h5``."""
    return int(Path(path).stem[5:])


def list_snapshots(directory):
    """The snapshot files of a snapshots/ folder, in order (none when it does not exist)."""
    return sorted(Path(directory).glob(SNAPSHOT_GLOB))


class Logger:
    """Rank 0 prints and appends to a log file (run.log)."""

    def __init__(self, comm, path=None):
        self.comm = comm
        self._f = open(path, "a") if (path is not None and comm.Get_rank() == 0) else None

    def __call__(self, *parts):
        if self.comm.Get_rank() == 0:
            text = " ".join(str(p) for p in parts)
            print(text, flush=True)
            if self._f is not None:
                self._f.write(text + "\n")
                self._f.flush()

    def quiet(self, *parts):
        """Into the log file only, not on the console."""
        if self._f is not None:
            self._f.write(" ".join(str(p) for p in parts) + "\n")
            self._f.flush()

    def stop(self, reason):
        """The run's stop reason, in the one format :meth:`RunDirectory.stop_reason` reads."""
        self(STOP_PREFIX + reason)

    def close(self):
        if self._f is not None:
            self._f.close()
            self._f = None


class RunDirectory:
    """The files of one run directory: their names, their formats, their writers and readers.

    Writers that touch the disk act on rank 0 only where they take a ``comm``; the readers are
    serial."""

    SCENE = "scene.toml"
    OBSERVABLES = "observables.csv"
    LOG = "run.log"
    STATUS = "run.status"
    CHECKPOINTS = "checkpoints"
    SNAPSHOTS = "snapshots"
    XDMF = "fields.xdmf"
    RESOLUTION = "resolution.json"
    STATUSES = ("running", "done", "interrupted", "unstable")

    def __init__(self, path):
        self.path = Path(path)

    def __fspath__(self):
        return str(self.path)

    def __str__(self):
        return str(self.path)

    # the paths
    @property
    def scene_path(self):
        return self.path / self.SCENE

    @property
    def observables_path(self):
        return self.path / self.OBSERVABLES

    @property
    def log_path(self):
        return self.path / self.LOG

    @property
    def status_path(self):
        return self.path / self.STATUS

    @property
    def checkpoints(self):
        return self.path / self.CHECKPOINTS

    @property
    def snapshots(self):
        return self.path / self.SNAPSHOTS

    @property
    def xdmf(self):
        return self.path / self.XDMF

    # what it holds
    def is_run(self):
        """True when it holds a run's observables (what ``phagompi resume`` needs first)."""
        return self.observables_path.is_file()

    def held(self):
        """The names of the files that make it hold an earlier run."""
        return [n for n in (self.OBSERVABLES, self.SCENE) if (self.path / n).exists()]

    def has_snapshots(self):
        """True when snapshots/ holds a snapshot file (a glob; no file is opened)."""
        return bool(list_snapshots(self.snapshots))

    def has_checkpoints(self):
        from phagompi.io.checkpoint import list_checkpoints

        return bool(list_checkpoints(self.checkpoints))

    def prepare(self, comm, overwrite):
        """Collective: make the directory for a new run (its old checkpoints removed); one that
        holds a run is refused unless ``overwrite``, which clears its observables and log."""
        from phagompi.io.checkpoint import list_checkpoints

        ok, error = True, None
        if comm.Get_rank() == 0:
            ok = overwrite or not self.held()
            try:
                if ok:
                    self.path.mkdir(parents=True, exist_ok=True)
                    if overwrite:
                        for p in (self.observables_path, self.log_path):
                            p.unlink(missing_ok=True)
                    for old in list_checkpoints(self.checkpoints):
                        old.unlink()                # a new run: no checkpoint of another
            except OSError as exc:
                error = f"--out {self.path}: cannot be written ({exc.strerror or exc})"
        ok, error = comm.bcast((ok, error), root=0)
        if error is not None:
            raise InputError(error)
        if not ok:
            raise InputError(f"--out {self.path}: holds an earlier run ({self.OBSERVABLES}); "
                             "choose another directory or pass --overwrite")
        return self

    # scene.toml
    def write_scene(self, text, comm):
        if comm.Get_rank() == 0:
            self.scene_path.write_text(text)

    def read_scene(self):
        """scene.toml as a dict (the resolved scene as written, not validated again)."""
        if not self.scene_path.is_file():
            raise InputError(f"{self.path}: no {self.SCENE} (not a complete phagompi run directory)")
        return tomllib.loads(self.scene_path.read_text())

    # run.status and run.log
    def set_status(self, word, comm):
        """run.status: running, done, interrupted (resume it) or unstable; for job scripts."""
        assert word in self.STATUSES, word
        if comm.Get_rank() == 0:
            self.status_path.write_text(word + "\n")

    def status(self):
        """The word in run.status, or None when absent or unreadable."""
        try:
            return self.status_path.read_text().strip() or None
        except OSError:
            return None

    def logger(self, comm):
        return Logger(comm, self.log_path)

    def append_log(self, text):
        """Serial: one line appended to run.log (a sweep's verdict on a case)."""
        with open(self.log_path, "a") as f:
            f.write(text + "\n")

    def stop_reason(self):
        """The last stop reason :meth:`Logger.stop` wrote ("" when none)."""
        try:
            text = self.log_path.read_text()
        except OSError:
            return ""
        lines = [ln for ln in text.splitlines() if ln.startswith(STOP_PREFIX)]
        return lines[-1][len(STOP_PREFIX):].removeprefix("stopped: ") if lines else ""

    # resolution.json
    def write_resolution(self, record, comm):
        """Collective: resolution.json (written by rank 0, atomically): the resolution monitor's
        verdict on the run so far (:meth:`~phagompi.simulation.monitor.ResolutionMonitor.record`),
        for sweeps and scripts.  Every rank returns once the file is in place (a run's last
        write: a rank that reads the directory after the run sees no temporary file)."""
        if comm.Get_rank() == 0:
            tmp = self.path / f".{self.RESOLUTION}.tmp"
            tmp.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
            tmp.replace(self.path / self.RESOLUTION)
        comm.Barrier()

    def resolution(self):
        """resolution.json as a dict ({} when absent or unreadable)."""
        try:
            return json.loads((self.path / self.RESOLUTION).read_text())
        except (OSError, ValueError):
            return {}

    # observables.csv
    def observables_writer(self, columns, comm, keep_rows=None):
        """The writer of observables.csv (a new file, or with ``keep_rows`` a resumed one)."""
        from phagompi.simulation.callbacks import CSVWriter

        return CSVWriter(self.observables_path, columns, comm, keep_rows=keep_rows)

    def observables(self):
        """observables.csv as ``{column: array}`` (:func:`observables_arrays`)."""
        return observables_arrays(self.path)

    def last_observables(self):
        """The last row of observables.csv as {column: value} ({} when none or unreadable)."""
        try:
            columns = self.observables()
        except (OSError, ValueError):
            return {}
        n = len(next(iter(columns.values()), []))
        return {k: v[-1].item() for k, v in columns.items()} if n else {}


def observables_arrays(directory):
    """``observables.csv`` of a run as ``{column: array}`` in the file's column order.

    Columns that hold only integers (``step``) are int64, the others float64 with the values
    exactly as written (the writer uses ``repr``); an empty cell reads as NaN.  No data rows
    give empty arrays.  ValueError when the file is missing."""
    path = RunDirectory(directory).observables_path
    if not path.is_file():
        raise InputError(f"{directory}: no {RunDirectory.OBSERVABLES} (not a phagompi run directory)")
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

    d = RunDirectory(directory)
    found = []
    for path in list_snapshots(d.snapshots):
        with h5py.File(path, "r") as f:
            found.append((float(f.attrs["t"]), 0, "snapshot", path))
    for path in list_checkpoints(d.checkpoints):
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

    scene = RunDirectory(directory).read_scene()      # for the grid spacing
    with h5py.File(path, "r") as f:
        rho = numpy.ascontiguousarray(f["rho"][...].T)          # stored [z, y, x]
        p = (numpy.stack([f[c][...].T for c in ("px", "py", "pz")]) if "px" in f else None)
    return Fields(t, rho, p, _spacing(scene["grid"]["dx"]), path, "snapshot")


def _from_checkpoint(t, path):
    from mpi4py import MPI

    from phagompi.core.basis import SCALAR, VECTOR
    from phagompi.core.grid import Grid
    from phagompi.io.checkpoint import load_arrays, read_header

    header = read_header(path)
    scene = json.loads(header["scene"])
    names = json.loads(header["fields"])
    grid = Grid(scene["grid"]["n"], scene["grid"]["dx"], comm=MPI.COMM_SELF, dtype=header["dtype"],
                symmetry=scene["grid"].get("symmetry", "none"))
    try:
        state, _ = load_arrays(path, grid, names, [])
        parities = (SCALAR, *VECTOR)       # rho, p: unfolded to the full box
        real = [grid.basis.unfold(grid.backend.to_host(grid.backward_real(s, parity=c)), c)
                for s, c in zip(state, parities)]
    finally:
        grid.close()
    p = numpy.stack(real[1:4]) if len(real) >= 4 else None
    return Fields(t, real[0], p, _spacing(scene["grid"]["dx"]), path, "checkpoint")


def _spacing(dx):
    return tuple(float(h) for h in dx) if isinstance(dx, (list, tuple)) else (float(dx),) * 3
