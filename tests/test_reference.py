"""The A_full reference's step-size retries (run_reference replaced by a script of outcomes)."""

import pytest

from phagompi.runs import reference
from phagompi.setup.scene import SceneError


def _scripted(monkeypatch, outcomes):
    seen = []

    def fake(ref, comm, log, main_rhs=None, signals=None):
        seen.append(ref["numerics"]["reference_dt"])
        out = outcomes.pop(0)
        if isinstance(out, Exception):
            raise out
        return {"A_full": out}

    monkeypatch.setattr(reference, "run_reference", fake)
    return seen


def _ref():
    return {"numerics": {"reference_dt": 0.4}, "grid": {"n": [48, 48, 56], "dx": 0.8}}


def test_a_sound_first_run_is_taken_as_is(monkeypatch):
    seen = _scripted(monkeypatch, [10.0])
    assert reference._run_with_retries(_ref(), None, lambda *a: None)["A_full"] == 10.0
    assert seen == [0.4]


def test_blow_up_then_spurious_then_confirmed(monkeypatch):
    """The demo's measured sequence: non-finite at 0.4 and 0.2, a spurious state at 0.1
    (volume check fails), 0.05 and 0.025 agree: the finer one is returned."""
    seen = _scripted(monkeypatch, [reference.NonFinite("blew up"), reference.NonFinite("blew up"),
                                   reference.SanityFailure("volume off by 3.33 %"), 83.6835, 83.6836])
    entry = reference._run_with_retries(_ref(), None, lambda *a: None)
    assert entry["A_full"] == 83.6836 and seen == [0.4, 0.2, 0.1, 0.05, 0.025]


def test_a_retried_result_needs_the_next_halving_to_agree(monkeypatch):
    seen = _scripted(monkeypatch, [reference.NonFinite("x"), 90.0, 84.0, 83.99])
    assert reference._run_with_retries(_ref(), None, lambda *a: None)["A_full"] == 83.99
    assert seen == [0.4, 0.2, 0.1, 0.05]


def test_sanity_failures_are_retried_at_most_twice(monkeypatch):
    """A failed check can be the step's doing (r_p 3 at dx 0.8: 1.53 % off V0 at dt 0.05), so it
    is retried at half the step; failing a third time it is the scene's, reported as such."""
    seen = _scripted(monkeypatch, [reference.SanityFailure("volume off by 1.5 %")] * 3)
    with pytest.raises(SceneError, match="volume off"):
        reference._run_with_retries(_ref(), None, lambda *a: None)
    assert seen == [0.4, 0.2, 0.1]
    seen = _scripted(monkeypatch, [reference.SanityFailure("volume off by 1.5 %"), 84.0, 84.01])
    assert reference._run_with_retries(_ref(), None, lambda *a: None)["A_full"] == 84.01
    assert seen == [0.4, 0.2, 0.1]


def test_gives_up_after_the_last_halving(monkeypatch):
    _scripted(monkeypatch, [reference.NonFinite("x")] * (reference.HALVINGS + 1))
    with pytest.raises(SceneError, match="no sound result from reference_dt 0.4"):
        reference._run_with_retries(_ref(), None, lambda *a: None)


def test_a_geometry_failure_is_refused_at_once(monkeypatch):
    """Issue 22 item 3: a SceneError that is no sanity check (the reference scene refused, the
    shell does not fit the box) is the scene's at any step: no retry at half the step."""
    from phagompi.core.errors import InputError

    for error in (SceneError("the engulfing shell does not fit in the box"),
                  InputError("cell.radius = 30: does not fit")):
        seen = _scripted(monkeypatch, [error, 84.0, 84.0])
        with pytest.raises(type(error), match="fit"):
            reference._run_with_retries(_ref(), None, lambda *a: None)
        assert seen == [0.4]


def test_two_blow_ups_at_the_same_model_time_stop_the_ladder(monkeypatch):
    """The same model time at two step sizes is not a step-size limit: one line, exit status 3
    (BlowUp), no third run, naming the 1.5x finer grid that would tell the grid from the model;
    blow-ups at times that differ go on halving."""
    lines = []
    seen = _scripted(monkeypatch, [reference.NonFinite("x", 23.12, "rho"),
                                   reference.NonFinite("x", 23.08, "rho"), 84.0, 84.0])
    with pytest.raises(reference.BlowUp) as info:
        reference._run_with_retries(_ref(), None, lines.append)
    assert seen == [0.4, 0.2] and info.value.exit_status == 3
    text = str(info.value)
    assert "\n" not in text and "same model time" in text and "t = 23.12 s" in text
    assert "model's only when a grid at least 1.5x finer" in text
    assert "--set grid.dx=0.533333 --set 'grid.n=[72,72,84]'" in text
    # a step-size blow-up comes later at the smaller step: the ladder goes on
    seen = _scripted(monkeypatch, [reference.NonFinite("x", 3.2, "rho"),
                                   reference.NonFinite("x", 2.0, "rho"), 84.0, 84.0])
    assert reference._run_with_retries(_ref(), None, lambda *a: None)["A_full"] == 84.0
    assert seen == [0.4, 0.2, 0.1, 0.05]


def test_same_time_tolerance():
    """The measured pairs (reference.same_time): the model's blow-up, 23.12 s at dt 0.02 and
    23.08 s at 0.01 (pixel fields, the former start); the demo's step-size one, 4.0 s at dt 0.8
    and 2.8 s at 0.4 (3.2 s and 2.0 s with the former start)."""
    assert reference.same_time(23.12, 23.08, 0.02)
    assert not reference.same_time(4.0, 2.8, 0.8)
    assert not reference.same_time(3.2, 2.0, 0.8)
    assert not reference.same_time(23.12, 22.0, 0.02)       # 5 % apart
    assert reference.same_time(0.8, 0.4, 0.4)              # within a coarse step
    assert not reference.same_time(None, 25.0, 0.02)


def test_the_cli_exits_3_for_a_model_blow_up(monkeypatch, capsys):
    from phagompi.commands import cli

    def blow(args):
        raise reference.BlowUp("reference run for A_full goes non-finite at the same model time")

    monkeypatch.setattr(cli, "cmd_scenes", blow)
    assert cli.main(["scenes"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["phagompi: error: reference run for A_full goes non-finite at the same model time"]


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


def test_the_blow_up_time_is_known_to_the_step():
    """The finite check runs after every step, not once per window: the demo's reference at
    dt 0.8 blows up at t = 4.0 s (measured; 3.2 s before the reference started at V0), inside
    its first 5 s window."""
    from mpi4py import MPI

    from phagompi.setup.scene import load_scene

    ref = reference.reference_scene(load_scene("demo"), 0)
    ref["numerics"]["reference_dt"] = 0.8
    with pytest.raises(reference.NonFinite) as info:
        reference.run_reference(ref, MPI.COMM_SELF, lambda *a: None)
    assert info.value.t < reference.WINDOW and info.value.t == pytest.approx(4.0)
    assert info.value.field == "rho"


def test_the_reference_starts_near_v0(monkeypatch, tmp_path):
    """Issue 22 item 2: started as the shell with the particle still inside it, the reference
    began one particle volume above V0, and mu times that excess (delta = 1/2 + mu E, about 850
    for r_p 10 at mu 0.2) blew it up within 0.1 s at every step; started with the particle
    excluded it runs.  Here r_p 3.5 in r_c 7 at mu 5 (measured: non-finite at t = 0.1 s
    before, finite to its end now; the end is too early to be steady)."""
    from mpi4py import MPI

    from phagompi.setup.scene import load_scene

    monkeypatch.setattr(reference, "cache_dir", lambda: tmp_path)
    monkeypatch.setattr(reference, "WINDOW", 0.25)
    monkeypatch.setattr(reference, "T_MIN", 0.25)
    scene = load_scene("demo", ["grid.n=32", "grid.dx=0.8", "cell.radius=7", "particles.0.radius=3.5",
                                "cell.center=[12.8,12.8,12.8]", "model.mu=5",
                                "numerics.reference_t_max=0.5"])
    with pytest.raises(reference.SanityFailure, match="no steady state"):
        reference.run_reference(reference.reference_scene(scene, 0), MPI.COMM_SELF, lambda *a: None)
