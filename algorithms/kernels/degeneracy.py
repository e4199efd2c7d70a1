"""What a scan does not constrain: the information of a scan match per direction, and a proposal
that keeps the motion model's sample along the directions the scan leaves blind.

A point-to-line match of a scan (ICP's, a likelihood field's near its mode) constrains the pose
through each end point's surface normal n: moving the pose by (dx, dy, dtheta) moves the end point
p (robot frame) by (dx, dy) + dtheta (-p_y, p_x), and the squared distance to the surface changes
by the square of g . (dx, dy, dtheta), with g = (n_x, n_y, n . (-p_y, p_x)). Summed over the beams,
H = sum g g^T / sigma^2 is the match's information (the Gauss-Newton Hessian). In a corridor whose
walls are blank for longer than the range every n is across the corridor, and H has a null
direction along it (Zhang, Kaess & Singh, "On degeneracy of optimization-based state estimation
problems", ICRA 2016). A hill-climbing matcher then stops anywhere along that direction, and with
a sensor precise to under a cell the particle keeps wherever it stopped: the filter's along-track
motion is the matcher's (biased toward the map's frontier), not the odometry's.

``blind_fuse`` takes the translation the scan constrains least: the weakest eigenvector u of H's
position block with the heading marginalised (its Schur complement), eigenvalue lambda. Along u
the motion model's variance is u^T P u (P: the covariance of the update's motion sample), so the
scan carries mu = lambda u^T P u times the motion model's information there. With mu < ``ratio``
the particle's matched pose moves along u toward its motion-model sample by 1 - mu / ratio of the
way (all the way where the scan says nothing, not at all where it says ``ratio`` times what the
motion model does). The other position direction and the heading keep the match: over one update
the motion model knows the lateral position and the heading better than a Gaussian of the
likelihood's sigma per beam suggests, but the matcher, not that Gaussian, is what places them (a
full 3-D fusion pulled them toward the motion sample too). The normals come from the scan alone
(a line fitted to each end point's neighbours), so H is the same for every particle up to its
heading.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ._jit import INNER

from .motion import SPOT_TURN, decompose, motion_stds


@njit(cache=True, **INNER)
def _minor_axis(a, b, c, lam, eps):
    """Unit eigenvector of the symmetric 2 x 2 matrix [[a, b], [b, c]] for its smaller eigenvalue
    ``lam``; with |b| at most ``eps`` the matrix is diagonal and the axis is x or y."""
    if abs(b) > eps:
        ex, ey = b, lam - a
    elif a <= c:
        ex, ey = 1.0, 0.0
    else:
        ex, ey = 0.0, 1.0
    nn = np.sqrt(ex * ex + ey * ey)
    return ex / nn, ey / nn


@njit(cache=True)
def scan_information(ranges, ca, sa, bidx, max_range, min_range, half, gate, sigma):
    """The match's information H (3, 3) in the robot frame from the beams ``bidx``: each end point's
    normal is the minor axis of the points of beams k - half .. k + half (all beams) within
    ``gate`` m of it, kept when at least 3 points lie on a line (minor / major spread under 0.1,
    in variance); beams with no return, or without a line, add nothing. Returns (H, lines used)."""
    B = ranges.shape[0]
    H = np.zeros((3, 3))
    used = 0
    g = np.empty(3)
    inv = 1.0 / (sigma * sigma)
    for kk in range(bidx.shape[0]):
        k = bidx[kk]
        r = ranges[k]
        if not (min_range <= r < max_range):
            continue
        px = r * ca[k]
        py = r * sa[k]
        n = 0
        mx = 0.0
        my = 0.0
        sxx = 0.0
        sxy = 0.0
        syy = 0.0
        for o in range(-half, half + 1):
            j = k + o
            if j < 0:
                j += B
            elif j >= B:
                j -= B
            rj = ranges[j]
            if not (min_range <= rj < max_range):
                continue
            qx = rj * ca[j]
            qy = rj * sa[j]
            if (qx - px) ** 2 + (qy - py) ** 2 > gate * gate:
                continue
            n += 1
            mx += qx
            my += qy
            sxx += qx * qx
            sxy += qx * qy
            syy += qy * qy
        if n < 3:
            continue
        mx /= n
        my /= n
        cxx = sxx / n - mx * mx
        cxy = sxy / n - mx * my
        cyy = syy / n - my * my
        tr = cxx + cyy
        det = cxx * cyy - cxy * cxy
        disc = np.sqrt(max(0.25 * tr * tr - det, 0.0))
        lmax = 0.5 * tr + disc
        lmin = 0.5 * tr - disc
        if lmax <= 0.0 or lmin > 0.1 * lmax:
            continue
        nx, ny = _minor_axis(cxx, cxy, cyy, lmin, 1e-15)  # the line's normal
        g[0] = nx
        g[1] = ny
        g[2] = -nx * py + ny * px
        for a in range(3):
            for b in range(3):
                H[a, b] += g[a] * g[b] * inv
        used += 1
    return H, used


@njit(cache=True, **INNER)
def motion_covariance(pose, o0, o1, alphas):
    """Covariance (3, 3) of the odometry motion model's sample from ``pose`` for the increment
    o0 -> o1 (``motion.sample_motion``'s noise, propagated through its first-order Jacobian)."""
    rot1, trans, rot2 = decompose(o0, o1)
    s_r1, s_t, s_r2 = motion_stds(rot1, trans, rot2, alphas)
    P = np.zeros((3, 3))
    if trans < SPOT_TURN:
        P[0, 0] = s_t * s_t
        P[1, 1] = s_t * s_t
        P[2, 2] = s_r1 * s_r1 + s_r2 * s_r2
        return P
    a = pose[2] + rot1
    ca = np.cos(a)
    sa = np.sin(a)
    J = np.array([[-trans * sa, ca, 0.0], [trans * ca, sa, 0.0], [1.0, 0.0, 1.0]])
    S = np.array([s_r1 * s_r1, s_t * s_t, s_r2 * s_r2])
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += J[i, k] * S[k] * J[j, k]
            P[i, j] = acc
    return P


@njit(cache=True)
def blind_fuse(matched, sampled, H_robot, o0, o1, alphas, ratio, lo, hi):
    """Move each matched pose (N, 3) toward its motion-model sample ``sampled`` (N, 3) along the
    translation the scan's information ``H_robot`` (robot frame) constrains least, when there it is
    under ``ratio`` times the motion model's (module notes). Returns (poses (N, 3), that ratio mu
    per particle (N,))."""
    N = matched.shape[0]
    out = matched.copy()
    mu_all = np.empty(N)
    # the translation block with the heading marginalised (its Schur complement): what the scan
    # says about the position when the heading is free; its weakest direction, robot frame
    hth = H_robot[2, 2]
    a = H_robot[0, 0] - (H_robot[0, 2] * H_robot[0, 2] / hth if hth > 0 else 0.0)
    b = H_robot[0, 1] - (H_robot[0, 2] * H_robot[1, 2] / hth if hth > 0 else 0.0)
    c = H_robot[1, 1] - (H_robot[1, 2] * H_robot[1, 2] / hth if hth > 0 else 0.0)
    disc = np.sqrt(max(0.25 * (a - c) ** 2 + b * b, 0.0))
    lam = max(0.5 * (a + c) - disc, 0.0)
    ex, ey = _minor_axis(a, b, c, lam, 1e-12 * (abs(a) + abs(c) + 1e-300))
    for p in range(N):
        th = matched[p, 2]
        cs = np.cos(th)
        sn = np.sin(th)
        ux = cs * ex - sn * ey  # the weakest direction in the world frame
        uy = sn * ex + cs * ey
        P = motion_covariance(sampled[p], o0, o1, alphas)
        var = ux * ux * P[0, 0] + 2.0 * ux * uy * P[0, 1] + uy * uy * P[1, 1]
        mu = lam * var
        mu_all[p] = mu
        if mu >= ratio:
            continue
        f = 1.0 - mu / ratio
        t = f * (ux * (sampled[p, 0] - matched[p, 0]) + uy * (sampled[p, 1] - matched[p, 1]))
        out[p, 0] = min(max(matched[p, 0] + t * ux, lo[0]), hi[0])
        out[p, 1] = min(max(matched[p, 1] + t * uy, lo[1]), hi[1])
    return out, mu_all
