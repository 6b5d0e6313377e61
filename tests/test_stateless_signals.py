"""Issue 22 item 5: the commands that keep no state (``bench``, ``reduced-vs-3d``) stop on
SIGTERM or SIGUSR1 within 10 s with one line and exit status 4, like a stopped run, instead of
being killed by the signal (exit 15 and MPICH's "BAD TERMINATION" banner before the fix).  The
signal is sent once every rank has installed its handler (read from /proc: SigCgt).  A signal
during the reduced solve or reduced-vs-3d's 3D build is acted on when that piece ends (not
polled inside: the test signals reduced-vs-3d once its 3D run steps); the static fields'
relaxation of ``run`` and ``bench step`` polls after each of its steps (last test)."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from launcher import mpirun, mpirun_env, stop_status

# 2 ranks and a timed stop: with another test beside them, 3 processes on 2 cores
ALONE = pytest.mark.alone


def _descendants(pid):
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(k) for k in (task / "children").read_text().split()]
            except OSError:
                kids = []
            out += kids
            todo += kids
    return out


def _catches(pid, signum):
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = int(next(ln.split()[1] for ln in status.splitlines() if ln.startswith("SigCgt:")), 16)
    return bool(caught >> (signum - 1) & 1)


def _pythons(pid):
    return [p for p in [pid, *_descendants(pid)]
            if "python" in Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0")[0].decode()]


def _start(cmd, ranks, env, cwd):
    """The command on ``ranks`` ranks, returned once every rank has installed phagompi's flag
    (SIGTERM is caught only by it, which takes SIGUSR1 and SIGINT at once; the MPI library may
    catch SIGUSR1 itself from its start), or after 120 s."""
    proc = subprocess.Popen(mpirun(ranks, *cmd) if ranks > 1 else cmd, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env, cwd=cwd)
    deadline = time.time() + 120
    while time.time() < deadline:
        if len([p for p in _pythons(proc.pid) if _catches(p, signal.SIGTERM)]) == ranks:
            break
        time.sleep(0.2)
    return proc


@pytest.mark.parametrize("ranks,args,signum", [
    (1, ["bench", "fft", "--n", "32", "--repeat", "10000000"], signal.SIGTERM),
    pytest.param(2, ["bench", "step", "--n", "32", "--steps", "10000000"], signal.SIGTERM,
                 marks=ALONE),
    pytest.param(2, ["reduced-vs-3d", "--dx", "1.0", "--dt", "1e-6", "--times", "1e-6,1e-3"],
                 signal.SIGUSR1, marks=ALONE),
], ids=["bench-fft-1", "bench-step-2", "reduced-vs-3d-2"])
def test_a_stateless_command_stops_on_a_signal_with_one_line(tmp_path, ranks, args, signum):
    cmd = [sys.executable, "-m", "phagompi.commands.cli", *args, *(
        ["--out", str(tmp_path / "rv")] if args[0] == "reduced-vs-3d" else [])]
    proc = _start(cmd, ranks, mpirun_env(), tmp_path)
    if args[0] == "reduced-vs-3d":           # past the reduced solve and the 3D build: stepping
        head = [proc.stdout.readline(), proc.stdout.readline()]
        assert head[0].startswith("reduced model:") and "t~ 1e-06" in head[1], head
    time.sleep(1.0)                          # into the timed loop (no harm if still building)
    sent = time.perf_counter()
    proc.send_signal(signum)
    output, _ = proc.communicate(timeout=60)
    status, within = stop_status(signum, ranks)
    assert time.perf_counter() - sent < within, output
    assert proc.returncode == status, output
    assert f"stopped by {signal.Signals(signum).name}" in output, output
    assert "nothing written" in output and "Traceback" not in output
    assert "BAD TERMINATION" not in output
    assert not (tmp_path / "rv").exists()


@pytest.mark.parametrize("ranks", [1, pytest.param(2, marks=ALONE)])
def test_a_signal_during_the_static_relaxation_stops_the_run_at_once(tmp_path, ranks):
    """The static fields' relaxation (minutes at 256^3, cold cache) polls the flag after each
    of its steps: before, a run signalled there was killed by the signal (exit -15 at 1 rank,
    MPICH's banner at 2), as the run's flag was installed only after the set-up.  Here the
    relaxation is made to take hours (1e6 steps) and the signal comes a second into it."""
    cmd = [sys.executable, "-m", "phagompi.commands.cli", "run", "demo", "--out", "r",
           "--set", "numerics.reference=none", "--set", "model.static_relax_time=1000",
           "--set", "model.static_dt=0.001"]
    env = dict(mpirun_env(), PHAGOMPI_CACHE=str(tmp_path / "cache"))
    proc = _start(cmd, ranks, env, tmp_path)
    time.sleep(1.0)
    sent = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    output, _ = proc.communicate(timeout=60)
    status, within = stop_status(signal.SIGTERM, ranks)
    assert time.perf_counter() - sent < within, output
    assert proc.returncode == status, output
    assert "stopped by SIGTERM during the set-up (the static fields" in output, output
    assert "Traceback" not in output and "BAD TERMINATION" not in output
    run = tmp_path / "r"
    assert (run / "run.status").read_text() == "interrupted\n"
    # nothing that would make the same command refuse the directory, no half-relaxed field kept
    assert not (run / "observables.csv").exists() and not (run / "scene.toml").exists()
    assert not list((tmp_path / "cache").glob("static/*"))
