"""Issue 22 item 5: a signal during the A_full reference stops ``phagompi run`` cleanly (exit 4,
within 10 s) and keeps what the reference computed; the same command then goes on from it, to
the A_full an uninterrupted reference gives, bit for bit.  One rank (2 oversubscribed ranks
took 2 min a reference on the loaded 2-core test machine): the reference's stop is decided by
the time loop's one collective reduction, as for the run itself, whose SIGTERM under
``mpirun -n 2`` tests/test_checkpoint.py covers."""

import json
import os
import signal
import subprocess
import sys
import time

SETS = ["--set", "grid.n=24", "--set", "grid.dx=1.6", "--set", "time.t_end=0.5",
        "--set", "numerics.reference_dt=0.05"]


def _command(cache, out):
    env = dict(os.environ, PHAGOMPI_CACHE=str(cache))
    return [sys.executable, "-m", "phagompi.commands.cli", "run", "demo", "--out", str(out),
            *SETS], env


def _a_full(cache):
    (entry,) = json.loads((cache / "a_full.json").read_text()).values()
    return entry["A_full"]


def test_sigterm_during_the_reference_keeps_it_for_the_next_run(tmp_path):
    cache, out = tmp_path / "cache", tmp_path / "run"
    cmd, env = _command(cache, out)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env)
    head = []
    for line in proc.stdout:
        head.append(line)
        if "A_full reference (dt" in line:      # the reference's first window: it runs
            break
    sent = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    rest, _ = proc.communicate(timeout=60)
    output = "".join(head) + rest
    assert proc.returncode == 4, output
    assert time.perf_counter() - sent < 10.0
    assert "BAD TERMINATION" not in output and "kept its state at t = " in output
    assert (out / "run.status").read_text() == "interrupted\n"
    (kept,) = (cache / "partial").iterdir()
    assert (kept / "complete.json").is_file() and not (cache / "a_full.json").exists()

    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "going on from the state an interrupted run kept" in again.stdout
    assert not kept.exists()
    fresh = tmp_path / "fresh"
    cmd2, env2 = _command(fresh, tmp_path / "run2")
    whole = subprocess.run(cmd2, capture_output=True, text=True, env=env2, timeout=300)
    assert whole.returncode == 0, whole.stdout + whole.stderr
    assert _a_full(cache) == _a_full(fresh)
