"""phagompi converge: the convergence analysis against an exact model, the spacings that keep
the box, and the command on a tiny scene (table, resumable rerun, refused change)."""

import csv
import math
import subprocess
import sys

import numpy as np
import pytest

from phagompi.analysis.convergence import coarsest_meeting, observed_order, study
from phagompi.core.errors import InputError
from phagompi.runs.converge import spacings
from phagompi.setup.scene import load_scene


def synthetic(h, p, t):
    """Q_h(t) = Q(t) + C(t) h^p exactly."""
    return {"t": t, "A": np.tanh(t) + (0.3 + 0.1 * np.sin(t)) * h ** p, "P": 0.1 * t}


@pytest.mark.parametrize("p", [1.0, 2.0])
def test_order_and_richardson_are_exact_on_the_asymptotic_model(p):
    t = np.linspace(0.0, 3.0, 31)
    hs = [1.0, 0.7, 0.4]                  # not a constant ratio
    r = study([(h, synthetic(h, p, t)) for h in hs], "A")
    assert r["h"] == hs and r["monotone"]
    assert r["p"] == pytest.approx(p, rel=1e-6)
    np.testing.assert_allclose(r["limit"], np.tanh(t), atol=1e-9)
    for h, e in zip(hs, r["err_max"]):
        assert e == pytest.approx(np.max((0.3 + 0.1 * np.sin(t)) * h ** p), rel=1e-6)
    assert coarsest_meeting(r, 0.4 * 0.7 ** p * 1.01) == 0.7      # max of C(t) is 0.4
    assert coarsest_meeting(r, 1e-9) is None


def test_growing_differences_give_no_order_and_no_estimate():
    t = np.linspace(0.0, 1.0, 5)
    runs = [(1.0, {"t": t, "A": t + 0.01}), (0.7, {"t": t, "A": t + 0.02}),
            (0.4, {"t": t, "A": t - 0.05})]
    r = study(runs, "A")
    assert not r["monotone"] and math.isnan(r["p"]) and r["limit"] is None
    assert coarsest_meeting(r, 1.0) is None          # no grid's error is known
    assert math.isnan(observed_order((1.0, 0.5, 0.25), (0.1, 0.2)))


def test_only_common_output_times_are_compared():
    fine = {"t": np.array([0.0, 0.5, 1.0, 1.5]), "A": np.array([0.0, 1.0, 2.0, 3.0])}
    coarse = {"t": np.array([0.0, 1.0]), "A": np.array([0.5, 2.5])}
    r = study([(0.5, fine), (1.0, coarse)], "A")
    assert r["t"].tolist() == [0.0, 1.0]
    assert r["max_diff"] == [0.5, 0.0] and r["final_diff"] == [0.5, 0.0]


def test_spacings_keep_the_box_on_every_axis():
    scene = load_scene("sphere", ["grid.n=[56,56,72]", "grid.dx=0.8", "cell.center=[22.4,22.4,18.4]"])
    grid = spacings(scene, [0.4, 0.8, 0.533])
    assert [n for _, n in grid] == [[56, 56, 72], [84, 84, 108], [112, 112, 144]]
    for dx, n in grid:
        assert [k * dx for k in n] == pytest.approx([44.8, 44.8, 57.6], rel=1e-12)
    with pytest.raises(InputError, match="asked twice"):
        spacings(scene, [0.8, 0.79])
    with pytest.raises(InputError, match="two or more"):
        spacings(scene, [0.8])
    with pytest.raises(InputError, match="positive"):
        spacings(scene, [0.8, -0.4])


def phagompi(*args, cwd):
    return subprocess.run([sys.executable, "-m", "phagompi.commands.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def test_the_command_on_a_tiny_scene(tmp_path):
    out = tmp_path / "cv"
    sets = ["--set", "time.t_end=0.5", "--set", "time.output_every=0.25", "--set",
            "numerics.reference=none", "--set", "time.progress_every=0.5"]
    r = phagompi("converge", "demo", "--dx", "1.6", "1.0667", "0.8", *sets, "--out", str(out),
                 "--tol", "1e-3", "--no-plot", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = list(csv.DictReader(open(out / "converge.csv")))
    assert [(x["quantity"], x["dx"]) for x in rows] == [
        (q, dx) for q in ("overlap", "P") for dx in ("1.6", "1.06667", "0.8")]
    for x in rows:                           # the finest grid's difference to itself is zero
        assert (float(x["max_diff_to_finest"]) == 0) == (x["dx"] == "0.8")
    for dx, n in (("1.6", 20), ("1.06667", 30), ("0.8", 40)):
        assert (out / f"dx{dx}" / "observables.csv").is_file()
        assert f"n = [{n}, {n}, {n}]" in (out / f"dx{dx}" / "scene.toml").read_text()
    again = phagompi("converge", "demo", "--dx", "1.6", "1.0667", "0.8", *sets, "--out", str(out),
                     "--no-plot", cwd=tmp_path)
    assert again.returncode == 0 and again.stdout.count(": skip") == 3, again.stdout
    changed = phagompi("converge", "demo", "--dx", "1.6", "1.0667", "0.8", *sets, "--set",
                       "model.alpha=2", "--out", str(out), cwd=tmp_path)
    assert changed.returncode == 2 and "model.alpha" in changed.stderr, changed.stderr
    assert "Traceback" not in changed.stderr


@pytest.mark.mpi(min_size=2)
def test_the_study_on_two_ranks_matches_one_rank(tmp_path_factory):
    """The same tiny study on every rank of COMM_WORLD and on COMM_SELF: the same table (the
    runs' observables agree to round-off between rank counts; the table has 4 digits)."""
    from mpi4py import MPI

    from phagompi.runs.converge import run_study

    comm = MPI.COMM_WORLD
    root = str(tmp_path_factory.mktemp("cv")) if comm.Get_rank() == 0 else None
    root = comm.bcast(root, root=0)
    sets = ["time.t_end=0.5", "time.output_every=0.25", "numerics.reference=none"]
    assert run_study("demo", sets, [1.6, 0.8], out=f"{root}/n", comm=comm, plot=False) == 0
    if comm.Get_rank() == 0:
        assert run_study("demo", sets, [1.6, 0.8], out=f"{root}/one", comm=MPI.COMM_SELF,
                         plot=False) == 0
        many = list(csv.DictReader(open(f"{root}/n/converge.csv")))
        one = list(csv.DictReader(open(f"{root}/one/converge.csv")))
        assert len(many) == len(one) == 4
        for a, b in zip(many, one):
            assert a["quantity"] == b["quantity"] and a["dx"] == b["dx"]
            for k in ("max_diff_to_finest", "final_diff_to_finest"):
                assert float(a[k]) == pytest.approx(float(b[k]), rel=1e-6, abs=1e-9)
    comm.Barrier()


def test_estimates_that_do_not_scale_with_the_order_certify_nothing():
    """Differences to the finest grid that shrink, but not as one power of dx (the pattern of
    the demo with pixel-wise static fields), are flagged and certify no dx."""
    t = np.linspace(0.0, 1.0, 3)
    offsets = {h: 0.02 * h ** 2 for h in (0.8, 0.571, 0.4)}     # order 2 on the finest three
    offsets[1.0] = 0.08                                          # 4x what order 2 predicts
    r = study([(h, {"t": t, "A": t + c}) for h, c in offsets.items()], "A")
    assert r["monotone"] and r["p"] == pytest.approx(2.0, rel=1e-6)
    assert not r["consistent"] and coarsest_meeting(r, 1.0) is None
    offsets[1.0] = 0.02                                          # the same, on the model
    r = study([(h, {"t": t, "A": t + c}) for h, c in offsets.items()], "A")
    assert r["consistent"] and coarsest_meeting(r, 0.0201) == 1.0


def test_the_geometric_bound_holds_for_spectral_convergence():
    """Q_h = Q + exp(-c / h): faster than any power, so one power of h does not fit; the
    geometric bound certifies what the true errors allow, and bounds every true error."""
    t = np.linspace(0.0, 2.0, 11)
    hs = [1.0667, 0.8, 0.64, 0.5333]

    def err(h):
        return (1.0 + 0.5 * np.sin(t)) * np.exp(-6.0 / h)

    r = study([(h, {"t": t, "A": np.cos(t) + err(h)}) for h in hs], "A")
    assert r["monotone"] and r["bound"] is not None and r["contraction"] >= 2.0
    for h, b in zip(hs, r["bound"]):
        assert np.max(err(h)) <= b * (1 + 1e-12)          # a bound, for every grid
    true = {h: np.max(err(h)) for h in hs}
    tol = 1.5 * true[0.8]
    got = coarsest_meeting(r, tol)
    assert got is not None and true[got] <= tol
    for p in (1, 2, 4):                      # algebraic convergence: no geometric bound
        slow = [(h, {"t": t, "A": np.cos(t) + 0.1 * h ** p}) for h in hs]
        assert study(slow, "A")["bound"] is None
