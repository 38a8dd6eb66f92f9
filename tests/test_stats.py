"""lanegame.stats against known answers: Student-t half-widths (and their coverage), paired
verdicts, Holm's correction, TOST equivalence and the drives that decide it, and the
stratified bootstrap."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sps

from lanegame.stats import (
    check_replicates,
    drives_to_decide,
    holm,
    paired,
    paired_verdict,
    stratified_bootstrap,
    t_half,
    tost,
    welch_half,
)


def test_t_half_known_answers():
    # sd of 1..4 is sqrt(5/3); t_{0.975,3} = 3.182446 (tables)
    assert t_half([1, 2, 3, 4]) == pytest.approx(3.182446 * math.sqrt(5 / 3) / 2, rel=1e-6)
    # n = 2: t_{0.975,1} = 12.7062
    assert t_half([0.0, 1.0]) == pytest.approx(12.7062 * math.sqrt(0.5) / math.sqrt(2),
                                               rel=1e-5)
    assert math.isnan(t_half([1.0]))
    x = np.arange(12.0).reshape(4, 3)
    np.testing.assert_allclose(t_half(x, axis=0), [t_half(x[:, j]) for j in range(3)])


@pytest.mark.parametrize("n", [4, 20])
def test_coverage_of_the_t_interval(n):
    # 2,000 synthetic experiments of n replicates with a known mean: the t interval covers
    # about 95% (>= 93%); at n = 4 the normal-quantile interval covers only about 86%
    rng = np.random.default_rng(12345)
    mu = 0.3
    x = rng.normal(mu, 0.1, size=(2000, n))
    m = x.mean(axis=1)
    half = t_half(x, axis=1)
    cover = np.mean(np.abs(m - mu) <= half)
    assert cover >= 0.93
    normal = np.mean(np.abs(m - mu) <= 1.96 * x.std(axis=1, ddof=1) / math.sqrt(n))
    if n == 4:
        assert normal < 0.9 < cover
    # skewed per-drive rates (a collision count per drive): the t interval still >= 93%
    y = rng.poisson(3.0, size=(2000, n)) / 100.0
    cover_y = np.mean(np.abs(y.mean(axis=1) - 0.03) <= t_half(y, axis=1))
    assert cover_y >= 0.93


def test_paired_interval_and_verdicts():
    a = np.array([1.0, 2.0, 3.0])
    b = np.array([0.0, 1.0, 2.5])
    r = paired(a, b)
    d = a - b
    half = sps.t.ppf(0.975, 2) * d.std(ddof=1) / math.sqrt(3)
    assert r.diff == pytest.approx(d.mean()) and r.n == 3
    assert (r.low, r.high) == pytest.approx((d.mean() - half, d.mean() + half))
    assert r.verdict == "better" and r.p_worse > 0.95
    assert paired(b, a).verdict == "worse" and paired(b, a).p_worse < 0.05
    assert paired_verdict(-0.1, 0.2) == "tied"
    assert paired_verdict(-0.004, 0.006, margin=0.01) == "equivalent"
    assert paired_verdict(-0.004, 0.016, margin=0.01) == "tied"
    assert paired_verdict(math.nan, math.nan) == "undecided"
    assert paired(a[:1], b[:1]).verdict == "undecided"
    with pytest.raises(ValueError, match="one length"):
        paired(a, b[:2])


def test_welch_half_against_scipy_and_pairing():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0.0, 1.0, 6), rng.normal(0.5, 2.0, 9)
    # scipy's Welch test (equal_var=False) gives the same interval
    ci = sps.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert welch_half(a, b) == pytest.approx((ci.high - ci.low) / 2, rel=1e-12)
    # equal variances and sizes: df = 2 (n - 1), half = t sqrt(2 s^2 / n)
    x, y = np.array([1.0, 2.0, 3.0]), np.array([2.0, 3.0, 4.0])
    assert welch_half(x, y) == pytest.approx(sps.t.ppf(0.975, 4) * math.sqrt(2 / 3))
    # shared noise: the paired interval is far narrower than the unpaired one
    noise = rng.normal(0.0, 1.0, 20)
    p = paired(noise + 0.1 + rng.normal(0, 0.05, 20), noise)
    assert (p.high - p.low) / 2 < 0.2 * welch_half(noise + 0.1, noise)
    assert math.isnan(welch_half(x[:1], y)) and math.isnan(welch_half(x * 0, y * 0))


def test_holm_known_answer():
    # sorted 0.005, 0.01, 0.03, 0.04 -> x4, x3, x2, x1 = 0.02, 0.03, 0.06, 0.04 -> monotone
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    out = holm([0.2, math.nan, 0.01])
    assert math.isnan(out[1]) and out[2] == pytest.approx(0.02) and out[0] == pytest.approx(0.2)
    assert holm([0.9, 0.8]).max() <= 1.0


def test_tost_verdicts_and_drives():
    rng = np.random.default_rng(0)
    target = 0.10
    close = target + rng.normal(0, 0.001, 20)
    e = tost(close, target, 0.02)
    assert e.verdict == "equivalent" and e.p < 0.05 and e.drives == 0
    assert target - 0.02 < e.low < e.high < target + 0.02
    far = target + 0.1 + rng.normal(0, 0.001, 20)
    assert tost(far, target, 0.02).verdict == "different"
    noisy = target + 0.005 + np.array([-0.05, 0.05, -0.03, 0.03])
    e = tost(noisy, target, 0.02)
    assert e.verdict == "inconclusive" and e.drives > 4
    # the drives named decide the test at the observed spread and difference
    sd = noisy.std(ddof=1)
    n = e.drives
    half = sps.t.ppf(0.95, n - 1) * sd / math.sqrt(n)
    assert half < 0.02 - 0.005
    assert sps.t.ppf(0.95, n - 2) * sd / math.sqrt(n - 1) >= 0.02 - 0.005
    assert drives_to_decide(sd, 0.02, 0.02) == -1  # exactly at the margin: never decided
    assert drives_to_decide(0.01, 0.05, 0.02) >= 2  # the "different" side
    assert tost([0.1], 0.1, 0.02).verdict == "undecided"
    # a zero-variance sample decides on the floor (the rule of three)
    zero = np.zeros(4)
    assert tost(zero, 0.0005, 0.002, floor=0.0).verdict == "equivalent"
    assert tost(zero, 0.0005, 0.002, floor=0.01).verdict == "inconclusive"


def test_stratified_bootstrap():
    rng = np.random.default_rng(1)
    strata = [rng.normal(m, 0.1, 10) for m in (0.0, 1.0, 2.0)]
    v, lo, hi = stratified_bootstrap(strata, rng=np.random.default_rng(0))
    assert v == pytest.approx(np.mean([s.mean() for s in strata]))
    assert lo < v < hi
    # strata are resampled within themselves: the interval is about as wide as the mean of
    # three means with sd 0.1/sqrt(10) each (width 2 x 1.96 x 0.1/sqrt(30)), far narrower
    # than resampling across roads would give
    assert hi - lo < 0.2
    # one stratum: the percentile interval of scipy's own bootstrap of the mean
    one = strata[0]
    v1, lo1, hi1 = stratified_bootstrap([one], rng=np.random.default_rng(0))
    ref = sps.bootstrap((one,), np.mean, n_resamples=2000, method="percentile",
                        rng=np.random.default_rng(0))
    assert (lo1, hi1) == pytest.approx((ref.confidence_interval.low,
                                        ref.confidence_interval.high))
    # single-value strata enter unresampled; no spread at all: a point
    v2, lo2, hi2 = stratified_bootstrap([[1.0], [3.0, 3.0]])
    assert (v2, lo2, hi2) == (2.0, 2.0, 2.0)
    assert math.isnan(stratified_bootstrap([[1.0], [2.0]])[1])


def test_check_replicates():
    assert check_replicates(2) == 2
    with pytest.raises(ValueError, match="at least 2"):
        check_replicates(1)
