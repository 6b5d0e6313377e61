"""The A_full reference's step-size retries (run_reference replaced by a script of outcomes)."""

import pytest

from phagompi.runs import reference
from phagompi.setup.scene import SceneError


def _scripted(monkeypatch, outcomes):
    seen = []

    def fake(ref, comm, log, main_rhs=None):
        seen.append(ref["numerics"]["reference_dt"])
        out = outcomes.pop(0)
        if isinstance(out, Exception):
            raise out
        return {"A_full": out}

    monkeypatch.setattr(reference, "run_reference", fake)
    return seen


def _ref():
    return {"numerics": {"reference_dt": 0.4}}


def test_a_sound_first_run_is_taken_as_is(monkeypatch):
    seen = _scripted(monkeypatch, [10.0])
    assert reference._run_with_retries(_ref(), None, lambda *a: None)["A_full"] == 10.0
    assert seen == [0.4]


def test_blow_up_then_spurious_then_confirmed(monkeypatch):
    """The demo's measured sequence: non-finite at 0.4 and 0.2, a spurious state at 0.1
    (volume check fails), 0.05 and 0.025 agree: the finer one is returned."""
    seen = _scripted(monkeypatch, [reference.NonFinite("blew up"), reference.NonFinite("blew up"),
                                   SceneError("volume off by 3.33 %"), 83.6835, 83.6836])
    entry = reference._run_with_retries(_ref(), None, lambda *a: None)
    assert entry["A_full"] == 83.6836 and seen == [0.4, 0.2, 0.1, 0.05, 0.025]


def test_a_retried_result_needs_the_next_halving_to_agree(monkeypatch):
    seen = _scripted(monkeypatch, [reference.NonFinite("x"), 90.0, 84.0, 83.99])
    assert reference._run_with_retries(_ref(), None, lambda *a: None)["A_full"] == 83.99
    assert seen == [0.4, 0.2, 0.1, 0.05]


def test_sanity_failures_are_retried_at_most_twice(monkeypatch):
    """A failed check can be the step's doing (r_p 3 at dx 0.8: 1.53 % off V0 at dt 0.05), so it
    is retried at half the step; failing a third time it is the scene's, reported as such."""
    seen = _scripted(monkeypatch, [SceneError("volume off by 1.5 %")] * 3)
    with pytest.raises(SceneError, match="volume off"):
        reference._run_with_retries(_ref(), None, lambda *a: None)
    assert seen == [0.4, 0.2, 0.1]
    seen = _scripted(monkeypatch, [SceneError("volume off by 1.5 %"), 84.0, 84.01])
    assert reference._run_with_retries(_ref(), None, lambda *a: None)["A_full"] == 84.01
    assert seen == [0.4, 0.2, 0.1]


def test_gives_up_after_the_last_halving(monkeypatch):
    _scripted(monkeypatch, [reference.NonFinite("x")] * (reference.HALVINGS + 1))
    with pytest.raises(SceneError, match="no sound result from reference_dt 0.4"):
        reference._run_with_retries(_ref(), None, lambda *a: None)


def test_the_reference_says_what_it_computes_and_prints_progress_with_an_eta(monkeypatch, tmp_path):
    """Issue 14 item 9: a first line (what, why, cached where), then progress lines with the
    ETA of the reference and the estimated cost of the run it serves."""
    from mpi4py import MPI

    from phagompi.setup.scene import load_scene

    monkeypatch.setattr(reference, "cache_dir", lambda: tmp_path)    # a cold A_full cache
    monkeypatch.setattr(reference, "WINDOW", 0.5)
    monkeypatch.setattr(reference, "T_MIN", 1.0)
    monkeypatch.setattr(reference, "PROGRESS_WALL", 0.0)
    monkeypatch.setattr(reference, "HALVINGS", 0)
    monkeypatch.setattr(reference, "SANITY_HALVINGS", 0)
    scene = load_scene("demo", ["grid.n=16", "grid.dx=0.8", "cell.radius=3", "particles.0.radius=1.5",
                                "cell.center=[6.4,6.4,5.0]", "numerics.reference_t_max=2",
                                "time.t_end=1", "time.scheme=etdrk2", "time.dt=0.01"])
    lines = []
    with pytest.raises(SceneError):      # far too short to settle: refused, after its lines
        reference.a_full(scene, 0, MPI.COMM_WORLD, log=lines.append)
    first = lines[0]
    assert first.startswith("A_full of particle 0: computing the overlap at full engulfment")
    assert "normalised" in first and f"cached in {tmp_path}" in first
    progress = [ln for ln in lines if "ETA" in ln]
    assert progress and all("for the run itself" in ln for ln in progress)
    assert sum(1 for ln in lines if ln.startswith("A_full reference: overlap")) == 1
