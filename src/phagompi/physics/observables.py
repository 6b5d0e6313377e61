"""Observables of the paper, computed by global reductions.

* ``A_i(t) = Int Phi_i rho / A_full_i``: relative contact area of particle i, A_full_i the
  overlap of the reference run with that particle at the cell's centre (:mod:`.reference`).
* ``A``: the mean of the A_i over the particles presented so far.  For two equal beads this is
  the paper's per-bead ``A_two / 2`` of Fig. 4.
* ``P(t) = Int |p| / Int rho``: actin per cell volume.  ``P_i`` assigns each point's actin to
  the body whose nucleation field Psi is largest there (the substrate counts as a body), a
  point where several are equal to within :data:`TIE` (round-off) shared equally, so the P_i of
  all bodies add up to P; for one particle P_1 = P.
* ``tail_rho``, ``tail_p``: the resolution monitor, each evolved field's spectral tail (the
  fraction of its fluctuation energy above 2/3 of the Nyquist wavenumber,
  :func:`~phagompi.core.resolution.spectral_tails`; p's three components together).
* ``overlap = sum_i Int Phi_i rho`` (micron^3, unnormalised; defined without a reference),
  ``volume = Int rho``, ``rho_min``, ``rho_max``; with a substrate ``contact_substrate =
  Int Phi_s rho`` (an absolute overlap, micron^3: the paper defines no A_full for it).
"""

from __future__ import annotations

import math

from phagompi.core.basis import VECTOR
from phagompi.core.resolution import spectral_tails

#: bodies whose Psi (at most 1) lie within this of the largest at a point share its actin
#: equally (P_i): the relaxed Psi carry round-off of about 1e-15, so a closer call is noise
TIE = 1e-12


class Observables:
    def __init__(self, problem, a_full):
        self.problem = problem
        self.grid = problem.grid
        self.a_full = dict(a_full)           # particle index -> overlap of the reference
        scene = problem.scene
        self.n_particles = len(scene["particles"])
        self.substrate = scene["substrate"]["enabled"]
        self.columns = ["t", "A", "P", "volume", "rho_min", "rho_max", "overlap"]
        if self.n_particles > 1:
            for i in range(self.n_particles):
                self.columns += [f"A_{i + 1}", f"P_{i + 1}"]
        if self.substrate:
            self.columns += ["contact_substrate"]
        #: the evolved fields and the state components each one is made of
        self.fields = {"rho": (0,)}
        if problem.model.evolve_actin:
            self.fields["p"] = (1, 2, 3)
        self.columns += [f"tail_{name}" for name in self.fields]
        self.columns += [f"asym_{name}" for name in self.fields]
        self._regions_for = None

    def _regions(self, active):
        """{id(body): the share (0..1) of each point's actin that goes to it}: 1 where the
        body's Psi is the largest, shared equally among the bodies within TIE of it (a point
        on the plane between two equal beads, or far from every body, where all Psi are
        round-off): which is larger there is round-off, which differs between the full box
        and a mirror box."""
        key = tuple(id(b) for b in active)
        if self._regions_for != key:
            xp = self.grid.xp
            top = active[0].Psi
            for b in active[1:]:
                top = xp.maximum(top, b.Psi)
            near = {id(b): b.Psi >= top - TIE for b in active}
            count = sum(m.astype(self.grid.real_dtype) for m in near.values())
            self._masks = {k: m / count for k, m in near.items()}
            self._regions_for = key
        return self._masks

    def compute(self, state, t):
        g, xp = self.grid, self.grid.xp
        model = self.problem.model
        rho = g.backward(state[0])
        volume = g.integral(rho)
        row = {"t": t, "volume": volume, "rho_min": g.min(rho), "rho_max": g.max(rho)}
        if model.evolve_actin:
            pabs = xp.sqrt(sum(g.backward(s, parity=c) ** 2 for s, c in zip(state[1:4], VECTOR)))
            row["P"] = g.integral(pabs) / volume
        else:
            pabs = None
            row["P"] = 0.0
        particles = {b.index: b for b in model.active if b.kind == "particle"}
        masks = self._regions(model.active) if pabs is not None and len(model.active) > 1 else {}
        a_values = []
        row["overlap"] = 0.0
        for i in range(self.n_particles):
            b = particles.get(i)
            if b is None:
                a_i, p_i = math.nan, math.nan
            else:
                full = self.a_full.get(i)
                overlap = g.integral(b.Phi * rho)
                row["overlap"] += overlap
                a_i = overlap / full if full else math.nan
                a_values.append(a_i)
                if pabs is None:
                    p_i = 0.0
                elif id(b) in masks:
                    p_i = g.integral(masks[id(b)] * pabs) / volume
                else:
                    p_i = row["P"]
            if self.n_particles > 1:
                row[f"A_{i + 1}"], row[f"P_{i + 1}"] = a_i, p_i
        row["A"] = sum(a_values) / len(a_values) if a_values else math.nan
        tails = spectral_tails(g, [[state[k] for k in ks] for ks in self.fields.values()])
        for name, tail in zip(self.fields, tails):
            row[f"tail_{name}"] = tail
        # the state's asymmetry about the planes x = 0, L/2 (p_x changes sign under the mirror)
        signs = {0: 1.0, 1: -1.0, 2: 1.0, 3: 1.0}
        asym = g.mirror_asymmetry([[(state[k], signs[k]) for k in ks]
                                   for ks in self.fields.values()])
        for name, value in zip(self.fields, asym):
            row[f"asym_{name}"] = value
        if self.substrate:
            sub = next(b for b in model.bodies if b.kind == "substrate")
            row["contact_substrate"] = g.integral(sub.Phi * rho)
        return row


RHO_RANGE = (-0.5, 1.5)   # rho beyond this is no longer a phase field: the step is unstable


def rho_out_of_range(row):
    """None, or ("rho", what is wrong) when the row's rho left RHO_RANGE (a blown-up run)."""
    lo, hi = RHO_RANGE
    if lo <= row["rho_min"] and row["rho_max"] <= hi:
        return None
    return ("rho", f"rho left [{lo:g}, {hi:g}] (min {row['rho_min']:.3g}, max {row['rho_max']:.3g})")
