"""The ``sbdf2`` scheme (issue 24 item 3): its GMRES against a dense solve, the model's drift
split (the arrays and the implicit part add up to the whole right-hand side), second order in
dt with fixed and with varying steps, a step an explicit scheme cannot take, and restarts bit
for bit (the step before kept in the checkpoint) on 1 and 2 ranks."""

import csv

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from phagompi.core.krylov import gmres
from phagompi.core.timesteppers import make_integrator
from phagompi.io.checkpoint import list_checkpoints
from phagompi.runs.resume import resume_run
from phagompi.runs.run import run_scene
from phagompi.setup.build import build
from phagompi.setup.scene import load_scene
from test_checkpoint import SMALL, final_state, shared_tmp


def test_gmres_matches_a_dense_solve_with_restarts():
    rng = np.random.default_rng(3)
    n = 60
    A = np.eye(n) + 0.4 * rng.standard_normal((n, n)) / np.sqrt(n)
    b = rng.standard_normal(n)
    exact = np.linalg.solve(A, b)
    def apply(v, out):
        return np.matmul(A, v, out=out)

    for restart in (60, 7):                  # one cycle; several restarts
        sol = gmres(apply, b, np.zeros(n), MPI.COMM_SELF, np, rtol=1e-10, restart=restart,
                    cycles=40)
        assert sol.converged and sol.ratio <= 1e-10
        assert np.abs(sol.x - exact).max() < 1e-8 * np.abs(exact).max()
    short = gmres(apply, b, np.zeros(n), MPI.COMM_SELF, np, rtol=1e-10, restart=3, cycles=1)
    assert not short.converged and 0.0 < short.ratio < 1.0   # it says so, with the ratio


@pytest.fixture(scope="module")
def demo():
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("one rank")
    scene = load_scene("demo", ["grid.n=24", "grid.dx=1.3333333333333333",
                                "numerics.reference=none"])
    pr = build(scene)
    m, g = pr.model, pr.grid
    integ = make_integrator("etdrk2", g, m.linear_coefficients(), 0.05)
    state = pr.state
    for k in range(20):                    # 1 s: actin made at the bead, the drift on
        state = integ.step(state, 0.05 * k, m.nonlinear).state
    return pr, state


def test_the_split_drift_adds_up_to_the_whole_right_hand_side(demo):
    pr, state = demo
    m, g = pr.model, pr.grid
    assert {"actin_ratcheting", "adhesion", "excluded_volume"} <= set(m.active_terms)
    whole = [a.copy() for a in m.nonlinear(state, 1.0).arrays]
    m.split_drift(True)
    try:
        rhs = m.nonlinear(state, 1.0)
        J = m.drift(rhs.implicit.coefficients, state[0])
        drift = g.backward(g.forward(J))
        assert (np.abs(drift) > 1e-3 * np.abs(drift).max()).sum() > 100   # it is there
        split = [rhs.arrays[0] + g.forward(J)] + list(rhs.arrays[1:])
    finally:
        m.split_drift(False)
    for a, b in zip(whole, split):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max()
    with pytest.raises(TypeError, match="only sbdf2"):
        m.split_drift(True)
        try:
            make_integrator("etdrk2", g, m.linear_coefficients(), 0.1).step(state, 1.0, m.nonlinear)
        finally:
            m.split_drift(False)


def advance(pr, state, dts, scheme="sbdf2", krylov_rtol=1e-10):
    """``state`` stepped by the steps ``dts`` (sbdf2 at tol 1: no rejection; its solve tight
    unless told), and the Krylov products made."""
    m, g = pr.model, pr.grid
    m.split_drift(scheme == "sbdf2")
    try:
        integ = make_integrator(scheme, g, m.linear_coefficients(), dts[0], tol=1.0,
                                dt_max=10.0, krylov_rtol=krylov_rtol)
        t = 1.0
        for h in dts:
            r = integ.step(state, t, m.nonlinear, h)
            assert r.accepted
            state, t = r.state, t + h
    finally:
        m.split_drift(False)
    return state, getattr(integ, "products", 0)


def test_sbdf2_is_second_order_with_fixed_and_with_varying_steps(demo):
    pr, state = demo
    g = pr.grid
    ref, _ = advance(pr, state, [0.00125] * 240, "etdrk2")        # 0.3 s
    assert np.abs(g.backward(ref[0] - state[0])).max() > 1e-3     # it moves
    for pattern in ([1.0], [1.0, 0.5]):                 # omega 1; omega 1/2 and 2
        errors = []
        for h in (0.1, 0.05, 0.025):
            steps = [h * p for p in pattern] * int(round(0.3 / (h * sum(pattern))))
            new, products = advance(pr, state, steps)
            assert products > len(steps)              # a solve each step
            errors.append(max(np.abs(g.backward(a - b)).max() for a, b in zip(new, ref)))
        for coarse, fine in zip(errors, errors[1:]):
            assert 3.0 < coarse / fine < 6.0, (pattern, errors)


def test_sbdf2_takes_a_step_that_makes_etdrk2_blow_up(demo):
    # the demo from t = 1 s for 8 s: etdrk2 at dt 0.4 goes non-finite (the drift limits an
    # explicit step), sbdf2 at dt 0.4 (its default solve) stays where etdrk2 at dt 0.1 goes
    pr, state = demo
    g = pr.grid
    rho = {}
    for scheme, dt in (("etdrk2", 0.4), ("etdrk2", 0.1), ("sbdf2", 0.4)):
        with np.errstate(all="ignore"):
            new, _ = advance(pr, state, [dt] * int(round(8 / dt)), scheme, krylov_rtol=1e-2)
        rho[scheme, dt] = g.backward(new[0])
    assert not np.isfinite(rho["etdrk2", 0.4]).all()
    fine = rho["etdrk2", 0.1]
    assert fine.min() > -0.01 and fine.max() < 1.01
    assert np.abs(rho["sbdf2", 0.4] - fine).max() < 0.05


SBDF2 = [x for x in SMALL if not x.startswith("time.")] + [
    "time.scheme=sbdf2", "time.dt=0.01", "time.tol=1e-4", "time.progress_every=100"]


def test_outputs_cost_sbdf2_few_steps(tmp_path):
    # the run lands on its 0.5 s outputs in equal steps and lets its controller grow the step:
    # about as many steps as the integrator stepped by hand straight to t_end, no loop (a loop
    # that kept the step it had before each landing froze it at the first: 2x the steps)
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("one rank")
    from phagompi.runs.run import integrator_for
    assert run_scene("demo", SBDF2 + ["time.t_end=4"], tmp_path / "run") == 0
    rows = list(csv.DictReader(open(tmp_path / "run" / "observables.csv")))
    assert [float(r["t"]) for r in rows] == pytest.approx([0.5 * i for i in range(9)])
    pr = build(load_scene("demo", SBDF2 + ["time.t_end=4"]))
    integ, state, t, straight = integrator_for(pr), pr.state, 0.0, 0
    while t < 4.0 - 1e-9:
        dt = min(integ.dt_next, 4.0 - t)
        r = integ.step(state, t, pr.model.nonlinear, dt)
        if r.accepted:
            state, t, straight = r.state, t + dt, straight + 1
    assert straight > 20 and int(rows[-1]["step"]) <= 1.25 * straight, (rows[-1]["step"], straight)


def test_a_particle_presented_later_keeps_the_error_at_the_tol(tmp_path):
    # the right-hand side changes at the presentation: sbdf2 does not extrapolate across it
    # (reset: an IMEX Euler step, unchecked, so no longer than time.dt); against adaptive at
    # tol 1e-6 the overlap after it stays within 1e-3 of its size (measured 1.4e-4; a reset
    # that kept the step it had made 2.6e-3; no reset at all 5.7e-5: this does not tell those)
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("one rank")
    late = ["particles.0.appear_time=1.0", "time.t_end=2", "time.output_every=0.25"]
    overlap = {}
    for name, sets in (("ref", ["time.scheme=adaptive", "time.tol=1e-6"]),
                       ("sbdf2", ["time.scheme=sbdf2", "time.tol=1e-4"])):
        assert run_scene("demo", [x for x in SBDF2 if not x.startswith("time.scheme")]
                         + late + sets, tmp_path / name) == 0
        rows = list(csv.DictReader(open(tmp_path / name / "observables.csv")))
        overlap[name] = np.array([float(r["overlap"]) for r in rows if float(r["t"]) > 1.0])
    assert overlap["ref"].min() > 1.0                       # the bead is there, in contact
    assert np.abs(overlap["sbdf2"] - overlap["ref"]).max() < 1e-3 * overlap["ref"].max(), overlap


@pytest.mark.mpi
def test_sbdf2_restarts_bit_for_bit_with_the_step_before(tmp_path_factory):
    base = shared_tmp(tmp_path_factory, "sbdf2-bitwise")
    assert run_scene("demo", SBDF2 + ["time.t_end=2"], base / "whole") == 0
    assert run_scene("demo", SBDF2 + ["time.t_end=1"], base / "half") == 0
    MPI.COMM_WORLD.Barrier()
    with h5py.File(list_checkpoints(base / "half" / "checkpoints")[-1], "r") as f:
        assert set(f["history"]) == set(f["state"])               # the step before, kept
        assert 0 < f.attrs["history_h"] <= 1.0
    assert resume_run(base / "half", ["time.t_end=2"]) == 0
    MPI.COMM_WORLD.Barrier()
    a, ha = final_state(base / "whole")
    b, hb = final_state(base / "half")
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert (base / "whole" / "observables.csv").read_text() == \
        (base / "half" / "observables.csv").read_text()
    assert ha["step"] == hb["step"] and ha["dt_next"] == hb["dt_next"]


@pytest.mark.mpi(min_size=2)
def test_sbdf2_on_two_ranks_agrees_with_one_to_round_off(tmp_path_factory):
    # and a checkpoint (with its step before) written on N ranks resumed on one
    comm = MPI.COMM_WORLD
    base = shared_tmp(tmp_path_factory, "sbdf2-ranks")
    assert run_scene("demo", SBDF2 + ["time.t_end=2"], base / "two") == 0
    assert run_scene("demo", SBDF2 + ["time.t_end=1"], base / "two_to_one") == 0
    comm.Barrier()
    if comm.Get_rank() == 0:
        assert run_scene("demo", SBDF2 + ["time.t_end=2"], base / "one", comm=MPI.COMM_SELF) == 0
        assert resume_run(base / "two_to_one", ["time.t_end=2"], comm=MPI.COMM_SELF) == 0
    comm.Barrier()
    one, h1 = final_state(base / "one")
    for case in ("two", "two_to_one"):
        got, h = final_state(base / case)
        assert h["step"] == h1["step"], case
        for k in one:
            assert np.abs(got[k] - one[k]).max() <= 1e-9 * np.abs(one[k]).max(), (case, k)
    rows = [list(csv.DictReader(open(base / c / "observables.csv"))) for c in ("one", "two")]
    assert [r["t"] for r in rows[0]] == [r["t"] for r in rows[1]]
