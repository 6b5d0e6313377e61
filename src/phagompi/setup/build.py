"""From a resolved scene to a ready problem: grid, operators, static bodies, model, state."""

from __future__ import annotations

from dataclasses import dataclass

import numpy

from phagompi.physics.geometry import Substrate, place_particle
from phagompi.core.grid import Grid
from phagompi.physics.model import Body, Parameters, PhagocytosisModel
from phagompi.core.operators import Operators
from phagompi.setup.preflight import cell_center as _cell_center, check_inside, half_extents
from phagompi.setup.scene import SceneError
from phagompi.setup.static_cache import static_field
from phagompi.setup.symmetry import resolve_auto
from phagompi.physics.static_fields import interface_width, tanh_sphere


@dataclass
class Problem:
    scene: dict
    grid: Grid
    ops: Operators
    model: PhagocytosisModel
    state: list
    cell_center: numpy.ndarray
    pending: list          # particle indices presented later (appear_time > 0)
    static: dict | None = None   # body name -> (Phi, Psi) given from a checkpoint


def make_grid(scene, comm=None):
    if scene["grid"]["symmetry"] == "auto":             # the planes the scene has, in place
        resolve_auto(scene)
    g, n = scene["grid"], scene["numerics"]
    return Grid(g["n"], g["dx"], comm=comm, dtype=n["dtype"], decomposition=n["decomposition"],
                dealias=n["dealias"], backend=n["backend"], threads=n["threads"],
                symmetry=g["symmetry"])


def cell_center_of(scene, grid):
    """cell.center, or the box centre; on a substrate, the cell starts resting on its surface."""
    return _cell_center(scene, grid.lengths)


def make_particle_body(scene, grid, ops, index, cell_center, cell_extent, static=None, poll=None):
    """Place particle ``index`` against the cell, relax its Phi (and Psi), return its Body.

    ``static`` maps body names to (Phi, Psi) already computed (from a checkpoint); ``poll`` as
    for :func:`phagompi.setup.static_cache.static_field`."""
    p = scene["particles"][index]
    m = scene["model"]
    shape = place_particle(p, cell_center, cell_extent)
    margin = interface_width(m["D_phi"])
    shift = p.get("grid_shift")               # the A_full reference: the run's body, moved
    where = numpy.asarray(p["center"], dtype=float)
    if shift is not None:
        where = where + numpy.asarray(shift) * numpy.asarray(grid.dx)
    check_inside(grid.lengths, f"particles.{index}", list(where), half_extents(shape), margin)
    name = f"particle {index}"
    if static and name in static:
        phi, psi = static[name]
    else:
        phi = static_field(scene, grid, ops, shape, m["D_phi"], shift, poll)
        psi = phi
        if p["D_psi"] is not None and p["D_psi"] != m["D_phi"]:
            psi = static_field(scene, grid, ops, shape, p["D_psi"], shift, poll)
    return Body(name=name, kind="particle", Phi=phi, Psi=psi, kappa=p["kappa"],
                beta=p["beta"], lam=m["lambda"], appear_time=p["appear_time"], index=index)


def make_substrate_body(scene, grid, ops, static=None, poll=None):
    s, m = scene["substrate"], scene["model"]
    if static and "substrate" in static:
        phi = static["substrate"][0]
    else:
        phi = static_field(scene, grid, ops, Substrate(s["height"]), m["D_phi"], poll=poll)
    return Body(name="substrate", kind="substrate", Phi=phi, Psi=phi, kappa=s["kappa"], beta=s["beta"],
                lam=s["lambda"])


def build(scene, comm=None, grid=None, initial_rho=None, V0=None, static=None, log=None,
          poll=None):
    """Build the problem of a resolved scene (``initial_rho``/``V0`` override the tanh cell,
    ``static`` gives static fields by body name instead of relaxing them; ``log`` receives the
    model's line naming its kernel engine; ``poll``, a collective callable, is called after
    every static-field relaxation step and may raise to stop the build: a signal)."""
    grid = make_grid(scene, comm) if grid is None else grid
    ops = Operators(grid)
    m = scene["model"]
    rc = scene["cell"]["radius"]
    center = cell_center_of(scene, grid)
    check_inside(grid.lengths, "the cell", center, [rc] * 3, interface_width(m["D_rho"]))
    bodies = []
    if scene["substrate"]["enabled"]:
        bodies.append(make_substrate_body(scene, grid, ops, static, poll))
    pending = []
    for i, p in enumerate(scene["particles"]):
        if p["appear_time"] > 0:
            pending.append(i)
        else:
            bodies.append(make_particle_body(scene, grid, ops, i, center, lambda e: rc, static,
                                             poll))
    rho = tanh_sphere(grid, center, rc, m["D_rho"]) if initial_rho is None else initial_rho
    V0 = grid.integral(rho) if V0 is None else V0
    model = PhagocytosisModel(grid, ops, Parameters.from_scene(m), bodies, V0,
                              constraint=scene["numerics"]["constraint"], log=log)
    if pending and not model.evolve_actin and any(scene["particles"][i]["beta"] > 0 for i in pending):
        raise SceneError("a particle with beta > 0 is presented later, but model.alpha = 0 and no "
                         "body present at t = 0 has beta > 0: set model.alpha > 0")
    state = [grid.forward(rho)]
    if model.evolve_actin:
        state += [grid.zeros_spectral() for _ in range(3)]
    return Problem(scene, grid, ops, model, state, center, pending, static)


def centre_of_mass(grid, rho, ref):
    """The centre of mass of ``rho`` (the cell) about ``ref``, a point near it (its initial
    centre): ``ref`` plus the rho-weighted mean of the minimum-image offsets from ``ref``, a
    point exactly half a box away counting 0 (as far one way as the other), so that a field
    symmetric about ``ref`` has its centre there to round-off, however far its tails reach.
    Along a mirrored axis (``grid.symmetry``) the field is even about the plane through
    ``ref`` (a cell always lies on one): its centre is ``ref``'s coordinate there."""
    mass = grid.integral(rho)
    out = []
    for axis, d in enumerate(grid.offsets(ref)):
        if axis in grid.basis.mirrored:
            out.append(float(ref[axis]))
            continue
        half = 0.5 * grid.lengths[axis]
        d = grid.xp.where(abs(abs(d) - half) <= 1e-9 * half, 0.0, d)
        out.append(float(ref[axis]) + grid.integral(rho * d) / mass)
    return numpy.array(out)


def measure_extent(grid, rho, e, radius, ref):
    """(centre of mass about ``ref`` (:func:`centre_of_mass`), distance along unit ``e`` to the
    farthest rho >= 1/2 point within ``radius`` of the axis) of the cell: where a particle
    presented along ``e`` touches it."""
    xp = grid.xp
    com = centre_of_mass(grid, rho, ref)
    dx, dy, dz = grid.offsets(com)
    s = dx * e[0] + dy * e[1] + dz * e[2]
    off2 = dx * dx + dy * dy + dz * dz - s * s
    mask = (rho >= 0.5) & (off2 <= radius * radius)
    local = float(xp.max(xp.where(mask, s, -1e30)))
    from mpi4py import MPI
    return com, grid.comm.allreduce(local, op=MPI.MAX)
