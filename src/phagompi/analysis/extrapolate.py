"""Final engulfment A(t -> inf) from a finite run: a fit of the late tail.

Method (docs/sweeps.md):

1. Drop non-finite samples.  ``saturated`` when A is already within ``SAT_TOL`` of 1 or has
   changed by less than ``FLAT_TOL`` over the last ``FLAT_FRACTION`` of the run: A_inf is the
   last value (capped at 1) and the uncertainty that change.
2. The uptake rate dA/dt, smoothed by a centred difference over about 5 % of the samples;
   its maximum marks where A stops accelerating (end of the cup phase, the inflection).
   ``still_rising`` when that maximum lies in the last ``LATE_FRACTION`` of the run, or the
   rate there is still at least ``RISING_RATIO`` of it (accelerating, or growing about
   linearly): A_inf is the last value, a lower bound, without an uncertainty.
3. On the tail after the inflection (duration D) fit ``A_inf - c exp(-(t - t_w)/T)`` by least
   squares over three windows starting 0, D/4 and D/2 after it (each with at least
   ``MIN_POINTS`` samples).  For each T the best (A_inf, c) is linear; T is found by a scan in
   log T and a golden-section refinement (variable projection).  The estimate is the latest
   window's; its uncertainty combines the fit's standard error (covariance ``s^2 (J^T J)^-1``)
   and half the spread of A_inf between the windows, in quadrature.
4. ``too_short`` when the tail has fewer than ``MIN_POINTS`` samples, or the fitted T exceeds
   ``T_FRACTION`` D (the tail has not yet run for two relaxation times, so the limit is mostly
   extrapolation), or the T of the last two windows differ by more than a factor
   ``T_AGREEMENT`` (the tail is not yet one exponential: A is still slowing down).  ``clamped`` when the fit left [0, 1] (the value is clamped); else ``ok``.

Times in s (any unit, consistently); A dimensionless.
"""

from __future__ import annotations

import math

import numpy as np

SAT_TOL = 0.01          # A within this of 1: saturated
FLAT_TOL = 1e-3         # |change of A| over the last FLAT_FRACTION of the run below this: flat
FLAT_FRACTION = 0.25
LATE_FRACTION = 0.1     # the late rate is measured over this last part of the run
RISING_RATIO = 0.8      # late rate >= this * peak rate: still rising (no deceleration yet)
T_FRACTION = 0.5        # fitted T must be <= this * (time since the inflection)
T_AGREEMENT = 1.5       # T of the last two windows must agree within this factor
MIN_POINTS = 8
WINDOW_STARTS = (0.0, 0.25, 0.5)   # fit windows, as fractions of the post-inflection tail

FLAGS = ("ok", "too_short", "still_rising", "saturated", "clamped")


def final_engulfment(t, A):
    """(A_inf, uncertainty, flag, details) for the samples ``A(t)``; see the module docstring.

    ``details`` holds ``reason`` (one line), and where they were computed ``t_inflection``,
    ``T`` (relaxation time of the chosen fit), ``windows`` (list of (t_start, A_inf, T)),
    ``fit_err``, ``spread`` and ``raw`` (the unclamped fit value).
    """
    t = np.asarray(t, dtype=float)
    a = np.asarray(A, dtype=float)
    keep = np.isfinite(t) & np.isfinite(a)
    t, a = t[keep], a[keep]
    if t.size == 0:
        return math.nan, math.nan, "too_short", {"reason": "no finite samples"}
    order = np.argsort(t, kind="stable")
    t, a = t[order], a[order]
    last = float(a[-1])
    if t.size < MIN_POINTS or t[-1] <= t[0]:
        return last, math.nan, "too_short", {"reason": f"{t.size} samples (< {MIN_POINTS})"}
    span = t[-1] - t[0]

    # 1. saturated: at 1 already, or flat over the last part of the run
    late = t >= t[-1] - FLAT_FRACTION * span
    change = float(a[late].max() - a[late].min())
    if last >= 1.0 - SAT_TOL:
        return min(last, 1.0), max(1.0 - min(last, 1.0), change), "saturated", {
            "reason": f"A = {last:.4g} is within {SAT_TOL:g} of 1"}
    if change < FLAT_TOL:
        return last, change, "saturated", {
            "reason": f"A changed by {change:.2g} (< {FLAT_TOL:g}) over the last "
                      f"{FLAT_FRACTION * span:.3g} s"}

    # 2. where A stops accelerating, and whether it has yet
    rate = _smoothed_rate(t, a)
    i_peak = int(np.argmax(rate))
    t_peak = float(t[i_peak])
    peak = float(rate[i_peak])
    tail_end = t >= t[-1] - LATE_FRACTION * span
    late_rate = _slope(t[tail_end], a[tail_end]) if tail_end.sum() >= 2 else float(rate[-1])
    details = {"t_inflection": t_peak}
    if peak > 0 and (t_peak >= t[-1] - LATE_FRACTION * span or late_rate >= RISING_RATIO * peak):
        details["reason"] = (f"rate over the last {LATE_FRACTION * span:.3g} s is "
                             f"{late_rate / peak:.2f} of its peak (at t = {t_peak:.3g} s): not "
                             "yet levelling off")
        return last, math.nan, "still_rising", details

    # 3. tail fits over nested windows
    D = float(t[-1] - t_peak)
    fits = _tail_fits(t, a, t_peak, D)
    if not fits:
        details["reason"] = (f"tail after the inflection at t = {t_peak:.3g} s has "
                             f"{int((t >= t_peak).sum())} samples (< {MIN_POINTS}) or no fit")
        return last, math.nan, "too_short", details
    best = fits[-1]
    if not math.isfinite(best["T"]):
        details["reason"] = (f"no decay visible in the tail after t = {best['t0']:.3g} s (a "
                             "straight line fits as well): run longer")
        return last, math.nan, "too_short", details
    values = [f["A_inf"] for f in fits if math.isfinite(f["T"])]
    spread = 0.5 * (max(values) - min(values))
    err = math.hypot(best["err"], spread)
    details.update(T=best["T"], fit_err=best["err"], spread=spread, raw=best["A_inf"],
                   windows=[(f["t0"], f["A_inf"], f["T"]) for f in fits])
    value = min(max(best["A_inf"], 0.0), 1.0)

    # 4. flags
    if best["T"] > T_FRACTION * D:
        details["reason"] = (f"relaxation time T = {best['T']:.3g} s > {T_FRACTION:g} x the "
                             f"{D:.3g} s since the inflection: run longer")
        return value, err, "too_short", details
    if len(fits) >= 2 and not 1 / T_AGREEMENT <= best["T"] / fits[-2]["T"] <= T_AGREEMENT:
        details["reason"] = (f"tail not yet exponential: T = {fits[-2]['T']:.3g} s from "
                             f"t >= {fits[-2]['t0']:.3g} s, {best['T']:.3g} s from "
                             f"t >= {best['t0']:.3g} s: run longer")
        return value, err, "too_short", details
    if value != best["A_inf"]:
        details["reason"] = f"fit gave A_inf = {best['A_inf']:.4g}, clamped to [0, 1]"
        return value, err, "clamped", details
    details["reason"] = (f"fit A_inf - c exp(-t/T), T = {best['T']:.3g} s, over "
                         f"t >= {best['t0']:.3g} s")
    return value, err, "ok", details


def _tail_fits(t, a, t_peak, D):
    """The exponential fits of the tail over the nested windows t >= t_peak + q D."""
    fits = []
    for q in WINDOW_STARTS:
        sel = t >= t_peak + q * D
        if sel.sum() >= MIN_POINTS:
            fit = _fit_exponential(t[sel], a[sel])
            if fit is not None:
                fits.append(fit)
    return fits


def _slope(t, a):
    """Least-squares slope of a(t)."""
    tc = t - t.mean()
    den = float(np.dot(tc, tc))
    return float(np.dot(tc, a - a.mean()) / den) if den > 0 else 0.0


def _smoothed_rate(t, a):
    """dA/dt by centred differences over k = max(1, n/20) samples each side (ends one-sided)."""
    n = t.size
    k = max(1, n // 20)
    idx = np.arange(n)
    lo, hi = np.clip(idx - k, 0, n - 1), np.clip(idx + k, 0, n - 1)
    return (a[hi] - a[lo]) / (t[hi] - t[lo])


def _fit_exponential(t, a):
    """Least-squares fit a ~ A_inf - c exp(-(t - t[0])/T); dict or None if degenerate.

    Variable projection: for fixed T the model is linear in (A_inf, c); T is scanned on a log
    grid from half the sample spacing to 1e3 x the window and refined by golden section.
    """
    s = t - t[0]
    L = float(s[-1])
    if L <= 0:
        return None
    h = float(np.median(np.diff(s)))
    grid = np.logspace(math.log10(0.5 * h), math.log10(1e3 * L), 240)
    rss = _rss(s, a, grid)
    j = int(np.nanargmin(rss))
    if j == grid.size - 1:
        T = math.inf          # no decay visible in the window: a straight line fits as well
    else:
        lo, hi = math.log(grid[max(j - 1, 0)]), math.log(grid[min(j + 1, grid.size - 1)])
        g = (math.sqrt(5) - 1) / 2
        x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
        f1, f2 = _rss(s, a, np.exp([x1]))[0], _rss(s, a, np.exp([x2]))[0]
        for _ in range(60):
            if f1 < f2:
                hi, x2, f2 = x2, x1, f1
                x1 = hi - g * (hi - lo)
                f1 = _rss(s, a, np.exp([x1]))[0]
            else:
                lo, x1, f1 = x1, x2, f2
                x2 = lo + g * (hi - lo)
                f2 = _rss(s, a, np.exp([x2]))[0]
        T = math.exp(0.5 * (lo + hi))
    if not math.isfinite(T):
        return {"t0": float(t[0]), "A_inf": math.inf, "c": math.nan, "T": math.inf,
                "err": math.inf}
    e = np.exp(-s / T)
    M = np.column_stack([np.ones_like(e), -e])
    (A_inf, c), *_ = np.linalg.lstsq(M, a, rcond=None)
    resid = a - (A_inf - c * e)
    n = s.size
    J = np.column_stack([np.ones_like(e), -e, -c * e * s / T ** 2])
    s2 = float(np.dot(resid, resid)) / max(n - 3, 1)
    try:
        cov = s2 * np.linalg.inv(J.T @ J)
        err = math.sqrt(max(float(cov[0, 0]), 0.0))
    except np.linalg.LinAlgError:
        err = math.inf
    return {"t0": float(t[0]), "A_inf": float(A_inf), "c": float(c), "T": T, "err": err}


def _rss(s, a, Ts):
    """Residual sum of squares of the best linear (A_inf, c) for each T in ``Ts``."""
    E = np.exp(-s[None, :] / np.asarray(Ts)[:, None])
    n = s.size
    Se, See = E.sum(1), (E * E).sum(1)
    Sa, Sea = a.sum(), E @ a
    det = n * See - Se * Se
    with np.errstate(divide="ignore", invalid="ignore"):
        A0 = (See * Sa - Se * Sea) / det
        b = (n * Sea - Se * Sa) / det
    r = a[None, :] - A0[:, None] - b[:, None] * E
    out = (r * r).sum(1)
    out[~(np.abs(det) > 1e-12 * n * n)] = np.inf
    return out
