"""Statistics: confidence intervals, paired tests, verdicts, effect sizes, the noise interaction."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats


ALPHA = 0.05


# ----------------------------------------------------------------------------- statistics
def mean_ci(x, signed: bool | None = None) -> tuple[float, float, float, int]:
    """Mean over seeds and a 95 % interval that respects the bound of the quantity (see CI_RULE).

    ``signed``: whether the quantity can be negative (a difference, a bias); None infers it from the
    values (any negative value: signed). Every metric the harness reports is non-negative (errors,
    IoU, times, rates, ratios), and a t-interval around a few positive values can reach below zero.
    """
    x = np.asarray(pd.to_numeric(pd.Series(x), errors="coerce").dropna(), float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return (math.nan, math.nan, math.nan, 0)
    m = float(x.mean())
    if n < 2:
        return (m, math.nan, math.nan, n)
    if signed is None:
        signed = bool((x < 0).any())
    t = float(stats.t.ppf(0.975, n - 1))
    if signed:
        h = t * float(x.std(ddof=1)) / math.sqrt(n)
        return (m, m - h, m + h, n)
    if (x > 0).all():  # Cox's interval for the mean of a log-normal quantity: t on the log scale
        y = np.log(x)
        s2 = float(y.var(ddof=1))
        centre = float(y.mean()) + s2 / 2
        half = t * math.sqrt(s2 / n + s2 * s2 / (2 * (n - 1)))
        return (m, min(math.exp(centre - half), m), max(math.exp(centre + half), m), n)
    # some values are exactly 0 (a rate that never happened): percentile bootstrap of the mean, seeded
    res = stats.bootstrap((x,), np.mean, n_resamples=9999, method="percentile", confidence_level=0.95,
                          random_state=np.random.default_rng(0))
    return (m, float(res.confidence_interval.low), float(res.confidence_interval.high), n)


CI_RULE = ("Intervals are 95 % intervals of the mean over seeds. For the non-negative quantities reported here "
           "(errors, IoU, times, rates, ratios) they respect the bound at zero: Cox's t-interval on the log scale "
           "(for the mean of a log-normal quantity) when every value is positive, a percentile bootstrap of the mean "
           "(9999 resamples, seeded) when some are zero; a quantity that can be negative gets Student's t. With "
           "three seeds these intervals are wide: they say how far the seeds disagree.")


def fmt_ci(x, digits=3) -> str:
    m, lo, hi, n = mean_ci(x)
    if n == 0:
        return "-"
    if n < 2 or not np.isfinite(lo):
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def paired(df, metric, a, b, keys=("dataset", "sensor", "seed", "p_particles", "noise")):
    """Paired samples of ``metric`` for estimators a and b matched on ``keys``."""
    if metric not in df:  # no run measured it (no relations in the frames run, say)
        return np.zeros(0), np.zeros(0)
    keys = [k for k in keys if k in df]
    A = df[df["estimator"] == a].set_index(keys)[metric]
    B = df[df["estimator"] == b].set_index(keys)[metric]
    A = A[~A.index.duplicated()]
    B = B[~B.index.duplicated()]
    j = A.index.intersection(B.index)
    x = pd.to_numeric(A.loc[j], errors="coerce").to_numpy(float)
    y = pd.to_numeric(B.loc[j], errors="coerce").to_numpy(float)
    ok = np.isfinite(x) & np.isfinite(y)
    return x[ok], y[ok]


def wilcoxon(x, y) -> float:
    if len(x) < 2 or np.allclose(x, y):
        return math.nan
    try:
        return float(stats.wilcoxon(x, y).pvalue)
    except ValueError:
        return math.nan


MIN_EFFECT = 0.10  # the smallest relative effect a "supported" or "contradicted" verdict needs


def hodges_lehmann(x, y) -> float:
    """The Hodges-Lehmann estimate of the shift of x against y: the median of the Walsh averages of
    the paired differences, the effect estimate that goes with the signed-rank test."""
    d = np.asarray(x, float) - np.asarray(y, float)
    if len(d) == 0:
        return math.nan
    i, j = np.triu_indices(len(d))
    return float(np.median((d[i] + d[j]) / 2.0))


def relative_effect(x, y) -> float:
    """The Hodges-Lehmann shift relative to the comparison's median size (NaN when the comparison's
    values are all zero)."""
    y = np.asarray(y, float)
    if len(y) == 0:
        return math.nan
    scale = float(np.median(np.abs(y)))
    return hodges_lehmann(x, y) / scale if scale > 0 else math.nan


def verdict(x, y, lower_is_better=True) -> tuple[str, float]:
    """'supported' when x beats y significantly by a relevant margin, 'contradicted' when y beats x
    so, 'negligible' when the difference is significant but smaller than MIN_EFFECT of y's size,
    else 'not significant'.

    The direction is the signed-rank test's own (the sign of the rank-biserial correlation, the
    balance of positive and negative ranks), not the median of the differences: the two can
    disagree (many tiny gains against fewer large losses), and a significant test then speaks for
    the ranks."""
    p = wilcoxon(x, y)
    if not np.isfinite(p) or p >= ALPHA:
        return "not significant", p
    rel = relative_effect(x, y)
    if np.isfinite(rel) and abs(rel) < MIN_EFFECT:
        return "negligible", p
    r = rank_biserial(x, y)
    better = r < 0 if lower_is_better else r > 0
    return ("supported" if better else "contradicted"), p


VERDICT_RULE = ("A claim is 'supported' when a two-sided Wilcoxon signed-rank test on the paired runs gives p < 0.05, "
                "the signed ranks go the claim's way (the sign of r) and the effect is relevant: the Hodges-Lehmann shift (the "
                "median of the Walsh averages of the paired differences, the estimate that goes with the signed-rank test) "
                f"is at least {MIN_EFFECT:.0%} of the comparison's median (the relative effect); "
                "'contradicted' when the same holds the other way; 'negligible' when p < 0.05 but the relative effect is "
                f"under {MIN_EFFECT:.0%}; 'not significant' otherwise. The effect sizes are the median paired difference, "
                "the relative effect and the matched-pairs rank-biserial correlation r (from -1 to 1; positive: the first "
                "estimator has the larger values).")


def rank_biserial(x, y) -> float:
    """Matched-pairs rank-biserial correlation of x - y: (sum of positive ranks - sum of negative) / total."""
    d = np.asarray(x, float) - np.asarray(y, float)
    d = d[d != 0]
    if len(d) == 0:
        return math.nan
    r = stats.rankdata(np.abs(d))
    return float((r[d > 0].sum() - r[d < 0].sum()) / r.sum())


def _level(noise) -> tuple[str, float]:
    kind, _, lvl = str(noise).partition(":")
    try:
        return kind, float(lvl) if lvl else math.nan
    except ValueError:
        return kind, math.nan


def degradation_slopes(df, estimator, metric="ate_rmse", family="gaussian",
                       keys=("dataset", "sensor", "seed", "p_particles")) -> pd.Series:
    """Least-squares slope of ``metric`` against the noise level of ``family`` for each run group
    (scene, sensor, seed, N) of ``estimator`` that has at least two levels."""
    d = df[(df["estimator"] == estimator) & (df["status"] == "ok")].copy()
    if d.empty or "noise" not in d:
        return pd.Series(dtype=float)
    lv = d["noise"].map(_level)
    d = d[lv.map(lambda v: v[0] == family and np.isfinite(v[1]))]
    if d.empty:
        return pd.Series(dtype=float)
    d["_lvl"] = d["noise"].map(lambda v: _level(v)[1])
    keys = [k for k in keys if k in d]
    out = {}
    for key, g in d.groupby(keys, dropna=False):
        g = g[np.isfinite(pd.to_numeric(g[metric], errors="coerce"))]
        if g["_lvl"].nunique() >= 2:
            out[key] = float(np.polyfit(g["_lvl"].to_numpy(float), g[metric].to_numpy(float), 1)[0])
    return pd.Series(out, dtype=float)


def interaction_verdict(df, a, b, metric="ate_rmse", family="gaussian") -> dict:
    """Whether ``a`` degrades less than ``b`` as the noise level grows: the interaction of estimator
    and level, tested on the paired per-group slopes (a's slope against b's), not as two separate
    tests at each level."""
    sa, sb = degradation_slopes(df, a, metric, family), degradation_slopes(df, b, metric, family)
    j = sa.index.intersection(sb.index)
    x, y = sa.loc[j].to_numpy(float), sb.loc[j].to_numpy(float)
    v, p = verdict(x, y, lower_is_better=True) if len(j) else ("not tested", math.nan)
    return {"verdict": v, "p": p, "pairs": int(len(j)), "median_slope_a": float(np.median(x)) if len(j) else math.nan,
            "median_slope_b": float(np.median(y)) if len(j) else math.nan,
            "median_difference": float(np.median(x - y)) if len(j) else math.nan,
            "relative": relative_effect(x, y) if len(j) else math.nan,
            "r": rank_biserial(x, y) if len(j) else math.nan}
