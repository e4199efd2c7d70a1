"""Score a finished run: each scorer is one function from the run's output to record columns.

``SCORERS`` is applied in order by the runner; a scorer returns the columns it can compute (none
when the dataset lacks what it needs) and may leave artefacts (a rasterised map) in
``out.artefacts`` for the result store. Every column a scorer returns needs its row in
``bench.schema.COLUMNS``: a new metric is a function here (plain maths in ``bench.score.metrics``) and
that row.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from bench.score import metrics as M


@dataclass
class RunOutput:
    """What one run produced, as the scorers see it."""

    spec: object  # the RunSpec
    dataset: object  # the Dataset
    final: np.ndarray  # (T, 3) the final trajectory (a particle filter's best ancestral path)
    online: np.ndarray  # (T, 3) the per-step estimates
    covariances: list  # per step: (3, 3) or None
    diagnostics: list[dict]  # per step (keys: algorithms.base.DIAGNOSTICS)
    own_map: object = None  # the estimator's MapEstimate, or None
    about: dict = field(default_factory=dict)  # the estimator's summary()
    artefacts: dict = field(default_factory=dict)  # filled by scorers: "map" -> (prob, spec)


Scorer = Callable[[RunOutput], dict]
SCORERS: list[Scorer] = []


def scorer(fn: Scorer) -> Scorer:
    """Register a scorer. The same function loaded again (a plugin file loaded by path and then
    imported) replaces itself instead of scoring twice."""
    key = (fn.__qualname__, fn.__code__.co_filename)
    SCORERS[:] = [f for f in SCORERS if (f.__qualname__, f.__code__.co_filename) != key]
    SCORERS.append(fn)
    return fn


def score(out: RunOutput) -> dict:
    rec: dict = {}
    for fn in SCORERS:
        rec.update(fn(out))
    return rec


@scorer
def trajectory_accuracy(out: RunOutput) -> dict:
    ds = out.dataset
    if not ds.has_ground_truth:
        return {}
    gt, final = ds.gt, out.final
    rec = {}
    for how, sfx in (("none", ""), ("se2", "_se2")):
        a = M.ate(gt, final, alignment=how)
        for s in ("rmse", "mean", "median", "max"):
            rec[f"ate{sfx}_{s}"] = a.stats[s]
    rec["ate_online_rmse"] = M.ate(gt, out.online, alignment="none").stats["rmse"]
    rec["final_error"] = float(np.hypot(*(final[-1, :2] - gt[-1, :2])))
    rec["odom_final_error"] = float(np.hypot(*(ds.odom[-1, :2] - gt[-1, :2])))
    rec["rpe_trans_rmse"] = M.rpe(gt, final, 1, "frames", "translation").stats["rmse"]
    rec["rpe_rot_rmse"] = M.rpe(gt, final, 1, "frames", "rotation").stats["rmse"]
    rec["rpe_trans_1m_rmse"] = M.rpe(gt, final, 1.0, "m", "translation").stats["rmse"]
    if any(c is not None for c in out.covariances):
        rec["nees_mean"] = M.nees(gt, out.online, out.covariances).stats["mean"]
    return rec


@scorer
def relations(out: RunOutput) -> dict:
    rel = out.dataset.relations
    return M.relation_error(out.final, rel) if rel is not None and len(rel) else {}


@scorer
def maps(out: RunOutput) -> dict:
    from algorithms.rasterise import rasterise

    ds, rec = out.dataset, {}
    if ds.has_scans:
        usable = max(float(dict(out.spec.params).get("usable_range", 0) or 0), 0.0)
        usable = usable or (min(ds.lidar.max_range, 20.0) if ds.recorded else 0.0)
        scans = (lambda k: (ds.scan_ranges(k), ds.scan_angles(k))) if ds.varying_geometry else None
        prob = rasterise(out.final, ds.ranges, ds.lidar, ds.map_spec, usable_range=usable, scans=scans)
        out.artefacts["map"] = (prob, ds.map_spec)
        if ds.occ is not None:
            rec["iou"] = M.map_iou(prob, ds.occ)
            rec["iou_tol1"] = M.map_iou(prob, ds.occ, tolerance=1)
    own = out.own_map
    if own is not None and own.prob is not None:
        out.artefacts["own_map"] = (own.prob, own.spec)
        if ds.occ is not None and own.spec == ds.map_spec:
            rec["iou_own"] = M.map_iou(own.prob, ds.occ)
    if own is not None and own.landmarks is not None and ds.landmarks is not None and len(ds.landmarks):
        lm = M.landmark_rmse(own.landmarks, ds.landmarks, by_id=out.about.get("association", "id") == "id")
        rec["landmark_rmse"] = lm.stats["rmse"]
        rec["landmarks_mapped"] = lm.info.get("mapped", 0)
    return rec


@scorer
def filter_health(out: RunOutput) -> dict:
    n_part = out.about.get("particles")
    if not n_part:
        return {}
    rows = out.diagnostics
    ess = [d.get("ess_frac", np.nan) for d in rows]
    distinct = [d.get("distinct", np.nan) / n_part for d in rows]
    rec = M.filter_health(ess, distinct, [d.get("resampled", False) for d in rows])
    gains = [d["fit_after_mean"] - d["fit_before_mean"] for d in rows if "fit_after_mean" in d]
    if gains:
        rec["fit_gain_mean"] = float(np.mean(gains))
    spread = np.array([d.get("spread", np.nan) for d in rows], float)
    rec["spread_mean"] = float(np.nanmean(spread)) if np.isfinite(spread).any() else float("nan")
    return rec


@scorer
def memory(out: RunOutput) -> dict:
    mb = out.about.get("map_bytes")
    return {"map_mb": mb / 1e6} if mb is not None else {}
