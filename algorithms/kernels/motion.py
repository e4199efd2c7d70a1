"""Odometry motion model (Thrun, Burgard & Fox, Probabilistic Robotics, ch. 5.4).

An odometry increment between readings ``o0`` and ``o1`` is decomposed into (rot1, trans, rot2);
the noise of each part is Gaussian with variance
``a1 rot1^2 + a2 trans^2`` (rotations) and ``a3 trans^2 + a4 (rot1^2 + rot2^2)`` (translation).
A small variance floor keeps the density finite when the robot stands still.

A turn on the spot is not a (rot1, trans, rot2) motion: its few millimetres of translation (wheel
jitter, an odometry origin off the turning axis) point anywhere, so rot1 and rot2 come out as large
opposite angles, and their variances ``a1 rot^2`` would spread the heading by many degrees for a
turn the odometry measured to a few percent. Below ``SPOT_TURN`` of translation the increment is
read as a rotation (noise ``a1 rot^2``, rot = rot1 + rot2) plus a translation with isotropic noise
(``a3 trans^2 + a4 rot^2`` per axis), as ROS AMCL does below 1 cm (2 cm here: an odometry origin
a centimetre off the turning axis circles 2 cm in a half turn). The mean motion is the odometry
increment either way.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._jit import INNER, PARALLEL

VAR_FLOOR_ROT = 1e-6
VAR_FLOOR_TRANS = 1e-6
SPOT_TURN = 0.02  # m: an increment shorter than this is a turn on the spot (see the module notes)


TWO_PI = 2.0 * np.pi


@njit(cache=True, fastmath=False, **INNER)
def _wrap(a):
    """``a`` wrapped into (-pi, pi]: ``(a + pi) % (2 pi) - pi``, pi for -pi.

    Python's float modulo (numba's too) is a library ``fmod`` and a sign fix, 6 ns; an angle that is
    at most one turn out of range (every one here but a corrupt one) takes one subtraction or addition
    instead, whose result is the same to the bit: for x = a + pi in [2 pi, 4 pi) ``fmod`` is exact
    and so is x - 2 pi (Sterbenz), and for x in [-2 pi, 0) the modulo is x + 2 pi rounded once, as
    here. Any other angle keeps the modulo. ``fastmath=False``: so that no caller's fast math may fold
    the two additions of pi into one (``tests/algorithms/test_wrap.py`` holds it to the modulo)."""
    x = a + np.pi
    if x >= 0.0:
        if x >= TWO_PI:
            if x < 2.0 * TWO_PI:
                x = x - TWO_PI
            else:
                x = x % TWO_PI
    elif x >= -TWO_PI:
        x = x + TWO_PI
    else:
        x = x % TWO_PI
    a = x - np.pi
    if a == -np.pi:
        a = np.pi
    return a


@njit(cache=True)
def decompose(o0, o1):
    dx = o1[0] - o0[0]
    dy = o1[1] - o0[1]
    trans = np.sqrt(dx * dx + dy * dy)
    if trans < 1e-9:
        rot1 = 0.0
    else:
        rot1 = _wrap(np.arctan2(dy, dx) - o0[2])
    rot2 = _wrap(o1[2] - o0[2] - rot1)
    return rot1, trans, rot2


@njit(cache=True)
def motion_stds(rot1, trans, rot2, alphas):
    a1, a2, a3, a4 = alphas[0], alphas[1], alphas[2], alphas[3]
    if trans < SPOT_TURN:  # a turn on the spot: s_r2 is the whole rotation's, s_t each axis's
        rot = _wrap(rot1 + rot2)
        s_r1 = np.sqrt(a2 * trans * trans + VAR_FLOOR_ROT)
        s_t = np.sqrt(a3 * trans * trans + a4 * rot * rot + VAR_FLOOR_TRANS)
        s_r2 = np.sqrt(a1 * rot * rot + a2 * trans * trans + VAR_FLOOR_ROT)
        return s_r1, s_t, s_r2
    s_r1 = np.sqrt(a1 * rot1 * rot1 + a2 * trans * trans + VAR_FLOOR_ROT)
    s_t = np.sqrt(a3 * trans * trans + a4 * (rot1 * rot1 + rot2 * rot2) + VAR_FLOOR_TRANS)
    s_r2 = np.sqrt(a1 * rot2 * rot2 + a2 * trans * trans + VAR_FLOOR_ROT)
    return s_r1, s_t, s_r2


@njit(cache=True, parallel=PARALLEL)
def sample_motion(poses, o0, o1, alphas, noise):
    """Propagate poses (N, 3) by the odometry increment o0 -> o1 with standard-normal ``noise`` (N, 3)."""
    rot1, trans, rot2 = decompose(o0, o1)
    s_r1, s_t, s_r2 = motion_stds(rot1, trans, rot2, alphas)
    N = poses.shape[0]
    out = np.empty_like(poses)
    if trans < SPOT_TURN:  # the odometry's own increment, then isotropic position noise and the turn's
        for n in prange(N):
            th = poses[n, 2]
            ex = s_t * noise[n, 1]
            ey = s_t * noise[n, 0]
            out[n, 0] = poses[n, 0] + trans * np.cos(th + rot1) + ex * np.cos(th) - ey * np.sin(th)
            out[n, 1] = poses[n, 1] + trans * np.sin(th + rot1) + ex * np.sin(th) + ey * np.cos(th)
            out[n, 2] = _wrap(th + rot1 + rot2 + s_r2 * noise[n, 2])
        return out
    for n in prange(N):
        r1 = rot1 + s_r1 * noise[n, 0]
        t = trans + s_t * noise[n, 1]
        r2 = rot2 + s_r2 * noise[n, 2]
        th = poses[n, 2]
        out[n, 0] = poses[n, 0] + t * np.cos(th + r1)
        out[n, 1] = poses[n, 1] + t * np.sin(th + r1)
        out[n, 2] = _wrap(th + r1 + r2)
    return out


@njit(cache=True)
def log_motion_density(prev, pose, rot1, trans, rot2, s_r1, s_t, s_r2):
    """log p(pose | prev, odometry increment (rot1, trans, rot2)) with the given stds."""
    dx = pose[0] - prev[0]
    dy = pose[1] - prev[1]
    if trans < SPOT_TURN:  # a turn on the spot (motion_stds): Gaussian in x, y and theta
        ex = dx - trans * np.cos(prev[2] + rot1)
        ey = dy - trans * np.sin(prev[2] + rot1)
        et = _wrap(pose[2] - prev[2] - rot1 - rot2)
        return (-0.5 * ((ex * ex + ey * ey) / (s_t * s_t) + (et / s_r2) ** 2)
                - np.log(s_t * s_t * s_r2) - 1.5 * np.log(2.0 * np.pi))
    t_h = np.sqrt(dx * dx + dy * dy)
    if t_h < 1e-9:
        r1_h = 0.0
    else:
        r1_h = _wrap(np.arctan2(dy, dx) - prev[2])
    r2_h = _wrap(pose[2] - prev[2] - r1_h)
    # a backwards move reads as (rot1 + pi, -trans): pick the closer decomposition
    e1 = _wrap(rot1 - r1_h)
    e2 = trans - t_h
    e3 = _wrap(rot2 - r2_h)
    alt1 = _wrap(rot1 - _wrap(r1_h + np.pi))
    alt2 = trans + t_h
    alt3 = _wrap(rot2 - _wrap(r2_h - np.pi))
    la = -0.5 * ((e1 / s_r1) ** 2 + (e2 / s_t) ** 2 + (e3 / s_r2) ** 2)
    lb = -0.5 * ((alt1 / s_r1) ** 2 + (alt2 / s_t) ** 2 + (alt3 / s_r2) ** 2)
    norm = -np.log(s_r1 * s_t * s_r2) - 1.5 * np.log(2.0 * np.pi)
    return max(la, lb) + norm


@njit(cache=True)
def log_motion_density_batch(prev, poses, o0, o1, alphas):
    """log density (M,) of poses (M, 3) after prev (M, 3) given the odometry increment."""
    rot1, trans, rot2 = decompose(o0, o1)
    s_r1, s_t, s_r2 = motion_stds(rot1, trans, rot2, alphas)
    M = poses.shape[0]
    out = np.empty(M)
    for m in range(M):
        out[m] = log_motion_density(prev[m], poses[m], rot1, trans, rot2, s_r1, s_t, s_r2)
    return out
