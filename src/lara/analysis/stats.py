"""Student t statistics for claims paired by seed: the t distribution, the paired t-test, TOST.

Written out here (math only) rather than taken from scipy: the test needs the t CDF and its
quantile and nothing else, and scipy is not a dependency of the project. The CDF comes from the
regularized incomplete beta function, evaluated by its continued fraction (Numerical Recipes,
2nd ed., section 6.4, modified Lentz); the quantile inverts the CDF by bisection.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass


def incomplete_beta(a: float, b: float, x: float) -> float:
    """The regularized incomplete beta function I_x(a, b), for a, b > 0 and 0 <= x <= 1."""
    if not (a > 0 and b > 0 and 0.0 <= x <= 1.0):
        raise ValueError(f"incomplete_beta needs a, b > 0 and 0 <= x <= 1, got a={a}, b={b}, x={x}")
    if x in (0.0, 1.0):
        return x
    log_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    # The continued fraction converges fast for x below (a + 1) / (a + b + 2); above, use the symmetry
    # I_x(a, b) = 1 - I_{1-x}(b, a).
    if x < (a + 1) / (a + b + 2):
        return math.exp(log_front) * _beta_fraction(a, b, x) / a
    return 1.0 - math.exp(log_front) * _beta_fraction(b, a, 1.0 - x) / b


def _beta_fraction(a: float, b: float, x: float, max_terms: int = 500, eps: float = 1e-15) -> float:
    tiny = 1e-300  # keeps a denominator off zero (Lentz)
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, max_terms + 1):
        for numerator in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),  # even step
                          -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):  # odd step
            d = 1.0 + numerator * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + numerator / c
            c = c if abs(c) > tiny else tiny
            h *= c * d
        if abs(c * d - 1.0) < eps:
            return h
    raise ArithmeticError(f"incomplete beta continued fraction did not converge (a={a}, b={b}, x={x})")


def t_cdf(t: float, df: float) -> float:
    """P(T <= t) for Student's t with `df` degrees of freedom (t may be +-inf)."""
    if df <= 0:
        raise ValueError(f"degrees of freedom must be > 0, got {df}")
    if math.isinf(t):
        return 1.0 if t > 0 else 0.0
    tail = 0.5 * incomplete_beta(df / 2, 0.5, df / (df + t * t))  # P(T > |t|)
    return 1.0 - tail if t > 0 else tail


def t_two_sided_p(t: float, df: float) -> float:
    """P(|T| >= |t|), straight from the incomplete beta (no 1 - cdf cancellation for large t)."""
    if math.isinf(t):
        return 0.0
    return incomplete_beta(df / 2, 0.5, df / (df + t * t))


def t_quantile(p: float, df: float) -> float:
    """The t with P(T <= t) = p: t_quantile(0.975, 2) = 4.302653."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"a quantile needs 0 < p < 1, got {p}")
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:  # bracket: the CDF is increasing
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


def _t_statistic(numerator: float, se: float) -> float:
    # Identical differences have no spread: the statistic is infinite unless there is no effect.
    if se > 0:
        return numerator / se
    return 0.0 if numerator == 0 else math.copysign(math.inf, numerator)


@dataclass(frozen=True)
class PairedTest:
    """The mean of paired differences and the two-sided p of H0: mean 0 (Student t, n - 1 dof)."""

    n: int
    mean: float
    sd: float  # sample std of the differences
    p: float

    @property
    def se(self) -> float:
        return self.sd / math.sqrt(self.n)

    def interval(self, confidence: float = 0.95) -> tuple[float, float]:
        """The confidence interval of the mean difference: mean +- t_{(1+c)/2, n-1} se."""
        half = t_quantile(0.5 + confidence / 2, self.n - 1) * self.se
        return self.mean - half, self.mean + half


def paired_t(differences: list[float]) -> PairedTest:
    """Student's paired t-test on the differences (one per seed)."""
    n = len(differences)
    if n < 2:
        raise ValueError(f"a paired t-test needs 2 or more differences, got {n}")
    mean, sd = statistics.fmean(differences), statistics.stdev(differences)
    return PairedTest(n, mean, sd, t_two_sided_p(_t_statistic(mean, sd / math.sqrt(n)), n - 1))


def tost_p(test: PairedTest, margin: float) -> float:
    """Two one-sided tests of equivalence within +-margin: the larger of the p-values of
    H0: mean <= -margin and H0: mean >= +margin. Below alpha exactly when the (1 - 2 alpha)
    confidence interval lies inside (-margin, +margin)."""
    if margin <= 0:
        raise ValueError(f"an equivalence margin must be > 0, got {margin}")
    df = test.n - 1
    p_above_lower = 1.0 - t_cdf(_t_statistic(test.mean + margin, test.se), df)
    p_below_upper = t_cdf(_t_statistic(test.mean - margin, test.se), df)
    return max(p_above_lower, p_below_upper)


def holm_adjusted(ps: list[float | None]) -> list[float | None]:
    """Holm's step-down adjustment of a family of p-values (None: a claim without a test, left out
    of the family). Adjusted p_(i) = max over j <= i of min(1, (m - j + 1) p_(j)), in ascending
    order of p; an adjusted p below alpha keeps the family-wise error rate at alpha, for any
    dependence between the tests (Holm 1979)."""
    tested = sorted((p, i) for i, p in enumerate(ps) if p is not None)
    adjusted: list[float | None] = [None] * len(ps)
    running = 0.0
    for rank, (p, i) in enumerate(tested):
        running = max(running, min(1.0, (len(tested) - rank) * p))
        adjusted[i] = running
    return adjusted
