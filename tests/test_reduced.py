"""The reduced model (section 5, appendix B): each term against an independent computation or
a known answer, the convergence of the discretisation, the range checks and the command."""

import json
import math

import numpy as np
import pytest

from phagompi.reduced import profiles, terms
from phagompi.reduced.basis import CosineBasis
from phagompi.reduced.scene import load_reduced_scene
from phagompi.reduced.solver import Limits, ReducedModel, ReducedParameters
from phagompi.setup.scene import SceneError

P5 = dict(tau=10.0, D_rho=0.5, D_p=0.2)


# ------------------------------------------------------------------ leading-order profiles
def test_actin_profile_solves_its_ode():
    """Phi_p is the bounded solution of D_p Phi'' - Phi / tau = rho0' (derivation in the docs)."""
    h = 0.01
    u = np.linspace(-6, 6, 13)
    f = lambda x: profiles.actin_profile(x, **P5)  # noqa: E731
    lhs = P5["D_p"] * (f(u + h) - 2 * f(u) + f(u - h)) / h ** 2 - f(u) / P5["tau"]
    assert np.max(np.abs(lhs - profiles.rho0_prime(u, P5["D_rho"]))) < 1e-5


def test_pushing_integral_against_a_spectral_solution():
    """I_p by quadrature against an FFT solution of the same ODE on a long periodic line."""
    L, N = 400.0, 2 ** 16
    u = (np.arange(N) - N // 2) * (L / N)
    k = 2 * np.pi * np.fft.fftfreq(N, L / N)
    src = profiles.rho0_prime(u, P5["D_rho"])
    phi = np.real(np.fft.ifft(np.fft.fft(src) / (-P5["D_p"] * k ** 2 - 1 / P5["tau"])))
    I_fft = np.sum(phi * src ** 2) * (L / N)
    assert abs(profiles.pushing_integral(**P5) - I_fft) < 1e-10 * I_fft


def test_rho0_derivative_integral():
    """Int rho0'^2 du = 1 / (3 w): the number behind the prefactor 6 of the pushing term."""
    u = np.linspace(-60, 60, 200001)
    val = np.trapezoid(profiles.rho0_prime(u, 0.5) ** 2, u)
    assert abs(val - 1 / (3 * profiles.width(0.5))) < 1e-10


# ------------------------------------------------------------------ geometry and terms
def test_basis_is_spectrally_accurate():
    b = CosineBasis(24)
    f = np.exp(np.cos(b.theta))
    assert np.max(np.abs(b.d1 @ f + np.sin(b.theta) * f)) < 1e-12
    assert np.max(np.abs(b.d2 @ f - (np.sin(b.theta) ** 2 - np.cos(b.theta)) * f)) < 1e-11
    assert np.max(np.abs(b.d1_over_sin @ f + f)) < 1e-12          # exact at the poles too
    assert abs(b.integral_sin(f) - (math.e - 1 / math.e)) < 1e-13


def test_mean_curvature_against_divergence_of_the_normal():
    """H of an axisymmetric shape against 1/2 div n computed by finite differences in 3D."""
    Rf = lambda t: 5 + 0.7 * np.cos(2 * t) + 0.3 * np.cos(3 * t)  # noqa: E731
    Rt = lambda t: -1.4 * np.sin(2 * t) - 0.9 * np.sin(3 * t)  # noqa: E731
    Rtt = lambda t: -2.8 * np.cos(2 * t) - 2.7 * np.cos(3 * t)  # noqa: E731

    def f(p):
        r = np.linalg.norm(p)
        return r - Rf(np.arccos(p[2] / r))

    def n(p, h=1e-6):
        g = np.array([(f(p + h * e) - f(p - h * e)) / (2 * h) for e in np.eye(3)])
        return g / np.linalg.norm(g)

    for th in (0.3, 1.0, 2.0, 2.9):
        R = Rf(th)
        p = R * np.array([np.sin(th) * np.cos(0.4), np.sin(th) * np.sin(0.4), np.cos(th)])
        div = sum((n(p + 1e-4 * e)[i] - n(p - 1e-4 * e)[i]) / 2e-4 for i, e in enumerate(np.eye(3)))
        H = terms.mean_curvature(R, Rt(th), Rtt(th), Rt(th) / np.tan(th))
        assert abs(H - 0.5 * div) < 1e-5
    assert abs(terms.mean_curvature(4.0, 0.0, 0.0, 0.0) - 0.25) < 1e-15


def test_projector_terms_vanish_where_the_normals_are_parallel():
    """On a sphere concentric with the bead the cell normal is the bead normal: P = 0."""
    bead = terms.BeadGeometry(R0=5.0, r0=1.0)
    rs = 1.4                                        # shell radius around the bead centre
    th = np.linspace(0.0, 0.2, 11)
    R = bead.d * np.cos(th) - np.sqrt(rs ** 2 - (bead.d * np.sin(th)) ** 2)
    R_t = -bead.d * np.sin(th) + bead.d ** 2 * np.sin(th) * np.cos(th) / np.sqrt(
        rs ** 2 - (bead.d * np.sin(th)) ** 2)
    G, m_r, m_t = bead(R, th)
    assert np.allclose(G, rs - 1.0)
    Psi = np.exp(-G ** 2 / 2.0)
    lam_p, lam_q = terms.projector_coefficients(R, R_t, Psi, m_r, m_t)
    P = terms.actin_pushing(25.0, 50.0, terms.Lambda(R, R_t), lam_p, lam_q, R, R_t, 0.25)
    assert np.max(np.abs(P)) < 1e-10
    # the touching sphere R = R0 is tilted against the bead away from the contact point
    th2 = np.array([0.0, 0.2])
    G, m_r, m_t = bead(np.full(2, 5.0), th2)
    lam_p, lam_q = terms.projector_coefficients(5.0, 0.0, np.exp(-G ** 2 / 2.0), m_r, m_t)
    P = terms.actin_pushing(25.0, 50.0, 1.0, lam_p, lam_q, 5.0, 0.0, 0.25)
    assert abs(P[0]) < 1e-12 and P[1] > 100.0


def test_pushing_is_psi_sin2_of_the_normals_angle():
    """Lambda^2 (lambda_p + lambda_q R_t / R) = Psi (1 - (m . nu)^2), nu the unit cell normal."""
    rng = np.random.default_rng(1)
    R, R_t, th = 4 + rng.random(50), rng.normal(size=50), rng.random(50) * np.pi
    bead = terms.BeadGeometry(5.0, 1.0)
    G, m_r, m_t = bead(R, th)
    Psi = np.exp(-G ** 2 / 2.0)
    lam_p, lam_q = terms.projector_coefficients(R, R_t, Psi, m_r, m_t)
    Lam = terms.Lambda(R, R_t)
    cos_g = Lam * (m_r - R_t / R * m_t)
    assert np.allclose(Lam ** 2 * (lam_p + lam_q * R_t / R), Psi * (1 - cos_g ** 2), atol=1e-14)


def test_adhesion_pulls_towards_the_bead_surface():
    bead = terms.BeadGeometry(5.0, 1.0)
    R = np.array([4.5, 5.0, 5.5])                   # at theta = 0: G = 0.5, 0, -0.5
    G, m_r, m_t = bead(R, np.zeros(3))
    K = terms.adhesion(12.0, 0.5, 1.0, G, np.exp(-G ** 2 / 0.5), m_r, m_t, R, 0.0)
    # the equation has -K: outwards (towards the bead) outside it, inwards inside it
    assert -K[0] > 0 and abs(K[1]) < 1e-14 and -K[2] < 0


# ------------------------------------------------------------------ known limits
def _curvature_only(**kw):
    return ReducedModel(ReducedParameters(beta=0.0, kappa=0.0, **kw), n=32)


def test_pure_curvature_mode_decays_at_the_linear_rate():
    """No bead forces: a small P2 shape mode decays as exp(-D_rho (l-1)(l+2) t / R0^2)."""
    m = _curvature_only()
    x = np.cos(m.basis.theta)
    P2 = 0.5 * (3 * x ** 2 - 1)
    r = m.solve(10.0, [10.0], R_init=5.0 + 1e-4 * P2, rtol=1e-10, atol=1e-13)
    amp = np.dot(r.R[-1] - r.R[-1].mean(), P2 - P2.mean()) / np.dot(P2 - P2.mean(), P2 - P2.mean())
    assert abs(amp / 1e-4 - math.exp(-0.5 * 4 * 10.0 / 25.0)) < 2e-3


def test_pure_curvature_equilibrium_sphere_and_its_volume():
    """The sphere relaxes to -2 a D_rho / R = mu~ (R^3 - R0^3) (known volume offset)."""
    m = _curvature_only(mu_tilde=8.0)
    x = np.cos(m.basis.theta)
    r = m.solve(200.0, [200.0], R_init=5.0 + 0.3 * x ** 2, rtol=1e-10, atol=1e-12)
    R = r.R[-1]
    assert np.ptp(R) < 1e-6                           # round again
    Req = R.mean()
    roots = np.roots([m.p.mu_tilde, 0.0, 0.0, -m.p.mu_tilde * 125.0, 2 * m.p.a * m.p.D_rho])
    expected = max(r.real for r in roots if abs(r.imag) < 1e-12)
    assert abs(Req - expected) < 1e-7 and expected < 5.0
    assert abs(m.volume(np.full_like(R, Req)) - Req ** 3) < 1e-12   # exact for spheres


# ------------------------------------------------------------------ convergence, range, command
def test_spectral_convergence_in_the_pedestal_phase():
    """Fig. 5 parameters up to t = 1e-4 (smooth pedestal): errors fall faster than any power."""
    th = np.linspace(0, np.pi, 801)
    shapes = {}
    for n in (32, 64, 96, 192):
        m = ReducedModel(ReducedParameters(), n=n)
        r = m.solve(1e-4, [1e-4], rtol=1e-11, atol=1e-13)
        shapes[n] = m.basis.evaluate(r.R[-1], th)
    e = [np.max(np.abs(shapes[n] - shapes[192])) for n in (32, 64, 96)]
    assert e[0] > e[1] > e[2] and e[2] < 1e-6
    # tripling n gains more than a sixth-order method would (3^6 = 729)
    assert e[0] / e[2] > 1000


def test_fig5_reaches_maximum_engulfment_and_stops_at_the_range_limit():
    scene = load_reduced_scene("fig5", ["numerics.n=256"])
    from phagompi.reduced.run import solve_scene
    r = solve_scene(scene)
    assert "single-valued" in r.stop
    rows = r.table()
    chi = [row["chi_deg"] for row in rows]
    assert 95 < max(chi) < 125 and chi[0] < 50          # from touching to a cup past the equator
    assert all(abs(row["volume_rel"]) < 0.05 for row in rows)
    assert r.wall_s < 30


def test_range_check_for_collapse():
    m = ReducedModel(ReducedParameters(beta=0.0, kappa=0.0, mu_tilde=0.1), n=16,
                     limits=Limits(R_min_fraction=0.999))
    r = m.solve(50.0, [50.0])
    assert "origin" in r.stop and r.t_stop < 50.0


def test_scene_errors_name_the_field():
    with pytest.raises(SceneError, match="model.beta"):
        load_reduced_scene("fig5", ["model.beta=-1"])
    with pytest.raises(SceneError, match="numerics.nn"):
        load_reduced_scene("fig5", ["numerics.nn=3"])
    with pytest.raises(SceneError, match="r0 and geometry.lambda_r"):
        load_reduced_scene("fig5", ["geometry.lambda_r=0.3"])


def test_command_writes_outputs_and_refuses_to_overwrite(tmp_path):
    from phagompi.commands.cli import main
    out = tmp_path / "r"
    args = ["reduced", "fig5", "--out", str(out), "--set", "numerics.n=128", "--no-figures"]
    assert main(args) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["left_range"] and s["max_engulfed_angle_deg"] > 90
    import h5py
    with h5py.File(out / "shape.h5") as f:
        assert f["R"].shape == (len(f["t"]), 129) and f["R"][0, 0] == 5.0
    again = load_reduced_scene(str(out / "reduced.toml"))      # the resolved scene loads again
    assert again["numerics"]["n"] == 128 and again["geometry"]["r0"] == 1.0
    assert main(args) == 2                       # refused: already holds a run


def test_explicit_output_times():
    scene = load_reduced_scene("fig5", ["numerics.n=64", "time.output_times=[0.0, 1e-4, 3e-4]"])
    from phagompi.reduced.run import solve_scene
    r = solve_scene(scene)
    # the given times, the stage 2e-4, and the state where the run left the model's range
    assert np.allclose(r.t[:4], [0.0, 1e-4, 2e-4, 3e-4]) and r.t[-1] == r.t_stop > 3e-4


def test_reduced_model_matches_the_3d_model_early_on():
    """The 3D model with the same epsilon-modified fields (eps = 0.5, coarse dx = 1): the
    engulfed angle and the pedestal's growth agree with the reduced model at t~ = 2e-5."""
    from phagompi.reduced.compare3d import compare
    scene = load_reduced_scene("fig5", ["numerics.n=128"])
    rows, theta, shapes = compare(scene, 0.5, 1.0, 1e-5, [0.0, 2e-5], log=lambda *a: None)
    row = rows[1]
    assert abs(row["chi_3d_deg"] - row["chi_reduced_deg"]) < 1.0
    assert row["chi_3d_deg"] > rows[0]["chi_3d_deg"] + 0.5      # it moved (44.5 deg at t = 0)
    near = theta <= 0.5                                         # the pedestal around the bead
    (_, Rr0, R30), (_, Rr, R3) = shapes
    grow_r = np.trapezoid((Rr - Rr0)[near] * np.sin(theta[near]), theta[near])
    grow_3 = np.trapezoid((R3 - R30)[near] * np.sin(theta[near]), theta[near])
    assert grow_r > 1e-4 and 0.7 < grow_3 / grow_r < 1.3


@pytest.mark.mpi(min_size=2)
def test_3d_comparison_is_the_same_on_several_ranks():
    from mpi4py import MPI
    from phagompi.reduced.compare3d import compare
    scene = load_reduced_scene("fig5", ["numerics.n=64"])
    quiet = lambda *a: None  # noqa: E731
    rows_w, _, shapes_w = compare(scene, 0.5, 1.0, 1e-5, [2e-5], comm=MPI.COMM_WORLD, log=quiet)
    if MPI.COMM_WORLD.Get_rank() == 0:
        rows_s, _, shapes_s = compare(scene, 0.5, 1.0, 1e-5, [2e-5], comm=MPI.COMM_SELF, log=quiet)
        assert np.max(np.abs(shapes_w[0][2] - shapes_s[0][2])) < 1e-9
        assert abs(rows_w[0]["chi_3d_deg"] - rows_s[0]["chi_3d_deg"]) < 1e-6
    else:
        assert rows_w == []
    MPI.COMM_WORLD.Barrier()
