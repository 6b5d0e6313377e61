"""The space error of a time series from runs at several grid spacings (``phagompi converge``).

Given Q_h(t) at spacings h_1 > h_2 > ... > h_m (the same output times), with the model
Q_h(t) = Q(t) + C(t) h^p + (higher order):

* the difference of each grid to the finest, max over t and at the last time;
* the observed order between three successive grids, from the max-norm differences
  d_i = max_t |Q_{h_i} - Q_{h_{i+1}}|: the p that solves
  d_i / d_{i+1} = (h_i^p - h_{i+1}^p) / (h_{i+1}^p - h_{i+2}^p) (for a constant ratio
  r = h_i / h_{i+1} this is p = log(d_i / d_{i+1}) / log r);
* the Richardson limit from the two finest grids with the order of the three finest,
  Q_inf(t) = Q_{h_m} + (Q_{h_m} - Q_{h_{m-1}}) / ((h_{m-1} / h_m)^p - 1), and each grid's
  estimated error max_t |Q_h - Q_inf|.

The estimate is only as good as the asymptotic model: it is reported as such when the
difference to the finest grid does not shrink with each refinement (``monotone`` false) or the order is below ``MIN_ORDER``; with two
grids there is no order, and only the difference of the coarse grid to the fine one is known.
Pure numpy; no MPI.
"""

from __future__ import annotations

import math

import numpy

MIN_ORDER = 0.5        # an observed order below this is no asymptotic regime
CONSISTENCY = 2.0      # each coarser grid's estimated error within this factor of C h^p
GEOMETRIC_MIN = 2.0    # the least contraction per refinement for the geometric bound ...
MAX_ALGEBRAIC = 4.5    # ... where the observed order is above this (super-algebraic)


def common_series(runs, quantity):
    """(t, [Q_h(t)]) on the output times every run has (to 1e-9 s), runs sorted by h
    descending; ``runs`` are (h, {column: array}).  Raises ValueError when there are none."""
    runs = sorted(runs, key=lambda r: -r[0])
    keys = [numpy.round(numpy.asarray(c["t"], dtype=float), 9) for _, c in runs]
    times = set(keys[0].tolist())
    for k in keys[1:]:
        times &= set(k.tolist())
    t = numpy.array(sorted(times))
    if t.size == 0:
        raise ValueError("the runs share no output time")
    series = []
    for k, (_, c) in zip(keys, runs):
        where = {v: i for i, v in enumerate(k.tolist())}
        q = numpy.asarray(c[quantity], dtype=float)
        series.append(q[[where[v] for v in t.tolist()]])
    return t, series


def observed_order(h, d):
    """The order p from three spacings h = (h1, h2, h3) (descending) and the max-norm
    differences d = (|Q1 - Q2|, |Q2 - Q3|); nan when the differences do not shrink."""
    h1, h2, h3 = h
    d1, d2 = d
    if not (d1 > 0 and d2 > 0):
        return math.nan
    target = d1 / d2

    def ratio(p):
        return (h1 ** p - h2 ** p) / (h2 ** p - h3 ** p)

    lo, hi = 1e-3, 20.0
    if not ratio(lo) <= target <= ratio(hi):
        return math.nan if target < ratio(lo) else hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ratio(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


def study(runs, quantity):
    """The convergence table of ``quantity`` over ``runs`` [(h, columns)]: a dict with ``h``
    (descending), ``max_diff``/``final_diff`` (to the finest; 0 for the finest), ``order``
    (per successive triple; nan where unknown), ``p`` (the three finest, nan if unknown),
    ``monotone`` (the difference to the finest shrinks with every refinement), ``limit`` (Richardson Q_inf(t) or None),
    ``err_max``/``err_final`` (to Q_inf; nan without a limit), ``consistent`` (a limit, and
    every grid's estimated error within a factor CONSISTENCY of what the order predicts from
    the next finer grid's: err_i / err_{i+1} ~ (h_i / h_{i+1})^p), ``t``."""
    runs = sorted(runs, key=lambda r: -r[0])
    h = [float(r[0]) for r in runs]
    if len(h) < 2 or len(set(h)) < len(h):
        raise ValueError("a convergence study needs two or more distinct spacings")
    t, q = common_series(runs, quantity)
    finest = q[-1]
    max_diff = [float(numpy.nanmax(numpy.abs(x - finest))) for x in q]
    final_diff = [float(abs(x[-1] - finest[-1])) for x in q]
    succ = [float(numpy.nanmax(numpy.abs(q[i] - q[i + 1]))) for i in range(len(q) - 1)]
    order = [observed_order(h[i:i + 3], succ[i:i + 2]) for i in range(len(q) - 2)]
    monotone = all(max_diff[i + 1] < max_diff[i] for i in range(len(q) - 1))
    p = order[-1] if order else math.nan
    limit, err_max, err_final = None, [math.nan] * len(q), [math.nan] * len(q)
    if math.isfinite(p) and p >= MIN_ORDER:
        limit = q[-1] + (q[-1] - q[-2]) / ((h[-2] / h[-1]) ** p - 1.0)
        err_max = [float(numpy.nanmax(numpy.abs(x - limit))) for x in q]
        err_final = [float(abs(x[-1] - limit[-1])) for x in q]
    consistent = limit is not None and all(
        1 / CONSISTENCY <= (err_max[i] / err_max[i + 1]) / (h[i] / h[i + 1]) ** p <= CONSISTENCY
        for i in range(len(q) - 2)) and all(e > 0 for e in err_max)
    rho, bound = geometric_bound(h, succ)
    return {"quantity": quantity, "h": h, "t": t, "max_diff": max_diff, "final_diff": final_diff,
            "successive": succ, "order": order, "p": p, "monotone": monotone, "limit": limit,
            "err_max": err_max, "err_final": err_final, "consistent": consistent,
            "contraction": rho, "bound": bound}


def geometric_bound(h, succ):
    """(rho, bound) for spectral (super-algebraic) convergence on the finest grids.

    The observed order of a triple of grids (:func:`observed_order` of their differences
    d_i = max_t |Q_i - Q_{i+1}|) above MAX_ALGEBRAIC is faster than any algebraic order the
    schemes here can have (pixel fields: about 1-2).  Over the longest run of such triples at
    the fine end, with rho = min d_i / d_{i+1} (>= GEOMETRIC_MIN) and assuming the errors e_i
    shrink at least as fast: e_i <= d_i + e_{i+1} <= d_i + e_i / rho gives
    e_i <= d_i rho / (rho - 1) and, for the finest grid, e_m <= d_{m-1} / (rho - 1).  Grids
    outside the run get nan; (nan, None) when no triple qualifies (pixel fields get none)."""
    m = len(succ)                      # grids: m + 1
    k = m - 1                          # the first grid of the run: triples k-1 .. m-2 qualify
    while k >= 1:
        order = observed_order(h[k - 1:k + 2], succ[k - 1:k + 1])
        ratio = succ[k - 1] / succ[k] if succ[k] > 0 else math.inf
        if not (math.isfinite(order) and order > MAX_ALGEBRAIC and ratio >= GEOMETRIC_MIN):
            break
        k -= 1
    if k == m - 1:
        return math.nan, None
    rho = min(succ[i] / succ[i + 1] for i in range(k, m - 1))
    return rho, ([math.nan] * k + [succ[i] * rho / (rho - 1.0) for i in range(k, m)]
                 + [succ[-1] / (rho - 1.0)])


def coarsest_meeting(result, tol):
    """The largest spacing whose error is shown to be <= tol, or None: by the Richardson
    estimate (max over t) where it holds (a limit, the difference to the finest grid shrinking
    with each refinement, the estimates scaling as dx^p), else by the geometric bound where the
    convergence is super-algebraic (:func:`geometric_bound`); None when neither holds."""
    if result["limit"] is not None and result["monotone"] and result["consistent"]:
        errors = result["err_max"]
    elif result.get("bound") is not None and result["monotone"]:
        errors = result["bound"]
    else:
        return None
    ok = [h for h, e in zip(result["h"], errors) if math.isfinite(e) and e <= tol]
    return max(ok) if ok else None


def plot_convergence(results):
    """Log-log: each quantity's difference to the finest grid (and, where known, the
    Richardson error estimate) against dx, with the observed order; returns the figure."""
    from phagompi.analysis.style import new_axes

    fig, ax = new_axes(None, size=(5.6, 4.2))
    for k, (q, r) in enumerate(results.items()):
        color = f"C{k}"
        h = numpy.array(r["h"])
        d = numpy.array(r["max_diff"])
        ax.loglog(h[:-1], d[:-1], "o--", color=color, label=f"{q}: max|{q} - {q}_finest|")
        if r["limit"] is not None:
            ax.loglog(h, r["err_max"], "s-", color=color,
                      label=f"{q}: est. error (Richardson, p = {r['p']:.2f})")
    ax.set_xlabel("dx (µm)")
    ax.set_ylabel("max over t of the error")
    ax.legend(fontsize=7)
    return fig
