"""The work-precision study in its quick form: it runs every scheme, and the errors behave."""

import json
import math

from phagompi.commands import workprecision as wp


def test_quick_study_errors_shrink_with_dt_and_outputs_are_written(tmp_path):
    res = wp.study(quick=True, log=lambda *a: None)
    cases = res["grids"]["0.8"]["cases"]
    by = {(c["scheme"], c["dt"] if c["scheme"] != "adaptive" else c["tol"]): c for c in cases}
    for scheme in ("paper", "etdrk2"):
        coarse, fine = by[(scheme, 0.04)], by[(scheme, 0.02)]
        assert fine["err_A"] < coarse["err_A"] / 1.8          # at least first order
        assert fine["steps"] == 2 * coarse["steps"]
    assert by[("etdrk2", 0.02)]["rhs"] == 2 * by[("etdrk2", 0.02)]["steps"]
    assert math.isfinite(by[("adaptive", 1e-3)]["err_A"])
    wp.write_json(res, tmp_path / "wp.json")
    wp.plot(res, tmp_path / "wp.png")
    assert json.loads((tmp_path / "wp.json").read_text())["grids"]["0.8"]["n"] == 40
    assert (tmp_path / "wp.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
