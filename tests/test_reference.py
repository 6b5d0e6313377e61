"""The A_full reference's step-size retries (run_reference replaced by a script of outcomes)."""

import pytest

from phagompi.simulation import reference
from phagompi.setup.scene import SceneError


def _scripted(monkeypatch, outcomes):
    seen = []

    def fake(ref, comm, log):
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
