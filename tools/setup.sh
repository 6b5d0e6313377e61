#!/usr/bin/env bash
# Idempotent set-up of everything phagompi needs, from a bare Debian machine:
#   Debian packages (MPICH, parallel HDF5 for MPICH, FFTW), a project venv,
#   mpi4py built against MPICH, h5py built against parallel HDF5, mpi4py-fft
#   built against FFTW, and phagompi itself (editable, with test extras).
# Source builds go through pip's wheel cache, so a second run takes seconds.
set -euo pipefail

VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
APT_PKGS="mpich libmpich-dev libhdf5-mpich-dev libfftw3-dev pkg-config"

# Pinned versions: the source builds below are cached by pip under these names.
MPI4PY_VERSION=4.1.2
H5PY_VERSION=3.16.0
MPI4PY_FFT_VERSION=2.0.6

say() { printf '[setup] %s\n' "$*"; }

missing=""
for p in $APT_PKGS; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
    say "installing Debian packages:$missing"
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
else
    say "Debian packages present"
fi

if [ ! -x "$VENV/bin/python" ]; then
    say "creating venv $VENV"
    "$PYTHON" -m venv "$VENV"
fi
PY="$VENV/bin/python"
PIP="$PY -m pip --disable-pip-version-check -q"

# Build requirements first: the source builds below run without build isolation
# (with isolation pip compiles a second mpi4py inside the build env; seen to take 21 GB).
$PIP install --upgrade "pip>=24" setuptools wheel "cython>=3" pkgconfig "numpy>=1.26,<3"

have() { $PY - "$1" "$2" <<'EOF'
import sys
from importlib.metadata import version, PackageNotFoundError
try:
    sys.exit(0 if version(sys.argv[1]) == sys.argv[2] else 1)
except PackageNotFoundError:
    sys.exit(1)
EOF
}

if ! have mpi4py "$MPI4PY_VERSION"; then
    say "mpi4py $MPI4PY_VERSION against MPICH (first time: a few minutes)"
    MPICC=mpicc $PIP install --no-build-isolation --no-binary mpi4py "mpi4py==$MPI4PY_VERSION"
fi
if ! have h5py "$H5PY_VERSION"; then
    say "h5py $H5PY_VERSION against parallel HDF5 (first time: several minutes)"
    HDF5_MPI=ON CC=mpicc HDF5_PKGCONFIG_NAME=hdf5-mpich \
        $PIP install --no-build-isolation --no-binary h5py "h5py==$H5PY_VERSION"
fi
if ! have mpi4py-fft "$MPI4PY_FFT_VERSION"; then
    say "mpi4py-fft $MPI4PY_FFT_VERSION against FFTW"
    $PIP install --no-build-isolation --no-binary mpi4py-fft "mpi4py-fft==$MPI4PY_FFT_VERSION"
fi

say "phagompi (editable, with test extras)"
$PIP install --no-build-isolation -e ".[test]"

# Fail loudly on a wrong stack rather than at the first test.
$PY - <<'EOF'
import sys
import h5py, mpi4py
from mpi4py import MPI
from mpi4py_fft.fftw import FFTW_ESTIMATE  # noqa: F401 (FFTW backend compiled)
errors = []
if not h5py.get_config().mpi:
    errors.append("h5py was built without MPI (h5py.get_config().mpi is False)")
lib = MPI.Get_library_version()
if "MPICH" not in lib:
    errors.append("mpi4py does not link MPICH: " + lib.splitlines()[0])
if errors:
    for e in errors:
        print("[setup] ERROR:", e, file=sys.stderr)
    sys.exit(1)
print("[setup] ok: mpi4py %s (%s), h5py %s with MPI, HDF5 %s"
      % (mpi4py.__version__, lib.splitlines()[0].strip(), h5py.__version__, h5py.version.hdf5_version))
EOF
