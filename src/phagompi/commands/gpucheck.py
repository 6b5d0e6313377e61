"""The single-GPU check behind ``benchmarks/gpu_check.sh``: correctness against numpy, then
timings against the FFT floor and peak device memory.

    python -m phagompi.commands.gpucheck [--check-n 64] [--sizes 128 256] [--steps 20]

1. Correctness: the sphere scene at ``check-n``^3 (box 102.4 um) runs ``--check-steps`` paper
   steps on numpy and on cupy from the same start; the relative differences of A(t) (the bead
   overlap, every step) and of the fields must stay <= 1e-10 in float64 and <= 1e-4 in float32.
2. Per size and precision: ms per paper step (device synchronised, median), the FFT floor (the
   step's own transforms, counted, run bare through cupy.fft on the same grid), their ratio, and
   the memory pool's high-water mark (every device allocation of the run, cuFFT work areas
   included, goes through it) after building the problem and stepping.

Needs numpy and cupy; mpi4py, mpi4py-fft, numexpr and h5py are optional (the numpy reference
then uses numpy.fft and plain numpy).  Exit status 0 when every check passes, 1 otherwise,
2 when no GPU can be used.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy

TOLERANCE = {"float64": 1e-10, "float32": 1e-4}


def gpu_available():
    """None when a GPU can be used, else the one-line reason."""
    from phagompi.core.backend import BackendError, get_backend

    try:
        get_backend("cupy")
    except BackendError as exc:
        return str(exc)
    return None


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m phagompi.commands.gpucheck", description=__doc__.split("\n")[0])
    p.add_argument("--check-n", type=int, default=64)
    p.add_argument("--check-steps", type=int, default=10)
    p.add_argument("--sizes", type=int, nargs="+", default=[128, 256])
    p.add_argument("--dtypes", nargs="+", default=["float64", "float32"])
    p.add_argument("--steps", type=int, default=20)
    args = p.parse_args(argv)
    why = gpu_available()
    if why is not None:
        print(f"gpu_check: {why}", file=sys.stderr)
        return 2
    import cupy

    from phagompi.runs.gpu import compare_backends, time_gpu_step

    dev = cupy.cuda.runtime.getDeviceProperties(0) if hasattr(cupy.cuda.runtime, "getDeviceProperties") else {}
    name = dev.get("name", b"?")
    print(f"device: {name.decode() if isinstance(name, bytes) else name}, cupy {cupy.__version__}, "
          f"numpy {numpy.__version__}", flush=True)
    ok = True
    for dtype in args.dtypes:
        t0 = time.perf_counter()
        r = compare_backends(args.check_n, dtype, steps=args.check_steps)
        good = r["A_rel"] <= TOLERANCE[dtype] and r["field_rel"] <= TOLERANCE[dtype]
        ok &= good
        print(f"check {r['n']}^3 {dtype}: {r['steps']} steps, A(t) rel diff {r['A_rel']:.2e}, "
              f"fields rel diff {r['field_rel']:.2e} (limit {TOLERANCE[dtype]:g}), "
              f"{r['kernels']} generated kernels: {'ok' if good else 'FAILED'} "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
    print(f"{'n':>5} {'dtype':>8} {'ms/step':>9} {'FFT floor':>9} {'ratio':>6} {'peak GB':>8} "
          f"{'transforms':>10}")
    for n in args.sizes:
        for dtype in args.dtypes:
            r = time_gpu_step(n, dtype, steps=args.steps)
            print(f"{n:>5} {dtype:>8} {r['step_ms']:9.2f} {r['floor_ms']:9.2f} {r['ratio']:6.2f} "
                  f"{r['peak_gb']:8.2f} {r['backward']:>4}b+{r['forward']}f", flush=True)
    print("correctness: " + ("ok" if ok else "FAILED"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
