"""Summary statistics of trial records: mean, std and 95 % intervals.

- Success rates: Wilson score intervals.
- Counts (collision checks, nearest-neighbour lookups, contacts, restarts, waited ticks):
  BCa bootstrap intervals of the mean (:func:`count_ci`; percentile bootstrap where BCa is
  undefined). A bootstrap mean of non-negative values is never negative, so the interval
  stays in range, and a fixed resampling seed makes it deterministic (byte-identical reruns).
- Times and path lengths: t intervals of the mean (:func:`mean_ci`), comparable with the
  published mean ± 1.96 std / sqrt(n).

Fewer than two values give NaN intervals (no values: NaN mean too).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np
from scipy import stats as st

COUNTS = ("collision_checks", "nn_lookups", "contacts", "restarts", "waited_ticks")
RESAMPLES = 9999  # bootstrap resamples of count intervals
BOOTSTRAP_SEED = 0  # fixed: the same values always give the same interval


def wilson(successes: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion."""
    if n == 0:
        return (0.0, 1.0)
    ci = st.binomtest(int(successes), int(n)).proportion_ci(confidence_level=level,
                                                              method="wilson")
    return (float(ci.low), float(ci.high))


def _moments(a: np.ndarray) -> dict | None:
    """``n, mean, std`` and NaN bounds when there are fewer than two values, else None."""
    n = len(a)
    if n == 0:
        return dict(n=0, mean=math.nan, std=math.nan, lo=math.nan, hi=math.nan)
    if n < 2:
        return dict(n=n, mean=float(a.mean()), std=math.nan, lo=math.nan, hi=math.nan)
    return None


def mean_ci(x: Sequence[float], level: float = 0.95) -> dict:
    """Mean, sample std and the t-interval of the mean (NaNs when fewer than two values)."""
    a = np.asarray(x, float)
    if (few := _moments(a)) is not None:
        return few
    n = len(a)
    mean = float(a.mean())
    std = float(a.std(ddof=1))
    half = float(st.t.ppf(0.5 + level / 2, n - 1)) * std / math.sqrt(n)
    return dict(n=n, mean=mean, std=std, lo=mean - half, hi=mean + half)


def count_ci(x: Sequence[float], level: float = 0.95, resamples: int = RESAMPLES,
             seed: int = BOOTSTRAP_SEED) -> dict:
    """Mean, sample std and a BCa bootstrap interval of the mean of non-negative counts.

    The interval lies inside ``[min(x), max(x)]``, so it never goes below 0 for counts.
    Resampling uses a fixed seed: the same values give the same interval on every run. Where
    BCa is undefined (e.g. a jackknife without spread) the percentile interval is used; all
    values equal give the degenerate interval ``[v, v]``.
    """
    a = np.asarray(x, float)
    if (few := _moments(a)) is not None:
        return few
    mean, std = float(a.mean()), float(a.std(ddof=1))
    if a.min() == a.max():
        return dict(n=len(a), mean=mean, std=std, lo=mean, hi=mean)
    lo = hi = math.nan
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # degenerate BCa: NaN, then the percentile one
            ci = st.bootstrap((a,), np.mean, n_resamples=resamples, confidence_level=level,
                              method=method, random_state=np.random.default_rng(seed),
                              vectorized=True, axis=-1).confidence_interval
        lo, hi = float(ci.low), float(ci.high)
        if math.isfinite(lo) and math.isfinite(hi):
            break
    # Floating-point guard: the bootstrap means of values in [min, max] lie in [min, max].
    lo, hi = max(lo, float(a.min())), min(hi, float(a.max()))
    return dict(n=len(a), mean=mean, std=std, lo=lo, hi=hi)


def summarize(records: list[dict]) -> dict:
    """The paper's columns over trial records, plus contacts, path length, restarts, waits.

    Success rate over all trials (Wilson interval); time to goal, path length over the
    successful trials (as the paper reports times; t intervals); counts over all trials
    (bootstrap intervals, :func:`count_ci`).
    """
    n = len(records)
    ok = [r for r in records if r["success"]]
    out = {"trials": n, "successes": len(ok)}
    rate = len(ok) / n if n else math.nan
    lo, hi = wilson(len(ok), n)
    out["success_rate"] = dict(mean=rate, lo=lo, hi=hi)
    out["time_s"] = mean_ci([r["time_s"] for r in ok])
    out["path_length"] = mean_ci([r["path_length"] for r in ok])
    for k in COUNTS:
        out[k] = count_ci([r[k] for r in records])
    return out
