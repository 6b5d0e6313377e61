"""A_full with its own error: the extrapolated limit's estimated error, the stopping rule that
holds it below reference.A_FULL_TOL, and where a run writes it (run.log, checkpoint attrs)."""

import json
import math

import pytest

from phagompi.runs import reference


def _aitken_limits(samples):
    return [reference.extrapolate(samples[:n])[0] if n >= 3 else math.nan
            for n in range(1, len(samples) + 1)]


def test_the_error_estimate_bounds_the_error_of_a_two_mode_approach():
    """x_n = L + a r^n + b s^n (the overlap's slow approach plus a faster mode): Aitken is
    exact for one mode; the estimate must cover what the second leaves."""
    L, a, b, r, s = 77.0, -0.9, 0.5, 0.85, 0.55
    samples = [L + a * r ** n + b * s ** n for n in range(30)]
    limits = _aitken_limits(samples)
    assert math.isinf(reference.limit_error(limits[:3]))      # two changes are needed
    checked = 0
    for n in range(5, 30):
        err = reference.limit_error(limits[:n])
        true = abs(limits[n - 1] - L)
        assert err >= true, (n, err, true)
        assert err < 60 * true + 1e-12, (n, err, true)        # not uselessly loose
        checked += 1
    assert checked == 25
    # the rule stops where the estimate is below 1e-4 of the value: the error is then too
    first = next(n for n in range(5, 30) if reference.limit_error(limits[:n]) <= 1e-4 * L)
    assert abs(limits[first - 1] - L) <= 1e-4 * L
    # a single geometric mode: Aitken exact, the estimate 0 once the limits stop changing
    exact = _aitken_limits([L + a * r ** n for n in range(8)])
    assert reference.limit_error(exact) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.mpi
def test_a_run_writes_a_fulls_error_to_its_log_and_checkpoint(tmp_path, monkeypatch):
    from mpi4py import MPI

    from phagompi.runs.run import run_scene
    from phagompi.io.checkpoint import list_checkpoints, read_header

    comm = MPI.COMM_WORLD
    cache = comm.bcast(str(tmp_path) if comm.Get_rank() == 0 else None)
    monkeypatch.setattr(reference, "cache_dir", lambda: __import__("pathlib").Path(cache))
    out = f"{cache}/run"
    sets = ["grid.n=[24,24,28]", "grid.dx=0.8", "cell.radius=6", "particles.0.radius=1.5",
            "cell.center=[9.6,9.6,8.4]", "time.t_end=0.1", "time.scheme=etdrk2",
            "time.dt=0.05", "numerics.reference_dt=0.05", "output.checkpoint_wall=0"]
    assert run_scene("demo", sets, out=out, comm=comm) == 0
    if comm.Get_rank() != 0:
        return
    log = open(f"{out}/run.log").read()
    line = next(ln for ln in log.splitlines() if ln.startswith("A_full reference: overlap"))
    assert "error +-" in line and "relative" in line
    header = read_header(list_checkpoints(__import__("pathlib").Path(out) / "checkpoints")[-1])
    errors = json.loads(header["a_full_error"])
    full = json.loads(header["a_full"])
    assert set(errors) == {"0"} and 0.0 <= errors["0"] <= reference.A_FULL_TOL * full["0"]
