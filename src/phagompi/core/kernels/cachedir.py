"""The cache directory (``$PHAGOMPI_CACHE``) is trusted only when no one else can write it.

It holds code that runs (the compiled loop kernels and numba's pickled cache beside them) and
the A_full values that set every A, so a directory that another user owns, or that group or
others may write, could make a run execute or report anyone's data.  :func:`refusal` says why
a directory is not private (one phrase) or returns None; :func:`private` creates a missing one
0700 first (its missing parents with the default mode).  Each check costs a few ``stat`` calls; the answer is
not cached, so a directory changed between runs of one process is judged again.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path


def refusal(path, files=()):
    """Why ``path`` (a directory) and ``files`` in it are not private, or None.

    Private: owned by this process's user and not writable by group or others (each file of
    ``files`` that exists too); a path that exists but is no directory is refused."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    except OSError as exc:
        return f"{path}: cannot be read ({exc.strerror or exc})"
    if not stat.S_ISDIR(st.st_mode):
        return f"{path}: is not a directory"
    why = _not_private(path, st)
    if why:
        return why
    for name in files:
        f = path / name
        try:
            fst = f.lstat()
        except FileNotFoundError:
            continue
        if stat.S_ISLNK(fst.st_mode):
            return f"{f}: is a symbolic link"
        why = _not_private(f, fst)
        if why:
            return why
    return None


def _not_private(path, st):
    uid = os.getuid()
    if st.st_uid != uid:
        return f"{path}: owned by uid {st.st_uid}, not by this user (uid {uid})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return (f"{path}: writable by group or others (mode {stat.S_IMODE(st.st_mode):o}; "
                f"chmod go-w {path})")
    return None


def write_private(path, write, binary=False):
    """Replace ``path`` atomically by what ``write(f)`` writes to an open file: a temporary
    file beside it, created 0600, then renamed over it (a reader sees the old file or the new
    one, never a part)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb" if binary else "w") as f:
        write(f)
    os.replace(tmp, path)


def private(path):
    """``path`` created 0700 where missing (parents too); (path, refusal or None)."""
    path = Path(path)
    if not path.exists():
        try:
            os.makedirs(path, mode=0o700, exist_ok=True)
        except OSError as exc:
            return path, f"{path}: cannot be created ({exc.strerror or exc})"
    return path, refusal(path)


def closed(dirs):
    """True where one of ``dirs`` (a chain, each inside the one before) lets neither group nor
    others enter it (no x bit for them): then nothing below it is reachable by them."""
    for d in dirs:
        try:
            if not os.stat(d).st_mode & (stat.S_IXGRP | stat.S_IXOTH):
                return True
        except OSError:
            pass
    return False
