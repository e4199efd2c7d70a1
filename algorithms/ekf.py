"""The EKF of the ``ekf-slam`` baseline (algorithms.baselines): filterpy's ExtendedKalmanFilter
with a growing state and the odometry motion model. Its own module, so that importing the
baselines (to list or configure them) loads neither filterpy nor the kernels."""
from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from .kernels.motion import decompose
from .types import wrap_angle


class GrowingEKF(ExtendedKalmanFilter):
    """filterpy's ExtendedKalmanFilter with a state that grows by two numbers per landmark.

    filterpy fixes ``dim_x`` at construction; growing replaces ``x``, ``P``, the identity ``_I``,
    ``F``, ``Q`` and the gain ``K`` together, here and only here. The motion step is the odometry
    motion model: ``predict(u=(o0, o1, alphas))`` with F and Q set from its Jacobians.
    """

    def __init__(self, pose, pose_cov):
        super().__init__(dim_x=3, dim_z=2)
        self.x = np.asarray(pose, float).reshape(3, 1)
        self.P = np.asarray(pose_cov, float).reshape(3, 3)

    @property
    def n_landmarks(self) -> int:
        return (self.dim_x - 3) // 2

    def grow(self, xy, P_ll, P_lx):
        """Append a landmark with mean ``xy`` (2,), covariance P_ll (2, 2), cross-covariance
        P_lx (2, dim_x) with the current state."""
        n = self.dim_x
        x = np.vstack([self.x, np.asarray(xy, float).reshape(2, 1)])
        P = np.zeros((n + 2, n + 2))
        P[:n, :n] = self.P
        P[n:, :n] = P_lx
        P[:n, n:] = P_lx.T
        P[n:, n:] = P_ll
        self.dim_x = n + 2
        self.x, self.P = x, P
        self._I = np.eye(n + 2)
        self.F = np.eye(n + 2)
        self.Q = np.zeros((n + 2, n + 2))
        self.K = np.zeros((n + 2, 2))
        return n  # index of the new landmark's x in the state

    def predict_x(self, u=0):
        o0, o1, _ = u
        rot1, trans, rot2 = decompose(o0, o1)
        th = float(self.x[2, 0])
        self.x[0, 0] += trans * math.cos(th + rot1)
        self.x[1, 0] += trans * math.sin(th + rot1)
        self.x[2, 0] = wrap_angle(th + rot1 + rot2)

    def set_motion(self, o0, o1, alphas):
        """F (pose Jacobian) and Q (odometry noise mapped into the pose) for this increment."""
        a = alphas
        rot1, trans, rot2 = decompose(o0, o1)
        th = float(self.x[2, 0])
        s, c = math.sin(th + rot1), math.cos(th + rot1)
        n = self.dim_x
        F = np.eye(n)
        F[0, 2] = -trans * s
        F[1, 2] = trans * c
        V = np.array([[-trans * s, c, 0.0], [trans * c, s, 0.0], [1.0, 0.0, 1.0]])
        M = np.diag([a[0] * rot1**2 + a[1] * trans**2 + 1e-8,
                     a[2] * trans**2 + a[3] * (rot1**2 + rot2**2) + 1e-8,
                     a[0] * rot2**2 + a[1] * trans**2 + 1e-8])
        Q = np.zeros((n, n))
        Q[:3, :3] = V @ M @ V.T
        self.F, self.Q = F, Q
