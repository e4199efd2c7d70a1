"""FastSLAM 1.0 landmark kernels: one 2-D EKF per landmark per particle, batched over particles.

Arrays: ``mu`` (N, L, 2) landmark means, ``sig`` (N, L, 2, 2) covariances, ``seen`` (N, L) bool.
Each particle owns its rows (resampling copies them by fancy indexing), so kernels update them in
place in parallel. Sightings are rows (id, range, bearing); ``q`` = (range var, bearing var).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._jit import INNER, PARALLEL

from .motion import _wrap


@njit(cache=True, **INNER)
def _predict(x, y, th, lx, ly):
    dx = lx - x
    dy = ly - y
    q = dx * dx + dy * dy
    r = np.sqrt(q)
    b = _wrap(np.arctan2(dy, dx) - th)
    return dx, dy, q, r, b


@njit(cache=True, **INNER)
def _innovation(x, y, th, mu_l, sig_l, z_r, z_b, qr, qb):
    """Innovation, S (2x2) and H (2x2, w.r.t. the landmark) of one sighting."""
    dx, dy, q, r, b = _predict(x, y, th, mu_l[0], mu_l[1])
    h00 = dx / r
    h01 = dy / r
    h10 = -dy / q
    h11 = dx / q
    # S = H sig H^T + Q
    a00 = h00 * sig_l[0, 0] + h01 * sig_l[1, 0]
    a01 = h00 * sig_l[0, 1] + h01 * sig_l[1, 1]
    a10 = h10 * sig_l[0, 0] + h11 * sig_l[1, 0]
    a11 = h10 * sig_l[0, 1] + h11 * sig_l[1, 1]
    s00 = a00 * h00 + a01 * h01 + qr
    s01 = a00 * h10 + a01 * h11
    s11 = a10 * h10 + a11 * h11 + qb
    v0 = z_r - r
    v1 = _wrap(z_b - b)
    return v0, v1, s00, s01, s11, h00, h01, h10, h11


@njit(cache=True, **INNER)
def _gauss2_log(v0, v1, s00, s01, s11):
    det = s00 * s11 - s01 * s01
    if det <= 0:
        return -1e300
    m = (s11 * v0 * v0 - 2 * s01 * v0 * v1 + s00 * v1 * v1) / det
    return -0.5 * m - np.log(2 * np.pi) - 0.5 * np.log(det)


@njit(cache=True, **INNER)
def _init_landmark(x, y, th, z_r, z_b, qr, qb, mu_l, sig_l):
    a = th + z_b
    c = np.cos(a)
    s = np.sin(a)
    mu_l[0] = x + z_r * c
    mu_l[1] = y + z_r * s
    # G = d(landmark)/d(z) = [[c, -r s], [s, r c]];  sig = G Q G^T
    g00, g01, g10, g11 = c, -z_r * s, s, z_r * c
    sig_l[0, 0] = g00 * g00 * qr + g01 * g01 * qb
    sig_l[0, 1] = g00 * g10 * qr + g01 * g11 * qb
    sig_l[1, 0] = sig_l[0, 1]
    sig_l[1, 1] = g10 * g10 * qr + g11 * g11 * qb


@njit(cache=True, parallel=PARALLEL)
def update_landmarks(poses, mu, sig, seen, count, sightings, qr, qb, log_p_new, ml_assoc, gate_log):
    """EKF-update each particle's landmarks with the sightings; returns log weight increments (N,).

    Known-id association (``ml_assoc`` False): sighting id = landmark slot. Maximum-likelihood
    association: each sighting goes to the particle's most likely landmark when its log-likelihood
    exceeds ``gate_log``, else starts a new landmark in the next free slot (``count[p]``).
    A new landmark contributes ``log_p_new`` to the weight."""
    N = poses.shape[0]
    L = mu.shape[1]
    K = sightings.shape[0]
    out = np.zeros(N)
    for p in prange(N):
        x = poses[p, 0]
        y = poses[p, 1]
        th = poses[p, 2]
        lw = 0.0
        for k in range(K):
            z_r = sightings[k, 1]
            z_b = sightings[k, 2]
            if ml_assoc:
                best = -1
                best_l = -np.inf
                for l in range(count[p]):
                    v0, v1, s00, s01, s11, _, _, _, _ = _innovation(x, y, th, mu[p, l], sig[p, l], z_r, z_b, qr, qb)
                    ll = _gauss2_log(v0, v1, s00, s01, s11)
                    if ll > best_l:
                        best_l = ll
                        best = l
                if best < 0 or best_l < gate_log:
                    if count[p] >= L:
                        continue  # out of slots: the sighting is dropped
                    lid = count[p]
                    count[p] += 1
                else:
                    lid = best
            else:
                lid = int(sightings[k, 0])
                if lid < 0 or lid >= L:
                    continue
            if not seen[p, lid]:
                _init_landmark(x, y, th, z_r, z_b, qr, qb, mu[p, lid], sig[p, lid])
                seen[p, lid] = True
                lw += log_p_new
                continue
            v0, v1, s00, s01, s11, h00, h01, h10, h11 = _innovation(x, y, th, mu[p, lid], sig[p, lid], z_r, z_b, qr, qb)
            lw += _gauss2_log(v0, v1, s00, s01, s11)
            det = s00 * s11 - s01 * s01
            i00 = s11 / det
            i01 = -s01 / det
            i11 = s00 / det
            S = sig[p, lid]
            # K = S H^T S^-1
            p00 = S[0, 0] * h00 + S[0, 1] * h01
            p01 = S[0, 0] * h10 + S[0, 1] * h11
            p10 = S[1, 0] * h00 + S[1, 1] * h01
            p11 = S[1, 0] * h10 + S[1, 1] * h11
            k00 = p00 * i00 + p01 * i01
            k01 = p00 * i01 + p01 * i11
            k10 = p10 * i00 + p11 * i01
            k11 = p10 * i01 + p11 * i11
            mu[p, lid, 0] += k00 * v0 + k01 * v1
            mu[p, lid, 1] += k10 * v0 + k11 * v1
            # sig = (I - K H) sig, symmetrised
            a00 = 1 - (k00 * h00 + k01 * h10)
            a01 = -(k00 * h01 + k01 * h11)
            a10 = -(k10 * h00 + k11 * h10)
            a11 = 1 - (k10 * h01 + k11 * h11)
            n00 = a00 * S[0, 0] + a01 * S[1, 0]
            n01 = a00 * S[0, 1] + a01 * S[1, 1]
            n10 = a10 * S[0, 0] + a11 * S[1, 0]
            n11 = a10 * S[0, 1] + a11 * S[1, 1]
            S[0, 0] = n00
            S[1, 1] = n11
            S[0, 1] = 0.5 * (n01 + n10)
            S[1, 0] = S[0, 1]
        out[p] = lw
    return out


@njit(cache=True, parallel=PARALLEL)
def score_landmark_poses(poses, owners, mu, sig, seen, count, sightings, qr, qb, ml_assoc):
    """Fitness of M poses against owners' landmark maps: (sum of P(z_k), log-lik) over the
    sightings of known landmarks (by id, or by maximum likelihood with ``ml_assoc``)."""
    M = poses.shape[0]
    K = sightings.shape[0]
    L = mu.shape[1]
    sp = np.zeros(M)
    ll = np.zeros(M)
    for m in prange(M):
        p = owners[m]
        for k in range(K):
            if ml_assoc:
                l = -np.inf
                for j in range(count[p]):
                    v0, v1, s00, s01, s11, _, _, _, _ = _innovation(poses[m, 0], poses[m, 1], poses[m, 2], mu[p, j],
                                                                    sig[p, j], sightings[k, 1], sightings[k, 2], qr, qb)
                    l = max(l, _gauss2_log(v0, v1, s00, s01, s11))
                if l == -np.inf:
                    continue
            else:
                lid = int(sightings[k, 0])
                if lid < 0 or lid >= L or not seen[p, lid]:
                    continue
                v0, v1, s00, s01, s11, _, _, _, _ = _innovation(poses[m, 0], poses[m, 1], poses[m, 2], mu[p, lid],
                                                                sig[p, lid], sightings[k, 1], sightings[k, 2], qr, qb)
                l = _gauss2_log(v0, v1, s00, s01, s11)
            ll[m] += l
            sp[m] += np.exp(l)
    return sp, ll
