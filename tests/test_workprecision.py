"""The work-precision study in its quick form (the demo's first 1.6 s): every scheme runs, the
observed orders are the schemes' orders, and the outputs are written."""

import json
import math

from mpi4py import MPI

from phagompi.runs import workprecision as wp


def test_quick_study_orders_tolerance_and_outputs(tmp_path):
    res = wp.study(quick=True, log=lambda *a: None, partial=tmp_path / "partial.json")
    g = res["scenes"]["demo dx 0.8"]
    by = {(wp._label(c), wp._value(c)): c for c in g["cases"]}
    # every dt divides the output interval, so every run has the reference's output times
    assert all(math.isfinite(c["err_A"]) for c in g["cases"])
    # observed orders between dt 0.1 and 0.05: paper first order, etdrk2 second order
    assert 0.8 < by[("paper", 0.05)]["order_A"] < 1.5
    assert 1.7 < by[("etdrk2", 0.05)]["order_A"] < 3.0
    assert by[("etdrk2", 0.05)]["steps"] == 2 * by[("etdrk2", 0.1)]["steps"] == 32
    assert by[("etdrk2", 0.05)]["rhs"] == 2 * by[("etdrk2", 0.05)]["steps"]
    # the old explicit constraint at its stable dt: first order too, same size of error as paper
    assert 0.5 < by[("paper-expl", 0.04)]["err_A"] / (0.8 * by[("paper", 0.05)]["err_A"]) < 2.0
    # adaptive lands within 2x of its tolerance
    assert by[("adaptive", 1e-3)]["err_A"] <= 2e-3
    # sbdf2: one right-hand side a step, its solves counted, within its tolerance here; hybrid
    # is adaptive until its switch (none in 1.6 s): the same steps and errors, where sbdf2's
    # differ (so the comparison can see a difference)
    sb, hy, ad = by[("sbdf2", 1e-3)], by[("hybrid", 1e-3)], by[("adaptive", 1e-3)]
    assert sb["rhs"] == sb["steps"] and sb["products"] > sb["steps"] and sb["err_A"] <= 1e-3
    assert (hy["steps"], hy["rhs"], hy["err_A"], hy["err_P"], hy["products"]) == (
        ad["steps"], ad["rhs"], ad["err_A"], ad["err_P"], 0)
    assert (sb["steps"], sb["err_A"]) != (ad["steps"], ad["err_A"])
    # float32 is compared with float64 at the same scheme and dt
    assert 0 < by[("etdrk2-f32", 0.05)]["f32_minus_f64_A"] < 1e-2
    assert res["targets"]["3"][0]["cost_ratio"] > 0
    wp.write_json(res, tmp_path / "wp.json")
    wp.plot(res, tmp_path / "wp.png")
    assert json.loads((tmp_path / "wp.json").read_text())["scenes"]["demo dx 0.8"]["n"] == [40, 40, 40]
    assert json.loads((tmp_path / "partial.json").read_text())["quick"] is True
    assert (tmp_path / "wp.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "target 3" in wp.table(res)
    assert "krylov" in wp.table(res).splitlines()[0]


def test_a_scene_with_an_adaptive_reference(tmp_path):
    # the sphere section's kind of reference (``ref_tol``), on the demo's first 0.4 s: the case
    # at the reference's own scheme and tol is the same run (error exactly 0), another is not;
    # A_full given (the demo's, smooth fields), a normalisation common to every case
    cfg = dict(scene="demo", over=wp._demo_grid(40), t_end=0.4, output_every=0.2, ref_tol=1e-3,
               A_full=76.1872, cases=wp._cases(paper=[], etdrk2=[0.1], adaptive=[1e-3]))
    res = {"ranks": 1, "scenes": {"demo": wp.study_scene(cfg, lambda *a: None, MPI.COMM_WORLD)}}
    g = res["scenes"]["demo"]
    by = {(wp._label(c), wp._value(c)): c for c in g["cases"]}
    assert g["ref_tol"] == 1e-3 and g["ref_dt"] is None and g["richardson_err_A"] is None
    assert by[("adaptive", 1e-3)]["err_A"] == 0.0 and by[("adaptive", 1e-3)]["err_P"] == 0.0
    assert by[("etdrk2", 0.1)]["err_A"] > 0
    assert "(adaptive)" in wp.table(res)
