"""The backend seam without a GPU: the numexpr -> CUDA C translation, the zero-copy FFTW
engine, and whole runs through the CuPy code path on a numpy-built fake CuPy (tests/fakecupy.py).

The fake evaluates the generated CUDA C source by parsing it, so agreement with numexpr here
checks the generated text, not the expression it came from."""

import math
import sys

import numpy as np
import numexpr
import pytest

import fakecupy
from phagompi.core.kernels import expressions
from phagompi.physics import terms
from phagompi.core.backend import BackendError, get_backend, kernel_source
from phagompi.setup.build import build
from phagompi.core.grid import Grid
from phagompi.physics.observables import Observables
from phagompi.setup.scene import load_scene
from phagompi.core.timesteppers import ETDRK2, PaperScheme, make_integrator

SPHERE = ["grid.symmetry=none", "grid.n=32", "grid.dx=1.6", "cell.radius=8", "particles.0.radius=5",
          "numerics.reference=none", "model.static_relax_time=0.2"]


# ---------------------------------------------------------------------------- translation
@pytest.mark.parametrize("expr, real, c", [
    ("-rho * (1 - rho) * (delta - rho)", "double",
     "(((-v_rho) * (1.0 - v_rho)) * (v_delta - v_rho))"),
    ("a * 2.5", "float", "(v_a * 2.5f)"),
    ("x ** 2", "double", "(v_x * v_x)"),
    ("x ** 3", "double", "(v_x * (v_x * v_x))"),
    ("x ** 4", "double", "((v_x * v_x) * (v_x * v_x))"),
    ("x ** -2", "double", "(1.0 / (v_x * v_x))"),
    ("x ** 0.5", "float", "sqrt(v_x)"),
    ("x ** y", "double", "pow(v_x, v_y)"),
    ("where(a < b, a, b)", "double", "((v_a < v_b) ? v_a : v_b)"),
    ("where((a > 0) & ~(b >= 1) | (c == d), sqrt(a), abs(b))", "double",
     "((((v_a > 0.0) && (!(v_b >= 1.0))) || (v_c == v_d)) ? sqrt(v_a) : fabs(v_b))"),
    ("exp(-z) + 1e-3", "float", "(exp((-v_z)) + 0.001f)"),
])
def test_cuda_translation_text(expr, real, c):
    assert expressions.to_cuda(expr, real) == c


@pytest.mark.parametrize("expr", ["a[0]", "foo(a)", "a < b < c", "a.real", "lambda: 1", "a % 2",
                                  "sqrt(a, b)", "where(a, b)", "'text'", "sqrt + 1", "True * a"])
def test_unsupported_syntax_is_refused(expr):
    with pytest.raises(expressions.ExpressionError):
        expressions.to_cuda(expr)


def test_fused_sum_is_the_same_sum_bit_for_bit():
    parts = tuple(terms.TERMS[n].parts[0] for n in ("double_well", "actin_ratcheting",
                                                    "adhesion", "excluded_volume"))
    fused = expressions.fused_sum(parts)
    assert fused == terms.rho_expression(["double_well", "actin_ratcheting", "adhesion",
                                          "excluded_volume"])
    assert fused.count(") - (") == 3 and ") + (" not in fused
    rng = np.random.default_rng(3)
    v = {n: rng.standard_normal(5000) for n in expressions.variables(fused)}
    v["delta"], v["alpha"] = 0.47, 4.0
    plain = numexpr.evaluate(" + ".join(f"({t})" for t in parts), local_dict=v)
    assert np.array_equal(numexpr.evaluate(fused, local_dict=v), plain)


def _all_expressions():
    """Every expression the step evaluates: the model's terms, fused and one by one, the actin
    components, and the integrators' updates."""
    pr = build(load_scene("sphere", SPHERE))
    m = pr.model
    g = pr.grid
    exprs = [t.parts[0] for t in terms.TERMS.values() if t.parts and t.equation == "rho"]
    exprs += list(m.expressions().values())
    exprs += [terms.DOUBLE_WELL_WEIGHT, PaperScheme.UPDATE, ETDRK2.STAGE, ETDRK2.CORRECT]
    return exprs


COMPLEX_NAMES = {"u", "nu", "ai", "n0i", "n1i"}


@pytest.mark.parametrize("expr", _all_expressions())
def test_generated_cuda_agrees_with_numexpr(expr):
    """Evaluate the generated C (parsed by the fake) and numexpr on the same random inputs."""
    rng = np.random.default_rng(abs(hash(expr)) % 2 ** 32)
    names = expressions.variables(expr)
    v = {}
    for n in names:
        if n in COMPLEX_NAMES:
            v[n] = rng.standard_normal(4096) + 1j * rng.standard_normal(4096)
        elif n in ("delta", "alpha", "dt"):
            v[n] = float(rng.uniform(0.1, 2.0))
        else:
            v[n] = rng.uniform(-1.5, 1.5, 4096)
    want = numexpr.evaluate(expr, local_dict=v)
    env = {f"v_{n}": (np.float64(x) if isinstance(x, float) else x) for n, x in v.items()}
    got = fakecupy.c_to_numpy(expressions.to_cuda(expr, "double"), env)
    assert got.dtype == want.dtype
    assert np.max(np.abs(got - want)) <= 1e-14 * max(1.0, np.max(np.abs(want)))


def test_kernel_source_types_follow_the_arrays():
    ins, out, op = kernel_source("E * (u + dt * nu)", ["E", "u", "dt", "nu"],
                                 ("float32", "complex64", "scalar", "complex64"))
    assert ins == "float32 v_E, complex64 v_u, float32 v_dt, complex64 v_nu"
    assert out == "complex64 r_out" and op == "r_out = (v_E * (v_u + (v_dt * v_nu)));"
    ins, out, op = kernel_source("1 - x", ["x"], ("float64",))
    assert (ins, out, op) == ("float64 v_x", "float64 r_out", "r_out = (1.0 - v_x);")
    ins, out, op = kernel_source("a * s", ["a", "s"], ("float32", "scalar"), "float64")
    assert ins == "float32 v_a, float64 v_s" and out == "float64 r_out"


# ---------------------------------------------------------------------------- FFTW engine
@pytest.mark.parametrize("dtype, tol", [("float64", 1e-13), ("float32", 1e-5)])
def test_zero_copy_transforms_keep_inputs_unless_told(dtype, tol):
    g = Grid((16, 12, 10), 0.5, dtype=dtype)
    rng = np.random.default_rng(0)
    u = g.empty()
    u[...] = rng.standard_normal(u.shape)
    keep = u.copy()
    ref = np.fft.rfftn(keep) / keep.size
    u_hat = g.forward(u)
    assert np.array_equal(u, keep)
    assert np.max(np.abs(u_hat - ref)) < tol
    hat_keep = u_hat.copy()
    back = g.backward(u_hat)
    assert np.array_equal(u_hat, hat_keep)
    assert np.max(np.abs(back - keep)) < 10 * tol
    # misaligned and non-contiguous arrays take the copying path and give the same numbers
    odd = np.empty(u.size + 1, dtype=u.dtype)[1:].reshape(u.shape)
    odd[...] = keep
    assert np.array_equal(g.forward(odd), u_hat)
    assert np.array_equal(g.backward(hat_keep[:, :, :].copy(order="F")), back)
    # overwrite_input: same numbers, the scratch input may be gone
    assert np.array_equal(g.forward(u, overwrite_input=True), u_hat)
    assert np.array_equal(g.backward(hat_keep.copy(), overwrite_input=True), back)


def test_threads_give_the_same_transform():
    a, b = Grid(24, 0.5, threads=1), Grid(24, 0.5, threads=2)
    u = np.random.default_rng(1).standard_normal(a.real.shape)
    assert np.max(np.abs(a.forward(u) - b.forward(u))) < 1e-15
    assert "2 thread(s)" in b.describe()
    Grid(8, 0.5, threads=1)   # leave numexpr on one thread for the other tests


# ---------------------------------------------------------------------------- the CuPy path
def test_cupy_is_refused_in_one_line_without_cupy(monkeypatch):
    monkeypatch.setitem(sys.modules, "cupy", None)
    with pytest.raises(BackendError) as err:
        get_backend("cupy")
    assert "CuPy" in str(err.value) and "\n" not in str(err.value)


def test_cupy_is_refused_on_more_than_one_rank(monkeypatch):
    fakecupy.install(monkeypatch)

    class TwoRanks:
        def Get_size(self):  # noqa: N802 (the mpi4py spelling)
            return 2

    with pytest.raises(ValueError, match="one rank"):
        Grid(8, 0.5, backend="cupy", comm=TwoRanks())


def _run(scene_overrides, scheme, steps, dt=0.02):
    scene = load_scene("sphere", SPHERE + scene_overrides + [f"time.scheme={scheme}"])
    pr = build(scene)
    integ = make_integrator(scheme, pr.grid, pr.model.linear_coefficients(), dt, tol=1.0)
    pr.model.split_drift(getattr(integ, "implicit", False))       # sbdf2: the drift implicit
    obs = Observables(pr, {0: 1.0})
    rows, state = [], pr.state
    for k in range(steps):
        state = integ.step(state, k * dt, pr.model.nonlinear, dt).state
    pr.state = state
    rows.append(obs.compute(state, steps * dt))
    return pr, rows


@pytest.mark.parametrize("scheme, dtype, tol", [("paper", "float64", 1e-12),
                                                ("etdrk2", "float64", 1e-12),
                                                ("paper", "float32", 1e-4),
                                                ("sbdf2", "float64", 1e-12)])
def test_a_run_through_the_cupy_path_matches_numpy(monkeypatch, scheme, dtype, tol):
    fake = fakecupy.install(monkeypatch)
    ref, ref_rows = _run([f"numerics.dtype={dtype}"], scheme, 6)
    pr, rows = _run([f"numerics.dtype={dtype}", "numerics.backend=cupy"], scheme, 6)
    assert pr.grid.xp is fake and pr.grid.backend.name == "cupy"
    assert all(isinstance(s, fakecupy.DeviceArray) for s in pr.state)
    assert len(pr.grid.backend._kernels) >= 5          # the terms ran as generated kernels
    for key in ("overlap", "P", "volume", "rho_max"):
        assert abs(rows[-1][key] - ref_rows[-1][key]) <= tol * abs(ref_rows[-1][key])
    for a, b in zip(pr.state, ref.state):
        host = pr.grid.backend.to_host(a)
        assert np.max(np.abs(host - b)) <= tol * np.max(np.abs(b))
    assert ref_rows[-1]["P"] > 0 and abs(ref_rows[-1]["overlap"]) > 0   # the bead and actin act


@pytest.mark.parametrize("scheme", ["paper", "sbdf2"])
def test_fields_stay_on_the_device_while_stepping(monkeypatch, scheme):
    fakecupy.install(monkeypatch)
    scene = load_scene("sphere", SPHERE + ["numerics.backend=cupy"])
    pr = build(scene)
    integ = make_integrator(scheme, pr.grid, pr.model.linear_coefficients(), 0.02, tol=1.0)
    pr.model.split_drift(getattr(integ, "implicit", False))   # sbdf2: GMRES on the device
    state = integ.step(pr.state, 0.0, pr.model.nonlinear, 0.02).state
    before = dict(fakecupy.TRANSFERS)
    for k in range(3):
        state = integ.step(state, (k + 1) * 0.02, pr.model.nonlinear, 0.02).state
    assert fakecupy.TRANSFERS == before
    assert getattr(integ, "products", 1) > 0


def test_hybrid_switches_on_the_device(monkeypatch):
    # the switch (the drift split, sbdf2's step before made again) and the steps after it move
    # no array off the device
    from phagompi.core.hybrid import Hybrid
    fakecupy.install(monkeypatch)
    pr = build(load_scene("sphere", SPHERE + ["numerics.backend=cupy"]))
    g, lin, m = pr.grid, pr.model.linear_coefficients(), pr.model
    h = Hybrid(make_integrator("adaptive", g, lin, 0.02, tol=1.0),
               make_integrator("sbdf2", g, lin, 0.02, tol=1.0), m.split_drift)
    state = h.step(pr.state, 0.0, m.nonlinear, 0.02).state
    assert h.phase == "explicit"
    before = dict(fakecupy.TRANSFERS)
    h.rejections = 0                     # switch after the next accepted step
    state = h.step(state, 0.02, m.nonlinear, 0.02).state
    h.rejections = 3
    for k in range(2):
        state = h.step(state, (k + 2) * 0.02, m.nonlinear, 0.02).state
    assert h.phase == "implicit" and h.second.accepted == 2 and h.products > 0
    assert fakecupy.TRANSFERS == before


def test_a_gpu_checkpoint_restarts_on_the_cpu_and_back(monkeypatch, tmp_path):
    from phagompi.io.checkpoint import load_arrays, write_checkpoint
    from phagompi.simulation.loop import Simulation

    fakecupy.install(monkeypatch)
    runs = {}
    for backend in ("cupy", "numpy"):
        scene = load_scene("sphere", SPHERE + [f"numerics.backend={backend}"])
        pr = build(scene)
        integ = make_integrator("paper", pr.grid, pr.model.linear_coefficients(), 0.02)
        for k in range(3):
            pr.state = integ.step(pr.state, k * 0.02, pr.model.nonlinear).state
        runs[backend] = (pr, integ)
    gpu, integ = runs["cupy"]
    sim = Simulation(gpu, integ, 0.06, t0=0.06, step0=3)
    path = write_checkpoint(tmp_path / "ck", sim)
    cpu = runs["numpy"][0]
    names, bodies = cpu.model.names, [b.name for b in cpu.model.bodies]
    state, static = load_arrays(path, cpu.grid, names, bodies)
    for a, b in zip(state, cpu.state):
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b))
    back, _ = load_arrays(path, gpu.grid, names, bodies)
    assert isinstance(back[0], fakecupy.DeviceArray)
    assert all(np.array_equal(gpu.grid.backend.to_host(a), gpu.grid.backend.to_host(b))
               for a, b in zip(back, gpu.state))
    assert math.isfinite(float(np.max(np.abs(static["particle 0"][0]))))


def test_the_gpu_check_script_runs_on_the_fake(monkeypatch, capsys):
    """benchmarks/gpu_check.sh's driver end to end (tiny sizes): its checks pass and it prints
    the table."""
    from phagompi.commands import gpucheck

    fakecupy.install(monkeypatch)
    status = gpucheck.main(["--check-n", "16", "--check-steps", "2", "--sizes", "16",
                            "--steps", "2"])
    out = capsys.readouterr().out
    assert status == 0, out
    assert out.count(": ok (") == 2 and "correctness: ok" in out
    assert "   16  float64" in out and "   16  float32" in out and "7b+5f" in out


def test_the_gpu_check_refuses_cleanly_without_cupy(monkeypatch, capsys):
    from phagompi.commands import gpucheck

    monkeypatch.setitem(sys.modules, "cupy", None)
    assert gpucheck.main([]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("gpu_check:") and "CuPy" in err and "\n" not in err


def test_the_gpu_check_runs_without_mpi4py(tmp_path):
    """The GPU path needs numpy and cupy alone (docs/core.md): the check's driver end to end on
    the fake, in a process where mpi4py cannot be imported."""
    import os
    import subprocess
    from pathlib import Path

    here = Path(__file__).resolve().parent
    code = ("import sys; sys.modules['mpi4py'] = None; import pytest, fakecupy; "
            "fakecupy.install(pytest.MonkeyPatch()); from phagompi.commands import gpucheck; "
            "status = gpucheck.main(['--check-n', '16', '--check-steps', '2', '--sizes', '16', "
            "'--steps', '2', '--dtypes', 'float64']); "
            "assert sys.modules['mpi4py'] is None; sys.exit(status)")
    env = dict(os.environ, PHAGOMPI_CACHE=str(tmp_path),
               PYTHONPATH=os.pathsep.join([str(here), str(here.parent / "src")]))
    for key in [k for k in env if k.startswith(("PMI_", "PMIX_", "OMPI_", "MPI_", "HYDRA_"))]:
        del env[key]                   # a child of an MPI rank is no rank
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "correctness: ok" in done.stdout
