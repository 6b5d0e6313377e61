"""Parameter sweeps (case expansion, resume, failures, array tasks, groups) and A(t -> inf)."""

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from phagompi.commands.cli import main
from phagompi.analysis.extrapolate import final_engulfment
from phagompi.setup.scene import load_scene
from phagompi.io.sweepdir import SUMMARY_TAIL
from phagompi.runs.sweep import run_sweep, t_half
from phagompi.setup.sweep import SweepError, load_sweep

# a cell of radius 9 um and a bead of 3 um on a 32^3 grid (dx 1): about 170 steps/s on 1 core
SMALL = {"grid.n": 32, "grid.dx": 1.0, "cell.radius": 9.0, "cell.center": [16.0, 16.0, 13.0],
         "particles.0.radius": 3.0, "time.scheme": "etdrk2", "time.dt": 0.05, "time.t_end": 1.0,
         "time.progress_every": 100.0, "output.checkpoint_wall": 0.0}


@pytest.fixture(scope="module", autouse=True)
def reference_cache(tmp_path_factory):
    """A_full references cached in one directory for the module (shared by the ranks)."""
    comm = MPI.COMM_WORLD
    path = str(tmp_path_factory.mktemp("cache")) if comm.Get_rank() == 0 else None
    old = os.environ.get("PHAGOMPI_CACHE")
    os.environ["PHAGOMPI_CACHE"] = comm.bcast(path, root=0)
    yield
    if old is None:
        os.environ.pop("PHAGOMPI_CACHE", None)
    else:
        os.environ["PHAGOMPI_CACHE"] = old


def toml_value(v):
    return json.dumps(v)


def write_sweep(directory, vary, base="demo", **changes):
    """A sweep file over the SMALL scene; ``vary``: key -> TOML text of its values."""
    fixed = {k: v for k, v in {**SMALL, **changes}.items() if k not in vary and v is not None}
    lines = [f'base = "{base}"', "", "[set]"]
    lines += [f'"{k}" = {toml_value(v)}' for k, v in fixed.items()]
    lines += ["", "[vary]"] + [f'"{k}" = {v}' for k, v in vary.items()]
    path = Path(directory) / "small.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def summary(out):
    with open(Path(out) / "summary.csv", newline="") as f:
        return list(csv.DictReader(f))


def times(case_dir):
    with open(Path(case_dir) / "observables.csv", newline="") as f:
        return [float(r["t"]) for r in csv.DictReader(f)]


# ------------------------------------------------------------------ the sweep definition
def test_cases_are_the_product_of_the_varied_values_with_readable_ids(tmp_path):
    path = write_sweep(tmp_path, {"model.alpha": "[1, 2.5]",
                                  "particles.0.radius": "{start = 2, stop = 3, num = 3}",
                                  "particles.0.theta": "{start = 0, stop = 90, step = 45}"})
    sw = load_sweep(path)
    assert sw.vary == {"model.alpha": [1, 2.5], "particles.0.radius": [2.0, 2.5, 3.0],
                       "particles.0.theta": [0, 45, 90]}
    assert len(sw.cases) == 18
    first, last = sw.cases[0], sw.cases[-1]
    assert first.id == "c000-model.alpha=1-particles.0.radius=2-particles.0.theta=0"
    assert last.id == "c017-model.alpha=2.5-particles.0.radius=3-particles.0.theta=90"
    assert sw.cases[3].params == {"model.alpha": 1, "particles.0.radius": 2.5,
                                  "particles.0.theta": 0}      # the first key varies slowest
    assert len({c.id for c in sw.cases}) == 18
    scene = load_scene(sw.base_source, last.overrides)
    assert scene["model"]["alpha"] == 2.5 and scene["model"]["beta"] == 7.5
    assert scene["particles"][0]["radius"] == 3.0 and scene["particles"][0]["theta"] == 90
    assert scene["grid"]["n"] == [32, 32, 32]                    # the [set] keys too
    assert sw.out == Path("out/sweeps/small")


def test_ids_are_sanitised_and_ranges_round_off(tmp_path):
    sw = load_sweep(write_sweep(tmp_path, {"time.scheme": '["paper", "et/dr k2"]',
                                           "model.alpha": "{start = 0.1, stop = 0.3, step = 0.1}"}))
    assert sw.vary["model.alpha"] == [0.1, 0.2, 0.3]
    assert sw.cases[5].id == "c005-time.scheme=et_dr_k2-model.alpha=0.3"


@pytest.mark.parametrize("vary,field", [
    ("3", "vary.model.alpha"),
    ("{start = 1, stop = 2}", "vary.model.alpha"),
    ("{start = 1, stop = 2, num = 0}", "vary.model.alpha.num"),
    ("{start = 1, stop = 2, step = -1}", "vary.model.alpha.step"),
    ("[]", "vary.model.alpha"),
])
def test_bad_ranges_name_the_field(tmp_path, vary, field):
    with pytest.raises(SweepError, match=field.replace(".", r"\.")):
        load_sweep(write_sweep(tmp_path, {"model.alpha": vary}))


def test_bad_sweep_files_are_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "demo"\nrepeat = 3\n')
    with pytest.raises(SweepError, match="unknown key 'repeat'"):
        load_sweep(bad)
    bad.write_text('[vary]\n"model.alpha" = [1, 2]\n')
    with pytest.raises(SweepError, match="base: missing"):
        load_sweep(bad)
    bad.write_text('base = "demo"\n[set]\n"model.alpha" = 1\n[vary]\n"model.alpha" = [1, 2]\n')
    with pytest.raises(SweepError, match="both in"):
        load_sweep(bad)
    assert main(["sweep", str(tmp_path / "missing.toml")]) == 2


def test_command_line_sets_reach_the_sweep_and_the_scene():
    sw = load_sweep("uptake-diagram")
    assert sw.vary["model.alpha"][0] == 0.5 and sw.vary["model.alpha"][-1] == 10
    assert sw.vary["particles.0.radius"] == list(range(2, 12))
    coarse = load_sweep("uptake-diagram", ["vary.model.alpha=[2,8]", "grid.n=32"])
    assert [c.params["model.alpha"] for c in coarse.cases[::10]] == [2, 8]
    assert len(coarse.cases) == 20 and coarse.out == Path("out/sweeps/uptake-diagram")
    scene = load_scene(coarse.base_source, coarse.cases[-1].overrides)
    assert scene["grid"]["n"] == [32, 32, 32] and scene["cell"]["radius"] == 14
    assert scene["model"]["beta"] == 24 and scene["particles"][0]["beta"] == 24   # 3 alpha
    assert scene["particles"][0]["radius"] == 11
    pinned = load_sweep("uptake-diagram", ["model.alpha=3",
                                           "vary.particles.0.radius={start=2, stop=11, num=4}"])
    assert list(pinned.vary) == ["particles.0.radius"] and pinned.set["model.alpha"] == 3
    assert pinned.vary["particles.0.radius"] == [2.0, 5.0, 8.0, 11.0]


def test_dry_run_prints_the_table_and_writes_nothing(tmp_path, capsys):
    path = write_sweep(tmp_path, {"time.dt": "[0.05, 0.1]"})
    assert main(["sweep", str(path), "--dry-run", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    table = [line.split() for line in out.splitlines()]
    assert ["0", "c000-time.dt=0.05", "run"] in table and ["1", "c001-time.dt=0.1", "run"] in table
    assert not (tmp_path / "o").exists()


# ----------------------------------------------------------------------- running
def test_a_failed_and_an_unstable_case_do_not_stop_the_others(tmp_path, capsys):
    # dt 0.07 does not divide t_end (bad input at run time), dt 0.25 blows up (with the explicit
    # volume constraint, stable below about 0.08 s here), dt 0.05 runs
    path = write_sweep(tmp_path, {"time.dt": "[0.07, 0.25, 0.05]"},
                       **{"time.t_end": 1.5, "numerics.constraint": "explicit"})
    out = tmp_path / "o"
    assert main(["sweep", str(path), "--out", str(out)]) == 1
    rows = summary(out)
    assert list(rows[0]) == ["case", "time.dt", *SUMMARY_TAIL]
    assert [r["status"] for r in rows] == ["failed", "unstable", "done"]
    assert "multiple of time.dt" in rows[0]["message"]
    assert "unstable at t" in rows[1]["message"] and rows[1]["A_inf"] == ""
    assert float(rows[2]["t_end"]) == 1.5 and 0 < float(rows[2]["A_final"]) < 1
    assert rows[2]["dir"] == "cases/c002-time.dt=0.05" and rows[2]["symmetry"] == "none"
    assert (out / rows[2]["dir"] / "run.status").read_text() == "done\n"
    # again: nothing runs, still a failure; with --retry-failed the two run again (and fail)
    capsys.readouterr()
    stamp = (out / rows[2]["dir"] / "observables.csv").stat().st_mtime_ns
    assert main(["sweep", str(path), "--out", str(out)]) == 1
    assert "0 to run, 3 skipped" in capsys.readouterr().out
    assert (out / rows[2]["dir"] / "observables.csv").stat().st_mtime_ns == stamp
    assert main(["sweep", str(path), "--out", str(out), "--retry-failed"]) == 1
    assert "2 to run, 1 skipped" in capsys.readouterr().out


def test_interrupted_sweep_resumes_and_skips_finished_cases(tmp_path):
    """SIGTERM in the first case: it checkpoints, the second stays pending; a rerun resumes
    the first from its checkpoint, runs the second, and a third run skips both."""
    path = write_sweep(tmp_path, {"particles.0.theta": "[0, 20]"},
                       **{"time.t_end": 20.0, "output.checkpoint_every": 1.0})
    out = tmp_path / "o"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-m", "phagompi.commands.cli", "sweep", str(path), "--out",
                             str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env)
    first = out / "cases" / "c000-particles.0.theta=0"
    second = out / "cases" / "c001-particles.0.theta=20"
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if (first / "observables.csv").exists() and len(times(first)) >= 6:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    log, _ = proc.communicate(timeout=120)
    assert proc.returncode == 4, log
    assert (first / "run.status").read_text() == "interrupted\n"
    assert not (second / "run.status").exists()
    assert [r["status"] for r in summary(out)] == ["interrupted", "pending"]
    t_stop = times(first)[-1]
    assert 2.5 <= t_stop < 20

    assert run_sweep(load_sweep(path, out=out)) == 0
    assert "resuming" in (first / "run.log").read_text()
    ts = times(first)
    assert ts == [0.5 * i for i in range(41)]                 # no row lost or repeated
    rows = summary(out)
    assert [r["status"] for r in rows] == ["done", "done"]
    assert float(rows[0]["t_end"]) == 20 and float(rows[1]["t_end"]) == 20
    assert float(rows[0]["wall_s"]) > 0
    assert float(rows[0]["A_final"]) > 0.5 and 0 < float(rows[0]["t_half"]) < 20
    assert rows[0]["A_inf_flag"] in ("ok", "too_short", "still_rising", "saturated", "clamped")

    stamps = [(d / "observables.csv").stat().st_mtime_ns for d in (first, second)]
    assert run_sweep(load_sweep(path, out=out)) == 0
    assert [(d / "observables.csv").stat().st_mtime_ns for d in (first, second)] == stamps

    # a longer t_end is allowed: both done cases continue from their end checkpoints
    assert run_sweep(load_sweep(path, ["time.t_end=21"], out=out)) == 0
    assert times(first) == times(second) == [0.5 * i for i in range(43)]
    # anything else is a different sweep
    with pytest.raises(SweepError, match="model.kappa"):
        run_sweep(load_sweep(path, ["model.kappa=10"], out=out))
    with pytest.raises(SweepError, match="vary.particles.0.theta"):
        run_sweep(load_sweep(path, ["vary.particles.0.theta=[0, 30]"], out=out))


def test_array_task_runs_one_case_and_summary_only_collects(tmp_path, capsys):
    from phagompi.setup.scene import builtin_text

    base = tmp_path / "scenes" / "cell.toml"        # a base file, relative to the sweep file
    base.parent.mkdir()
    text = builtin_text("demo")
    base.write_text(text)
    path = write_sweep(tmp_path, {"particles.0.theta": "[0, 20]"}, base="scenes/cell.toml")
    out = tmp_path / "o"
    assert main(["sweep", str(path), "--out", str(out), "--summary-only"]) == 2   # not started
    assert main(["sweep", str(path), "--out", str(out), "--case", "1"]) == 0
    assert [r["status"] for r in summary(out)] == ["pending", "done"]
    capsys.readouterr()
    assert main(["sweep", str(path), "--out", str(out), "--summary-only", "--case", "0"]) == 0
    assert "case 0 c000-particles.0.theta=0 pending" in capsys.readouterr().out
    assert main(["sweep", str(path), "--out", str(out), "--case", "2"]) == 2
    # the base scene file is part of the definition
    base.write_text(text.replace("alpha = 4.0", "alpha = 5.0"))
    assert "alpha = 5.0" in base.read_text()
    with pytest.raises(SweepError, match="base scene"):
        run_sweep(load_sweep(path, out=out))


@pytest.mark.mpi(min_size=2)
def test_two_groups_run_two_cases_at_the_same_time(tmp_path_factory):
    comm = MPI.COMM_WORLD
    d = Path(comm.bcast(str(tmp_path_factory.mktemp("groups")) if comm.Get_rank() == 0 else None))
    path = d / "small.toml"
    if comm.Get_rank() == 0:
        write_sweep(d, {"particles.0.theta": "[0, 20]"}, **{"time.t_end": 4.0})
    comm.Barrier()
    assert run_sweep(load_sweep(path, out=d / "o"), group_size=1) == 0
    comm.Barrier()
    rows = summary(d / "o")
    assert [r["status"] for r in rows] == ["done", "done"]
    info = [json.loads((d / "o" / r["dir"] / "case.json").read_text()) for r in rows]
    assert sorted(i["group"] for i in info) == [0, 1]
    assert sorted(r for i in info for r in i["ranks"]) == [0, 1]
    a, b = info
    assert a["started"] < b["finished"] and b["started"] < a["finished"]   # they overlapped
    assert times(d / "o" / rows[0]["dir"]) == times(d / "o" / rows[1]["dir"])


# ------------------------------------------------------------------ A(t -> inf)
T = np.linspace(0.0, 100.0, 201)


def test_exponential_approach_with_noise():
    rng = np.random.default_rng(3)
    a = 0.8 - 0.6 * np.exp(-T / 15) + rng.normal(0, 2e-3, T.size)
    value, err, flag, details = final_engulfment(T, a)
    assert flag == "ok"
    assert 0 < err < 0.005 and abs(value - 0.8) < 3 * err
    assert details["T"] == pytest.approx(15, rel=0.25)


def test_logistic_curve_not_yet_converged():
    a = 0.9 / (1 + np.exp(-(T - 30) / 12))
    assert 0.9 - a[-1] > 1e-3                   # the last value is not the answer
    value, err, flag, _ = final_engulfment(T, a)
    assert flag == "ok" and abs(value - 0.9) < max(3 * err, 1e-3) and err < 0.01
    assert abs(value - 0.9) < abs(a[-1] - 0.9)


def test_t_squared_cup_then_exponential_relaxation():
    cup = 0.1 + 0.3 * (T / 20) ** 2                  # A ~ t^2 up to t = 20, slope 0.03
    relax = 0.4 + 0.03 * 12 * (1 - np.exp(-(T - 20) / 12))
    a = np.where(T < 20, cup, relax)
    value, err, flag, details = final_engulfment(T, a)
    assert flag == "ok" and value == pytest.approx(0.76, abs=2e-3)
    assert details["t_inflection"] == pytest.approx(20, abs=3)


def test_saturated_runs_return_the_last_value():
    full = 1 - 0.5 * np.exp(-T / 5)
    value, err, flag, _ = final_engulfment(T, full)
    assert flag == "saturated" and value == pytest.approx(full[-1]) and value <= 1
    flat = 0.3 + 0.2 * (1 - np.exp(-T / 3)) + 1e-6 * np.sin(T)
    value, err, flag, _ = final_engulfment(T, flat)
    assert flag == "saturated" and value == flat[-1] and err < 1e-3


def test_too_short_runs_are_flagged():
    slow = 0.8 - 0.6 * np.exp(-T / 150)              # T longer than the run
    assert final_engulfment(T, slow)[2] == "too_short"
    assert final_engulfment(T[:5], slow[:5])[2] == "too_short"
    # still slowing down to t = 30 s: a fast and a slow time scale, the slow one emerging
    t = T[:61]
    two = 0.9 - 0.5 * np.exp(-t / 2) - 0.05 * np.exp(-t / 12)
    value, err, flag, details = final_engulfment(t, two)
    assert flag == "too_short" and "not yet exponential" in details["reason"]


def test_still_rising_and_clamped():
    value, err, flag, _ = final_engulfment(T, 0.1 + 0.5 * (T / 100) ** 2)
    assert flag == "still_rising" and value == pytest.approx(0.6) and math.isnan(err)
    assert final_engulfment(T, 0.1 + 0.004 * T)[2] == "still_rising"
    t = T[:121]                                       # to t = 60 s
    over = 1.05 - 1.0 * np.exp(-t / 25)
    assert over[-1] < 0.99
    value, err, flag, details = final_engulfment(t, over)
    assert flag == "clamped" and value == 1.0 and details["raw"] == pytest.approx(1.05, abs=1e-3)


def test_nan_samples_are_dropped_and_t_half_interpolates():
    a = 0.8 - 0.6 * np.exp(-T / 15)
    a[:3] = np.nan
    assert final_engulfment(T, a)[0] == pytest.approx(0.8, abs=1e-3)
    assert final_engulfment([], [])[2] == "too_short"
    assert t_half([0, 1, 2], [0.2, 0.4, 0.6]) == pytest.approx(1.5)
    assert t_half([0, 1], [0.1, 0.2]) is None


def test_a_committed_table_takes_each_finished_case_and_a_fresh_sweep_skips_them(tmp_path, capsys):
    """--table: each finished case's row goes into the table as it ends; a sweep into a new OUT
    (another machine) runs none of them and its summary has their rows."""
    path = write_sweep(tmp_path, {"time.dt": "[0.25, 0.05]"},
                       **{"time.t_end": 1.5, "numerics.constraint": "explicit"})
    table = tmp_path / "table.csv"
    assert main(["sweep", str(path), "--out", str(tmp_path / "a"), "--table", str(table)]) == 1
    with open(table, newline="") as f:
        kept = list(csv.DictReader(f))
    assert [r["status"] for r in kept] == ["unstable", "done"]
    assert [r["case"] for r in kept] == [r["case"] for r in summary(tmp_path / "a")]
    assert kept[1]["dx"] == "1" and kept[1]["n"] == "[32, 32, 32]" and float(kept[1]["worst_tail"]) > 0
    capsys.readouterr()
    assert main(["sweep", str(path), "--out", str(tmp_path / "b"), "--table", str(table)]) == 1
    assert "0 to run, 2 skipped" in capsys.readouterr().out
    assert not list((tmp_path / "b").rglob("observables.csv"))        # nothing ran
    assert summary(tmp_path / "b") == summary(tmp_path / "a")
    # --retry-failed runs the unstable row again, not the done one
    assert main(["sweep", str(path), "--out", str(tmp_path / "c"), "--table", str(table),
                 "--retry-failed"]) == 1
    assert "1 to run, 1 skipped" in capsys.readouterr().out


def test_refine_moves_a_flagged_case_onto_the_finer_grid_of_its_box(tmp_path, capsys):
    """A threshold no grid meets: --refine 1 moves the case once onto the 1.5x grid (from its
    checkpoint before the warning, here none: from t = 0), and says so in its log."""
    path = write_sweep(tmp_path, {"time.dt": "[0.05]"},
                       **{"output.tail_threshold": 1e-12, "grid.n": 16, "grid.dx": 2.0,
                          "cell.center": [16.0, 16.0, 13.0]})
    out = tmp_path / "o"
    assert main(["sweep", str(path), "--out", str(out), "--refine", "1"]) == 0
    row = summary(out)[0]
    assert row["status"] == "done" and row["n"] == "[24, 24, 24]"
    assert float(row["dx"]) == pytest.approx(32 / 24, rel=1e-5)
    log = (out / row["dir"] / "run.log").read_text()
    assert "refined onto dx 1.33333 from t = 0" in log
    printed = capsys.readouterr().out
    assert "[sweep] c000-time.dt=0.05: spectral tail" in printed
    # the initial state crossed: the coarse run stopped there and the finer grid started afresh
    assert "stopping at t = 0 s, before time.t_end (output.tail_stop)" in printed


def test_a_case_flagged_mid_run_stops_there_and_goes_on_from_its_last_good_checkpoint(tmp_path,
                                                                                     capsys):
    """--refine: the coarse run stops at its first row above the threshold (rho's tail at dx 2,
    no actin: 4.39e-4 at 0.5 s, 4.54e-4 at 0.6 s, against 4.5e-4), and the finer grid goes on
    from the newest checkpoint no later than the last row within it (0.5 s) to t_end; no coarse
    step after the crossing is taken."""
    path = write_sweep(tmp_path, {"time.dt": "[0.05]"},
                       **{"output.tail_threshold": 4.5e-4, "grid.n": 16, "grid.dx": 2.0,
                          "model.beta": 0.0, "particles.0.beta": 0.0,
                          "time.output_every": 0.1, "output.checkpoint_every": 0.25})
    out = tmp_path / "o"
    assert main(["sweep", str(path), "--out", str(out), "--refine", "1"]) == 0
    printed = capsys.readouterr().out
    assert "stopping at t = 0.6 s, before time.t_end (output.tail_stop)" in printed
    assert "done: t = 0.6 s" in printed                   # the coarse run's end
    row = summary(out)[0]
    assert row["status"] == "done" and row["n"] == "[24, 24, 24]" and float(row["t_end"]) == 1.0
    log = (out / row["dir"] / "run.log").read_text()
    assert "refined onto dx 1.33333 from" in log and "ckpt_0000000010.h5" in log   # t = 0.5 s
    assert "stopping at" not in log.split("regridded:")[1]   # the last grid ran to t_end
    assert times(out / row["dir"]) == pytest.approx([0.1 * k for k in range(11)])
    assert float(row["worst_tail"]) <= 4.5e-4             # every row kept within the threshold