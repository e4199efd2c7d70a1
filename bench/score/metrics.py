"""Metrics: each is a function of (reference, estimate) returning a :class:`MetricResult` with its
statistics, the raw per-pose (or per-pair) errors and their unit.

- :func:`ate`: absolute trajectory error of positions, after SE(2) alignment (Umeyama, no scale)
  or none; agrees with evo's APE (translation part).
- :func:`rpe`: relative pose error, translation (m) or rotation (deg), delta in frames or metres,
  consecutive pairs; agrees with evo's RPE.
- :func:`map_iou`: occupied cells of an estimated grid against the ground truth's surface cells.
- :func:`landmark_rmse`, :func:`relation_error` (Kuemmerle et al. 2009), :func:`nees`,
  :func:`filter_health` (effective sample size and particle diversity over time).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from algorithms.types import se2_between, wrap_angle


@dataclass
class MetricResult:
    name: str
    unit: str
    errors: np.ndarray
    stats: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @classmethod
    def of(cls, name, unit, errors, **info):
        e = np.asarray(errors, float)
        if len(e) == 0:
            st = {k: float("nan") for k in ("rmse", "mean", "median", "std", "min", "max", "sse")}
        else:
            st = {
                "rmse": float(np.sqrt(np.mean(e * e))), "mean": float(np.mean(e)), "median": float(np.median(e)),
                "std": float(np.std(e)), "min": float(np.min(e)), "max": float(np.max(e)), "sse": float(np.sum(e * e)),
            }
        return cls(name, unit, e, st, info)


def _check_pair(ref, est):
    ref = np.asarray(ref, float)
    est = np.asarray(est, float)
    if ref.shape != est.shape or ref.ndim != 2 or ref.shape[1] < 2:
        raise ValueError(f"trajectories must have the same shape (N, 3): got {ref.shape} and {est.shape}")
    return ref, est


def umeyama_se2(ref_xy: np.ndarray, est_xy: np.ndarray):
    """Rotation R (2x2) and translation t minimising sum |ref - (R est + t)|^2 (no scale)."""
    mr = ref_xy.mean(axis=0)
    me = est_xy.mean(axis=0)
    C = (ref_xy - mr).T @ (est_xy - me) / len(ref_xy)
    U, _, Vt = np.linalg.svd(C)
    S = np.eye(2)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[1, 1] = -1
    R = U @ S @ Vt
    return R, mr - R @ me


def align(ref, est, how: str = "se2"):
    """The estimate expressed in the reference frame (a new array)."""
    ref, est = _check_pair(ref, est)
    if how == "none":
        return est.copy()
    if how != "se2":
        raise ValueError(f"alignment must be 'se2' or 'none', got {how!r}")
    R, t = umeyama_se2(ref[:, :2], est[:, :2])
    out = est.copy()
    out[:, :2] = est[:, :2] @ R.T + t
    if est.shape[1] > 2:
        out[:, 2] = wrap_angle(est[:, 2] + math.atan2(R[1, 0], R[0, 0]))
    return out


def ate(ref, est, alignment: str = "se2") -> MetricResult:
    """Absolute trajectory error: position error per pose (m)."""
    ref, est = _check_pair(ref, est)
    a = align(ref, est, alignment)
    return MetricResult.of("ate", "m", np.linalg.norm(a[:, :2] - ref[:, :2], axis=1), alignment=alignment)


_between = se2_between  # rows of poses (N, 3)


def pairs(poses, delta: float, unit: str = "frames"):
    """Consecutive index pairs (as evo's RPE): every ``delta`` frames, or each time the path
    length of ``poses`` since the last index reaches ``delta`` metres."""
    n = len(poses)
    if unit == "frames":
        d = int(delta)
        if d < 1 or d != delta:
            raise ValueError("delta in frames must be a positive integer")
        ids = np.arange(0, n, d)
    elif unit in ("m", "meters", "metres"):
        if delta <= 0:
            raise ValueError("delta in metres must be positive")
        ids = [0]
        acc = 0.0
        step = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
        for i in range(1, n):
            acc += float(step[i - 1])
            if acc >= delta:
                ids.append(i)
                acc = 0.0
        ids = np.array(ids)
    else:
        raise ValueError(f"delta unit must be 'frames' or 'm', got {unit!r}")
    return np.column_stack([ids[:-1], ids[1:]]).astype(int)


def rpe(ref, est, delta: float = 1, unit: str = "frames", part: str = "translation",
        pairs_from_reference: bool = False) -> MetricResult:
    """Relative pose error over consecutive pairs: E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j); its
    translation norm (m) or rotation angle (deg)."""
    ref, est = _check_pair(ref, est)
    ij = pairs(ref if pairs_from_reference else est, delta, unit)
    if len(ij) == 0:
        return MetricResult.of("rpe_" + part, "m" if part == "translation" else "deg", [], delta=delta, delta_unit=unit)
    q = _between(ref[ij[:, 0]], ref[ij[:, 1]])
    p = _between(est[ij[:, 0]], est[ij[:, 1]])
    e = _between(q, p)
    if part == "translation":
        return MetricResult.of("rpe_translation", "m", np.hypot(e[:, 0], e[:, 1]), delta=delta, delta_unit=unit)
    if part == "rotation":
        return MetricResult.of("rpe_rotation", "deg", np.degrees(np.abs(e[:, 2])), delta=delta, delta_unit=unit)
    raise ValueError("part must be 'translation' or 'rotation'")


def surface(occ: np.ndarray) -> np.ndarray:
    """Obstacle cells with a free 4-neighbour: the part of a ground-truth map a range sensor sees."""
    occ = np.asarray(occ, bool)
    free = ~occ
    nb = np.zeros_like(occ)
    nb[1:] |= free[:-1]
    nb[:-1] |= free[1:]
    nb[:, 1:] |= free[:, :-1]
    nb[:, :-1] |= free[:, 1:]
    return occ & nb


def grow_square(mask: np.ndarray, k: int) -> np.ndarray:
    """The boolean grid ``mask`` grown by k cells in the 8-neighbourhood: set where a set cell lies
    within k cells along both axes (cells beyond the grid count as unset). The cells of
    ``scipy.ndimage.binary_dilation(mask, np.ones((3, 3)), iterations=k)``, by 4k shifted ORs of
    whole rows and columns (no scipy.ndimage to import: 0.3 s on a run's critical path)."""
    m = np.asarray(mask, bool)
    rows = m.copy()
    for s in range(1, min(int(k), m.shape[0] - 1) + 1):
        rows[s:] |= m[:-s]
        rows[:-s] |= m[s:]
    out = rows.copy()
    for s in range(1, min(int(k), m.shape[1] - 1) + 1):
        out[:, s:] |= rows[:, :-s]
        out[:, :-s] |= rows[:, s:]
    return out


def map_iou(est_prob: np.ndarray, gt_occ: np.ndarray, threshold: float = 0.5, tolerance: int = 0,
            gt_surface: bool = True) -> float:
    """IoU of occupied cells (probability > threshold) against the ground truth's occupied cells
    (by default its surface cells, see :func:`surface`). With ``tolerance`` k, a cell counts as
    matched when the other grid has an occupied cell within k cells (8-neighbourhood):
    TP / (TP + FP + FN) with TP = est cells near gt, FP = the other est cells, FN = gt cells far
    from every est cell."""
    est = np.nan_to_num(np.asarray(est_prob, float), nan=0.0) > threshold
    gt = surface(gt_occ) if gt_surface else np.asarray(gt_occ, bool)
    if est.shape != gt.shape:
        raise ValueError(f"grids differ in shape: {est.shape} vs {gt.shape}")
    if tolerance <= 0:
        inter = np.sum(est & gt)
        union = np.sum(est | gt)
        return float(inter / union) if union else float("nan")
    gt_d = grow_square(gt, tolerance)
    est_d = grow_square(est, tolerance)
    tp = np.sum(est & gt_d)
    fp = np.sum(est & ~gt_d)
    fn = np.sum(gt & ~est_d)
    den = tp + fp + fn
    return float(tp / den) if den else float("nan")


def landmark_rmse(est_lm: np.ndarray, gt_lm: np.ndarray, by_id: bool = True) -> MetricResult:
    """Landmark position error (m): by id (row k = landmark k), or after an optimal one-to-one
    assignment (Hungarian) when the estimator's landmarks carry no ids."""
    gt_lm = np.asarray(gt_lm, float)
    est_lm = np.asarray(est_lm, float)
    if by_id:
        n = min(len(gt_lm), len(est_lm))
        ok = np.isfinite(est_lm[:n, 0])
        err = np.linalg.norm(est_lm[:n][ok] - gt_lm[:n][ok], axis=1)
        return MetricResult.of("landmark", "m", err, mapped=int(ok.sum()), total=len(gt_lm))
    from scipy.optimize import linear_sum_assignment

    e = est_lm[np.isfinite(est_lm[:, 0])]
    if len(e) == 0:
        return MetricResult.of("landmark", "m", [], mapped=0, total=len(gt_lm))
    cost = np.linalg.norm(gt_lm[:, None, :] - e[None, :, :], axis=2)
    r, c = linear_sum_assignment(cost)
    return MetricResult.of("landmark", "m", cost[r, c], mapped=len(r), total=len(gt_lm), spurious=len(e) - len(r))


def relation_error(poses: np.ndarray, relations: np.ndarray) -> dict:
    """Kuemmerle et al. (2009): for each relation (i, j, dx, dy, dtheta), e = (pose_i^-1 pose_j) -
    relation (angle normalised); mean and std of |e_xy| (m), |e_theta| (deg) and their squares."""
    poses = np.asarray(poses, float)
    rel = np.asarray(relations, float)
    i = rel[:, 0].astype(int)
    j = rel[:, 1].astype(int)
    d = _between(poses[i], poses[j])
    et = np.hypot(d[:, 0] - rel[:, 2], d[:, 1] - rel[:, 3])
    er = np.degrees(np.abs(wrap_angle(d[:, 2] - rel[:, 4])))
    return {
        "rel_trans_mean": float(et.mean()), "rel_trans_std": float(et.std()),
        "rel_rot_mean": float(er.mean()), "rel_rot_std": float(er.std()),
        "rel_trans2_mean": float((et**2).mean()), "rel_trans2_std": float((et**2).std()),
        "rel_rot2_mean": float((er**2).mean()), "rel_rot2_std": float((er**2).std()),
        "relations": int(len(rel)),
    }


def nees(ref, est, covs) -> MetricResult:
    """Normalised estimation error squared of the pose, e^T P^-1 e, per pose with a covariance."""
    ref, est = _check_pair(ref, est)
    out = []
    for r, e, P in zip(ref, est, covs):
        if P is None or not np.isfinite(P).all():
            continue
        d = e - r
        d[2] = wrap_angle(d[2])
        try:
            out.append(float(d @ np.linalg.solve(P, d)))
        except np.linalg.LinAlgError:
            continue
    return MetricResult.of("nees", "", out)


def filter_health(ess_frac, distinct_frac, resampled) -> dict:
    """Degeneration numbers of a particle filter run."""
    ess_frac = np.asarray(ess_frac, float)
    ok = np.isfinite(ess_frac)
    if not ok.any():
        return {}
    distinct_frac = np.asarray(distinct_frac, float)
    return {
        "ess_frac_mean": float(np.nanmean(ess_frac)), "ess_frac_min": float(np.nanmin(ess_frac)),
        "distinct_frac_mean": float(np.nanmean(distinct_frac)),
        "resample_rate": float(np.nanmean(np.asarray(resampled, float))),
    }
