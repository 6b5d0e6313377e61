"""Issue 22 item 11: the caches are not trusted blindly.  A kernel file whose text is not the
generated one never runs (it is written again); the A_full cache uses an entry only when its
checksum and full key hold; a cache directory that another user owns, or that group or others
may write, is refused in one line; a new cache is made 0700."""

import json
import os
import stat

import numpy as np
import numexpr
import pytest
from mpi4py import MPI

from phagompi.core import backend
from phagompi.core.kernels import jit
from phagompi.setup.scene import load_scene
from phagompi.runs import afull_cache, reference

EXPR = "a * b + 4.25"


def _fresh(monkeypatch):
    """Forget the kernels this process compiled (as a new process would)."""
    monkeypatch.setattr(jit, "_kernels", {})
    monkeypatch.setattr(jit, "_failed", {})


def _kernel_file(cache):
    files = list((cache / "kernels").glob("k_*.py"))
    assert len(files) == 1
    return files[0]


@pytest.mark.skipif(not jit.enabled(), reason="numba not installed or PHAGOMPI_JIT=0")
def test_a_tampered_kernel_file_never_runs_and_is_written_again(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("PHAGOMPI_CACHE", str(cache))
    _fresh(monkeypatch)
    a = np.random.default_rng(1).random((6, 6, 6))
    good = jit.evaluate(EXPR, {"a": a, "b": a})
    path = _kernel_file(cache)
    text = path.read_text()
    marker = tmp_path / "marker"
    path.write_text(f"open({str(marker)!r}, 'w').write('ran')\n" + text)
    _fresh(monkeypatch)
    got = jit.evaluate(EXPR, {"a": a, "b": a})
    assert not marker.exists()                          # the added line never ran
    assert path.read_text() == text                     # the file holds the generated text again
    assert np.array_equal(got, good) and np.array_equal(got, numexpr.evaluate(EXPR, {"a": a, "b": a}))


def test_a_new_cache_is_made_private(tmp_path, monkeypatch):
    cache = tmp_path / "new" / "cache"
    monkeypatch.setenv("PHAGOMPI_CACHE", str(cache))
    assert jit.cache_refusal() is None
    for d in (cache, cache / "kernels", cache / "kernels" / "__pycache__"):
        assert stat.S_IMODE(d.stat().st_mode) == 0o700


@pytest.mark.parametrize("how", ["group-writable", "other user"])
def test_a_cache_others_can_write_is_refused_in_one_line(how, tmp_path, monkeypatch):
    cache = tmp_path / "shared"
    cache.mkdir(mode=0o700)
    monkeypatch.setenv("PHAGOMPI_CACHE", str(cache))
    if how == "group-writable":
        cache.chmod(0o770)
        phrase = "writable by group or others"
    else:
        uid = os.getuid()
        monkeypatch.setattr(os, "getuid", lambda: uid + 1)   # the directory is now another's
        phrase = f"owned by uid {uid}"
    why = jit.cache_refusal()
    assert why is not None and phrase in why and str(cache) in why and "\n" not in why
    if jit.enabled():
        with pytest.raises(backend.BackendError, match=phrase):
            backend.choose_engine("numpy")
        _fresh(monkeypatch)
        a = np.ones((4, 4, 4))
        assert jit.evaluate(EXPR, {"a": a, "b": a}) is None       # nothing loaded from it
        assert not list((cache / "kernels").glob("k_*.py"))
    with pytest.raises(afull_cache.CacheError, match=phrase):
        reference.a_full(load_scene("demo"), 0, MPI.COMM_SELF)


# ---------------------------------------------------------------- the A_full cache

def _faked_reference(monkeypatch, tmp_path):
    """a_full with the reference run replaced by a counter (value 80 + the number of runs)."""
    runs = []

    def fake(ref, comm, log, main_rhs=None, signals=None):
        runs.append(1)
        return {"A_full": 80.0 + len(runs), "t": 20.0}

    monkeypatch.setattr(reference, "_run_with_retries", fake)
    monkeypatch.setattr(reference, "cache_dir", lambda: tmp_path / "cache")
    return runs


def _a_full(scene, lines=None):
    return reference.a_full(scene, 0, MPI.COMM_SELF, log=(lines if lines is not None else []).append)["A_full"]


def test_a_full_entries_are_checked_before_use(tmp_path, monkeypatch):
    runs = _faked_reference(monkeypatch, tmp_path)
    path = tmp_path / "cache" / "a_full.json"
    demo, other = load_scene("demo"), load_scene("demo", ["model.alpha=2"])
    assert _a_full(demo) == 81.0 and _a_full(demo) == 81.0 and len(runs) == 1   # cached
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    (key, entry), = json.loads(path.read_text()).items()
    assert len(key) == 64 and entry["checksum"] == afull_cache.checksum(entry)

    # damaged: a value changed in place (the checksum no longer matches)
    path.write_text(json.dumps({key: dict(entry, A_full=99.0)}))
    lines = []
    assert _a_full(demo, lines) == 82.0 and len(runs) == 2
    assert any("damaged" in line and "not used" in line for line in lines)

    # foreign: a sound entry (checksum recomputed) moved under another reference's key
    other_key, _ = reference.cache_key(reference.reference_scene(other, 0))
    data = json.loads(path.read_text())
    moved = dict(data[key], A_full=55.0)
    data[other_key] = dict(moved, checksum=afull_cache.checksum(moved))
    path.write_text(json.dumps(data))
    lines = []
    assert _a_full(other, lines) == 83.0 and len(runs) == 3
    assert any("foreign" in line for line in lines)
    assert _a_full(demo) == 82.0 and len(runs) == 3        # the sound entry is still used

    # not a finite number, checksum and key intact
    data = json.loads(path.read_text())
    bad = dict(data[key], A_full=float("nan"))
    data[key] = dict(bad, checksum=afull_cache.checksum(bad))
    path.write_text(json.dumps(data))
    assert _a_full(demo) == 84.0 and len(runs) == 4


def test_a_full_cache_file_writable_by_others_is_refused(tmp_path, monkeypatch, capsys):
    runs = _faked_reference(monkeypatch, tmp_path)
    _a_full(load_scene("demo"))
    path = tmp_path / "cache" / "a_full.json"
    path.chmod(0o666)
    with pytest.raises(afull_cache.CacheError, match="a_full.json: writable by group or others"):
        _a_full(load_scene("demo"))
    assert len(runs) == 1


def test_phagompi_run_refuses_a_shared_cache_in_one_line(tmp_path, monkeypatch, capsys):
    from phagompi.commands import cli

    cache = tmp_path / "cache"
    cache.mkdir()
    cache.chmod(0o777)
    monkeypatch.setenv("PHAGOMPI_CACHE", str(cache))
    assert cli.main(["run", "demo", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{cache}: writable by group or others" in err[0]
    assert not (cache / "a_full.json").exists() and not (tmp_path / "o").exists()   # nothing written


def test_a_kept_reference_state_is_used_only_whole(tmp_path):
    """The state a signal kept (afull_cache.Partial) comes back exactly; blocks of another step
    (a save cut short) or a file that does not load start the reference afresh."""
    from types import SimpleNamespace

    lines = []
    kept = afull_cache.Partial(tmp_path / "partial" / "k", MPI.COMM_SELF, lines.append)
    state = [np.arange(6.0).reshape(2, 3) + 1j, np.ones((2, 3), complex)]
    sim = SimpleNamespace(problem=SimpleNamespace(state=state), t=2.5, step=50)
    kept.save(sim, [70.0, 71.5])
    into, samples = [np.zeros((2, 3), complex) for _ in state], []
    assert kept.restore(into, samples) == {"t0": 2.5, "step0": 50}
    assert all(np.array_equal(a, b) for a, b in zip(into, state)) and samples == [70.0, 71.5]
    head = tmp_path / "partial" / "k" / "complete.json"
    head.write_text(head.read_text().replace('"step": 50', '"step": 60'))
    assert kept.restore([np.zeros((2, 3), complex) for _ in state], []) == {}
    kept.save(sim, [70.0])
    (tmp_path / "partial" / "k" / "r0of1.npz").write_bytes(b"PK\x03\x04 not a zip")
    assert kept.restore([np.zeros((2, 3), complex) for _ in state], []) == {}
    assert any("does not load" in line for line in lines)
    kept.drop()
    assert not (tmp_path / "partial" / "k").exists()
