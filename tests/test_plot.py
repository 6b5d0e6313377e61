"""``phagompi plot``: every kind draws what it should, offscreen, from synthetic run directories
(the layout of run.py / snapshots.py) and one tiny real run."""

import csv
import math
import os
import subprocess
import sys

import h5py
import numpy
import pytest
from mpi4py import MPI

from phagompi.analysis import plotting, render3d
from phagompi.setup.scene import load_scene, to_toml

N, DX = 32, 0.8
L = N * DX


@pytest.fixture(autouse=True)
def no_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setenv("MPLBACKEND", "Agg")


def tanh_ball(centre, radius, n=N, dx=DX, width=1.0):
    """0.5 (1 - tanh((r - R)/w)) on the periodic [x, y, z] grid, minimum-image distance."""
    x = numpy.arange(n) * dx
    d = [((x - c + L / 2) % L - L / 2) for c in centre]
    r = numpy.sqrt(d[0][:, None, None] ** 2 + d[1][None, :, None] ** 2 + d[2][None, None, :] ** 2)
    return 0.5 * (1 - numpy.tanh((r - radius) / width))


def synthetic_run(path, alpha=4.0, cell=(12.8, 12.8, 10.0), radius=7.0, bead=2.5, times=(10.0,),
                  particles=1, rows=None):
    """A run directory as run.py writes it: scene.toml, observables.csv, snapshots/."""
    path.mkdir(parents=True)
    top = [cell[0], cell[1], (cell[2] + radius + bead) % L]
    sets = [f"model.alpha={alpha}", f"grid.n={N}", f"cell.radius={radius}",
            f"cell.center=[{cell[0]}, {cell[1]}, {cell[2]}]", f"particles.0.radius={bead}",
            f"particles.0.center=[{top[0]}, {top[1]}, {top[2]}]"]
    if particles == 2:
        sets += ["particles.1.radius=2.0", "particles.1.theta=90"]
    (path / "scene.toml").write_text(to_toml(load_scene("demo", sets)))
    t = numpy.arange(0.0, 20.01, 0.5)
    a = 1 - 0.8 * numpy.exp(-alpha * t / 20) if rows is None else rows(t)
    cols = {"t": t, "A": a, "P": alpha * t * numpy.exp(-t / 5), "volume": 0 * t + 1400.0,
            "rho_min": 0 * t, "rho_max": 0 * t + 1, "overlap": 10 * a}
    if particles == 2:
        cols.update({"A_1": a + 0.05, "P_1": 0 * t, "A_2": a - 0.05, "P_2": 0 * t})
    cols["step"] = numpy.arange(len(t)) * 50
    with open(path / "observables.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows(zip(*cols.values()))
    if times:
        snaps = path / "snapshots"
        snaps.mkdir()
        rho = tanh_ball(cell, radius)
        with h5py.File(snaps / "static.h5", "w") as f:
            f["Phi_particle_0"] = tanh_ball(top, bead).T        # stored [z, y, x]
        for k, tk in enumerate(times, start=1):
            with h5py.File(snaps / f"snap_{k:06d}.h5", "w") as f:
                f.attrs["t"] = tk
                f["rho"] = rho.T
                f["pabs"] = (rho * tanh_ball(top, bead + 3)).T
                for c in ("px", "py", "pz"):
                    f[c] = 0 * rho.T
    return path


def test_isosurface_of_a_tanh_sphere_has_its_radius_area_and_outward_normals():
    R, dx = 7.3, 0.8
    x = (numpy.arange(48) - 24 + 0.3) * dx
    r = numpy.sqrt(x[:, None, None] ** 2 + x[None, :, None] ** 2 + x[None, None, :] ** 2)
    f = 0.5 * (1 - numpy.tanh((r - R) / 1.0))
    tris = render3d.isosurface(f, 0.5, (dx,) * 3, (x[0],) * 3)
    radii = numpy.linalg.norm(tris.reshape(-1, 3), axis=1)
    assert abs(radii.mean() - R) < 0.1 * dx and radii.std() < 0.1 * dx
    normal = numpy.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    assert ((normal * tris.mean(axis=1)).sum(axis=1) > 0).all()
    assert 0.5 * numpy.linalg.norm(normal, axis=1).sum() == pytest.approx(4 * math.pi * R ** 2, rel=0.01)
    grad_normals = render3d.surface_normals(f, tris, (dx,) * 3, (x[0],) * 3)
    radial = tris.mean(axis=1) / numpy.linalg.norm(tris.mean(axis=1), axis=1, keepdims=True)
    assert (grad_normals * radial).sum(axis=1).min() > 0.99


def test_picture_is_centred_on_a_cell_across_the_periodic_boundary():
    cell, R = (1.0, 24.0, 12.8), 6.0
    fields = {"rho": tanh_ball(cell, R), "Phi_particle_0": tanh_ball((1.0, 24.0, 12.8 + R + 2), 2.0)}
    cropped, origin, spacing, stride = render3d.prepare(fields, [DX] * 3)
    assert stride == 1
    tris = render3d.surfaces(cropped, origin, spacing)["cell"][0].reshape(-1, 3)
    lo, hi = tris.min(axis=0), tris.max(axis=0)
    assert numpy.allclose(hi - lo, 2 * R, atol=DX)               # whole, not cut by the boundary
    assert numpy.allclose((lo + hi) / 2, cell, atol=DX / 2)      # at its own coordinates
    big = {"rho": numpy.zeros((200, 200, 200))}
    big["rho"][50:150, 50:150, 50:150] = 1
    assert render3d.prepare(big, [0.4] * 3, max_points=48 ** 3)[3] == 3


def test_snapshot_picture_shows_the_cell_and_the_particle(tmp_path):
    run = synthetic_run(tmp_path / "run", times=(5.0, 10.0))
    paths = plotting.make_plots([run], "snapshot", tmp_path / "out", formats=("png", "pdf"), index=1)
    assert [p.name for p in paths] == ["snapshot-t0005.0.png", "snapshot-t0005.0.pdf"]
    import matplotlib.image

    img = matplotlib.image.imread(paths[0])[..., :3]
    blue = (img[..., 2] > img[..., 0] + 0.15).mean()             # the cell
    orange = ((img[..., 0] > 0.6) & (img[..., 2] < 0.35)).mean()  # the bead
    assert blue > 0.05 and orange > 0.0005
    assert paths[0].stat().st_size > 20_000 and paths[1].stat().st_size > 20_000
    fig = plotting.plot_snapshot(run)
    assert "t = 10 s" in fig.axes[0].get_title()


def _contour_radius(ax, gid, centre):
    cs = next(c for c in ax.collections if c.get_gid() == gid)
    pts = numpy.concatenate([p.vertices for p in cs.get_paths()])
    return numpy.hypot(pts[:, 0] - centre[0], pts[:, 1] - centre[1])


def test_section_outlines_have_the_cell_and_particle_radii(tmp_path):
    cell, R, bead = (12.8, 12.8, 10.0), 7.0, 2.5
    run = synthetic_run(tmp_path / "run", cell=cell, radius=R, bead=bead)
    fig = plotting.plot_section(run)
    rho_ax, p_ax = fig.axes[0], fig.axes[2]                      # axes 1 and 3: colour bars
    r = _contour_radius(rho_ax, "cell", (cell[0], cell[2]))
    assert abs(r.mean() - R) < DX / 2 and r.std() < DX / 2
    rp = _contour_radius(p_ax, "particle_0", (cell[0], cell[2] + R + bead))
    assert abs(rp.mean() - bead) < DX / 2
    assert rho_ax.get_xlabel() == "x (µm)" and rho_ax.get_ylabel() == "z (µm)"
    assert "t = 10 s" in rho_ax.get_title()


def test_oblique_section_contains_both_centres(tmp_path):
    run = synthetic_run(tmp_path / "run", cell=(12.8, 12.8, 12.8), radius=6.0)
    fields = {"rho": tanh_ball((12.8, 12.8, 12.8), 6.0)}
    scene = plotting.load_scene(run)
    scene["particles"][0]["center"] = [12.8 + 6.0, 12.8 + 6.0, 12.8]     # at 45 degrees
    (run / "scene.toml").write_text(to_toml(scene))
    point, h, v, name, mid = plotting.section_plane(run, fields, [DX] * 3)
    assert numpy.allclose(h, [2 ** -0.5, 2 ** -0.5, 0]) and name.startswith("s along")
    s, w, cut = plotting.sample_section(fields, [DX] * 3, point, h, v, mid)
    j = numpy.argmin(abs(w - (12.8 - point[2])))
    inside = s[cut["rho"][j] > 0.5]                               # the cell's chord on this line
    assert inside.max() - inside.min() == pytest.approx(12.0, abs=2 * DX)


def test_A_plot_names_alpha_and_draws_a_t2_guide(tmp_path):
    runs = [synthetic_run(tmp_path / f"a{a}", alpha=a, times=()) for a in (4, 1)]
    fig = plotting.plot_A(runs)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == [r"$\alpha$ = 4", r"$\alpha$ = 1", r"$\propto t^2$"]   # beta = 3 alpha dropped
    t, g = ax.get_lines()[-1].get_data()
    assert numpy.allclose(g / t ** 2, g[0] / t[0] ** 2)
    assert ax.get_xlabel() == "t (s)"
    assert plotting.run_labels(runs, "beta") == [r"$\beta$ = 12", r"$\beta$ = 3"]
    log = plotting.plot_A(runs, loglog=True).axes[0]
    assert log.get_xscale() == "log" and log.get_lines()[0].get_xdata()[0] > 0


def test_P_plot_marks_the_maximum(tmp_path):
    run = synthetic_run(tmp_path / "run", times=())
    ax = plotting.plot_P([run]).axes[0]
    marker = next(line for line in ax.get_lines() if line.get_marker() == "o")
    assert marker.get_xdata()[0] == pytest.approx(5.0)          # P = 4 t exp(-t/5)


def test_deltaA_interpolates_the_reference_and_splits_particles(tmp_path):
    ref = synthetic_run(tmp_path / "ref", times=(), rows=lambda t: 0.04 * t)
    run = synthetic_run(tmp_path / "run", times=(), rows=lambda t: 0.04 * t + 0.1)
    two = synthetic_run(tmp_path / "two", times=(), rows=lambda t: 0.04 * t, particles=2)
    with open(ref / "observables.csv") as f:              # the reference on a coarser time grid
        lines = f.readlines()
    (ref / "observables.csv").write_text("".join(lines[:1] + lines[1::3]))
    (t, da), = plotting.delta_a(run, ref).values()
    assert numpy.allclose(da, 0.1) and t[-1] <= 19.5
    parts = plotting.delta_a(two, ref)
    assert list(parts) == [", particle 1", ", particle 2"]
    assert numpy.allclose(parts[", particle 1"][1], 0.05) and numpy.allclose(parts[", particle 2"][1], -0.05)
    ax = plotting.plot_deltaA([run, two], ref).axes[0]
    assert len([ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]) == 3


def write_summary(path):
    """A 3 (alpha) x 2 (r_p) sweep, keys in the order r_p, alpha: one failed, one fallback to
    A_final, one not-ok flag."""
    path.mkdir()
    header = ["case", "particles.0.radius", "model.alpha", "status", "t_end", "A_final", "A_inf",
              "A_inf_err", "A_inf_flag", "t_half", "P_max", "t_P_max", "wall_s", "dir", "message"]
    rows = []
    for r in (3.0, 5.0):
        for a in (1.0, 2.0, 4.0):
            v = round(0.1 * a + 0.01 * r, 3)
            status, a_inf, flag, msg = "done", v, "ok", ""
            if (r, a) == (5.0, 4.0):
                status, a_inf, flag, msg = "failed", "", "", "unstable"
            if (r, a) == (3.0, 2.0):
                a_inf, flag = "", "too_short"
            if (r, a) == (5.0, 1.0):
                flag = "not_converged"
            rows.append([f"r{r}-a{a}", r, a, status, 50, v, a_inf, 0.01, flag, 3, 0.1, 4, 1.0,
                         f"r{r}-a{a}", msg])
    with open(path / "summary.csv", "w", newline="") as f:
        csv.writer(f).writerows([header] + rows)
    return path


def test_uptake_heatmap_puts_each_case_in_its_cell(tmp_path):
    sweep = write_summary(tmp_path / "sweep")
    xkey, xs, ykey, ys, value, flag, status = plotting.uptake_table(sweep)
    assert (xkey, ykey, xs, ys) == ("model.alpha", "particles.0.radius", [1, 2, 4], [3, 5])
    fig = plotting.plot_uptake(sweep)
    ax = fig.axes[0]
    mesh = next(c for c in ax.collections if c.get_gid() == "uptake")
    shown = numpy.ma.masked_invalid(mesh.get_array()).reshape(2, 3)
    expect = [[0.13, 0.23, 0.43], [0.15, 0.25, math.nan]]        # (3, 2): A_final fallback
    assert numpy.ma.getmaskarray(shown).tolist() == [[False] * 3, [False, False, True]]
    assert numpy.allclose(shown.filled(math.nan), expect, equal_nan=True)
    hatched = [p.get_xy() for p in ax.patches if p.get_hatch()]
    assert sorted(tuple(map(float, xy)) for xy in hatched) == [(-0.5, 0.5), (0.5, -0.5)]
    assert "failed" in [t.get_text() for t in ax.texts]
    assert ax.get_xlabel().startswith(r"$\alpha$")
    out = plotting.make_plots([sweep], "all", tmp_path / "plots")
    assert [p.name for p in out] == ["uptake.png"] and out[0].stat().st_size > 20_000


def test_a_partly_filled_table_shows_the_sweeps_missing_cells(tmp_path, capsys):
    """A committed table (a CSV file, finished rows only) framed by the sweep's levels: a level
    with no row at all gets its column and row, empty and masked; the rows keep their cells."""
    from phagompi.commands import cli

    sweep = write_summary(tmp_path / "sweep")
    table = tmp_path / "table.csv"
    table.write_text((sweep / "summary.csv").read_text())
    levels = {"model.alpha": [1.0, 2.0, 4.0, 8.0], "particles.0.radius": [3.0, 5.0, 11.0]}
    xkey, xs, ykey, ys, value, flag, status = plotting.uptake_table(table, levels)
    assert (xs, ys) == ([1, 2, 4, 8], [3, 5, 11])
    assert status[:, 3].tolist() == ["missing"] * 3 and status[2].tolist() == ["missing"] * 4
    assert numpy.isnan(value[2]).all() and value[0, 0] == pytest.approx(0.13)
    fig = plotting.plot_uptake(table, levels=levels)
    shown = next(c for c in fig.axes[0].collections if c.get_gid() == "uptake").get_array()
    assert int((~numpy.ma.getmaskarray(shown)).sum()) == 5          # 6 rows, one failed
    assert "missing" not in [t.get_text() for t in fig.axes[0].texts]
    with pytest.raises(ValueError, match="the sweep varies model.beta"):
        plotting.uptake_table(table, {"model.beta": [1.0]})
    with pytest.raises(ValueError, match="--kind uptake only"):
        plotting.make_plots([table], "A", tmp_path / "o")
    assert cli.main(["plot", str(table), "--kind", "uptake", "--out", str(tmp_path / "p")]) == 0
    assert (tmp_path / "p" / "uptake.png").stat().st_size > 20_000
    notes = tmp_path / "notes.txt"
    notes.write_text("x")
    assert cli.main(["plot", str(notes), "--kind", "uptake"]) == 2
    assert "neither a directory nor a sweep table" in capsys.readouterr().err


def test_bad_input_is_one_line_value_error(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="no observables.csv"):
        plotting.make_plots([empty], "A", tmp_path / "o")
    with pytest.raises(ValueError, match="nothing to plot"):
        plotting.make_plots([empty], "all", tmp_path / "o")
    run = synthetic_run(tmp_path / "run", times=())
    with pytest.raises(ValueError, match="no snapshots"):
        plotting.make_plots([run], "snapshot", tmp_path / "o")
    with pytest.raises(ValueError, match="unknown"):
        plotting.make_plots([run], "movie", tmp_path / "o")
    with pytest.raises(ValueError, match="--reference"):
        plotting.make_plots([run], "deltaA", tmp_path / "o")
    with pytest.raises(ValueError, match="no summary.csv"):
        plotting.make_plots([run], "uptake", tmp_path / "o")


def cli(*args):
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    return subprocess.run([sys.executable, "-m", "phagompi.commands.cli", "plot", *args], capture_output=True,
                          text=True, env=dict(env, MPLBACKEND="Agg", OMP_NUM_THREADS="1"), timeout=300)


def test_cli_plots_everything_without_a_display(tmp_path):
    run = synthetic_run(tmp_path / "run", times=(4.0,))
    res = cli(str(run))
    assert res.returncode == 0, res.stderr
    names = sorted(p.name for p in (run / "plots").iterdir())
    assert names == ["A.png", "P.png", "section-t0004.0.png", "snapshot-t0004.0.png"]
    assert res.stdout.count("wrote ") == 4
    assert all((run / "plots" / n).stat().st_size > 10_000 for n in names)
    bad = cli(str(tmp_path / "nowhere"), "--kind", "A")
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "nowhere" in bad.stderr


def test_a_real_tiny_run_plots(tmp_path):
    from phagompi.runs.run import run_scene

    # r_p 2.5: an r_p 2 bead's smooth static field peaks at 0.52 at dx 0.8 (its pixel field,
    # 24 % too large there, at 0.60), too little of it above 1/2 for a surface of 50 triangles
    sets = ["grid.n=32", "cell.radius=8", "cell.center=[12.8,12.8,10]", "particles.0.radius=2.5",
            "time.t_end=1", "output.snapshot_every=1", "output.checkpoint_every=0",
            "output.checkpoint_wall=0"]
    assert run_scene("demo", sets, tmp_path / "run", comm=MPI.COMM_SELF) == 0
    paths = plotting.make_plots([tmp_path / "run"], "all", tmp_path / "plots")
    assert {p.name for p in paths} == {"A.png", "P.png", "snapshot-t0001.0.png", "section-t0001.0.png"}
    t, fields, dx = plotting.load_snapshot(tmp_path / "run")
    cropped, origin, spacing, _ = render3d.prepare(fields, dx)
    tris = render3d.surfaces(cropped, origin, spacing)
    cell = tris["cell"][0].reshape(-1, 3)
    width = cell.max(axis=0) - cell.min(axis=0)
    assert t == 1.0 and numpy.allclose(width[:2], 16.0, atol=2 * DX)   # still about r_c = 8 wide
    assert len(tris["particle_0"][0]) > 50


@pytest.mark.mpi(min_size=2)
def test_under_mpirun_only_rank_0_plots(tmp_path_factory):
    from phagompi.commands.cli import main

    comm = MPI.COMM_WORLD
    base = comm.bcast(str(tmp_path_factory.mktemp("plot-mpi")) if comm.rank == 0 else None)
    if comm.rank == 0:
        synthetic_run(__import__("pathlib").Path(base) / "run", times=())
    comm.Barrier()
    assert main(["plot", f"{base}/run", "--kind", "P", "--out", f"{base}/plots"]) == 0
    comm.Barrier()
    assert sorted(os.listdir(f"{base}/plots")) == ["P.png"]
