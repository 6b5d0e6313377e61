"""Bad input refused before any heavy work (docs/errors.md): pre-flight checks, foreign
checkpoints, memory, the command line's error reporting.

The tests marked ``mpi`` run on 1 rank in the serial suite and on 2 in ``make test-mpi``."""

import csv
import math
import os
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest
from mpi4py import MPI

import fakecupy
from launcher import OPEN_MPI, launcher_blocks, mpirun, mpirun_env
from test_checkpoint import SMALL, shared_tmp
from phagompi.runs import resume as resume_module
from phagompi.runs import run as run_module
from phagompi.runs.resume import resume_run
from phagompi.runs.run import run_scene
from phagompi.core.backend import BackendError
from phagompi.core.errors import InputError, ResourceError
from phagompi.io.checkpoint import CheckpointError, list_checkpoints
from phagompi.physics.geometry import Spherocylinder, Spheroid, unit
from phagompi.setup import memory as mem, memory_probes, preflight as pf
from phagompi.setup.scene import SceneError, builtin_names, load_scene


def phagompi(*args, ranks=1, env=None):
    cmd = [sys.executable, "-m", "phagompi.commands.cli", *args]
    if ranks > 1:
        cmd = mpirun(ranks, *cmd)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                          env=mpirun_env(**(env or {})))


def one_line_refusal(r, *words):
    """Exit status 2, one line on stderr naming ``words``, no traceback; the program's lines are
    counted apart from the launcher's notices (Open MPI's mpirun adds one after a non-zero exit:
    tests/launcher.py), which only Open MPI may print."""
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
    lines, notices = launcher_blocks(r.stderr)
    assert len(lines) == 1, r.stderr
    assert not notices or OPEN_MPI, r.stderr
    assert not launcher_blocks(r.stdout)[1], r.stdout
    for w in words:
        assert w in lines[0], lines[0]


OPEN_MPI_NOTICE = """particles.0 starts inside the cell: move it
--------------------------------------------------------------------------
Primary job  terminated normally, but 1 process returned
a non-zero exit code. Per user-direction, the job has been aborted.
--------------------------------------------------------------------------
--------------------------------------------------------------------------
mpirun.openmpi detected that one or more processes exited with non-zero status, thus causing
the job to be terminated. The first process to do so was:

  Process name: [[20647,1],0]
  Exit code:    2
--------------------------------------------------------------------------
"""


def test_the_launchers_notice_is_told_from_the_programs_lines():
    # Open MPI 4.1.4's mpirun after `exit 2` on 2 ranks (captured here), after the program's line
    lines, notices = launcher_blocks(OPEN_MPI_NOTICE)
    assert lines == ["particles.0 starts inside the cell: move it"] and len(notices) == 2
    # a framed text that is not one of the launcher's notices stays the program's
    framed = "one\n" + "-" * 40 + "\nmy own table\n" + "-" * 40 + "\n"
    assert launcher_blocks(framed) == (["one", "my own table"], [])
    assert launcher_blocks("a\n" + "-" * 30 + "\nunclosed\n") == (["a", "unclosed"], [])


@pytest.fixture
def no_heavy_work(monkeypatch):
    """Fail the test if the A_full reference or the build starts."""
    def heavy(*a, **k):
        raise AssertionError("heavy work started before the pre-flight refusal")
    monkeypatch.setattr(run_module, "a_full", heavy)
    monkeypatch.setattr(run_module, "build", heavy)
    monkeypatch.setattr(resume_module, "build", heavy)
    monkeypatch.setattr(resume_module, "make_grid", heavy)


# ---------------------------------------------------------------------------- 6: before heavy work
@pytest.mark.mpi
@pytest.mark.parametrize("scene,overrides,match", [
    ("sphere", ["grid.n=64", "grid.dx=1.0"], "does not fit in the box"),
    ("demo", ["time.t_end=0.015", "time.scheme=etdrk2", "time.dt=0.01"], r"time\.t_end = 0\.015: must be a multiple of time\.dt = 0\.01"),
    ("demo", ["time.scheme=paper", "time.dt=0.2"], r"time\.output_every = 0\.5: must be a multiple of time\.dt = 0\.2"),
    ("demo", ["grid.n=24", "grid.dx=1.0", "cell.radius=9", "cell.center=[12,12,12]",
              "particles.0.radius=7", "particles.0.appear_time=1"], "engulfing shell"),
])
def test_cheap_refusals_come_before_the_reference_and_write_nothing(
        tmp_path_factory, no_heavy_work, scene, overrides, match):
    out = shared_tmp(tmp_path_factory, "pre") / "o"
    with pytest.raises(SceneError, match=match):
        run_scene(scene, overrides, out)
    assert not out.exists()


# ---------------------------------------------------------------------------- 3: overlaps
@pytest.mark.mpi
@pytest.mark.parametrize("scene,overrides,match", [
    ("two-beads-90", ["grid.n=64", "grid.dx=0.8", "cell.radius=10", "particles.0.center=[25,25,40]",
                      "particles.1.center=[25,25,41]"], r"particles\.0 and particles\.1 overlap"),
    ("sphere", ["particles.0.gap=-30"], r"particles\.0 starts inside the cell"),
    ("sphere", ["particles.0.gap=-2.5"], r"deeper than 2 um"),
    ("substrate", ["particles.0.appear_time=0", "particles.0.center=[80,51.2,8]"],
     r"particles\.0 reaches into the substrate"),
])
def test_overlapping_bodies_are_refused(tmp_path_factory, no_heavy_work, scene, overrides, match):
    out = shared_tmp(tmp_path_factory, "overlap") / "o"
    with pytest.raises(SceneError, match=match):
        run_scene(scene, overrides, out)
    assert not out.exists()


@pytest.mark.parametrize("overrides", [
    [],                                                   # gap 0: the diffuse profiles touch
    ["particles.0.gap=-1.9"],                             # within one interface width
    ["particles.0.shape=spheroid", "particles.0.aspect=4", "particles.0.contact=side",
     "particles.0.gap=-1.5"],
    ["particles.0.shape=spherocylinder", "particles.0.length=8", "particles.0.theta=90"],
])
def test_touching_and_shallow_contacts_are_accepted(overrides):
    pf.check_geometry(load_scene("sphere", overrides))


@pytest.mark.parametrize("name", builtin_names())
def test_every_builtin_scene_passes_the_geometry_checks(name):
    scene = load_scene(name)
    pf.check_time(scene)
    pf.check_geometry(scene)
    pf.check_reference_fits(scene)
    assert mem.estimate_memory(scene, 1) > 0


def test_two_beads_one_grid_spacing_apart_are_accepted_half_a_spacing_deep_refused():
    base = ["grid.n=64", "grid.dx=0.8", "cell.radius=10", "particles.0.center=[20,25,40]"]
    pf.check_geometry(load_scene("two-beads-90", base + ["particles.1.center=[28.8,25,40]"]))
    pf.check_geometry(load_scene("two-beads-90", base + ["particles.1.center=[28,25,40]"]))
    with pytest.raises(SceneError, match="overlap"):    # 0.8 um deep, more than dx / 2
        pf.check_geometry(load_scene("two-beads-90", base + ["particles.1.center=[27.2,25,40]"]))


# ---------------------------------------------------------------------------- 7: box fit per axis
def _brute_half_extents(shape):
    """max |x_i - c_i| over a fine sampling of the surface: independent of extent()."""
    t, f = np.meshgrid(np.linspace(0, np.pi, 721), np.linspace(0, 2 * np.pi, 1441), indexing="ij")
    n = unit(shape.axis)
    u = unit(np.cross(n, [1.0, 0.3, 0.1]))
    v = np.cross(n, u)
    if isinstance(shape, Spheroid):
        pts = (shape.a * np.sin(t) * np.cos(f))[..., None] * u + \
              (shape.a * np.sin(t) * np.sin(f))[..., None] * v + (shape.c * np.cos(t))[..., None] * n
    else:
        h = 0.5 * shape.length * np.sign(np.cos(t))
        pts = (shape.radius * np.sin(t) * np.cos(f))[..., None] * u + \
              (shape.radius * np.sin(t) * np.sin(f))[..., None] * v + \
              (shape.radius * np.cos(t) + h)[..., None] * n
    return np.abs(pts).reshape(-1, 3).max(axis=0)


@pytest.mark.parametrize("shape", [
    Spheroid(np.zeros(3), 2.0, 5.0, unit([1.0, 0.0, 0.0])),
    Spheroid(np.zeros(3), 2.0, 5.0, unit([1.0, 2.0, -0.5])),
    Spheroid(np.zeros(3), 6.0, 1.5, unit([0.2, -1.0, 0.7])),
    Spherocylinder(np.zeros(3), 2.0, 8.0, unit([0.3, 0.4, 1.0])),
])
def test_half_extents_are_the_real_reach_along_each_axis(shape):
    assert np.allclose(pf.half_extents(shape), _brute_half_extents(shape), rtol=1e-4)


def test_a_prolate_spheroid_side_on_fits_where_its_longest_reach_would_not():
    """48^3 at dx 0.8 (box 38.4), r_c 9, radius 3.5, aspect 2, theta 90, phi 0, side on: its
    reach along x is a = 2.78 um, not c = 5.56 um."""
    sets = ["grid.n=48", "grid.dx=0.8", "cell.radius=9", "particles.0.radius=3.5",
            "particles.0.shape=spheroid", "particles.0.aspect=2", "particles.0.theta=90",
            "particles.0.phi=0", "particles.0.contact=side", "numerics.reference=none"]
    pf.check_geometry(load_scene("sphere", sets))
    with pytest.raises(SceneError, match="does not fit"):     # tip first it does not fit
        pf.check_geometry(load_scene("sphere", sets[:-2] + ["particles.0.contact=tip"]))


# ---------------------------------------------------------------------------- 12: formatted floats
def test_messages_print_rounded_floats():
    # 48 * 0.8 = 38.400000000000006
    with pytest.raises(SceneError) as err:
        pf.check_geometry(load_scene("sphere", ["grid.n=48", "grid.dx=0.8"]))
    assert "38.4," in str(err.value) and "38.400000000000006" not in str(err.value)
    with pytest.raises(SceneError) as err:
        load_scene("demo", ["time.output_every=0.1", "time.dt=0.30000000000000004"])
    assert "0.30000000000000004" not in str(err.value) and "time.dt = 0.3" in str(err.value)


# ---------------------------------------------------------------------------- 4: memory
@pytest.mark.mpi
def test_a_grid_too_large_is_refused_with_the_estimate_and_a_hint(tmp_path_factory, no_heavy_work):
    out = shared_tmp(tmp_path_factory, "mem") / "o"
    with pytest.raises(ResourceError) as err:
        run_scene("sphere", ["grid.n=4096"], out)
    text = str(err.value)
    assert "GiB of arrays per rank" in text and "available" in text and "float32" in text
    assert "more ranks" in text and "\n" not in text
    assert not out.exists()


@pytest.mark.mpi
def test_the_memory_limit_is_the_nodes_available_memory(monkeypatch):
    scene = load_scene("demo")
    need = mem.estimate_memory(scene, MPI.COMM_WORLD.Get_size())
    node = MPI.COMM_WORLD.Split_type(MPI.COMM_TYPE_SHARED)
    local = node.Get_size()
    node.Free()
    total = local * (need + mem.LIBRARY_BYTES)
    monkeypatch.setattr(memory_probes, "available_host_memory", lambda: total + 1)
    assert mem.check_memory(scene, MPI.COMM_WORLD) == need
    monkeypatch.setattr(memory_probes, "available_host_memory", lambda: total - 1)
    with pytest.raises(ResourceError, match="available"):
        mem.check_memory(scene, MPI.COMM_WORLD)


def test_float32_halves_the_estimate_and_ranks_share_it(monkeypatch):
    """The same arrays at half the bytes, except the four spectral arrays that only the
    double-precision compiled loops hold (Operators.values_and_gradient)."""
    s64, s32 = load_scene("sphere"), load_scene("sphere", ["numerics.dtype=float32"])
    if mem.jit.enabled():
        assert mem.array_counts(s64)[1] - mem.array_counts(s32)[1] == 4
    monkeypatch.setattr(mem.jit, "enabled", lambda: False)
    assert mem.array_counts(s64) == mem.array_counts(s32)
    assert mem.estimate_memory(s32, 1) == pytest.approx(0.5 * mem.estimate_memory(s64, 1))
    assert mem.estimate_memory(s64, 4) < 0.3 * mem.estimate_memory(s64, 1)


def test_gpu_memory_is_checked_on_the_cupy_backend(monkeypatch):
    fake = fakecupy.install(monkeypatch)
    scene = load_scene("sphere", ["numerics.backend=cupy"])
    need = mem.estimate_memory(scene, 1)
    monkeypatch.setattr(fake.cuda.runtime, "FREE", need + 1)
    assert mem.check_memory(scene, MPI.COMM_SELF) == need
    monkeypatch.setattr(fake.cuda.runtime, "FREE", need // 2)
    with pytest.raises(ResourceError, match="GPU memory"):
        mem.check_memory(scene, MPI.COMM_SELF)


def _traced_peak(overrides, out):
    tracemalloc.start()
    try:
        assert run_scene("demo", overrides, out, comm=MPI.COMM_SELF) == 0
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("extra", [["time.scheme=paper"], ["time.scheme=etdrk2"],
                                   ["numerics.dealias=3/2"]])
def test_the_estimate_counts_the_arrays_a_run_allocates(tmp_path, extra):
    """numpy reports its array memory to tracemalloc: the traced peak of a 48^3 run (after a
    warm-up run, so compiled kernels and caches are not counted) is within 15 % of the
    estimate (measured: 0.94 to 1.08 of it)."""
    sets = ["time.t_end=0.1", "time.output_every=0.05", "output.checkpoint_every=0.05",
            "numerics.reference=none", "time.dt=0.05"]
    _traced_peak(SMALL + ["time.t_end=0.1", "time.output_every=0.05"] + extra, tmp_path / "warm")
    big = ["grid.n=48", "cell.center=[19.2,19.2,16.2]"] + sets + extra
    peak = _traced_peak(big, tmp_path / "big")
    est = mem.estimate_memory(load_scene("demo", big), 1)
    assert 0.85 <= est / peak <= 1.15, (est, peak)


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("extra", [[], ["numerics.dealias=3/2"], ["numerics.decomposition=slab"]])
def test_the_estimate_counts_the_packing_buffers(extra, monkeypatch):
    """On several ranks the default redistribution (PackedTransfer) allocates packing buffers
    when it first runs: their bytes, summed over the plan's (and the padded plan's)
    transfers after a forward and a backward transform, are within the estimate's term for
    them (its worst case: both buffers in both directions; how many a plan needs depends on
    where its arrays were allocated: 0.14-0.8 of the term seen); with
    PHAGOMPI_TRANSFER=alltoallw there are none, and the estimate drops by that term."""
    from phagompi.core.grid import Grid

    scene = load_scene("demo", ["grid.n=[20,18,14]"] + extra)
    ranks = MPI.COMM_WORLD.Get_size()
    packed = mem.estimate_memory(scene, ranks)
    monkeypatch.setenv("PHAGOMPI_TRANSFER", "alltoallw")
    term = packed - mem.estimate_memory(scene, ranks)
    monkeypatch.setenv("PHAGOMPI_TRANSFER", "packed")
    n = scene["numerics"]
    g = Grid(scene["grid"]["n"], 0.8, decomposition=n["decomposition"], dealias=n["dealias"])
    g.backward(g.forward(g.zeros()))
    held = sum(b.nbytes for e in (g._fft, g._fft_pad) if e is not None
               for t in e.transfers for b in getattr(t, "_buffers", {}).values())
    g.close()
    held = MPI.COMM_WORLD.allreduce(held, op=MPI.MAX)
    assert 0 < held <= term, (held, term)


# ---------------------------------------------------------------------------- 5, 8: the command line
def test_cupy_missing_is_one_line_and_status_2(tmp_path):
    (tmp_path / "cupy").mkdir()
    (tmp_path / "cupy" / "__init__.py").write_text("raise ImportError('no CUDA here')\n")
    env = {"PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    r = phagompi("run", "demo", "--set", "numerics.backend=cupy", "--out", str(tmp_path / "o"),
                 env=env)
    one_line_refusal(r, "numerics.backend = 'cupy' needs CuPy")
    assert not (tmp_path / "o").exists()


def test_cli_reports_input_errors_and_shows_bugs(monkeypatch, capsys):
    from phagompi.commands import cli

    for exc in (SceneError("grid.n = 7: bad"), CheckpointError("f.h5: bad"),
                BackendError("no GPU"), ResourceError("too large")):
        def refuse(*a, exc=exc, **k):
            raise exc
        monkeypatch.setattr(run_module, "run_scene", refuse)
        assert cli.main(["run", "demo"]) == 2
        assert str(exc) in capsys.readouterr().err
    for bug in (ValueError("a bug deep in the code"), OSError("disk on fire"), KeyError("x")):
        def broken(*a, bug=bug, **k):
            raise bug
        monkeypatch.setattr(run_module, "run_scene", broken)
        with pytest.raises(type(bug)):
            cli.main(["run", "demo"])
    assert issubclass(SceneError, InputError) and issubclass(BackendError, InputError)


@pytest.mark.parametrize("ranks", [1, 2])
def test_overlap_and_memory_refusals_from_the_command_line(tmp_path, ranks):
    r = phagompi("run", "sphere", "--set", "particles.0.gap=-30", "--out", str(tmp_path / "a"),
                 ranks=ranks)
    one_line_refusal(r, "particles.0 starts inside the cell")
    r = phagompi("run", "sphere", "--set", "grid.n=4096", "--out", str(tmp_path / "b"), ranks=ranks)
    one_line_refusal(r, "GiB", "float32")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    if ranks > 1 and OPEN_MPI:       # what Open MPI offers: --quiet drops its notice (and its errors)
        r = phagompi("run", "sphere", "--set", "particles.0.gap=-30", "--out", str(tmp_path / "a"),
                     ranks=ranks, env={"OMPI_MCA_orte_execute_quiet": "1"})
        assert [ln for ln in r.stderr.splitlines() if ln.strip()] == launcher_blocks(r.stderr)[0]
        one_line_refusal(r, "particles.0 starts inside the cell")


# ---------------------------------------------------------------------------- 1: foreign checkpoint
@pytest.mark.mpi
def test_a_checkpoint_of_another_run_is_refused_naming_the_key(tmp_path_factory):
    base = shared_tmp(tmp_path_factory, "foreign")
    assert run_scene("demo", SMALL + ["time.t_end=1"], base / "mine") == 0
    assert run_scene("demo", SMALL + ["time.t_end=1", "cell.radius=6"], base / "other") == 0
    MPI.COMM_WORLD.Barrier()
    foreign = list_checkpoints(base / "other" / "checkpoints")[-1]
    mine = base / "mine"

    def listing():
        return sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in mine.rglob("*")
                      if p.name != "run.log")

    before, rows = listing(), (mine / "observables.csv").read_text()
    with pytest.raises(CheckpointError, match=r"belongs to another run: its cell\.radius = 6, "
                                              r".*scene\.toml has 5"):
        resume_run(mine, ["time.t_end=2"], checkpoint=foreign)
    MPI.COMM_WORLD.Barrier()
    assert listing() == before and (mine / "observables.csv").read_text() == rows
    # its own checkpoint, named, still resumes
    own = list_checkpoints(mine / "checkpoints")[-1]
    assert resume_run(mine, ["time.t_end=1.5"], checkpoint=own) == 0
    MPI.COMM_WORLD.Barrier()
    ts = [float(r["t"]) for r in csv.DictReader(open(mine / "observables.csv"))]
    assert ts == pytest.approx([0.0, 0.5, 1.0, 1.5])


def test_a_particle_placed_later_does_not_make_its_own_checkpoint_foreign():
    from phagompi.setup.scene import first_difference

    dir_scene = load_scene("substrate")                 # particle 0: appear_time 50, no centre
    ckpt_scene = load_scene("substrate", ["particles.0.center=[51.2,51.2,40]",
                                          "particles.0.axis=[0,0,1]"])
    assert first_difference(ckpt_scene, dir_scene, unplaced=True) is None
    assert first_difference(ckpt_scene, dir_scene)[0] == "particles.0.axis"
    moved = load_scene("substrate", ["particles.0.radius=5"])
    assert first_difference(moved, dir_scene, unplaced=True)[0] == "particles.0.radius"
    assert math.isclose(first_difference(moved, dir_scene, unplaced=True)[1], 5.0)
