"""Field snapshots for ParaView: parallel HDF5 files plus one XDMF time series.

Layout (``OUT`` the run directory):

* ``snapshots/static.h5``: ``/Phi_<body>`` and ``/Psi_<body>`` (Psi only when it differs),
  written once;
* ``snapshots/snap_<k>.h5``: ``/rho``, ``/px``, ``/py``, ``/pz``, ``/pabs`` (= |p|), attribute ``t``;
* ``fields.xdmf``: a temporal collection; each time a 3DCoRectMesh in microns
  (origin 0, spacing dx) with the attributes above, ``p`` as a vector (JOIN of px, py, pz).

Arrays are stored z-slowest, i.e. as ``[z, y, x]`` (the XDMF convention), so ParaView's x, y, z
are the model's; all on the unpadded grid.  Written collectively (no gather).
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import h5py

from phagompi.core.basis import SCALAR, VECTOR

from phagompi.io.hdf5 import write_block
from phagompi.io.rundir import RunDirectory, list_snapshots, snapshot_index, snapshot_name


def _write(f, name, grid, block, parity=SCALAR):
    """Write a real-layout local block [x, y, z] as a global [z, y, x] dataset of the full box,
    collectively (on mirrored axes the block and its mirror images, :meth:`Basis.images`)."""
    nx, ny, nz = grid.shape
    dset = f.create_dataset(name, shape=(nz, ny, nx), dtype=grid.real_dtype)
    host = grid.backend.to_host(block)
    for (sx, sy, sz), piece in grid.basis.images(grid.real.slices, host, parity):
        write_block(dset, (sz, sy, sx), piece.transpose(2, 1, 0), grid.comm)


class SnapshotWriter:
    """Action: a snapshot of the fields into the run directory ``out`` (a path or a
    :class:`~phagompi.io.rundir.RunDirectory`), and the XDMF index beside them."""

    def __init__(self, out, problem, every, start_index=0):
        self.out = RunDirectory(out)
        self.dir = self.out.snapshots
        self.problem, self.grid = problem, problem.grid
        self.every = every
        self.index = start_index
        self.times = []          # (index, t) of the snapshots of this run directory
        self._static_for = None
        if self.grid.rank == 0:
            self.dir.mkdir(parents=True, exist_ok=True)
        self.grid.comm.Barrier()

    def resume(self, index):
        """Continue after snapshot ``index``: keep snapshots 1..index, drop later ones (a new
        run, index 0, drops them all; its first snapshot, 1, is the state at t = 0)."""
        self.index = index
        self.times = []
        if self.grid.rank == 0:
            for path in list_snapshots(self.dir):
                k = snapshot_index(path)
                if k > index:
                    path.unlink()
                else:
                    with h5py.File(path, "r") as f:
                        self.times.append((k, float(f.attrs["t"])))
        self.times = self.grid.comm.bcast(self.times, root=0)

    def _write_static(self):
        bodies = self.problem.model.bodies
        key = tuple(b.name for b in bodies)
        if self._static_for == key:
            return
        g = self.grid
        with h5py.File(self.dir / "static.h5", "w", driver="mpio", comm=g.comm) as f:
            for b in bodies:
                tag = b.name.replace(" ", "_")
                _write(f, f"Phi_{tag}", g, self._real(b.Phi))
                if b.Psi is not b.Phi:
                    _write(f, f"Psi_{tag}", g, self._real(b.Psi))
        self._static_for = key

    def _real(self, a):
        """A physical-layout array on the unpadded grid (identity unless dealias = 3/2)."""
        g = self.grid
        if g.physical is g.real:
            return a
        return g.backward_real(g.forward(a))

    def __call__(self, sim):
        """The time loop's action: a snapshot of the current state."""
        self.write(sim.t)

    def write(self, t):
        g, pr = self.grid, self.problem
        self._write_static()
        self.index += 1
        name = snapshot_name(self.index)
        with h5py.File(self.dir / name, "w", driver="mpio", comm=g.comm) as f:
            f.attrs["t"] = t
            rho = g.backward_real(pr.state[0])
            _write(f, "rho", g, rho)
            if pr.model.evolve_actin:
                comps = [g.backward_real(s, parity=c) for s, c in zip(pr.state[1:4], VECTOR)]
                for c, arr, parity in zip(("px", "py", "pz"), comps, VECTOR):
                    _write(f, c, g, arr, parity)
                _write(f, "pabs", g, g.xp.sqrt(comps[0] ** 2 + comps[1] ** 2 + comps[2] ** 2))
        self.times.append((self.index, t))
        self.write_xdmf()

    def write_xdmf(self):
        if self.grid.rank != 0:
            return
        g, model = self.grid, self.problem.model
        nx, ny, nz = g.shape
        dims = f"{nz} {ny} {nx}"
        statics = []
        rel = RunDirectory.SNAPSHOTS
        for b in model.bodies:
            tag = b.name.replace(" ", "_")
            statics.append((f"Phi_{tag}", f"{rel}/static.h5:/Phi_{tag}"))
            if b.Psi is not b.Phi:
                statics.append((f"Psi_{tag}", f"{rel}/static.h5:/Psi_{tag}"))
        prec = 8 if g.real_dtype().itemsize == 8 else 4

        def item(path):
            return (f'<DataItem Dimensions="{dims}" NumberType="Float" Precision="{prec}" '
                    f'Format="HDF">{path}</DataItem>')

        def scalar(name, path):
            return (f'<Attribute Name={quoteattr(name)} AttributeType="Scalar" Center="Node">'
                    f'{item(path)}</Attribute>')

        lines = ['<?xml version="1.0" ?>', '<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>',
                 '<Xdmf Version="3.0">', '<Domain>',
                 '<Grid Name="phagompi" GridType="Collection" CollectionType="Temporal">']
        for index, t in self.times:
            snap = f"{rel}/{snapshot_name(index)}"
            lines.append(f'<Grid Name="t={t:g}" GridType="Uniform">')
            lines.append(f'<Time Value="{t!r}"/>')
            lines.append(f'<Topology TopologyType="3DCoRectMesh" Dimensions="{dims}"/>')
            lines.append('<Geometry GeometryType="ORIGIN_DXDYDZ">'
                         '<DataItem Dimensions="3" NumberType="Float" Precision="8" Format="XML">'
                         '0 0 0</DataItem>'
                         f'<DataItem Dimensions="3" NumberType="Float" Precision="8" Format="XML">'
                         f'{g.dx[2]!r} {g.dx[1]!r} {g.dx[0]!r}</DataItem></Geometry>')
            lines.append(scalar("rho", f"{snap}:/rho"))
            if model.evolve_actin:
                lines.append(scalar("|p|", f"{snap}:/pabs"))
                lines.append(f'<Attribute Name="p" AttributeType="Vector" Center="Node">'
                             f'<DataItem ItemType="Function" Function="JOIN($0, $1, $2)" '
                             f'Dimensions="{dims} 3">{item(snap + ":/px")}{item(snap + ":/py")}'
                             f'{item(snap + ":/pz")}</DataItem></Attribute>')
            for name, path in statics:
                lines.append(scalar(name, path))
            lines.append('</Grid>')
        lines += ['</Grid>', '</Domain>', '</Xdmf>']
        xdmf = self.out.xdmf
        tmp = xdmf.with_name(f".{xdmf.name}.tmp")
        tmp.write_text("\n".join(lines) + "\n")
        tmp.replace(xdmf)
