"""Parallel-HDF5 checkpoints: collective, atomic, checksummed, restartable on any rank count.

One file per checkpoint, ``OUT/checkpoints/ckpt_<step>.h5``, written collectively with h5py's
``mpio`` driver (no gather).  It holds the *global* arrays, so a checkpoint written on N ranks
restarts on M:

* ``/state/<name>``: the spectral coefficients of every evolving field (rho, px, py, pz): with
  the attributes, the exact integrator state (the adaptive schemes' step-size controllers add
  their next step, ``dt_next``, given by the caller in ``extra_attrs``);
* ``/history/<name>``: for a two-step scheme (``sbdf2``), the state of the step before, with
  ``history_t`` and ``history_h`` (its time, the step from it) among the attributes;
* ``/static/<body>/Phi`` and ``Psi`` (real space): the static fields exactly as used;
* attributes: t, step, dt, V0, the resolved scene (JSON), code and format version, the rank
  count and decomposition of the writer, and ``observables_rows``: how many data rows of
  ``observables.csv`` belong to the run up to this state.

Safety: written to ``.ckpt_<step>.h5.tmp``, flushed and closed, then renamed by rank 0; the
newest ``output.checkpoint_keep`` are kept.  Each dataset carries an order-independent 64-bit
checksum (the sum, modulo 2^64, of a mix of each element's bits with its global index), the
same whatever the decomposition; it is verified on load.  A file that is truncated, fails a
checksum, has another format version or another scene is refused with one line naming it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy
from mpi4py import MPI

from phagompi import __version__
from phagompi.io.hdf5 import write_block
from phagompi.core.errors import InputError

FORMAT_VERSION = 1
MASK64 = (1 << 64) - 1
_GOLDEN = numpy.uint64(0x9E3779B97F4A7C15)
_MIX = numpy.uint64(0xBF58476D1CE4E5B9)


class CheckpointError(InputError):
    """A checkpoint cannot be used (the message names the file and the reason)."""


class NoCheckpoint(CheckpointError):
    """A checkpoint folder holds no usable checkpoint (none at all, or none valid)."""


# ---------------------------------------------------------------------------- checksums
def _local_checksum(block, slices, global_shape):
    """Sum mod 2^64 of mix(bits, global flat index) over a local block: order independent."""
    a = numpy.ascontiguousarray(block)
    if a.dtype.kind == "c":
        a = a.view(a.real.dtype).reshape(a.shape + (2,))
        slices = tuple(slices) + (slice(0, 2),)
        global_shape = tuple(global_shape) + (2,)
    bits = a.view(numpy.uint64 if a.dtype.itemsize == 8 else numpy.uint32).astype(numpy.uint64)
    idx = numpy.zeros(a.shape, dtype=numpy.uint64)
    stride = 1
    for axis in reversed(range(a.ndim)):
        sl = slices[axis]
        r = numpy.arange(sl.start, sl.stop, dtype=numpy.uint64) * numpy.uint64(stride)
        shape = [1] * a.ndim
        shape[axis] = r.size
        idx = idx + r.reshape(shape)
        stride *= global_shape[axis]
    with numpy.errstate(over="ignore"):
        h = (idx + numpy.uint64(1)) * _GOLDEN
        h ^= bits
        h *= _MIX
        h ^= h >> numpy.uint64(29)
        return int(numpy.sum(h, dtype=numpy.uint64))


def checksum(comm, block, slices, global_shape):
    """Global checksum of a distributed array (same value for every decomposition)."""
    return comm.allreduce(_local_checksum(block, slices, global_shape), op=MPI.SUM) & MASK64


# ---------------------------------------------------------------------------- file layout
def checkpoint_name(step):
    return f"ckpt_{step:010d}.h5"


def list_checkpoints(directory):
    """Finished checkpoint files in ``directory``, newest (highest step) last."""
    d = Path(directory)
    if not d.is_dir():
        return []
    return sorted(p for p in d.glob("ckpt_*.h5") if p.name[5:15].isdigit())


def _write_distributed(f, name, grid, block, slices, global_shape, dtype):
    dset = f.create_dataset(name, shape=tuple(global_shape), dtype=dtype)
    host = grid.backend.to_host(block)
    write_block(dset, slices, host, grid.comm)
    dset.attrs["checksum"] = str(checksum(grid.comm, host, slices, global_shape))
    return dset


def _read_distributed(f, name, grid, slices, path):
    try:
        dset = f[name]
    except KeyError:
        raise CheckpointError(f"{path}: dataset {name} is missing (truncated or incomplete file)") from None
    try:
        block, error = dset[slices], None
    except (OSError, ValueError) as exc:
        block, error = None, str(exc)
    errors = [e for e in grid.comm.allgather(error) if e]   # a rank alone must not raise
    if errors:
        raise CheckpointError(f"{path}: dataset {name} cannot be read ({errors[0]})")
    want = dset.attrs.get("checksum")
    got = checksum(grid.comm, block, slices, dset.shape)
    if want is None or int(want) != got:
        raise CheckpointError(f"{path}: dataset {name} fails its checksum (corrupted file)")
    return grid.backend.from_host(block)


def write_checkpoint(directory, sim, keep=2, extra_attrs=None, observables_rows=0, history=None):
    """Write the state of ``sim`` (a :class:`~phagompi.simulation.loop.Simulation`: its
    ``problem``, ``grid``, ``t``, ``step`` and ``integrator``) collectively; returns the final
    path.  ``observables_rows``: the data rows of observables.csv a resume keeps; ``history``:
    a two-step scheme's state of the step before (``/history/<name>``, spectral)."""
    pr, grid = sim.problem, sim.grid
    comm = grid.comm
    directory = Path(directory)
    if comm.Get_rank() == 0:
        directory.mkdir(parents=True, exist_ok=True)
    comm.Barrier()
    final = directory / checkpoint_name(sim.step)
    tmp = directory / f".{final.name}.tmp"
    scene = pr.scene
    with h5py.File(tmp, "w", driver="mpio", comm=comm) as f:
        a = f.attrs
        a["format_version"] = FORMAT_VERSION
        a["code_version"] = __version__
        a["t"] = sim.t
        a["step"] = sim.step
        a["dt"] = sim.integrator.dt
        a["scheme"] = sim.integrator.name
        a["V0"] = pr.model.V0
        a["ranks"] = comm.Get_size()
        a["decomposition"] = str(grid.decomposition)
        a["dtype"] = grid.dtype_name
        a["observables_rows"] = int(observables_rows)
        a["scene"] = json.dumps(_jsonable(scene), sort_keys=True)
        a["fields"] = json.dumps(pr.model.names)
        a["bodies"] = json.dumps([b.name for b in pr.model.bodies])
        for k, v in (extra_attrs or {}).items():
            a[k] = v
        a["complete"] = False
        for name, s in zip(pr.model.names, pr.state):
            _write_distributed(f, f"state/{name}", grid, s, grid.spectral_slices, grid.spectral_shape,
                               grid.complex_dtype)
        for name, s in zip(pr.model.names, history or ()):
            _write_distributed(f, f"history/{name}", grid, s, grid.spectral_slices,
                               grid.spectral_shape, grid.complex_dtype)
        for b in pr.model.bodies:
            key = b.name.replace(" ", "_")
            _write_distributed(f, f"static/{key}/Phi", grid, b.Phi, grid.physical.slices,
                               grid.physical.global_shape, grid.real_dtype)
            if b.Psi is not b.Phi:
                _write_distributed(f, f"static/{key}/Psi", grid, b.Psi, grid.physical.slices,
                                   grid.physical.global_shape, grid.real_dtype)
        a["complete"] = True
    comm.Barrier()
    if comm.Get_rank() == 0:
        fd = os.open(tmp, os.O_RDONLY)
        os.fsync(fd)
        os.close(fd)
        os.replace(tmp, final)
        for old in list_checkpoints(directory)[:-keep]:
            old.unlink(missing_ok=True)
    comm.Barrier()
    return final


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, numpy.generic):
        return obj.item()
    return obj


def read_header(path):
    """The attributes of a checkpoint (serial read; any rank)."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            a = dict(f.attrs)
            datasets = []
            f.visititems(lambda n, o: datasets.append((n, o.shape, str(o.dtype)))
                         if isinstance(o, h5py.Dataset) else None)
    except OSError as exc:
        raise CheckpointError(f"{path}: not a readable HDF5 file ({exc})") from None
    a["datasets"] = datasets
    return a


def validate_header(path, header):
    if "format_version" not in header:
        raise CheckpointError(f"{path}: not a phagompi checkpoint (no format_version)")
    if int(header["format_version"]) != FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format {header['format_version']} is incompatible "
                              f"with this phagompi (format {FORMAT_VERSION})")
    if not bool(header.get("complete", False)):
        raise CheckpointError(f"{path}: incomplete checkpoint (the write was interrupted)")


def collective_header(path, comm):
    """Rank 0 reads and checks the header; every rank gets it, or the same CheckpointError."""
    result = None
    if comm.Get_rank() == 0:
        try:
            h = read_header(path)
            validate_header(path, h)
            result = (h, None)
        except CheckpointError as exc:
            result = (None, str(exc))
    header, error = comm.bcast(result, root=0)
    if error is not None:
        raise CheckpointError(error)
    return header


def newest_valid(directory, comm, log=None):
    """The newest checkpoint in ``directory`` whose header is valid (the data are verified on load)."""
    errors = []
    paths = comm.bcast(list_checkpoints(directory) if comm.Get_rank() == 0 else None, root=0)
    for path in reversed(paths):
        try:
            return path, collective_header(path, comm)
        except CheckpointError as exc:
            errors.append(str(exc))
            if log:
                log(f"skipping {exc}")
    why = "; ".join(errors) if errors else "none found"
    raise NoCheckpoint(f"{directory}: no valid checkpoint ({why})")


def _open_collective(path, grid):
    """The checkpoint ``path`` opened for reading by every rank of ``grid`` (MPI-IO)."""
    try:
        return h5py.File(path, "r", driver="mpio", comm=grid.comm)
    except OSError as exc:
        raise CheckpointError(f"{path}: not a readable HDF5 file ({exc})") from None


def load_arrays(path, grid, names, bodies):
    """Read the state (spectral) and static fields for this rank's decomposition, verified."""
    path = Path(path)
    state, static = [], {}
    with _open_collective(path, grid) as f:
        for name in names:
            arr = _read_distributed(f, f"state/{name}", grid, grid.spectral_slices, path)
            state.append(grid.xp.ascontiguousarray(arr.astype(grid.complex_dtype)))
        for bname in bodies:
            key = bname.replace(" ", "_")
            phi = _read_distributed(f, f"static/{key}/Phi", grid, grid.physical.slices, path)
            psi = (_read_distributed(f, f"static/{key}/Psi", grid, grid.physical.slices, path)
                   if f"static/{key}/Psi" in f else phi)
            static[bname] = (phi, psi)
    return state, static


def load_history(path, grid, names):
    """A two-step scheme's state of the step before from a checkpoint that holds one
    (``/history/<name>``, verified), else None."""
    path = Path(path)
    with h5py.File(path, "r", driver="mpio", comm=grid.comm) as f:
        if "history" not in f:
            return None
        return [grid.xp.ascontiguousarray(
            _read_distributed(f, f"history/{name}", grid, grid.spectral_slices, path)
            .astype(grid.complex_dtype)) for name in names]


# ---------------------------------------------------------------------------- another grid
def _mode_map(n_old, n_new, sl, last):
    """For the new grid's local spectral indices ``sl`` along one axis: (old index, factor)
    of each, or (-1, 0) where the old grid has no such mode.  Modes |m| < n/2 of both grids are
    copied; the old grid's Nyquist mode (even n_old) is split in halves onto the new grid's
    +n_old/2 and -n_old/2 (trigonometric interpolation) when the new grid is finer; the new
    grid's own Nyquist mode is left empty when it is coarser.  ``last``: the real-to-complex
    axis (indices 0..n/2, the negative half implied)."""
    new = numpy.arange(sl.start, sl.stop)
    m = new if last else numpy.where(new <= (n_new - 1) // 2, new, new - n_new)
    if not last and n_new % 2 == 0:
        m = numpy.where(new == n_new // 2, -(n_new // 2), m)
    idx = numpy.full(new.size, -1, dtype=numpy.int64)
    fac = numpy.zeros(new.size)
    inside = (2 * numpy.abs(m) < n_old) & (2 * numpy.abs(m) < n_new)
    idx[inside] = numpy.where(m[inside] >= 0, m[inside], m[inside] + n_old)
    fac[inside] = 1.0
    if n_old % 2 == 0 and n_new >= n_old:
        nyq = numpy.abs(m) == n_old // 2
        idx[nyq] = n_old // 2
        fac[nyq] = 0.5 if n_new > n_old else 1.0
    return idx, fac


def _verify(f, name, old_shape, comm, path):
    """The checksum of ``name`` (a dataset of another grid), read in slabs of its first axis."""
    dset = f[name]
    n0 = dset.shape[0]
    r, size = comm.Get_rank(), comm.Get_size()
    sl = (slice(r * n0 // size, (r + 1) * n0 // size),) + tuple(slice(0, n) for n in dset.shape[1:])
    block = dset[sl] if sl[0].stop > sl[0].start else numpy.zeros((0,) + dset.shape[1:], dset.dtype)
    want = dset.attrs.get("checksum")
    got = checksum(comm, block, sl, dset.shape)
    if want is None or int(want) != got:
        raise CheckpointError(f"{path}: dataset {name} fails its checksum (corrupted file)")


def load_resampled(path, grid, names, old_shape):
    """The state of a checkpoint written on another grid of the same box (global real shape
    ``old_shape``), resampled onto ``grid`` by spectral interpolation: the Fourier coefficients
    of the modes both grids hold are copied (zero padding onto a finer grid, truncation onto a
    coarser one; see :func:`_mode_map` for the Nyquist modes).  A band-limited field the old
    grid resolves is the same function on the new one to round-off.  On a mirrored axis
    (``grid.symmetry``; both grids mirrored alike, ``old_shape`` the full box's) the cosine and
    sine coefficients are the unfolded field's Fourier coefficients of modes m >= 0, so they
    move as the real-to-complex axis's do, whatever the field's parity.  Each dataset's
    checksum is verified; every rank reads only the old modes its own pencil needs."""
    path = Path(path)
    old_shape = tuple(int(n) for n in old_shape)
    half = [a == 2 or a in grid.basis.mirrored for a in range(3)]   # modes 0..n/2 stored
    maps = [_mode_map(old_shape[a], grid.shape[a], grid.spectral_slices[a], half[a])
            for a in range(3)]
    state = []
    with _open_collective(path, grid) as f:
        for name in names:
            key = f"state/{name}"
            if key not in f:
                raise CheckpointError(f"{path}: dataset {key} is missing (truncated or incomplete file)")
            want = tuple(n // 2 + 1 if h else n for n, h in zip(old_shape, half))
            if tuple(f[key].shape) != want:
                raise CheckpointError(f"{path}: dataset {key} has shape {f[key].shape}, not the "
                                      f"{want} of its grid {list(old_shape)}")
            _verify(f, key, old_shape, grid.comm, path)
            used = [idx[idx >= 0] for idx, _ in maps]
            out = numpy.zeros(grid.spectral_local_shape, dtype=grid.complex_dtype)
            if all(u.size for u in used):
                lo = [int(u.min()) for u in used]
                box = f[key][tuple(slice(a, int(u.max()) + 1) for a, u in zip(lo, used))]
                sel = [numpy.flatnonzero(idx >= 0) for idx, _ in maps]
                src = [idx[s] - a for (idx, _), s, a in zip(maps, sel, lo)]
                part = box[numpy.ix_(*src)]
                for axis, ((_, fac), s) in enumerate(zip(maps, sel)):
                    shape = [1, 1, 1]
                    shape[axis] = s.size
                    part = part * fac[s].reshape(shape)
                out[numpy.ix_(*sel)] = part
            state.append(grid.xp.ascontiguousarray(grid.backend.from_host(out)))
    return state
