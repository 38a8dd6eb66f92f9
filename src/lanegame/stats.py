"""The statistics behind every verdict lanegame prints (docs/model.md section 9): Student-t
half-widths, paired t intervals and their verdicts, the Holm correction, two one-sided tests
(TOST) of equivalence against an exact value, and stratified bootstrap aggregates across roads
(rliable, Agarwal et al. 2021). Imports numpy and scipy only, so the pipeline (which computes)
and the report (which states) use the same functions.

Conventions: a *sample* is a 1-d array of per-replicate values (one per drive); intervals are
two-sided at ``level`` (default 0.95) unless named otherwise; a sample of fewer than two values
has no interval (NaN), and no verdict built on a NaN interval counts as a win or a loss.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .seeds import generator


def _sps():
    """``scipy.stats``, imported when an interval is first computed: it takes about a second
    to import, and every command imports this module (through the grid's simulator), so a
    module-level import would put that second on ``lanegame --help`` and every refusal."""
    from scipy import stats

    return stats

__all__ = [
    "MIN_REPLICATES", "Equivalence", "Paired", "check_replicates", "drives_to_decide",
    "holm", "mean_half", "paired", "paired_verdict", "stratified_bootstrap", "t_half",
    "tost", "welch_half",
]

#: An interval needs at least two drives (one gives no spread).
MIN_REPLICATES = 2


def check_replicates(n: int, what: str = "replicates") -> int:
    """``n`` as an int, or a ``ValueError`` when it is below :data:`MIN_REPLICATES`."""
    n = int(n)
    if n < MIN_REPLICATES:
        raise ValueError(f"{what} must be at least {MIN_REPLICATES} (got {n}): a confidence "
                         f"interval needs at least two drives")
    return n


def t_half(x, level: float = 0.95, axis: int = 0) -> np.ndarray | float:
    """Half-width of the Student-t interval of the mean of ``x`` along ``axis``:
    ``t_{(1+level)/2, n-1} sd / sqrt(n)`` (sd with ddof=1). NaN when ``n < 2``. A float for a
    1-d ``x``, else an array without ``axis``."""
    x = np.asarray(x, dtype=float)
    n = x.shape[axis]
    if n < 2:
        out = np.full(np.delete(x.shape, axis), np.nan) if x.ndim > 1 else np.nan
        return out if x.ndim > 1 else float("nan")
    q = _sps().t.ppf(0.5 + level / 2, n - 1)
    h = q * x.std(axis=axis, ddof=1) / math.sqrt(n)
    return float(h) if np.ndim(h) == 0 else h


def mean_half(x, level: float = 0.95) -> tuple[float, float]:
    """(mean, :func:`t_half`) of a 1-d sample."""
    x = np.asarray(x, dtype=float)
    half = t_half(x, level)
    assert isinstance(half, float)  # t_half of a 1-d sample is a float
    return float(x.mean()) if x.size else float("nan"), half


@dataclass(frozen=True)
class Paired:
    """A paired comparison of ``a`` against ``b`` (replicate j of one against replicate j of
    the other): ``diff`` the mean of ``a_j - b_j``, ``low``/``high`` its t interval, ``n``
    the pairs, ``p_worse`` the one-sided p-value of "``a`` is worse" (H0: mean difference
    >= 0, H1: < 0; NaN without an interval), ``verdict`` from :func:`paired_verdict`."""

    diff: float
    low: float
    high: float
    n: int
    p_worse: float
    verdict: str


def paired_verdict(low: float, high: float, margin: float = 0.0) -> str:
    """``better`` (low > 0), ``worse`` (high < 0), ``equivalent`` (the interval holds 0 and
    lies inside ``[-margin, margin]``), ``tied`` (it holds 0, but not inside the margin), or
    ``undecided`` when there is no interval (NaN: fewer than two pairs)."""
    if not (np.isfinite(low) and np.isfinite(high)):
        return "undecided"
    if low > 0:
        return "better"
    if high < 0:
        return "worse"
    if margin > 0 and -margin <= low and high <= margin:
        return "equivalent"
    return "tied"


def paired(a, b, margin: float = 0.0, level: float = 0.95) -> Paired:
    """The paired t interval of ``a - b`` (1-d, same length: common random numbers make
    replicate j of both meet the same traffic) and its verdict (:func:`paired_verdict`)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples must be 1-d of one length, got {a.shape} and "
                         f"{b.shape}")
    d = a - b
    n = d.size
    mean, half = mean_half(d, level)
    low, high = mean - half, mean + half
    p = float("nan")
    if n >= 2:
        sd = d.std(ddof=1)
        if sd > 0:
            p = float(_sps().t.cdf(mean / (sd / math.sqrt(n)), n - 1))
        else:
            p = 0.0 if mean < 0 else 1.0
    return Paired(mean, low, high, n, p, paired_verdict(low, high, margin))


def welch_half(a, b, level: float = 0.95) -> float:
    """Half-width of Welch's unpaired t interval of ``mean(a) - mean(b)`` (1-d samples,
    Welch-Satterthwaite degrees of freedom): what the difference's interval would be if the
    two samples met independent traffic. Against :func:`paired`'s half-width it measures
    what common random numbers gain (docs/model.md section 9). NaN when either sample has
    fewer than two values or neither has spread."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size < 2 or b.size < 2:
        return float("nan")
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    if va + vb == 0:
        return float("nan")
    df = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
    return float(_sps().t.ppf(0.5 + level / 2, df) * math.sqrt(va + vb))


def holm(p) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error control), same order as ``p``;
    NaN entries stay NaN and are not counted in the family."""
    p = np.asarray(p, dtype=float)
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = ok.size
    if m == 0:
        return out
    order = ok[np.argsort(p[ok], kind="stable")]
    adj = np.minimum(1.0, (m - np.arange(m)) * p[order])
    out[order] = np.maximum.accumulate(adj)
    return out


@dataclass(frozen=True)
class Equivalence:
    """A TOST of the mean of ``x`` against a fixed ``target`` with margin ``margin``:
    ``mean``, ``low``/``high`` the ``1 - 2 alpha`` (90%) t interval of the mean (the TOST's:
    equivalent at ``alpha`` exactly when it lies inside ``target +- margin``), ``p`` the
    TOST p-value (the larger one-sided one), ``verdict`` ``equivalent`` / ``different`` (the
    two-sided ``1 - alpha`` interval lies wholly outside ``target +- margin``) /
    ``inconclusive`` (/ ``undecided`` without an interval), and ``drives`` the drives that
    would decide an inconclusive row at the observed spread and difference (0 when decided;
    -1 when no number of drives would, the difference being exactly at the margin)."""

    mean: float
    low: float
    high: float
    p: float
    verdict: str
    drives: int


def tost(x, target: float, margin: float, alpha: float = 0.05,
         floor: float = 0.0) -> Equivalence:
    """Two one-sided t tests of H0: ``|E x - target| >= margin`` (Schuirmann 1987). ``floor``
    is a least standard error (e.g. the rule of three for a rate never observed, docs/model.md
    section 9): a sample without spread would otherwise give a zero-width interval."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 2:
        return Equivalence(float(x.mean()) if n else math.nan, math.nan, math.nan, math.nan,
                           "undecided", 0)
    mean = float(x.mean())
    se = max(float(x.std(ddof=1)) / math.sqrt(n), float(floor))
    d = mean - target
    q90 = _sps().t.ppf(1 - alpha, n - 1)
    q95 = _sps().t.ppf(1 - alpha / 2, n - 1)
    low, high = mean - q90 * se, mean + q90 * se
    if se > 0:
        t = _sps().t
        p = float(max(t.sf((d + margin) / se, n - 1), t.cdf((d - margin) / se, n - 1)))
    else:
        p = 0.0 if abs(d) < margin else 1.0
    if target - margin < low and high < target + margin:
        verdict = "equivalent"
    elif mean - q95 * se > target + margin or mean + q95 * se < target - margin:
        verdict = "different"
    else:
        verdict = "inconclusive"
    drives = 0
    if verdict == "inconclusive":
        sd = se * math.sqrt(n)
        drives = drives_to_decide(sd, abs(d), margin, alpha)
    return Equivalence(mean, low, high, p, verdict, drives)


def drives_to_decide(sd: float, gap: float, margin: float, alpha: float = 0.05,
                     limit: int = 10**7) -> int:
    """The least number of drives ``n`` that decides a TOST whose per-drive spread is ``sd``
    and whose observed distance from the target is ``gap``: equivalent when ``gap < margin``
    and ``t_{1-alpha,n-1} sd / sqrt(n) < margin - gap``; different when ``gap > margin`` and
    ``t_{1-alpha/2,n-1} sd / sqrt(n) < gap - margin``. -1 when ``gap == margin`` or more than
    ``limit`` drives would be needed."""
    room = abs(margin - gap)
    if room == 0 or not np.isfinite(sd):
        return -1
    if sd == 0:
        return MIN_REPLICATES
    one = 1 - alpha if gap < margin else 1 - alpha / 2

    def decided(n: int) -> bool:
        return _sps().t.ppf(one, n - 1) * sd / math.sqrt(n) < room

    lo, hi = 2, 4
    while not decided(hi):
        lo, hi = hi, hi * 2
        if hi > limit:
            return -1
    while lo < hi:  # the half-width falls with n: bisect the first n that decides
        mid = (lo + hi) // 2
        if decided(mid):
            hi = mid
        else:
            lo = mid + 1
    return int(hi)


def stratified_bootstrap(strata, statistic=None, level: float = 0.95,
                         n_resamples: int = 2000, rng: np.random.Generator | None = None
                         ) -> tuple[float, float, float]:
    """(point, low, high) of an aggregate across strata (roads) of per-replicate values, with
    a stratified percentile bootstrap (``scipy.stats.bootstrap``, each road's replicates
    resampled within the road, as rliable does over runs within tasks). ``strata`` is a list of
    1-d arrays; ``statistic`` maps one mean per stratum (array, strata first) to the aggregate
    (default: their mean, so every road weighs the same). Strata with one value enter
    unresampled; with no stratum of two or more, the interval is NaN."""
    strata = [np.asarray(s, dtype=float).ravel() for s in strata]
    strata = [s for s in strata if s.size]
    agg = statistic if statistic is not None else (lambda m: np.mean(m, axis=0))
    if not strata:
        return math.nan, math.nan, math.nan
    point = float(agg(np.array([s.mean() for s in strata])))
    if not any(s.size >= 2 for s in strata):
        return point, math.nan, math.nan
    if all(np.ptp(s) == 0 for s in strata):
        return point, point, point

    many = [s for s in strata if s.size >= 2]
    fixed = np.array([s.mean() for s in strata if s.size < 2])

    def stat(*samples, axis=-1):
        means = [np.mean(s, axis=axis) for s in samples]
        shape = np.shape(means[0])
        means += [np.full(shape, f) for f in fixed]
        return agg(np.stack(means))

    res = _sps().bootstrap(tuple(many), stat, n_resamples=n_resamples, confidence_level=level,
                        method="percentile", vectorized=True,
                        rng=rng if rng is not None else generator(0))
    return point, float(res.confidence_interval.low), float(res.confidence_interval.high)
