"""What a scene's A_full reference does, second by second: one line per PROBE s of model time
(default 1) with rho's range and where (r: distance from the bead centre, Phi there), the
largest |p| and where, the largest |p| within 3-7 um of the bead centre (the actin at the bead
surface), the overlap, the volume, Int p and the cell's centroid less the bead centre; the
fields of the last three lines are saved to OUT at the end or where the run leaves rho in
[-0.5, 1.5] or goes non-finite (issue 22 items 1, 2):

    PROBE=1 .venv/bin/python tools/reference_probe.py OUT.npz DT T_END SCENE [KEY=VALUE ...]
    PROBE=1 .venv/bin/python tools/reference_probe.py a8.npz 0.02 25 sphere particles.0.radius=5 \\
        model.alpha=8 "cell.center=[19.2,19.2,18.4]" "grid.n=[48,48,64]" grid.dx=0.8

One rank; the reference's own start (the shell around the particle, the particle excluded)
and integrator (ETDRK2 at DT), without its windows or stop.
"""

import math
import os
import sys
import time

import numpy as np
from mpi4py import MPI

from phagompi.core.timesteppers import make_integrator
from phagompi.physics.geometry import particle_shape
from phagompi.physics.static_fields import tanh_sphere
from phagompi.runs import reference
from phagompi.setup.build import build
from phagompi.setup.scene import load_scene
from phagompi.simulation.loop import Simulation
from phagompi.simulation.schedules import Schedule


def start(ref):
    problem = build(ref, comm=MPI.COMM_SELF)
    g, model = problem.grid, problem.model
    p, rc, D_rho = ref["particles"][0], ref["cell"]["radius"], ref["model"]["D_rho"]
    r_eq = (3 * particle_shape(p, np.asarray(p["center"])).volume / (4 * math.pi)) ** (1 / 3)
    r_out = (rc ** 3 + r_eq ** 3) ** (1 / 3)
    model.V0 = g.integral(tanh_sphere(g, problem.cell_center, rc, D_rho))
    rho = tanh_sphere(g, problem.cell_center, r_out, D_rho) * (1.0 - model.bodies[0].Phi)
    problem.state[0] = g.forward(rho)
    return problem


class Probe:
    def __init__(self, problem, out):
        g = self.g = problem.grid
        self.Phi, self.out, self.ring = np.asarray(problem.model.bodies[0].Phi), out, []
        X, Y, Z = self.XYZ = [np.asarray(a) for a in g.offsets(problem.cell_center)]
        self.R = np.sqrt(X ** 2 + Y ** 2 + Z ** 2) + 0 * self.Phi

    def where(self, a, pick):
        i = np.unravel_index(pick(a), a.shape)
        return f"@r{self.R[i]:.1f} Phi{self.Phi[i]:.2f}"

    def __call__(self, sim):
        g, R = self.g, self.R
        f = [np.asarray(g.backward(u)) for u in sim.problem.state]
        rho = f[0]
        pm = np.sqrt(sum(q ** 2 for q in f[1:])) if len(f) > 1 else 0 * rho
        self.ring = (self.ring + [(sim.t, f)])[-3:]
        pint = [g.integral(q) for q in f[1:]] or [0.0] * 3
        vol = g.integral(rho)
        shift = [g.integral(rho * c) / vol for c in self.XYZ]      # cell centroid - bead centre
        print(f"t {sim.t:7.2f} rho [{rho.min():.4f} {self.where(rho, np.argmin)}, {rho.max():.4f} "
              f"{self.where(rho, np.argmax)}] |p|max {pm.max():.4f} {self.where(pm, np.argmax)} "
              f"shell|p| {pm[(R > 3) & (R < 7)].max():.4e} ov {g.integral(self.Phi * rho):.3f} "
              f"vol {vol:.1f} Int p [{pint[0]:+.2f} {pint[1]:+.2f} {pint[2]:+.2f}] centroid "
              f"[{shift[0]:+.3f} {shift[1]:+.3f} {shift[2]:+.3f}]",
              flush=True)
        bad = not all(np.isfinite(a).all() for a in f) or rho.max() > 1.5 or rho.min() < -0.5
        if bad or sim.t >= sim.t_end - 1e-9:
            np.savez_compressed(self.out, t=[r[0] for r in self.ring], Phi=self.Phi,
                                **{f"f{k}_{i}": a for k, r in enumerate(self.ring)
                                   for i, a in enumerate(r[1])})
            print(f"# saved {self.out}", flush=True)
            sim.stop()


def main(argv):
    out, dt, t_end = argv[0], float(argv[1]), float(argv[2])
    ref = reference.reference_scene(load_scene(argv[3], argv[4:]), 0)
    problem = start(ref)
    integ = make_integrator("etdrk2", problem.grid, problem.model.linear_coefficients(), dt)
    sim = Simulation(problem, integ, t_end)
    every = max(1, int(round(float(os.environ.get("PROBE", "1")) / dt)))
    sim.add_callback(Schedule.steps(every), Probe(problem, out), name="probe", initial=True)
    wall = time.perf_counter()
    sim.run()
    print(f"# end t = {sim.t:g} s, {time.perf_counter() - wall:.0f} s wall", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
