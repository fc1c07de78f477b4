"""Summary statistics of trial records: mean, std, 95 % intervals (Wilson for rates)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import stats as st


def wilson(successes: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion."""
    if n == 0:
        return (0.0, 1.0)
    ci = st.binomtest(int(successes), int(n)).proportion_ci(confidence_level=level,
                                                              method="wilson")
    return (float(ci.low), float(ci.high))


def mean_ci(x: Sequence[float], level: float = 0.95) -> dict:
    """Mean, sample std and the t-interval of the mean (NaNs when fewer than two values)."""
    a = np.asarray(x, float)
    n = len(a)
    if n == 0:
        return dict(n=0, mean=math.nan, std=math.nan, lo=math.nan, hi=math.nan)
    mean = float(a.mean())
    if n < 2:
        return dict(n=n, mean=mean, std=math.nan, lo=math.nan, hi=math.nan)
    std = float(a.std(ddof=1))
    half = float(st.t.ppf(0.5 + level / 2, n - 1)) * std / math.sqrt(n)
    return dict(n=n, mean=mean, std=std, lo=mean - half, hi=mean + half)


def summarize(records: list[dict]) -> dict:
    """The paper's columns over trial records, plus contacts, path length, restarts, waits.

    Success rate over all trials (Wilson interval); time to goal, path length over the
    successful trials (as the paper reports times); counts over all trials.
    """
    n = len(records)
    ok = [r for r in records if r["success"]]
    out = {"trials": n, "successes": len(ok)}
    rate = len(ok) / n if n else math.nan
    lo, hi = wilson(len(ok), n)
    out["success_rate"] = dict(mean=rate, lo=lo, hi=hi)
    out["time_s"] = mean_ci([r["time_s"] for r in ok])
    out["path_length"] = mean_ci([r["path_length"] for r in ok])
    for k in ("collision_checks", "nn_lookups", "contacts", "restarts", "waited_ticks"):
        out[k] = mean_ci([r[k] for r in records])
    return out
