"""Every term of eqs. (1)-(2) of Winkler et al. (2023), written once: the registry.

    d rho/dt = D_rho Lap rho                                 rho_diffusion      (linear)
               - rho (1 - rho) (delta[rho] - rho)            double_well
               - alpha p . grad rho                          actin_ratcheting
               - sum_b kappa_b grad Phi_b . grad rho         adhesion
               - rho sum_b lambda_b Phi_b^2                  excluded_volume
               [+ D_rho c |grad rho|]                        surface_tension_correction
    d p/dt   = D_p Lap p                                     actin_diffusion    (linear)
               - sum_b beta_b Psi_b P_b(grad rho)            actin_source
               - p / tau                                     depolymerisation   (linear)
               - (sum_b Phi_b^2) p                           actin_sink

A :class:`Term` holds the element-wise text of its summands (numexpr syntax, the subset that
:mod:`phagompi.core.kernels.expressions` also translates to CUDA C and to compiled loops), the
names it reads, each declared in :data:`VARIABLES` with its meaning, and, for the per-body
terms, templates: ``{b}`` stands for a body's index (one summand per body), ``{i}`` for a
component ``x``, ``y``, ``z`` of eq. (2).  The linear terms carry their constant coefficients
instead (the integrator treats them exactly); the surface-tension correction, which needs the
Hessian of rho, is computed spectrally by :func:`surface_tension_correction`.

A term also says when it is on and what it is bound to: ``when`` (a condition on the
parameters), ``bodies`` (the active bodies it sums over: it is on only while one of them is),
and ``bind`` (the values of the body fields it reads, summed over those bodies), with
``makes`` naming the arrays that binding allocates (the memory estimate counts them,
:func:`held_arrays`) and ``borrows`` those it takes from the bodies as they are.
:func:`activate` applies the rules of every term to a set of bodies.

From the registry the model generates, once per set of active bodies, the texts that every
engine evaluates (:func:`rho_expression`, :func:`actin_expressions`): the numexpr passes, the
CuPy kernels and the fused numba loop all read the same texts, so they perform the same
operations in the same order (bit for bit on the CPU).  The sum of an equation's summands is
formed left to right in the order listed here, each negated summand after the first
subtracted (:func:`~phagompi.core.kernels.expressions.fused_sum`).

delta is a scalar of each right-hand side, like alpha: the volume constraint is the only
global coupling, so a scheme that treats it implicitly needs only the other terms at
delta = 1/2 and w = rho (1 - rho) (:data:`DOUBLE_WELL_WEIGHT`, one more output of the pass).
"""

from __future__ import annotations

import string
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

from phagompi.core.basis import SCALAR, flip
from phagompi.core.kernels.expressions import fused_sum, variables as names_of

COMPONENTS = ("x", "y", "z")

#: every name a term reads: name (``{b}`` a body index, ``{i}`` a component) -> meaning
VARIABLES = {
    "rho": "the cell's phase field rho",
    "delta": "delta[rho] = 1/2 + mu (Int rho d^3r - V0), the volume constraint (a scalar)",
    "alpha": "the ratcheting velocity alpha (a scalar)",
    "g{i}": "d_i rho, the gradient of rho",
    "p{i}": "p_i, the actin polarisation",
    "a{i}": "sum_b kappa_b d_i Phi_b, the adhesion drift of the active bodies",
    "lamPhi2": "sum_b lambda_b Phi_b^2, the excluded volume of the active bodies",
    "betaPsi{b}": "beta_b Psi_b, the actin nucleation of body b",
    "n{b}{i}": "n_b,i = d_i Phi_b / sqrt(|grad Phi_b|^2 + eps_b^2), the regularised normal",
    "s{b}": "beta_b Psi_b n_b . grad rho (a per-element temporary)",
    "betaPsi": "sum_b beta_b Psi_b over the actin sources",
    "Phi2": "sum_b Phi_b^2 over the bodies with an actin sink",
}


@dataclass(frozen=True)
class Term:
    """One term of eq. (1) (``equation = "rho"``) or eq. (2) (``"p"``).

    ``doc``: the term as in the paper and how it is computed.  ``parts``: the element-wise
    summands, added in this order (templates: a part with ``{b}`` repeats for each body, one
    with ``{i}`` is written per component).  ``temporaries``: (name, expression) pairs per
    body, computed per element before the parts that read them.  ``reads``: the names of
    :data:`VARIABLES` it needs.  ``linear``: for a linear term with constant coefficients,
    the function of the parameters giving (D, c) of ``D Lap u - c u``; ``spectral``: computed
    by its own function, not by an element-wise text.

    Activation and binding: ``when(setting)`` (a :class:`Setting`) says whether the term is
    on at all; ``bodies(body)`` selects the active bodies it sums over (None: a term of no
    body; else the term is on only while it selects one); ``bind(bodies)`` gives the values
    of the names in ``makes`` (arrays it allocates, summed over the selected bodies) and
    ``borrows`` (the bodies' own arrays), templates expanded per selected body.

    ``implicit``: for a term linear in rho, ``(kind, text)`` of its share of the drift
    operator J(u) = -v . grad u - r u that a scheme may treat implicitly (``sbdf2``):
    ``("velocity", v_i)`` or ``("rate", r)``."""

    name: str
    equation: str
    doc: str
    parts: tuple = ()
    reads: tuple = ()
    temporaries: tuple = ()
    linear: object = None
    spectral: bool = False
    when: Callable = None
    bodies: Callable = None
    bind: Callable = None
    makes: tuple = ()
    borrows: tuple = ()
    implicit: tuple = ()
    variables: dict = field(init=False, compare=False, repr=False)

    def __post_init__(self):
        declared = {n: VARIABLES[n] for n in self.reads}        # KeyError: undeclared
        object.__setattr__(self, "variables", declared)
        bound = set(self.makes) | set(self.borrows)
        if not bound <= set(self.reads) or (self.bind is None) != (not bound):
            raise ValueError(f"term {self.name}: binds {sorted(bound)}, reads "
                             f"{sorted(self.reads)}, bind {'given' if self.bind else 'missing'}")
        local = {n for n, _ in self.temporaries}
        for text in self.parts + tuple(e for _, e in self.temporaries):
            used = set(names_of(expand(text, b=0, i="x")))
            allowed = {expand(n, b=0, i=i) for n in set(self.reads) | local for i in COMPONENTS}
            if not used <= allowed:
                raise ValueError(f"term {self.name}: {text!r} reads undeclared "
                                 f"{sorted(used - allowed)}")

    def texts(self, bodies=0, i=None):
        """The summands of this term for ``bodies`` bodies (component ``i`` of eq. (2)),
        per-body parts body by body, in the order of :attr:`parts`."""
        out = []
        for part in self.parts:
            if "{b}" in part:
                out += [expand(part, b=b, i=i) for b in range(bodies)]
            else:
                out.append(expand(part, i=i))
        return out

    def is_on(self, setting):
        """Does this term apply to ``setting``, whose bodies are the active ones?"""
        if self.when is not None and not self.when(setting):
            return False
        return self.bodies is None or any(self.bodies(b) for b in setting.bodies)

    def selected(self, bodies):
        """The bodies of ``bodies`` this term sums over (all of them for a term of no body)."""
        return list(bodies) if self.bodies is None else [b for b in bodies if self.bodies(b)]

    def bound_names(self, count, which=None):
        """The names ``makes`` and ``borrows`` (``which``: one of them) stand for with
        ``count`` selected bodies."""
        return [expand(n, b=b, i=i) for n in (which if which is not None
                                               else self.makes + self.borrows)
                for b in (range(count) if "{b}" in n else (0,))
                for i in (COMPONENTS if "{i}" in n else ("x",))]

    def values(self, bodies):
        """The values of the names it binds for the selected ``bodies`` (checked against its
        declaration)."""
        if self.bind is None:
            return {}
        got = self.bind(bodies)
        want = self.bound_names(len(bodies))
        if sorted(got) != sorted(want):
            raise KeyError(f"term {self.name}: bind gives {sorted(got)}, declares {sorted(want)}")
        return got


class Setting(NamedTuple):
    """What decides which terms are on: the parameters, whether actin evolves, the active
    bodies (anything with the coefficients of :class:`~phagompi.physics.model.Body`)."""

    params: object
    evolve_actin: bool
    bodies: tuple


def expand(template, **values):
    """``template`` with its ``{b}`` and ``{i}`` fields replaced (the others left alone)."""
    keys = {f for _, f, _, _ in string.Formatter().parse(template) if f}
    return template.format(**{k: values.get(k, "{" + k + "}") for k in keys})


# ------------------------------------------------------------------------------ eq. (1)
RHO_DIFFUSION = Term(
    "rho_diffusion", "rho", """D_rho Lap rho: sets the interface width sqrt(8 D_rho).

    Linear with a constant coefficient: handed to the integrator, which treats it exactly.""",
    linear=lambda prm: (prm.D_rho, 0.0))

DOUBLE_WELL = Term(
    "double_well", "rho", """-rho (1 - rho) (delta[rho] - rho),
    delta[rho] = 1/2 + mu (Int rho d^3r - V0).

    Relaxation in the double-well potential; the global volume constraint delta enters as a
    scalar of each right-hand side.  With delta = 1/2 the planar profile
    1/2 (1 - tanh(x / sqrt(8 D_rho))) is stationary.  The static fields of the bodies relax
    under the same reaction (appendix A), through :func:`double_well`.""",
    parts=("-rho * (1 - rho) * (delta - rho)",), reads=("rho", "delta"))

ACTIN_RATCHETING = Term(
    "actin_ratcheting", "rho", """-alpha p . grad rho: actin pushing the membrane outwards.""",
    parts=("-alpha * (px * gx + py * gy + pz * gz)",), reads=("alpha", "p{i}", "g{i}"),
    when=lambda s: s.evolve_actin and s.params.alpha > 0, implicit=("velocity", "alpha * p{i}"))

ADHESION = Term(
    "adhesion", "rho", """-sum_b kappa_b grad Phi_b . grad rho: receptor-ligand adhesion.

    The kappa-weighted gradients of the active bodies are summed once per activation (a{i}).""",
    parts=("-(ax * gx + ay * gy + az * gz)",), reads=("a{i}", "g{i}"),
    bodies=lambda b: b.kappa > 0, makes=("a{i}",), implicit=("velocity", "a{i}"),
    bind=lambda bs: {f"a{c}": sum(b.kappa * b.grad[i] for b in bs)
                     for i, c in enumerate(COMPONENTS)})

EXCLUDED_VOLUME = Term(
    "excluded_volume", "rho", """-rho sum_b lambda_b Phi_b^2: the cell kept out of the bodies.

    From the interaction energy lambda/2 Int rho^2 Phi^2; summed once per activation.""",
    parts=("-rho * lamPhi2",), reads=("rho", "lamPhi2"),
    bodies=lambda b: b.lam > 0, makes=("lamPhi2",), implicit=("rate", "lamPhi2"),
    bind=lambda bs: {"lamPhi2": sum(b.lam * b.Phi ** 2 for b in bs)})

SURFACE_TENSION_CORRECTION = Term(
    "surface_tension_correction", "rho", """+D_rho c |grad rho|, c = -div(grad rho / |grad rho|)
    (optional, ``model.surface_tension_correction``): removes the phase field's inherent
    surface tension.  Computed spectrally by :func:`surface_tension_correction`.""",
    spectral=True, when=lambda s: s.params.surface_tension_correction)

#: not a term: the weight w = rho (1 - rho) of the volume constraint's stiff rank-one part
#: -mu w (Int rho - V0) of the double well (for a scheme that treats delta implicitly)
DOUBLE_WELL_WEIGHT = "rho * (1 - rho)"

# ------------------------------------------------------------------------------ eq. (2)
ACTIN_DIFFUSION = Term(
    "actin_diffusion", "p", """D_p Lap p (linear, treated exactly by the integrator).""",
    linear=lambda prm: (prm.D_p, 0.0))

ACTIN_SOURCE = Term(
    "actin_source", "p", """-sum_b beta_b Psi_b P_b(grad rho), P_b = I - n_b n_b,
    n_b = grad Phi_b / sqrt(|grad Phi_b|^2 + eps_b^2), eps_b = projector_eps max|grad Phi_b|.

    Nucleation tangential to each body's surface.  P_b(g) = g - n_b (n_b . g): with the
    per-element temporary s_b = beta_b Psi_b (n_b . grad rho), component i is
    sum_b s_b n_b,i - (sum_b beta_b Psi_b) d_i rho.  The regularised n_b vanishes smoothly
    where grad Phi_b does (docs/model.md).""",
    temporaries=(("s{b}", "betaPsi{b} * (n{b}x * gx + n{b}y * gy + n{b}z * gz)"),),
    parts=("s{b} * n{b}{i}", "-betaPsi * g{i}"),
    reads=("betaPsi{b}", "n{b}{i}", "g{i}", "betaPsi"),
    bodies=lambda b: b.beta > 0, makes=("betaPsi{b}", "betaPsi"), borrows=("n{b}{i}",),
    bind=lambda bs: _source_values(bs))

def _source_values(bodies):
    """beta_b Psi_b and the normal n_b of each source, and the sum of the beta_b Psi_b (with one
    source the same array as its beta_b Psi_b)."""
    v = {}
    for k, b in enumerate(bodies):
        v[f"betaPsi{k}"] = b.beta * b.Psi
        v.update(zip((f"n{k}x", f"n{k}y", f"n{k}z"), b.normal))
    # one source: its own array (the same values; one array fewer for the fused loop to read)
    v["betaPsi"] = (v["betaPsi0"] if len(bodies) == 1
                    else sum(v[f"betaPsi{k}"] for k in range(len(bodies))))
    return v


DEPOLYMERISATION = Term(
    "depolymerisation", "p", """-p / tau: actin turnover (linear, treated exactly).""",
    linear=lambda prm: (0.0, 1.0 / prm.tau))

ACTIN_SINK = Term(
    "actin_sink", "p", """-(sum_b Phi_b^2) p: no actin inside a body.

    Bodies with ``actin_sink = False`` are left out of the sum (the reduced model's
    comparison run).""",
    parts=("-Phi2 * p{i}",), reads=("Phi2", "p{i}"),
    when=lambda s: s.evolve_actin, bodies=lambda b: b.actin_sink, makes=("Phi2",),
    bind=lambda bs: {"Phi2": sum(b.Phi ** 2 for b in bs)})

#: the registry, in the order of the paper's equations (and of summation)
TERMS = {t.name: t for t in (RHO_DIFFUSION, DOUBLE_WELL, ACTIN_RATCHETING, ADHESION,
                             EXCLUDED_VOLUME, SURFACE_TENSION_CORRECTION, ACTIN_DIFFUSION,
                             ACTIN_SOURCE, DEPOLYMERISATION, ACTIN_SINK)}


# ------------------------------------------------------------------------------ generation
def linear_coefficients(params, equation):
    """(D, c) of the linear part D Lap u - c u of ``equation``, summed over its linear terms."""
    D, c = 0.0, 0.0
    for t in TERMS.values():
        if t.equation == equation and t.linear is not None:
            dt, ct = t.linear(params)
            D, c = D + dt, c + ct
    return D, c


def _pointwise(names, equation):
    terms = [TERMS[n] for n in names]
    wrong = [t.name for t in terms if t.equation != equation or t.linear or t.spectral]
    if wrong:
        raise ValueError(f"not element-wise terms of eq. for {equation}: {wrong}")
    return terms


def activate(setting):
    """(names of the non-linear terms on, in registry order; the values their bindings give;
    the bodies each sums over, by name) for ``setting``."""
    on, values, selected = [], {}, {}
    for t in TERMS.values():
        if t.linear is not None or not t.is_on(setting):
            continue
        bodies = t.selected(setting.bodies)
        on.append(t.name)
        values.update(t.values(bodies))
        selected[t.name] = bodies
    return on, values, selected


def held_arrays(setting):
    """Real arrays the bindings of the terms on in ``setting`` allocate (:attr:`Term.makes`)."""
    return sum(len(t.bound_names(len(t.selected(setting.bodies)), t.makes))
               for t in TERMS.values() if t.linear is None and t.is_on(setting))


def rho_expression(names):
    """One expression for the sum of the element-wise rho terms ``names`` (in registry order)."""
    return fused_sum(tuple(text for t in _pointwise(names, "rho") for text in t.texts()))


def drift_expressions(names):
    """(the velocity's x, y, z texts or None, the text of J(u) = -v . grad u - r u reading
    ``vx``, ``vy``, ``vz``, ``gx``..., ``rho``) of the implicit shares of the terms ``names``
    (:attr:`Term.implicit`), or (None, None) where none has one.  The velocity texts read the
    model's names; J reads the velocity as ``v{i}`` and the rate as the terms' own names."""
    shares = [TERMS[n].implicit for n in names if TERMS[n].implicit]
    velocity = [text for kind, text in shares if kind == "velocity"]
    rates = [text for kind, text in shares if kind == "rate"]
    if not shares:
        return None, None
    parts = ("-(vx * gx + vy * gy + vz * gz)",) if velocity else ()
    parts += tuple(f"-rho * {r}" for r in rates)
    v = [fused_sum(tuple(expand(t, i=i) for t in velocity)) for i in COMPONENTS] if velocity else None
    return v, fused_sum(parts)


def actin_expressions(names, bodies):
    """(temporaries, [the x, y, z expressions, None where a component has no summand]) of
    the element-wise actin terms ``names`` with ``bodies`` actin sources."""
    terms = _pointwise(names, "p")
    temps = [(expand(n, b=b), expand(e, b=b)) for t in terms for n, e in t.temporaries
             for b in range(bodies)]
    exprs = []
    for i in COMPONENTS:
        parts = tuple(text for t in terms for text in t.texts(bodies, i))
        exprs.append(fused_sum(parts) if parts else None)
    return temps, exprs


def double_well(rho, delta):
    """The double-well reaction -rho (1 - rho) (delta - rho) by the arrays' own arithmetic
    (numpy or cupy, in the registered text's order): the static fields' relaxation."""
    text = DOUBLE_WELL.parts[0]
    return eval(text, {"__builtins__": {}}, {"rho": rho, "delta": delta})  # noqa: S307


def surface_tension_correction(grid, rho_hat, grad_rho, eps, D_rho):
    """+D_rho c |grad rho|, c = -div(grad rho / |grad rho|), in the equivalent form
    D_rho (n.H.n - Lap rho): H the Hessian of rho, n = grad rho / |grad rho|_eps.

    The two agree wherever grad rho != 0 (c |grad rho| = n.H.n - Lap rho for a unit n);
    this one never differentiates n, whose spectral divergence rang and blew up (measured,
    docs/model.md).  Where |grad rho| << eps, n -> 0 and the term tends to -D_rho Lap rho.
    Six backward transforms (the Hessian's components; d_i d_j rho has the parity of rho
    flipped along i and j)."""
    xp = grid.xp
    mag2 = grad_rho[0] ** 2 + grad_rho[1] ** 2 + grad_rho[2] ** 2
    inv = 1.0 / xp.sqrt(mag2 + eps ** 2)
    n = [gc * inv for gc in grad_rho]
    out = None
    for i in range(3):
        for j in range(i, 3):
            parity = flip(SCALAR, i, j) if i != j else SCALAR
            d_i = grid.derivative_factors(SCALAR)[i]
            d_j = grid.derivative_factors(flip(SCALAR, i))[j]
            h = grid.backward(d_i * d_j * rho_hat, parity=parity)
            w = n[i] * n[j] - 1.0 if i == j else 2.0 * n[i] * n[j]
            out = w * h if out is None else out + w * h
    return D_rho * out
