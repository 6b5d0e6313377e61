"""What every time scheme shares: the result of a step, the right-hand side with the parts a
scheme may treat implicitly (:class:`Rhs`, :class:`Coupling`), the default error norm and the
controller's growth cap (:mod:`phagompi.core.timesteppers` and :mod:`phagompi.core.sbdf2`
build on them)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

FAC_MAX = 1.5      # growth cap: near the explicit stability limit larger caps were rejected often


class StepResult(NamedTuple):
    """What one call of :meth:`Integrator.step` gives: the new state (the old one when the
    step was rejected), the error estimate (nan for a scheme without one) and the verdict."""

    state: list
    error: float = math.nan
    accepted: bool = True


class Coupling(NamedTuple):
    """The stiff global part ``-gain * w * excess`` of component ``index`` of a right-hand side.

    ``w``: its spatial profile (spectral); ``excess``: ``e(u) = Int u_index - I0``; ``source``:
    ``Int N_index`` without the coupling; ``weight``: ``Int w`` (physical integrals);
    ``target``: I0."""

    index: int
    gain: float
    w: object
    excess: float
    source: float
    weight: float
    target: float = 0.0     # I0 (read only where the component's linear part decays)


@dataclass
class Rhs:
    """The spectral arrays of ``N(u)``, with the :class:`Coupling` that they leave out (or None)
    and the implicit part (:class:`~phagompi.core.sbdf2.Implicit`, for ``sbdf2`` only)."""

    arrays: list
    coupling: Coupling | None = None
    implicit: object = None


def as_rhs(n, implicit=False):
    """An :class:`Rhs` from what ``N`` returned (a list of arrays has no coupling); one with an
    implicit part only for a scheme that solves it (``implicit``)."""
    if isinstance(n, Rhs):
        if n.implicit is not None and not implicit:
            raise TypeError("this right-hand side leaves out an implicit part; only sbdf2 solves it")
        return n
    if isinstance(n, (list, tuple)):
        return Rhs(list(n))
    raise TypeError(f"a right-hand side is a list of arrays or an Rhs, not {type(n).__name__}")


def relative_rms(grid, differences, state):
    """The default error of an adaptive step: ``max_i RMS(E_i) / RMS(state[0])`` over the
    differences ``E_i`` of the embedded solutions (an iterable, read once; RMS over the box, by
    Parseval)."""
    err2 = 0.0
    for diff in differences:
        err2 = max(err2, grid.spectral_sum_squares(diff))
    scale = max(grid.spectral_sum_squares(state[0]), 1e-300)
    return (err2 / scale) ** 0.5
