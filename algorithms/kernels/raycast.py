"""Exact ray casting on a dense occupancy grid (Amanatides & Woo traversal)."""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._jit import INNER, PARALLEL


@njit(cache=True, fastmath=False, **INNER)  # stated: a caller's fastmath would be inherited (kernels/_jit.py)
def dda_init(px, py, ca, sa):
    """Start of an Amanatides & Woo traversal from (px, py) (cell units) along (ca, sa):
    (i, j, step_i, step_j, t_max_x, t_max_y, t_delta_x, t_delta_y)."""
    j = int(np.floor(px))
    i = int(np.floor(py))
    if ca > 0.0:
        step_j = 1
        tmx = (j + 1 - px) / ca
        tdx = 1.0 / ca
    elif ca < 0.0:
        step_j = -1
        tmx = (px - j) / (-ca)
        tdx = -1.0 / ca
    else:
        step_j = 0
        tmx = np.inf
        tdx = np.inf
    if sa > 0.0:
        step_i = 1
        tmy = (i + 1 - py) / sa
        tdy = 1.0 / sa
    elif sa < 0.0:
        step_i = -1
        tmy = (py - i) / (-sa)
        tdy = -1.0 / sa
    else:
        step_i = 0
        tmy = np.inf
        tdy = np.inf
    return i, j, step_i, step_j, tmx, tmy, tdx, tdy


@njit(cache=True, fastmath=False, **INNER)
def dda_step(i, j, step_i, step_j, tmx, tmy, tdx, tdy):
    """One step of the traversal into the next cell: (t at the crossed boundary, i, j, tmx, tmy).
    The ray casts use it; the map-update kernels (``tilemap``) step inline because they walk runs
    of cells within one tile."""
    if tmx < tmy:
        return tmx, i, j + step_j, tmx + tdx, tmy
    return tmy, i + step_i, j, tmx, tmy + tdy


@njit(cache=True, **INNER)
def _cast_one(occ, ox, oy, res, x, y, ca, sa, max_range):
    rows, cols = occ.shape
    px = (x - ox) / res
    py = (y - oy) / res
    j = int(np.floor(px))
    i = int(np.floor(py))
    if i < 0 or j < 0 or i >= rows or j >= cols:
        return max_range
    if occ[i, j]:
        return 0.0
    maxc = max_range / res
    i, j, step_i, step_j, tmx, tmy, tdx, tdy = dda_init(px, py, ca, sa)
    while True:
        t, i, j, tmx, tmy = dda_step(i, j, step_i, step_j, tmx, tmy, tdx, tdy)
        if t >= maxc:
            return max_range
        if i < 0 or j < 0 or i >= rows or j >= cols:
            return max_range
        if occ[i, j]:
            return t * res


@njit(cache=True, parallel=PARALLEL)
def raycast(occ, ox, oy, res, poses, angles, max_range):
    """Ranges (P, B) from each pose (P, 3) along each beam angle (B,) in the robot frame.

    ``occ`` is a boolean grid (rows, cols), row 0 at ``oy``. A beam that leaves the grid or runs
    past ``max_range`` returns ``max_range``; a pose inside an obstacle returns 0.
    """
    P = poses.shape[0]
    B = angles.shape[0]
    out = np.empty((P, B))
    for k in prange(P * B):
        p = k // B
        b = k % B
        a = poses[p, 2] + angles[b]
        out[p, b] = _cast_one(occ, ox, oy, res, poses[p, 0], poses[p, 1], np.cos(a), np.sin(a), max_range)
    return out


@njit(cache=True)
def visible_landmarks(occ, ox, oy, res, pose, lm, max_range, fov, slack):
    """Mask (L,) of landmarks within range and field of view and not hidden behind a wall.

    A landmark counts as seen when the ray toward it runs at least ``distance - slack`` metres
    before it meets an obstacle (so a pillar landmark is not hidden by its own surface).
    """
    L = lm.shape[0]
    out = np.zeros(L, dtype=np.bool_)
    for k in range(L):
        dx = lm[k, 0] - pose[0]
        dy = lm[k, 1] - pose[1]
        d = np.sqrt(dx * dx + dy * dy)
        if d > max_range or d < 1e-9:
            continue
        b = np.arctan2(dy, dx) - pose[2]
        b = (b + np.pi) % (2.0 * np.pi) - np.pi
        if abs(b) > 0.5 * fov + 1e-12:
            continue
        a = np.arctan2(dy, dx)
        r = _cast_one(occ, ox, oy, res, pose[0], pose[1], np.cos(a), np.sin(a), d + 1.0)
        if r >= d - slack:
            out[k] = True
    return out
