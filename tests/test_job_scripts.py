"""jobs/*.slurm's exit statuses, requeues and arguments, with a stand-in phagompi, launcher and
scontrol (no SLURM, no MPI; the real SLURM check is ``make test-slurm``, tools/slurm-test.sh).

A job ends with phagompi's exit status; only exit 4 (stopped by a signal after a checkpoint)
requeues, at most PHAGOMPI_MAX_REQUEUES times; the scripts work from any directory and take
the same arguments (SCENE or SWEEP, --out DIR, --set ...)."""

import os
import subprocess
from pathlib import Path

import pytest

JOBS = Path(__file__).resolve().parents[1] / "jobs"


@pytest.fixture
def stand_in(tmp_path):
    """A venv whose phagompi logs its arguments and exits with $STAND_IN_EXIT (its summary
    line for ``sweep --summary-only``), an mpiexec that runs it, and a scontrol that logs."""
    venv, bin_ = tmp_path / "venv", tmp_path / "bin"
    (venv / "bin").mkdir(parents=True)
    bin_.mkdir()
    log = tmp_path / "calls"
    (venv / "bin" / "phagompi").write_text(
        "#!/bin/sh\n"
        f'echo "phagompi $*" >> {log}\n'
        'case "$*" in *--summary-only*) echo "case 0 c0 x"; exit 0 ;; esac\n'
        'exit "${STAND_IN_EXIT:-0}"\n')
    (venv / "bin" / "mpiexec").write_text('#!/bin/sh\nshift 2\nexec "$@"\n')
    (bin_ / "scontrol").write_text(
        f'#!/bin/sh\n[ "$1" = show ] && exit 0\necho "scontrol $*" >> {log}\n')
    for f in [venv / "bin" / "phagompi", venv / "bin" / "mpiexec", bin_ / "scontrol"]:
        f.chmod(0o755)
    work = tmp_path / "elsewhere"            # the submit directory: not the repository
    work.mkdir()

    def job(script, *args, exit=0, **env):
        e = {k: v for k, v in os.environ.items() if not k.startswith(("SLURM_", "PHAGOMPI_"))}
        e.update({"PHAGOMPI_VENV": str(venv), "PHAGOMPI_LAUNCHER": "mpirun",
                  "STAND_IN_EXIT": str(exit), "PATH": f"{bin_}:{e['PATH']}", **env})
        log.unlink(missing_ok=True)
        p = subprocess.run(["bash", str(JOBS / script), *args], cwd=work, env=e,
                           capture_output=True, text=True, timeout=60)
        calls = log.read_text().splitlines() if log.exists() else []
        return p.returncode, calls, p.stdout + p.stderr

    job.work = work
    return job


@pytest.mark.parametrize("status", [0, 2, 3, 139])
def test_a_status_other_than_4_is_the_jobs_and_never_requeues(stand_in, status):
    for script, args in [("run.slurm", ["demo", "--out", "o"]),
                         ("long-run.slurm", ["demo", "--out", "o"]),
                         ("sweep-array.slurm", ["s.toml"])]:
        rc, calls, out = stand_in(script, *args, exit=status, SLURM_JOB_ID="7",
                                  SLURM_ARRAY_TASK_ID="0")
        assert rc == status, (script, out)
        assert not [c for c in calls if c.startswith("scontrol")], (script, calls)


def test_exit_4_requeues_at_most_max_times(stand_in):
    rc, calls, out = stand_in("long-run.slurm", "demo", "--out", "o", exit=4, SLURM_JOB_ID="7")
    assert rc == 0 and "scontrol requeue 7" in calls, out
    rc, calls, out = stand_in("sweep-array.slurm", "s.toml", exit=4, SLURM_JOB_ID="8",
                              SLURM_ARRAY_TASK_ID="0", SLURM_RESTART_COUNT="2")
    assert rc == 0 and "scontrol requeue 8" in calls, out
    rc, calls, out = stand_in("long-run.slurm", "demo", "--out", "o", exit=4, SLURM_JOB_ID="7",
                              SLURM_RESTART_COUNT="3", PHAGOMPI_MAX_REQUEUES="3")
    assert rc == 4 and not [c for c in calls if c.startswith("scontrol")], out
    assert "PHAGOMPI_MAX_REQUEUES=3: not requeued" in out
    # outside SLURM: exit 4, nothing to requeue; run.slurm never requeues
    assert stand_in("long-run.slurm", "demo", "--out", "o", exit=4)[0] == 4
    rc, calls, _ = stand_in("run.slurm", "demo", "--out", "o", exit=4, SLURM_JOB_ID="7")
    assert rc == 4 and not [c for c in calls if c.startswith("scontrol")]


def test_the_same_arguments_and_the_resume(stand_in):
    sets = ["--set", "grid.n=[16,16,16]", "--set", "time.t_end=5"]
    rc, calls, out = stand_in("long-run.slurm", "demo", "--out", "o", *sets, "--overwrite")
    assert rc == 0, out
    assert calls == ["phagompi run demo --out o --set grid.n=[16,16,16] --set time.t_end=5 --overwrite"]
    (stand_in.work / "o" / "checkpoints").mkdir(parents=True)
    (stand_in.work / "o" / "checkpoints" / "ckpt_0000000001.h5").write_text("")
    # a requeued start resumes with the --set only (checked there against the checkpoint)
    rc, calls, out = stand_in("long-run.slurm", "demo", "--out", "o", *sets, "--overwrite",
                              SLURM_JOB_ID="7", SLURM_RESTART_COUNT="1")
    assert calls == ["phagompi resume o --set grid.n=[16,16,16] --set time.t_end=5"], out
    # the same arguments for all three; run.slurm and sweep-array.slurm hand them on as given
    _, calls, _ = stand_in("run.slurm", "demo", "--out", "o", *sets)
    assert calls == ["phagompi run demo --out o --set grid.n=[16,16,16] --set time.t_end=5"]
    _, calls, _ = stand_in("sweep-array.slurm", "s.toml", "--out", "o", *sets,
                           SLURM_ARRAY_TASK_ID="3")
    assert calls[0] == "phagompi sweep s.toml --out o --set grid.n=[16,16,16] --set time.t_end=5 --case 3"
    # long-run.slurm needs --out: the old positional OUTDIR is refused before anything runs
    rc, calls, out = stand_in("long-run.slurm", "demo", "o")
    assert rc == 2 and calls == [] and "--out DIR" in out


def test_a_missing_venv_or_repository_is_refused(stand_in, tmp_path):
    rc, calls, out = stand_in("run.slurm", "demo", PHAGOMPI_VENV=str(tmp_path / "none"))
    assert rc == 2 and calls == [] and "make setup" in out
    copy = tmp_path / "copy.slurm"               # what SLURM runs: a copy, away from jobs/
    copy.write_text((JOBS / "run.slurm").read_text())
    p = subprocess.run(["bash", str(copy), "demo"], cwd=tmp_path, capture_output=True, text=True,
                       env={k: v for k, v in os.environ.items()
                            if not k.startswith(("SLURM_", "PHAGOMPI_"))},
                       timeout=60)
    assert p.returncode == 2 and "PHAGOMPI_ROOT" in p.stderr
