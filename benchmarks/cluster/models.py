"""The stated models of docs/cluster.md: the cluster's network and node (:data:`CLUSTER`),
the projection of a step from the measured one-rank steps and the transposes' traffic, the GPU
estimate (:data:`GPU`, :data:`HAND_PASSES`) and the reproduction's runs (:data:`RUNS`,
:data:`ADAPTIVE`).  Every number they give is a projection or an estimate, not a
measurement."""

from __future__ import annotations

import math

from cluster.decomposition import COMPLEX128, process_grid, transposes


#: The network and node the projection assumes (stated in docs/cluster.md; nothing here is
#: measured except the Alltoallw rate, which :func:`cluster.report.report` replaces by this machine's measured
#: rates, ``pack_curve``, by the size of the rank's complex array).
#: HDR InfiniBand: 200 Gb/s = 25 GB/s per direction per node link.
CLUSTER = dict(
    name="HDR InfiniBand 200 Gb/s, one NIC per node, 64 ranks (cores) per node",
    ranks_per_node=64,
    nic_GBps=25.0,             # link bandwidth per direction
    alltoall_efficiency=0.5,   # of the link, for an all-to-all through a fat tree under load
    latency_inter_us=1.5,      # MPI small-message latency between nodes
    latency_intra_us=0.5,      # MPI small-message latency inside a node (shared memory)
    pack_GBps=0.8,             # bytes sent per second per rank through Alltoallw's subarray
                               # datatypes (pack, copy, unpack; the rank's own block copied too)
    pack_curve=None,           # [(bytes of the rank's complex array, GB/s)]: replaces pack_GBps
)
PROJECTION_RANKS = (1, 8, 16, 32, 64, 128, 256, 512)


def pessimistic(net):
    """``net`` at half its bandwidths and twice its latencies (a busy machine, a poorer fabric)."""
    return dict(net, name="the nominal network at half the bandwidths, twice the latencies",
                nic_GBps=net["nic_GBps"] / 2, pack_GBps=net["pack_GBps"] / 2,
                pack_curve=[(b, r / 2) for b, r in net["pack_curve"] or []] or None,
                latency_inter_us=2 * net["latency_inter_us"],
                latency_intra_us=2 * net["latency_intra_us"])


def pencil_limit(n):
    """Most ranks a pencil of n^3 can take, every rank holding points: p0 <= n (it splits N0 of
    the real array and N1 of the spectral one), p1 <= n/2 + 1 (it splits N1 and Nh)."""
    return n * (n // 2 + 1)


def pencil_traffic(shape, ranks, ranks_per_node, itemsize=COMPLEX128):
    """Per transform, for the busiest rank, averaged over forward and backward: a list of
    (sub-communicator size, bytes to ranks on the same node, bytes to other nodes, peers on
    the same node, peers on other nodes).  Ranks are placed in order, ``ranks_per_node`` per
    node: the p1 sub-communicator (consecutive ranks) lies inside a node when p1 divides it;
    the p0 one (stride p1) spans ``ceil(p0 p1 / ranks_per_node)`` nodes."""
    p0, p1 = process_grid(ranks)
    worst = None
    for r0 in range(p0):
        for r1 in range(p1):
            ts = transposes(shape, (p0, p1), (r0, r1), itemsize)
            rank = r0 * p1 + r1
            rows = []
            for t in ts:
                stride = p1 if t["sub"] == 0 else 1     # ranks are r0 * p1 + r1
                base = rank - t["rank"] * stride
                on = off = peers_on = peers_off = 0
                for j in range(t["size"]):
                    if j == t["rank"]:
                        continue
                    b = 0.5 * (t["send"][j] + t["recv"][j])
                    same = (base + j * stride) // ranks_per_node == rank // ranks_per_node
                    if same:
                        on, peers_on = on + b, peers_on + 1
                    else:
                        off, peers_off = off + b, peers_off + 1
                rows.append((t["size"], on, off, peers_on, peers_off))
            total = sum(r[1] + r[2] for r in rows)
            if worst is None or total > worst[0]:
                worst = (total, rows)
    return worst[1] if worst else []


def latency_bandwidth_split(n, ranks, transforms, net=CLUSTER):
    """(latency part, bandwidth part), seconds, of the transposes of ``transforms`` transforms of
    an n^3 grid on ``ranks`` ranks (:func:`pencil_traffic`): per transpose, (peers) x latency;
    every byte sent through the datatype engine at :func:`pack_GBps`; and the node's bytes to other
    nodes (every rank of the node sends as much) through the node's effective link."""
    if ranks == 1:
        return 0.0, 0.0
    R = min(net["ranks_per_node"], ranks)
    link = net["nic_GBps"] * 1e9 * net["alltoall_efficiency"]
    local = COMPLEX128 * n * n * (n // 2 + 1) / ranks
    lat = bw = 0.0
    for _size, on, off, peers_on, peers_off in pencil_traffic((n,) * 3, ranks, R):
        lat += peers_on * net["latency_intra_us"] * 1e-6 + peers_off * net["latency_inter_us"] * 1e-6
        bw += (on + off) / (pack_GBps(local, net) * 1e9) + R * off / link
    return transforms * lat, transforms * bw


def pack_GBps(local_bytes, net):
    """The Alltoallw rate of a rank whose complex array has ``local_bytes``: ``pack_curve``
    interpolated log-log in the array size (constant beyond its ends), else ``pack_GBps``."""
    curve = sorted(net.get("pack_curve") or [])
    if not curve:
        return net["pack_GBps"]
    if local_bytes <= curve[0][0]:
        return curve[0][1]
    for (b0, r0), (b1, r1) in zip(curve, curve[1:]):
        if local_bytes <= b1:
            return r0 * (r1 / r0) ** (math.log(local_bytes / b0) / math.log(b1 / b0))
    return curve[-1][1]


def reduction_seconds(ranks, net=CLUSTER):
    """One small allreduce: 2 log2(P) latencies (recursive doubling, up and down)."""
    if ranks == 1:
        return 0.0
    lat = net["latency_inter_us"] if ranks > net["ranks_per_node"] else net["latency_intra_us"]
    return 2 * math.log2(ranks) * lat * 1e-6


def local_compute(points, measured):
    """Seconds of one step's local work on a rank holding ``points`` grid points: the measured
    one-rank step times ``measured`` = [(points, seconds), ...] interpolated log-log; above the
    largest, its last slope; below the smallest, the smallest's cost per point (which leaves
    out the fixed per-step cost of small blocks: optimistic there).  This carries the measured per-point cost of each block size (it grows
    with the size: caches, TLB) and the fixed per-step cost of small blocks."""
    pts = sorted(measured)
    if len(pts) == 1 or points < pts[0][0]:
        return pts[0][1] * points / pts[0][0]     # below the smallest: its cost per point
    k = next((i for i in range(1, len(pts) - 1) if points <= pts[i][0]), len(pts) - 1)
    (x0, y0), (x1, y1) = pts[k - 1], pts[k]
    slope = math.log(y1 / y0) / math.log(x1 / x0)
    return y0 * (points / x0) ** slope


def projected_step(n, ranks, measured, transforms, reductions, net=CLUSTER):
    """(compute, transposes, reductions) seconds of one step of an n^3 grid on ``ranks``
    ranks: :func:`local_compute` of the n^3 / P points of a rank, the transposes of
    ``transforms`` transforms (:func:`latency_bandwidth_split`), ``reductions`` allreduces."""
    return (local_compute(n ** 3 / ranks, measured),
            sum(latency_bandwidth_split(n, ranks, transforms, net)),
            reductions * reduction_seconds(ranks, net))


# --------------------------------------------------------------------------- GPU model
#: The GPU estimate's assumptions (docs/cluster.md): an H100 SXM, memory-bound kernels.
GPU = dict(
    name="NVIDIA H100 SXM (80 GB HBM3, 3.35 TB/s)",
    peak_TBps=3.35,
    efficiency=0.7,            # of the peak bandwidth, for streaming element-wise kernels and cuFFT
    fft_passes=3,              # read+write passes of the complex array per 3D cuFFT at 256^3-512^3
)


# --------------------------------------------------------------------------- the reproduction
#: Every "Full resolution" command of docs/reproduction.md, at the built-in scenes' grids (all
#: 256^3, dx 0.4): figure and scene | runs | model seconds each | reference dt of its A_full run
#: (the scene's t_end unless the command sets one; the sweep sets reference_dt 0.01).
RUNS_TABLE = """
1A small-sphere                                   |   1 | 400 | 0.02
1B large-sphere                                   |   1 | 400 | 0.02
1C spherocylinder (--set time.t_end=400)          |   1 | 400 | 0.02
1D two-beads-90 (--set time.t_end=10)             |   1 |  10 | 0.02
1E substrate                                      |   1 | 200 | 0.02
2A/B sphere, alpha 0.5 1 2 4 8                    |   5 | 400 | 0.02
2C uptake-diagram, 11 alphas x 10 radii           | 110 | 400 | 0.01
3A/B small-sphere r_p 5, alpha 1                  |   1 | 400 | 0.02
3A/B four spheroids, alpha 1                      |   4 | 200 | 0.02
3C small-sphere r_p 5, alpha 4                    |   1 | 400 | 0.02
3C four spheroids, alpha 4                        |   4 | 200 | 0.02
4 small-sphere r_p 4 (one bead)                   |   1 | 400 | 0.02
4 two-beads-45, -90, -180                         |   3 | 200 | 0.02
"""
RUNS = [(name.strip(), int(count), float(t), float(dt)) for name, count, t, dt in
        (line.split("|") for line in RUNS_TABLE.strip().splitlines())]
REFERENCE_T = 20.0     # s of model time of an A_full reference run (its minimum; measured at dx 0.4)

#: Adaptive steps of the Fig. 2 scene at tol 1e-4 (measured by the lead, 2 ranks): at dx 0.4
#: (112x112x144, /tmp/work/conv/dx0.4) 670 accepted and 41 rejected steps in the first 50 s
#: (1422 right-hand sides), 100 accepted between t = 40 and 50 s (dt 0.096-0.101 s); at dx 0.8
#: to 400 s (56x56x72, /tmp/work/r15/f2a4) dt stayed at 0.12-0.13 s from 50 s to 400 s, with
#: 152 rejections against 2744 accepted steps (5.5 %).  Held: dx 0.4's late rate, 10 accepted
#: steps per model second, with 5.5 % rejections, from 50 s on.
ADAPTIVE = dict(first_t=50.0, first_accepted=670, first_rejected=41,
                late_accepted_per_s=10.0, late_rejected_per_s=0.55)


def adaptive_trials(t_end, a=ADAPTIVE):
    """(accepted, rejected) steps of a run to ``t_end``: the measured first 50 s, then the
    late rate of :data:`ADAPTIVE` (dt about 0.1 s, at the stability limit) held to t_end."""
    if t_end <= a["first_t"]:
        f = t_end / a["first_t"]    # the early steps are the short ones: a lower bound here
        return a["first_accepted"] * f, a["first_rejected"] * f
    rest = t_end - a["first_t"]
    return (a["first_accepted"] + rest * a["late_accepted_per_s"],
            a["first_rejected"] + rest * a["late_rejected_per_s"])




#: Passes over memory outside ``backend.evaluate`` (not counted by instrumenting it), in units
#: of one spectral array S = 16 N0 N1 (N2/2+1) bytes (a real array is about S, a real
#: spectral-shaped one S/2); each read or write of a whole array counts once.  Counted from the
#: code by hand (an estimate): per right-hand side the gradient's three i k_j rho_hat products
#: (read + write each); per transform on the GPU path (SerialEngine) the input copy cuFFT's
#: c2r needs and the copy into the caller's array (backward), the scaling into the caller's
#: array (forward) -- about 2 read+write pairs either way; per adaptive step five
#: spectral_sum_squares (real**2, imag**2, their sum, the Hermitian weight, the reduction:
#: about 6.5 S each), the exponential factors of the new dt for the two linear coefficients
#: (z, exp, the two phi functions with their series branch: about 25 operations on S/2 arrays
#: each, 25 S per coefficient) and the finite check (4.5 S).
HAND_PASSES = dict(gradient_per_rhs=6.0, copies_per_transform=4.0, sum_squares_per_step=32.5,
                   factors_per_step=50.0, finite_check_per_step=4.5)




def gpu_step_seconds(n, counts, rhs_per_step=2, transforms_per_rhs=12, gpu=GPU):
    """The GPU estimate of one adaptive step (``rhs_per_step`` 2) or one paper step (1) at n^3:
    the bytes it moves over the device memory at ``efficiency`` of the peak bandwidth.
    ``counts``: :func:`count_elementwise`'s result (bytes per point, scaled to n^3)."""
    bw = gpu["peak_TBps"] * 1e12 * gpu["efficiency"]
    points = float(n) ** 3
    S = COMPLEX128 * n * n * (n // 2 + 1)
    h = HAND_PASSES
    fft = 2 * gpu["fft_passes"] * S + h["copies_per_transform"] * S
    per_rhs = transforms_per_rhs * fft + h["gradient_per_rhs"] * S
    if rhs_per_step == 2:
        elem = counts["step"] * points + (h["sum_squares_per_step"] + h["factors_per_step"]
                                          + h["finite_check_per_step"]) * S
    else:
        elem = counts["rhs"] * points * 1.2 + h["finite_check_per_step"] * S   # + the update
    total = rhs_per_step * per_rhs + elem
    return total / bw, total
