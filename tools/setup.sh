#!/usr/bin/env bash
# Idempotent set-up of everything phagompi needs: a project venv, mpi4py built against an MPI,
# h5py built against a parallel HDF5 built with that MPI, mpi4py-fft built against FFTW, and
# phagompi itself (editable, with test extras).  Two ways to get MPI, HDF5 and FFTW:
#
#   site stack (clusters; no root, no apt): MPICC set, or an `mpicc` on PATH that is not
#     Debian's /usr/bin/mpicc (what `module load openmpi hdf5 fftw` gives).  HDF5 from HDF5_DIR
#     (or HDF5_ROOT), else pkg-config (HDF5_PKGCONFIG_NAME, hdf5-<mpi>, hdf5), else h5pcc on
#     PATH; FFTW from FFTW_ROOT/FFTW_DIR, FFTW_INCLUDE_DIR/FFTW_LIBRARY_DIR, else pkg-config
#     fftw3, else the compiler's default paths.
#   Debian stack (default on Debian when no other mpicc is on PATH): Debian's MPICH, parallel
#     HDF5 for MPICH and FFTW (apt-get, with sudo when not root, only what is missing); it uses
#     /usr/bin/mpicc.mpich and hdf5-mpich explicitly, whatever /usr/bin/mpicc points to.
#     mpi4py is PyPI's wheel of the pinned version (on MPICH through a libmpi.so.12 stub in the
#     venv); h5py and mpi4py-fft are built side by side, h5py on every core, while phagompi's
#     other dependencies install (docs/setup.md: why not Debian's python3-mpi4py and h5py).
#
# It prints what it found before building (`tools/setup.sh --dry-run`: only that) and stops
# with one line naming what is missing.
# Source builds go through pip's wheel cache, so a second run takes seconds; the MPI-linked
# builds of a site stack are cached apart, per stack (pip's cache key knows no MPI).
set -euo pipefail

VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
DEBIAN_PKGS="mpich libmpich-dev libhdf5-mpich-dev libfftw3-dev pkg-config"
# Debian's own Python needs its venv module and headers apart
case $(readlink -f "$(command -v "$PYTHON" 2>/dev/null || echo "$PYTHON")") in
    /usr/bin/python3*) DEBIAN_PKGS="$DEBIAN_PKGS python3-venv python3-dev" ;;
esac

# Pinned versions: the source builds below are cached by pip under these names.
MPI4PY_VERSION=4.1.2
H5PY_VERSION=3.16.0
MPI4PY_FFT_VERSION=2.0.6

say() { printf '[setup] %s\n' "$*"; }
die() { printf '[setup] ERROR: %s\n' "$*" >&2; exit 1; }
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT

# ---- which stack ------------------------------------------------------------------------------
path_mpicc=$(command -v mpicc 2>/dev/null || true)
if [ -n "${MPICC:-}" ]; then
    stack=site; why="MPICC=$MPICC"
elif [ -n "$path_mpicc" ] && [ "$path_mpicc" != /usr/bin/mpicc ]; then
    stack=site; MPICC=$path_mpicc; why="mpicc on PATH"
elif command -v dpkg-query >/dev/null && command -v apt-get >/dev/null; then
    stack=debian; why="Debian, no site mpicc on PATH"
elif [ -n "$path_mpicc" ]; then
    stack=site; MPICC=$path_mpicc; why="mpicc on PATH"
else
    die "no MPI: no mpicc on PATH and no apt-get; load your site's modules (e.g. module load openmpi hdf5 fftw) or set MPICC=/path/to/mpicc (docs/setup.md, Clusters)"
fi

if [ "$stack" = debian ]; then
    missing=""
    for p in $DEBIAN_PKGS; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
    done
    if [ -n "$missing" ]; then
        SUDO=""
        if [ "$(id -u)" -ne 0 ]; then
            # sudo without a password, or one asked on a terminal
            { command -v sudo >/dev/null && { sudo -n true 2>/dev/null || [ -t 0 ]; }; } ||
                die "missing Debian packages:$missing; install them as root (apt-get install$missing), or load your site's MPI, HDF5 and FFTW modules so that mpicc is on PATH"
            SUDO="sudo"
        fi
        say "installing Debian packages:$missing"
        $SUDO apt-get update -qq
        DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
    else
        say "Debian packages present"
    fi
    MPICC=/usr/bin/mpicc.mpich
    MPIEXEC=${MPIEXEC:-/usr/bin/mpiexec.mpich}
fi

# ---- MPI: what mpicc compiles against (from mpi.h's macros; nothing is run) --------------------
[ -x "$(command -v "$MPICC" 2>/dev/null)" ] ||
    die "MPICC=$MPICC is not an executable; load your site's MPI module or point MPICC at its mpicc"
MPICC=$(command -v "$MPICC")
printf '#include <mpi.h>\n' > "$TMP/v.c"
"$MPICC" -E -dM "$TMP/v.c" > "$TMP/mpi.macros" 2>"$TMP/mpi.err" ||
    die "$MPICC cannot compile '#include <mpi.h>': $(head -1 "$TMP/mpi.err")"
macro() { awk -v m="$1" '$1 == "#define" && $2 == m {$1 = $2 = ""; gsub(/^ +|"/, ""); print; exit}' "$TMP/mpi.macros"; }
if [ -n "$(macro OMPI_MAJOR_VERSION)" ]; then
    mpi_name="Open MPI $(macro OMPI_MAJOR_VERSION).$(macro OMPI_MINOR_VERSION).$(macro OMPI_RELEASE_VERSION)"; flavour=openmpi
elif [ -n "$(macro I_MPI_VERSION)" ]; then
    mpi_name="Intel MPI $(macro I_MPI_VERSION)"; flavour=impi
elif [ -n "$(macro CRAY_MPICH_VERSION)" ]; then
    mpi_name="Cray MPICH $(macro CRAY_MPICH_VERSION)"; flavour=mpich
elif [ -n "$(macro MVAPICH2_VERSION)" ]; then
    mpi_name="MVAPICH2 $(macro MVAPICH2_VERSION)"; flavour=mpich
elif [ -n "$(macro MPICH_VERSION)" ]; then
    mpi_name="MPICH $(macro MPICH_VERSION)"; flavour=mpich
else
    mpi_name="MPI $(macro MPI_VERSION).$(macro MPI_SUBVERSION) (implementation not recognised)"; flavour=mpi
fi
if [ -z "${MPIEXEC:-}" ]; then
    # the launcher beside mpicc: mpicc.openmpi -> mpiexec.openmpi, else mpiexec or mpirun
    d=$(dirname "$MPICC"); b=$(basename "$MPICC")
    for l in ${b/mpicc/mpiexec} ${b/mpicc/mpirun} mpiexec mpirun; do
        [ "$l" != "$b" ] && [ -x "$d/$l" ] && { MPIEXEC=$d/$l; break; }
    done
fi
MPIEXEC=${MPIEXEC:-$(command -v mpiexec 2>/dev/null || true)}
# the libmpi a program built by mpicc loads (to catch an HDF5 built with another MPI)
libmpi_of() { ldd "$1" 2>/dev/null | awk '$1 ~ /^libmpi/ && $3 ~ /^\// {print $3}' | xargs -r readlink -f | sort -u | paste -sd ' '; }
printf '#include <mpi.h>\nint main(int c, char **v) { MPI_Init(&c, &v); return MPI_Finalize(); }\n' > "$TMP/m.c"
"$MPICC" "$TMP/m.c" -o "$TMP/m" 2>"$TMP/mpi.err" || die "$MPICC cannot link an MPI program: $(head -1 "$TMP/mpi.err")"
mpi_lib=$(libmpi_of "$TMP/m")
# The extensions are linked with Python's LIBDIR (-L/usr/lib/...) ahead of mpicc's own flags: a
# libmpi.so of another MPI there (Debian's alternatives, a system MPI) would be linked instead.
# The MPI's library directories go first (LDFLAGS); a test link the same way must agree.
pylibdir=$("$PYTHON" -c 'import sysconfig; print(sysconfig.get_config_var("LIBDIR") or "")' 2>/dev/null || true)
if [ "$stack" = site ]; then
    mpi_libdirs=$("$MPICC" -show 2>/dev/null | tr ' ' '\n' | sed -n 's/^-L//p' | paste -sd ' ' || true)
    [ -z "$mpi_libdirs" ] || { LDFLAGS="$(printf -- '-L%s ' $mpi_libdirs)${LDFLAGS:-}"; export LDFLAGS; }
fi
"$MPICC" ${LDFLAGS:-} "$TMP/m.c" ${pylibdir:+-L"$pylibdir"} -o "$TMP/m2" 2>/dev/null &&
    [ "$(libmpi_of "$TMP/m2")" != "$mpi_lib" ] &&
    die "linked like a Python extension, $MPICC loads $(libmpi_of "$TMP/m2") instead of $mpi_lib (a libmpi.so of another MPI in $pylibdir): set LDFLAGS=-L<the directory of this MPI's libmpi.so>"

# ---- parallel HDF5 ----------------------------------------------------------------------------
parallel_h5() {  # $1: include dir; prints the HDF5 version when its H5pubconf.h is parallel
    local conf="$1/H5pubconf.h"
    [ -f "$conf" ] || return 1
    grep -q '^#define H5_HAVE_PARALLEL 1' "$conf" || { echo serial; return 0; }
    awk '$2 == "H5_VERSION" {gsub(/"/, "", $3); print $3}' "$conf"
}
have_pc() { command -v pkg-config >/dev/null && pkg-config --exists "$1" 2>/dev/null; }
pc_incdirs() { pkg-config --cflags-only-I "$1" | tr ' ' '\n' | sed -n 's/^-I//p'; }
hdf5_how=""; hdf5_version=""; serial_seen=""
if [ "$stack" = debian ]; then
    HDF5_PKGCONFIG_NAME=hdf5-mpich
fi
try_hdf5_dir() {
    local v; v=$(parallel_h5 "$1/include") || return 1
    if [ "$v" = serial ]; then serial_seen="$1"; return 1; fi
    hdf5_version=$v; HDF5_DIR=$1; hdf5_how="HDF5_DIR=$1"; unset HDF5_PKGCONFIG_NAME
}
try_hdf5_pc() {
    have_pc "$1" || return 1
    local d v
    for d in $(pc_incdirs "$1"); do
        v=$(parallel_h5 "$d") || continue
        if [ "$v" = serial ]; then serial_seen="pkg-config $1"; return 1; fi
        hdf5_version=$v; HDF5_PKGCONFIG_NAME=$1; hdf5_how="pkg-config $1"; return 0
    done
    return 1
}
if [ -n "${HDF5_DIR:-${HDF5_ROOT:-}}" ]; then
    d=${HDF5_DIR:-$HDF5_ROOT}; unset HDF5_DIR
    if ! try_hdf5_dir "$d"; then
        [ -n "$serial_seen" ] && what="is a serial HDF5" || what="has no include/H5pubconf.h"
        die "HDF5_DIR=$d $what; point HDF5_DIR at the parallel HDF5 built with $mpi_name"
    fi
else
    for name in ${HDF5_PKGCONFIG_NAME:-} hdf5-$flavour hdf5-mpi hdf5; do
        try_hdf5_pc "$name" && break
    done
    if [ -z "$hdf5_how" ] && command -v h5pcc >/dev/null; then
        try_hdf5_dir "$(dirname "$(dirname "$(command -v h5pcc)")")" || true
    fi
    [ -n "$hdf5_how" ] ||
        die "no parallel HDF5${serial_seen:+ (only a serial one: $serial_seen)}: load your site's parallel HDF5 module built with $mpi_name (e.g. module load hdf5-mpi, cray-hdf5-parallel) or set HDF5_DIR=/its/prefix"
fi

if [ -n "${HDF5_DIR:-}" ]; then
    hdf5_libdirs="$HDF5_DIR/lib $HDF5_DIR/lib64"
else
    hdf5_libdirs="$(pkg-config --libs-only-L "$HDF5_PKGCONFIG_NAME" | sed 's/-L//g') $(pkg-config --variable=libdir "$HDF5_PKGCONFIG_NAME")"
fi
for d in $hdf5_libdirs; do
    [ -e "$d/libhdf5.so" ] || continue
    h5_lib=$(libmpi_of "$d/libhdf5.so")
    [ -z "$h5_lib" ] || [ -z "$mpi_lib" ] || [ "$h5_lib" = "$mpi_lib" ] ||
        die "mixed MPI stack: mpicc ($mpi_name) links $mpi_lib, the HDF5 from $hdf5_how links $h5_lib; load the HDF5 built with this MPI"
    break
done

# ---- FFTW -------------------------------------------------------------------------------------
fftw_how="compiler default paths"
fftw_root=${FFTW_ROOT:-${FFTW_DIR:-}}
if [ -n "$fftw_root" ]; then
    [ -d "$fftw_root" ] || die "FFTW_ROOT=$fftw_root is not a directory; point it at the FFTW prefix (lib/libfftw3.so, include/fftw3.h)"
    FFTW_INCLUDE_DIR=${FFTW_INCLUDE_DIR:-$fftw_root/include}
    if [ -z "${FFTW_LIBRARY_DIR:-}" ]; then
        FFTW_LIBRARY_DIR=$fftw_root/lib
        [ -e "$fftw_root/lib64/libfftw3.so" ] && FFTW_LIBRARY_DIR=$fftw_root/lib64
    fi
    fftw_how="FFTW_ROOT=$fftw_root"
elif [ -n "${FFTW_LIBRARY_DIR:-}" ]; then
    fftw_how="FFTW_LIBRARY_DIR=$FFTW_LIBRARY_DIR"
elif have_pc fftw3; then
    FFTW_INCLUDE_DIR=$(pkg-config --variable=includedir fftw3)
    FFTW_LIBRARY_DIR=$(pkg-config --variable=libdir fftw3)
    fftw_how="pkg-config fftw3"
fi
fftw_link() {  # $1: library name (fftw3, fftw3f)
    local p=${1#fftw3}; p=fftw${p}_
    printf '#include <fftw3.h>\nint main(void) { %splan q = %splan_dft_1d(4, 0, 0, FFTW_FORWARD, FFTW_ESTIMATE); return q != 0; }\n' "$p" "$p" > "$TMP/f.c"
    "$MPICC" "$TMP/f.c" -o "$TMP/f" ${FFTW_INCLUDE_DIR:+-I"$FFTW_INCLUDE_DIR"} \
        ${FFTW_LIBRARY_DIR:+-L"$FFTW_LIBRARY_DIR"} -l"$1" -lm >/dev/null 2>&1
}
fftw_link fftw3 ||
    die "no FFTW 3 ($fftw_how: cannot link -lfftw3 with fftw3.h): load your site's FFTW module (e.g. module load fftw) or set FFTW_ROOT=/its/prefix (lib/libfftw3.so, include/fftw3.h)"
fftw_single=yes; fftw_link fftw3f || fftw_single="no (libfftw3f missing: float32 runs fall back to numpy's FFT or fail)"
# mpi4py-fft's setup.py reads these two
[ -z "${FFTW_INCLUDE_DIR:-}" ] || export FFTW_INCLUDE_DIR
[ -z "${FFTW_LIBRARY_DIR:-}" ] || export FFTW_LIBRARY_DIR

# ---- Python -----------------------------------------------------------------------------------
command -v "$PYTHON" >/dev/null || die "no $PYTHON: load your site's Python module (3.11 or newer) or set PYTHON=/path/to/python3"
"$PYTHON" -c 'import sys, venv; sys.exit(sys.version_info < (3, 11))' 2>/dev/null ||
    die "$PYTHON is older than 3.11 (pyproject.toml: requires-python >= 3.11) or lacks venv: load a newer Python module or set PYTHON=/path/to/python3"
[ -f "$("$PYTHON" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')/Python.h" ] ||
    die "$PYTHON has no Python.h (headers needed to build mpi4py and h5py): load a Python module with headers or install python3-dev"

say "stack: $stack ($why)"
say "  MPI      $mpi_name, mpicc $MPICC"
say "  launcher ${MPIEXEC:-none next to mpicc or on PATH (start runs with srun)}${MPIEXEC:+ ($("$MPIEXEC" --version 2>&1 | grep -m1 -E '[0-9]+\.[0-9]+' | tr -s ' ' | sed 's/^ //'))}"
say "  libmpi   ${mpi_lib:-not seen by ldd (static?)}${LDFLAGS:+; LDFLAGS=$LDFLAGS}"
say "  HDF5     $hdf5_version, parallel, from $hdf5_how"
say "  FFTW     from $fftw_how; single precision: $fftw_single"
say "  Python   $(command -v "$PYTHON") $("$PYTHON" -c 'import platform; print(platform.python_version())'), venv $VENV"
[ "${1:-}" != --dry-run ] || exit 0

# ---- venv and builds --------------------------------------------------------------------------
if [ ! -x "$VENV/bin/python" ]; then
    say "creating venv $VENV"
    "$PYTHON" -m venv "$VENV"
fi
PY="$VENV/bin/python"
PIP="$PY -m pip --disable-pip-version-check -q"

# Build requirements first: the source builds below run without build isolation
# (with isolation pip compiles a second mpi4py inside the build env; seen to take 21 GB).
$PIP install --upgrade "pip>=24" setuptools wheel "cython>=3" pkgconfig "numpy>=1.26,<3"

# The stack the MPI-linked packages are built against; a venv built against another is rebuilt.
stack_id="$mpi_name|$(readlink -f "$MPICC")|$hdf5_how|$fftw_how|${LDFLAGS:-}|$($PY -c 'import sys; print(sys.version)')"
stack_file="$VENV/phagompi-stack.txt"
reinstall=""
if [ -f "$stack_file" ] && [ "$(head -1 "$stack_file")" != "$stack_id" ]; then
    say "the venv was built against another stack ($(head -1 "$stack_file" | cut -d'|' -f1)): rebuilding mpi4py, h5py, mpi4py-fft"
    reinstall="--force-reinstall --no-deps"
fi
CACHE=""
if [ "$stack" = site ]; then
    # pip keys its wheel cache by sdist URL and Python only: one cache per stack.
    pipcache=$($PY -m pip --disable-pip-version-check cache dir 2>/dev/null || true)  # not -q: it silences this
    [ -n "$pipcache" ] &&
        CACHE="--cache-dir $pipcache/phagompi-$(printf '%s' "$stack_id" | sha256sum | cut -c1-12)"
fi

have() { [ -z "$reinstall" ] && $PY - "$1" "$2" <<'EOF'
import sys
from importlib.metadata import version, PackageNotFoundError
try:
    sys.exit(0 if version(sys.argv[1]) == sys.argv[2] else 1)
except PackageNotFoundError:
    sys.exit(1)
EOF
}

build_mpi4py() {
    MPICC=$MPICC $PIP install $CACHE $reinstall --no-build-isolation --no-binary mpi4py "mpi4py==$MPI4PY_VERSION"
}
build_h5py() {  # $@: more pip options
    env HDF5_MPI=ON CC="$MPICC" ${HDF5_DIR:+HDF5_DIR=$HDF5_DIR} ${HDF5_PKGCONFIG_NAME:+HDF5_PKGCONFIG_NAME=$HDF5_PKGCONFIG_NAME} \
        $PIP install $CACHE $reinstall "$@" --no-build-isolation --no-binary h5py "h5py==$H5PY_VERSION"
}
build_fft() {  # $@: more pip options
    $PIP install $CACHE $reinstall "$@" --no-build-isolation --no-binary mpi4py-fft "mpi4py-fft==$MPI4PY_FFT_VERSION"
}

# Debian stack: PyPI's mpi4py wheel loads the MPICH ABI's libmpi.so.12, looked for first in
# $VENV/lib; Debian's MPICH has only libmpich.so.12 (a symlink to it would not do: the loader
# matches a loaded library by its soname).  The stub: an empty library, soname libmpi.so.12,
# that needs libmpich.so.12.  True when the wheel's mpi4py then runs on MPICH.
mpich_wheel() {
    "$MPICC" -shared -Wl,-soname,libmpi.so.12 -Wl,--no-as-needed -o "$VENV/lib/libmpi.so.12" &&
        $PIP install $reinstall --only-binary mpi4py "mpi4py==$MPI4PY_VERSION" &&
        $PY -c 'import sys; from mpi4py import MPI; sys.exit("MPICH" not in MPI.Get_library_version())'
}

# phagompi's dependencies and test extras other than numpy, mpi4py, h5py and mpi4py-fft
other_deps() {
    $PY - <<'EOF'
import re
import tomllib
project = tomllib.load(open("pyproject.toml", "rb"))["project"]
skip = {"numpy", "mpi4py", "h5py", "mpi4py-fft"}
print(" ".join(d for d in project["dependencies"] + project["optional-dependencies"]["test"]
               if re.match(r"[A-Za-z0-9._-]+", d).group().lower() not in skip))
EOF
}

# Debian stack, after mpi4py: h5py (a compile per core) and mpi4py-fft built side by side,
# without debug information (-g0: half the compile time, the same code), while phagompi's other
# dependencies install beside them, numpy held at the version the two are built against.
debian_builds() {
    local jobs="" j failed="" cores
    cores=$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc 2>/dev/null || echo 1)  # nproc heeds these
    printf '[build_ext]\nparallel = %s\n' "$cores" > "$TMP/build_ext.cfg"
    printf 'numpy==%s\n' "$($PY -c 'import numpy; print(numpy.__version__)')" > "$TMP/numpy.txt"
    export CFLAGS="${CFLAGS:+$CFLAGS }-g0"
    if ! have h5py "$H5PY_VERSION"; then
        say "h5py $H5PY_VERSION against parallel HDF5 $hdf5_version, $cores compiles at once (first time: minutes)"
        DIST_EXTRA_CONFIG=$TMP/build_ext.cfg build_h5py --no-deps > "$TMP/h5py.log" 2>&1 &
        jobs="$jobs h5py:$!"
    fi
    if ! have mpi4py-fft "$MPI4PY_FFT_VERSION"; then
        say "mpi4py-fft $MPI4PY_FFT_VERSION against FFTW, beside it"
        build_fft --no-deps > "$TMP/mpi4py-fft.log" 2>&1 &
        jobs="$jobs mpi4py-fft:$!"
    fi
    say "phagompi's other dependencies, beside them"
    # shellcheck disable=SC2046 (one word a requirement)
    $PIP install -c "$TMP/numpy.txt" $(other_deps) > "$TMP/deps.log" 2>&1 &
    jobs="$jobs deps:$!"
    for j in $jobs; do
        wait "${j#*:}" && continue
        failed="$failed ${j%%:*}"
        printf '[setup] %s failed, its last lines:\n' "${j%%:*}" >&2
        tail -n 15 "$TMP/${j%%:*}.log" >&2
    done
    [ -z "$failed" ] || die "failed:$failed (their last lines above)"
}

if [ "$stack" = debian ]; then
    if ! have mpi4py "$MPI4PY_VERSION"; then
        say "mpi4py $MPI4PY_VERSION: PyPI's wheel, on $mpi_name through $VENV/lib/libmpi.so.12"
        if ! mpich_wheel; then
            say "  the wheel does not run on $mpi_name: mpi4py from source (first time: a few minutes)"
            rm -f "$VENV/lib/libmpi.so.12"
            reinstall="--force-reinstall --no-deps" build_mpi4py
        fi
    fi
    debian_builds
else
    if ! have mpi4py "$MPI4PY_VERSION"; then
        say "mpi4py $MPI4PY_VERSION against $mpi_name (first time: a few minutes)"
        build_mpi4py
    fi
    if ! have h5py "$H5PY_VERSION"; then
        say "h5py $H5PY_VERSION against parallel HDF5 $hdf5_version (first time: several minutes)"
        build_h5py
    fi
    if ! have mpi4py-fft "$MPI4PY_FFT_VERSION"; then
        say "mpi4py-fft $MPI4PY_FFT_VERSION against FFTW"
        build_fft
    fi
fi
printf '%s\n' "$stack_id" > "$stack_file"

# The launcher of the MPI mpi4py links: make test-mpi, make demo and the tests use it.
if [ -n "${MPIEXEC:-}" ]; then
    printf '#!/bin/sh\n# the launcher of the MPI this venv was built against (tools/setup.sh)\nexec %s "$@"\n' \
        "$MPIEXEC" > "$VENV/bin/mpiexec"
    chmod +x "$VENV/bin/mpiexec"
fi

say "phagompi (editable, with test extras)"
$PIP install --no-build-isolation -e ".[test]"

# Fail loudly on a wrong stack rather than at the first test (tools/check_stack.py: one MPI
# library under mpi4py and h5py's HDF5, h5py with MPI, mpi4py-fft's FFTW backend).
$PY tools/check_stack.py
