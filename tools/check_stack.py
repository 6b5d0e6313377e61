"""Is this venv's MPI stack consistent?  Run by tools/setup.sh last; by hand after a module change:
    .venv/bin/python tools/check_stack.py
First, without loading either library (two MPIs in one process may crash before a message):
mpi4py's extension and h5py's (through HDF5) must load the same libmpi, as ldd resolves them
now.  Then: h5py built with MPI, mpi4py-fft's FFTW backend importable.  Exit status 1 with one
line per error.  PyPI's mpi4py wheel holds one extension per MPI ABI (MPI.mpich..., MPI.openmpi...)
and loads the one of the libmpi it finds first, in the venv's lib/ first (where tools/setup.sh
puts the libmpi.so.12 stub that hands Debian's MPICH to the wheel): that one is checked, with
the venv's lib/ searched as mpi4py searches it, and the stub counted as the library it needs.
"""

import glob
import os
import subprocess
import sys
from importlib.util import find_spec


def libmpi(package, pattern):
    """{realpath: soname} of the libmpi* that ldd resolves for ``package``'s extensions (those in
    the venv's lib/ left out: the stub, whose own libmpi ldd lists too)."""
    found, venv_lib = {}, os.path.join(sys.prefix, "lib")
    env = dict(os.environ, LD_LIBRARY_PATH=os.pathsep.join(
        [venv_lib] + [d for d in os.environ.get("LD_LIBRARY_PATH", "").split(os.pathsep) if d]))
    for ext in glob.glob(os.path.join(find_spec(package).submodule_search_locations[0], pattern)):
        out = subprocess.run(["ldd", ext], capture_output=True, text=True, env=env).stdout
        for line in out.splitlines():
            parts = line.split()
            if len(parts) > 2 and parts[0].startswith("libmpi") and parts[1] == "=>":
                path = parts[0] if parts[2] == "not" else os.path.realpath(parts[2])
                if not path.startswith(venv_lib + os.sep):
                    found[path] = parts[0]
    return found


def mpi4py_extension():
    """The glob of the mpi4py extension that will load: the one of the MPI ABI mpi4py picks
    (it opens the libmpi it finds, nothing else) where it has one per ABI, else MPI.*.so."""
    where = find_spec("mpi4py").submodule_search_locations[0]
    if not glob.glob(os.path.join(where, "MPI.*.*.so")):
        return "MPI.*.so"
    from mpi4py import _mpiabi
    try:
        return "MPI.%s.*.so" % _mpiabi._get_mpiabi()
    except (OSError, RuntimeError):       # no libmpi found: ldd of every one names what is missing
        return "MPI.*.so"


def main():
    errors = []
    a, b = libmpi("mpi4py", mpi4py_extension()), libmpi("h5py", "*.so")
    unresolved = sorted(k for k in {**a, **b} if not k.startswith("/"))
    if unresolved:
        errors.append("not found at run time: %s (load the modules the venv was built with)"
                      % ", ".join(unresolved))
    elif a and b and set(a) != set(b):
        errors.append("mixed MPI stack: mpi4py links %s, h5py's HDF5 links %s; load one MPI and "
                      "the HDF5 built with it, then rerun make setup (it rebuilds the venv)"
                      % (", ".join(sorted(a)), ", ".join(sorted(b))))
    elif not (a and b):
        print("[setup] note: ldd shows no libmpi in %s (static link?): consistency not checked"
              % " and ".join(n for n, f in (("mpi4py", a), ("h5py", b)) if not f))
    if errors:
        for e in errors:
            print("[setup] ERROR:", e, file=sys.stderr)
        return 1

    import h5py
    import mpi4py
    from mpi4py import MPI
    from mpi4py_fft.fftw import FFTW_ESTIMATE  # noqa: F401 (FFTW backend compiled)
    if not h5py.get_config().mpi:
        print("[setup] ERROR: h5py was built without MPI (h5py.get_config().mpi is False)",
              file=sys.stderr)
        return 1
    print("[setup] ok: mpi4py %s (%s), h5py %s with MPI, HDF5 %s, libmpi %s"
          % (mpi4py.__version__, " ".join(MPI.Get_library_version().splitlines()[0].split()),
             h5py.__version__, h5py.version.hdf5_version, ", ".join(sorted(a)) or "static"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
