"""Baselines in the same registry: dead reckoning, KISS-ICP LiDAR odometry and EKF-SLAM."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import Estimator, MapEstimate
from .registry import ESTIMATORS
from .types import BeamGeometry, Frame, Setup, wrap_angle


def se2_compose(a, b):
    """a (+) b for planar poses."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap_angle(a[2] + b[2])])


def se2_between(a, b):
    """a^-1 (+) b: pose b seen from pose a."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[2] - a[2])])


@ESTIMATORS.register("odometry", "dead reckoning: chains the odometry increments from the initial pose")
class Odometry(Estimator):
    needs = frozenset({"odometry"})

    def reset(self, setup: Setup, rng) -> None:
        self.start = np.asarray(setup.initial_pose, float)
        self.o0 = None

    def step(self, frame: Frame) -> np.ndarray:
        if self.o0 is None:
            self.o0 = np.asarray(frame.odom, float)
        return se2_compose(self.start, se2_between(self.o0, frame.odom))


# ----------------------------------------------------------------------------- KISS-ICP
@ESTIMATORS.register("kiss-icp", "KISS-ICP LiDAR odometry (kiss-icp package), scans lifted to 3D with z = 0")
class KissICPOdometry(Estimator):
    needs = frozenset({"scan", "odometry"})

    @classmethod
    def relative_cost(cls, params, beams):
        """KISS-ICP's registration of every beam: 0.36 ms a frame on 20 beams, 1.7 ms on 360 (the paper's
        and the noise suite on the development machine)."""
        return 2.5 + 0.05 * float(beams)

    @dataclass
    class Config:
        voxel_size: float = 0.0  # 0: max_range / 100 clipped to [0.1, 0.2] m
        odometry_guess: bool = False  # give the odometry increment as ICP's initial guess
        max_points_per_voxel: int = 20
        initial_threshold: float = 2.0
        min_motion_th: float = 0.1
        max_num_threads: int = 1
        min_points: int = 10  # fewer points: follow the odometry for that frame

    def reset(self, setup: Setup, rng) -> None:
        from kiss_icp.config import KISSConfig
        from kiss_icp.config.config import AdaptiveThresholdConfig, DataConfig, MappingConfig, RegistrationConfig
        from kiss_icp.kiss_icp import KissICP

        if setup.lidar is None:
            raise ValueError("kiss-icp needs LiDAR scans")
        c = self.config
        lid = setup.lidar
        self.lidar = lid
        voxel = c.voxel_size if c.voxel_size > 0 else float(np.clip(lid.max_range / 100.0, 0.1, 0.2))
        cfg = KISSConfig(
            data=DataConfig(max_range=float(lid.max_range) * (1 - 1e-6), min_range=float(lid.min_range), deskew=False),
            mapping=MappingConfig(voxel_size=voxel, max_points_per_voxel=c.max_points_per_voxel),
            registration=RegistrationConfig(max_num_threads=c.max_num_threads),
            adaptive_threshold=AdaptiveThresholdConfig(initial_threshold=c.initial_threshold, min_motion_th=c.min_motion_th),
        )
        self.icp = KissICP(cfg)
        self.voxel = voxel
        self.geometry = BeamGeometry(lambda ang: (np.cos(ang), np.sin(ang)))
        self.setup_angles = lid.angles
        self.start = np.asarray(setup.initial_pose, float)
        self.last_odom = None
        self.skipped = 0

    @staticmethod
    def _to_4x4(p):
        c, s = math.cos(p[2]), math.sin(p[2])
        T = np.eye(4)
        T[:2, :2] = [[c, -s], [s, c]]
        T[0, 3], T[1, 3] = p[0], p[1]
        return T

    def step(self, frame: Frame) -> np.ndarray:
        r = np.asarray(frame.ranges, float)
        ca, sa = self.geometry.get(self.setup_angles if frame.angles is None else frame.angles)
        ok = (r < self.lidar.max_range) & (r >= max(self.lidar.min_range, 1e-6))
        pts = np.column_stack([r[ok] * ca[ok], r[ok] * sa[ok], np.zeros(ok.sum())])
        odom = np.asarray(frame.odom, float)
        inc = None if self.last_odom is None else self._to_4x4(se2_between(self.last_odom, odom))
        self.last_odom = odom
        if inc is not None and self.config.odometry_guess:
            self.icp.last_delta = inc
        if len(pts) >= self.config.min_points:
            self.icp.register_frame(pts, np.zeros(0))
        else:
            self.skipped += 1
            if inc is not None:
                self.icp.last_pose = self.icp.last_pose @ inc
                self.icp.last_delta = inc
        T = self.icp.last_pose
        rel = np.array([T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])])
        self.diagnostics = {"points": int(len(pts)), "skipped_frames": self.skipped}
        return se2_compose(self.start, rel)


# ----------------------------------------------------------------------------- EKF-SLAM
def _range_bearing(x, j):
    dx = x[j, 0] - x[0, 0]
    dy = x[j + 1, 0] - x[1, 0]
    q = dx * dx + dy * dy
    return dx, dy, q


def _hx(x, j):
    dx, dy, q = _range_bearing(x, j)
    return np.array([[math.sqrt(q)], [wrap_angle(math.atan2(dy, dx) - x[2, 0])]])


def _H(x, j):
    dx, dy, q = _range_bearing(x, j)
    r = math.sqrt(q)
    H = np.zeros((2, x.shape[0]))
    H[0, 0], H[0, 1] = -dx / r, -dy / r
    H[1, 0], H[1, 1], H[1, 2] = dy / q, -dx / q, -1.0
    H[0, j], H[0, j + 1] = dx / r, dy / r
    H[1, j], H[1, j + 1] = -dy / q, dx / q
    return H


def _residual(a, b):
    y = a - b
    y[1, 0] = wrap_angle(y[1, 0])
    return y


@ESTIMATORS.register("ekf-slam", "EKF-SLAM over range-bearing landmarks on filterpy's ExtendedKalmanFilter; state grows per landmark")
class EKFSLAM(Estimator):
    needs = frozenset({"landmarks", "odometry"})

    @classmethod
    def relative_cost(cls, params, beams):
        """About 0.65 ms a frame on the built-in scenes' landmarks (the paper's suite)."""
        return 7.0

    @dataclass
    class Config:
        association: str = "id"  # or "nn": Mahalanobis-gated nearest neighbour
        gate: float = 0.99  # chi-square quantile (2 dof) to accept an association
        new_landmark: float = 0.9999  # beyond this quantile from every landmark: a new one
        range_sigma: float = 0.0  # 0: the sensor's
        bearing_sigma: float = 0.0

        def validate(self):
            if self.association not in ("id", "nn"):
                raise ValueError("association must be 'id' or 'nn'")

    def reset(self, setup: Setup, rng) -> None:
        from scipy.stats import chi2

        from .ekf import GrowingEKF  # filterpy and the motion kernels load here, not on import

        if setup.landmark_sensor is None:
            raise ValueError("ekf-slam needs landmark sightings")
        c = self.config
        ls = setup.landmark_sensor
        self.R = np.diag([(c.range_sigma or ls.range_sigma) ** 2 + 1e-10, (c.bearing_sigma or ls.bearing_sigma) ** 2 + 1e-12])
        self.ekf = GrowingEKF(setup.initial_pose, np.eye(3) * 1e-10)
        self.ids: dict[int, int] = {}  # landmark id -> state index
        self.alphas = np.array(setup.motion_alphas, float)
        self.last_odom = None
        self.gate = chi2.ppf(c.gate, 2)
        self.new_gate = chi2.ppf(c.new_landmark, 2)

    def _add(self, z):
        e = self.ekf
        x, y, th = e.x[:3, 0]
        r, b = z
        a = th + b
        xy = np.array([x + r * math.cos(a), y + r * math.sin(a)])
        Gx = np.array([[1, 0, -r * math.sin(a)], [0, 1, r * math.cos(a)]])
        Gz = np.array([[math.cos(a), -r * math.sin(a)], [math.sin(a), r * math.cos(a)]])
        Pxx = e.P[:3, :3]
        P_ll = Gx @ Pxx @ Gx.T + Gz @ self.R @ Gz.T
        P_lx = Gx @ e.P[:3, :]
        return e.grow(xy, P_ll, P_lx)

    def _mahalanobis(self, z, j):
        e = self.ekf
        H = _H(e.x, j)
        S = H @ e.P @ H.T + self.R
        y = _residual(z.reshape(2, 1), _hx(e.x, j))
        return float((y.T @ np.linalg.solve(S, y))[0, 0])

    def step(self, frame: Frame) -> np.ndarray:
        e = self.ekf
        odom = np.asarray(frame.odom, float)
        if self.last_odom is not None:
            e.set_motion(self.last_odom, odom, self.alphas)
            e.predict(u=(self.last_odom, odom, self.alphas))
        self.last_odom = odom
        sight = frame.sightings if frame.sightings is not None else np.zeros((0, 3))
        new = updated = 0
        for lid, r, b in sight:
            z = np.array([r, b])
            if self.config.association == "id":
                j = self.ids.get(int(lid))
                if j is None:
                    self.ids[int(lid)] = self._add(z)
                    new += 1
                    continue
            else:
                if e.n_landmarks:
                    d = [self._mahalanobis(z, 3 + 2 * k) for k in range(e.n_landmarks)]
                    k = int(np.argmin(d))
                    if d[k] > self.new_gate:
                        self._add(z)
                        new += 1
                        continue
                    if d[k] > self.gate:
                        continue
                    j = 3 + 2 * k
                else:
                    self._add(z)
                    new += 1
                    continue
            e.update(z.reshape(2, 1), _H, _hx, R=self.R, args=(j,), hx_args=(j,), residual=_residual)
            e.x[2, 0] = wrap_angle(e.x[2, 0])
            updated += 1
        self.diagnostics = {"landmarks": e.n_landmarks, "new": new, "updated": updated,
                            "pose_std_xy": float(math.sqrt(max(e.P[0, 0] + e.P[1, 1], 0.0)))}
        return e.x[:3, 0].copy()

    def covariance(self) -> np.ndarray:
        return self.ekf.P[:3, :3].copy()

    def map(self) -> MapEstimate:
        e = self.ekf
        n = e.n_landmarks
        if self.config.association == "id" and self.ids:
            L = max(self.ids) + 1
            lm = np.full((L, 2), np.nan)
            cov = np.full((L, 2, 2), np.nan)
            for lid, j in self.ids.items():
                lm[lid] = e.x[j:j + 2, 0]
                cov[lid] = e.P[j:j + 2, j:j + 2]
        else:
            lm = e.x[3:, 0].reshape(n, 2).copy()
            cov = np.array([e.P[3 + 2 * k:5 + 2 * k, 3 + 2 * k:5 + 2 * k] for k in range(n)]).reshape(n, 2, 2)
        return MapEstimate(landmarks=lm, landmark_cov=cov)
