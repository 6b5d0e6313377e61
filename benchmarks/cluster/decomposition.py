"""The bytes of the pencil transposes from the decomposition alone (mpi4py-fft's rules):
block sizes, the processor grid, the transposes of one transform and their bytes per rank.
``tests/test_cluster_cost.py`` checks them against mpi4py-fft's MPI datatypes."""

from __future__ import annotations

import math

COMPLEX128 = 16       # bytes of one spectral coefficient (float64 runs)


def blockdist(n, p, i):
    """(count, start) of block ``i`` of ``n`` points over ``p`` ranks: the first ``n % p``
    blocks hold one point more (mpi4py-fft's rule)."""
    q, r = divmod(n, p)
    return q + (1 if i < r else 0), i * q + min(i, r)


def process_grid(ranks):
    """The 2D processor grid (p0, p1), p0 >= p1, p0 * p1 = ranks, as balanced as possible:
    what ``MPI.Compute_dims(ranks, 2)`` gives and mpi4py-fft's pencil uses."""
    p1 = max(d for d in range(1, int(math.isqrt(ranks)) + 1) if ranks % d == 0)
    return ranks // p1, p1


def transposes(shape, pgrid, coords, itemsize=COMPLEX128):
    """The transposes of one forward transform as rank ``coords = (r0, r1)`` of the processor
    grid ``pgrid = (p0, p1)`` does them (mpi4py-fft PFFT, real-to-complex along the last axis
    first, ``collapse=True``: a sub-communicator of size 1 makes no transpose).

    Returns one dict per transpose: ``sub`` (1: the p1 sub-communicator, 0: the p0 one),
    ``size`` (ranks of its sub-communicator), ``rank`` (this
    rank's index in it), ``send`` and ``recv`` (bytes to and from each rank of it, this one
    included).  The backward transform does the same transposes in reverse: it sends what the
    forward one receives.

    The local arrays: real (N0/p0, N1/p1, N2); after the r2c transform of the last axis the
    complex (n0, n1, Nh), Nh = N2 // 2 + 1; transpose in the p1 sub-communicator to
    (n0, N1, Nh/p1); transpose in the p0 one to (N0, N1/p0, Nh/p1).  With p1 = 1 (a slab)
    one transpose, in the p0 sub-communicator, from (n0, N1, Nh) to (N0, N1, Nh/p0)."""
    N0, N1, N2 = shape
    Nh = N2 // 2 + 1
    p0, p1 = pgrid
    r0, r1 = coords
    n0 = blockdist(N0, p0, r0)[0]
    n1 = blockdist(N1, p1, r1)[0]
    out = []
    if p1 > 1:
        # (n0, n1, Nh) split along axis 2 over p1 -> (n0, N1, h2), h2 = Nh/p1
        h2 = blockdist(Nh, p1, r1)[0]
        send = [n0 * n1 * blockdist(Nh, p1, j)[0] * itemsize for j in range(p1)]
        recv = [n0 * blockdist(N1, p1, j)[0] * h2 * itemsize for j in range(p1)]
        out.append(dict(sub=1, size=p1, rank=r1, send=send, recv=recv))
        if p0 > 1:
            # (n0, N1, h2) split along axis 1 over p0 -> (N0, m1, h2)
            m1 = blockdist(N1, p0, r0)[0]
            send = [n0 * blockdist(N1, p0, j)[0] * h2 * itemsize for j in range(p0)]
            recv = [blockdist(N0, p0, j)[0] * m1 * h2 * itemsize for j in range(p0)]
            out.append(dict(sub=0, size=p0, rank=r0, send=send, recv=recv))
    elif p0 > 1:
        # slab: (n0, N1, Nh) split along axis 2 over p0 -> (N0, N1, Nh/p0)
        h = blockdist(Nh, p0, r0)[0]
        send = [n0 * N1 * blockdist(Nh, p0, j)[0] * itemsize for j in range(p0)]
        recv = [blockdist(N0, p0, j)[0] * N1 * h * itemsize for j in range(p0)]
        out.append(dict(sub=0, size=p0, rank=r0, send=send, recv=recv))
    return out


def off_rank(t, key="send"):
    """Bytes of transpose ``t`` that leave (``send``) or reach (``recv``) this rank."""
    return sum(b for j, b in enumerate(t[key]) if j != t["rank"])


def bytes_per_transform(shape, pgrid, coords, itemsize=COMPLEX128):
    """(forward, backward): bytes rank ``coords`` sends to other ranks in one transform."""
    ts = transposes(shape, pgrid, coords, itemsize)
    return sum(off_rank(t, "send") for t in ts), sum(off_rank(t, "recv") for t in ts)


def even_split_bytes(shape, pgrid, itemsize=COMPLEX128):
    """The closed form where every split is even: each transpose moves the whole local complex
    array, 16 N0 N1 (N2/2+1) / P bytes, of which the fraction (p - 1)/p leaves the rank."""
    N0, N1, N2 = shape
    P = pgrid[0] * pgrid[1]
    local = itemsize * N0 * N1 * (N2 // 2 + 1) / P
    return local * sum((p - 1) / p for p in pgrid if p > 1)


def max_bytes_per_step(shape, ranks, n_backward, n_forward, itemsize=COMPLEX128):
    """The largest bytes any rank sends per step of ``n_backward`` + ``n_forward`` transforms."""
    pg = process_grid(ranks)
    best = 0
    for r0 in range(pg[0]):
        for r1 in range(pg[1]):
            f, b = bytes_per_transform(shape, pg, (r0, r1), itemsize)
            best = max(best, n_forward * f + n_backward * b)
    return best
