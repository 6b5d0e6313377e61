"""The A_full reference's time series, window by window: the extrapolated limit of the overlap
(Aitken) and its estimated error, the windows still to run, and the same model time of two
blow-ups (the ladder's stop)."""

import math

MAX_CORRECTION = 0.02  # accept once the extrapolated remainder is below 2 % of the value ...
SAME_TIME = 0.02       # blow-ups this close (relative, plus a coarse step) are at the same time


def same_time(t1, t2, dt1):
    """Whether blow-ups at model times ``t1`` (step ``dt1``) and ``t2`` (a smaller step) are at
    the same time: within SAME_TIME of the later one plus one step ``dt1`` (the finite check
    runs after each step, so each time is known to a step).  Measured: the model's own blow-up
    (alpha 8, r_p 5, grid [48, 48, 64] at dx 0.8, `pixel` fields, the reference started one
    particle volume above V0) at t = 23.12 s at dt 0.02 and 23.08 s at dt 0.01
    (0.17 % apart); a step-size one (the demo's reference) at 4.0 s at dt 0.8 and 2.8 s at dt
    0.4 (30 % apart; 3.2 s and 2.0 s with the former start: it takes a few steps, whatever
    their size).  2 % lies a factor of about 10 from each."""
    if t1 is None or t2 is None:
        return False
    return abs(t1 - t2) <= SAME_TIME * max(t1, t2) + dt1


def limit_error(limits):
    """Estimated error of the last extrapolated limit, from the extrapolated limits of the
    successive windows: the last change plus the geometric tail of those to come,
    |d_n| / (1 - q), q = |d_n / d_(n-1)| (at most 0.9); infinite before two changes are known."""
    finite = [v for v in limits if math.isfinite(v)]
    if len(finite) < 3:
        return math.inf
    d1, d2 = finite[-2] - finite[-3], finite[-1] - finite[-2]
    if d2 == 0.0:
        return 0.0
    q = min(abs(d2 / d1), 0.9) if d1 != 0.0 else 0.9
    return abs(d2) / (1.0 - q)


def extrapolate(values):
    """Aitken extrapolation of an exponential approach from the last three samples.

    Returns (limit, limit - last).  With fewer than three samples, or increments that do not
    shrink geometrically (ratio outside (0, 0.95)), the remainder is infinite (not converged),
    unless the last increment is already zero.
    """
    if len(values) < 3:
        return values[-1], math.inf
    d1, d2 = values[-2] - values[-3], values[-1] - values[-2]
    if d2 == 0.0:
        return values[-1], 0.0
    r = d2 / d1 if d1 != 0.0 else math.inf
    if not 0.0 < r < 0.95:
        return values[-1], math.inf
    corr = d2 * r / (1.0 - r)
    return values[-1] + corr, corr


def windows_left(values):
    """Windows until the extrapolated remainder falls below MAX_CORRECTION of the value, for
    the geometric approach of the last three samples; None where that is not yet seen."""
    value, corr = extrapolate(values)
    if not math.isfinite(corr):
        return None
    if abs(corr) <= MAX_CORRECTION * abs(value):
        return 0
    r = (values[-1] - values[-2]) / (values[-2] - values[-3])
    return math.ceil(math.log(MAX_CORRECTION * abs(value) / abs(corr)) / math.log(r))


