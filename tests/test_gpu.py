"""The single-GPU path on a real GPU (skipped where CuPy or a CUDA device is missing).

The same comparisons as tests/test_backend.py makes on the fake CuPy, on the device itself;
benchmarks/gpu_check.sh adds the 64^3 check and the timings."""

import pytest

cupy = pytest.importorskip("cupy")
try:
    if cupy.cuda.runtime.getDeviceCount() < 1:
        pytest.skip("no CUDA device", allow_module_level=True)
except cupy.cuda.runtime.CUDARuntimeError:  # pragma: no cover
    pytest.skip("no usable CUDA device", allow_module_level=True)

from phagompi.runs.gpu import compare_backends  # noqa: E402


@pytest.mark.parametrize("dtype, tol", [("float64", 1e-10), ("float32", 1e-4)])
def test_gpu_run_matches_numpy(dtype, tol):
    res = compare_backends(32, dtype, steps=5)
    assert res["A_rel"] <= tol and res["field_rel"] <= tol
    assert res["kernels"] >= 5
