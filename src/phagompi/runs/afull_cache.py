"""The A_full cache file (``$PHAGOMPI_CACHE/a_full.json``): entries keyed by the full SHA-256
of every parameter a reference depends on (:func:`phagompi.runs.reference.cache_key`),
each holding those parameters and a checksum of itself.  An entry is used only when its
checksum matches and its parameters are the key's (so a damaged entry, or one moved from
another key, is computed again and replaced), and only from a private cache: the directory
and the file this user's and not writable by group or others
(:mod:`phagompi.core.kernels.cachedir`).  Rank 0 reads and writes it; the file is replaced
atomically and written 0600.  :class:`Partial` keeps the state of a reference run that a signal
stopped, for the next run to go on from.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import zipfile

import numpy
from mpi4py import MPI

from phagompi.core.errors import InputError
from phagompi.core.kernels import cachedir


class CacheError(InputError):
    """The A_full cache is not private (another user's, or writable by group or others)."""


def _load_cache(path):
    """The cache file's entries ({} where missing or not a JSON object)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def checksum(entry):
    """SHA-256 of an entry's JSON (sorted keys), its ``checksum`` left out."""
    text = json.dumps({k: v for k, v in entry.items() if k != "checksum"}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def cache_refusal(path):
    """Why the A_full cache file ``path`` may not be read or written (one line), or None: its
    directory (created 0700 where missing) and the file must be this user's and not writable by
    group or others (:mod:`phagompi.core.kernels.cachedir`)."""
    _, why = cachedir.private(path.parent)
    why = why or cachedir.refusal(path.parent, files=[path.name])
    if why:
        return (f"the A_full cache {why}: A_full sets every A, so it is read only from a cache "
                "no one else can write; set PHAGOMPI_CACHE to a directory of your own")
    return None


def cached_entry(path, key, parts, log):
    """The entry of ``key`` in the A_full cache file, or None where there is none or it is not
    sound: a checksum that does not match (damaged), parameters that are not ``parts`` (the full
    key: an entry moved from another key or written by another version), a value that is not
    a finite number.  What is refused is said (one line) and computed again."""
    entry = _load_cache(path).get(key)
    if entry is None:
        return None
    why = None
    if not isinstance(entry, dict) or entry.get("checksum") != checksum(entry):
        why = "damaged (its checksum does not match)"
    elif entry.get("parameters") != parts:
        why = "foreign (its parameters are not this reference's)"
    elif not (isinstance(entry.get("A_full"), float) and math.isfinite(entry["A_full"])):
        why = "damaged (A_full is not a finite number)"
    if why:
        log(f"A_full cache {path}: the entry {key[:12]}... is {why}: not used, computing it again")
        return None
    return entry


def store(path, key, entry, log):
    """Rank 0: add ``entry`` (with its checksum) under ``key``, replacing the file atomically
    (written 0600)."""
    try:
        data = _load_cache(path)
        data[key] = dict(entry, checksum=checksum(entry))
        text = json.dumps(data, indent=1, sort_keys=True)
        cachedir.write_private(path, lambda f: f.write(text))
    except OSError as exc:
        log(f"warning: could not write the A_full cache {path}: {exc}")


class Partial:
    """What an interrupted reference run computed, kept for the next run to go on from:
    ``DIR/r<rank>of<size>.npz`` (each rank's spectral blocks and their step, allow_pickle off)
    and, once every rank has written, ``DIR/complete.json`` (t, step, the overlap samples;
    removed before the blocks are written again, so a save cut short is never used).  ``DIR`` is
    ``$PHAGOMPI_CACHE/partial/<key>``, the key of the reference at its step
    (:func:`phagompi.runs.reference.cache_key`), so only the same reference at the same
    step and rank count goes on from it; anything else, or a file that does not load, starts
    afresh.  Collective over ``comm``."""

    def __init__(self, directory, comm, log):
        self.dir, self.comm, self.log = directory, comm, log
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        self._mine = directory / f"r{self.rank}of{self.size}.npz"

    def _private(self):
        _, why = cachedir.private(self.dir.parent)
        return why or cachedir.private(self.dir)[1]

    def restore(self, state, samples):
        """Fill ``state`` (the local spectral arrays, in place) and ``samples`` (a list) from a
        kept run; the Simulation's ``t0``/``step0`` as a dict ({} where there is none)."""
        head = None
        if self.rank == 0 and not self._private():
            try:
                head = json.loads((self.dir / "complete.json").read_text())
                head = head if head.get("ranks") == self.size else None
            except (OSError, ValueError, AttributeError):
                head = None
        head = self.comm.bcast(head, root=0)
        if head is None:
            return {}
        ok = True
        try:
            with numpy.load(self._mine, allow_pickle=False) as f:
                blocks = [f[f"s{i}"] for i in range(len(state))]
                ok = int(f["step"]) == head["step"]          # this rank's blocks are of that step
            ok = ok and all(b.shape == s.shape and b.dtype == s.dtype for b, s in zip(blocks, state))
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            ok = False
        if not self.comm.allreduce(ok, op=MPI.LAND):
            self.log(f"A_full reference: the kept state in {self.dir} does not load; starting afresh")
            return {}
        for s, b in zip(state, blocks):
            s[...] = b
        samples[:] = [float(v) for v in head["samples"]]
        self.log(f"A_full reference: going on from the state an interrupted run kept "
                 f"(t = {head['t']:g} s, {self.dir})")
        return {"t0": float(head["t"]), "step0": int(head["step"])}

    def save(self, sim, samples):
        """On a signal: every rank's blocks, then rank 0's ``complete.json``."""
        why = self.comm.bcast(self._private() if self.rank == 0 else None, root=0)
        if why:
            self.log(f"A_full reference: not kept ({why})")
            return
        if self.rank == 0:                   # no complete.json while the blocks change
            (self.dir / "complete.json").unlink(missing_ok=True)
        self.comm.Barrier()
        tmp = self.dir / f".r{self.rank}of{self.size}.tmp.npz"
        numpy.savez(tmp, step=sim.step,
                    **{f"s{i}": numpy.asarray(s) for i, s in enumerate(sim.problem.state)})
        os.replace(tmp, self._mine)
        self.comm.Barrier()
        if self.rank == 0:
            text = json.dumps({"t": sim.t, "step": sim.step, "ranks": self.size,
                               "samples": [float(v) for v in samples]})
            (self.dir / ".complete.tmp").write_text(text)
            os.replace(self.dir / ".complete.tmp", self.dir / "complete.json")
            self.log(f"A_full reference: kept its state at t = {sim.t:g} s in {self.dir}; the "
                     "next run goes on from it")
        self.comm.Barrier()

    def drop(self):
        """Rank 0: the kept state is no longer needed (the reference ended)."""
        if self.rank == 0 and self.dir.is_dir():
            for f in self.dir.iterdir():
                f.unlink(missing_ok=True)
            self.dir.rmdir()
