"""The Dataset type: ground truth, sensor geometry and a sequence of frames, as arrays.

File format (``.npz``, written by :meth:`Dataset.save`): one NumPy archive with the arrays below
plus ``format = "fastslam-bench-dataset"``, ``version`` and a JSON ``meta`` string. See
``datasets/README.md``.

======================  =================  ==================================================
array                   shape              meaning
======================  =================  ==================================================
t                       (T,)               timestamps (s), file order
odom                    (T, 3)             odometry pose reading per frame
gt                      (T, 3)             ground-truth pose (NaN where unknown)
ranges                  (T, B)             LiDAR ranges (m); >= max_range is no return
angles                  (B,)               beam angles in the robot frame (rad)
lidar                   (3,)               max_range, min_range, range_sigma
sight_ptr               (T + 1,)           frame k's sightings are rows sight_ptr[k]:sight_ptr[k+1]
sightings               (K, 3)             landmark id, range (m), bearing (rad)
landmarks               (L, 2)             ground-truth landmark positions (NaN where unknown)
landmark_sensor         (4,)               max_range, fov, range_sigma, bearing_sigma
occ                     (rows, cols) bool  ground-truth occupancy (empty when unknown)
map_spec                (5,)               resolution, origin x, origin y, rows, cols
alphas                  (4,)               odometry noise parameters of the motion model
relations               (R, 5)             frame i, frame j, dx, dy, dtheta (real logs)
scan_geometry           (T,) int           scans that change geometry: frame k's beam angles
                                           are row scan_geometry[k] of angle_sets (version 2)
angle_sets              (G, B)             the beam angles of each geometry, NaN after its
                                           last beam; frame k has the first n of ranges[k]
======================  =================  ==================================================

A scanner that changes geometry from scan to scan (beam count, start angle) keeps each scan's own
angles: ``ranges`` is then (T, B) for the widest geometry, frame k's scan its first n_g values
(the rest is padding, never read), and ``lidar.angles`` the widest geometry's angles. Files with
one geometry are written as version 1, as before.
"""
from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from algorithms.types import Frame, LandmarkSensorSpec, LidarSpec, MapSpec, Setup

from bench.data.safe_io import check_bounds, check_map_spec
from bench.errors import DatasetError, located

FORMAT = "fastslam-bench-dataset"
VERSION = 2  # the newest this code reads; a file without per-scan geometry is written as version 1

_ARRAYS = ("t", "odom", "gt", "ranges", "angles", "lidar", "sight_ptr", "sightings", "landmarks",
           "landmark_sensor", "occ", "map_spec", "alphas", "relations", "scan_geometry", "angle_sets")


def scan_geometries(keys) -> tuple[np.ndarray, list]:
    """Group scans by geometry: ``keys`` is one hashable per scan (its beam count, first angle and
    increment, as the reader sees them); returns (index (T,) into the distinct keys, the distinct
    keys in order of first appearance)."""
    index: dict = {}
    out = np.empty(len(keys), dtype=np.int64)
    for k, key in enumerate(keys):
        out[k] = index.setdefault(key, len(index))
    return out, list(index)


def pad_geometries(angle_list) -> np.ndarray:
    """(G, B) angle sets, NaN after each geometry's last beam, from a list of angle arrays."""
    B = max(len(a) for a in angle_list)
    out = np.full((len(angle_list), B), np.nan)
    for g, a in enumerate(angle_list):
        out[g, :len(a)] = a
    return out


@dataclass
class Dataset:
    name: str
    t: np.ndarray
    odom: np.ndarray
    gt: np.ndarray
    map_spec: MapSpec
    ranges: np.ndarray | None = None
    lidar: LidarSpec | None = None
    sight_ptr: np.ndarray | None = None
    sightings: np.ndarray | None = None
    landmarks: np.ndarray | None = None
    landmark_sensor: LandmarkSensorSpec | None = None
    occ: np.ndarray | None = None
    alphas: tuple = (0.005, 0.005, 0.01, 0.01)
    relations: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    source: str = ""
    scan_geometry: np.ndarray | None = None  # (T,) row of angle_sets per scan, for a scanner that changes geometry
    angle_sets: np.ndarray | None = None  # (G, B), NaN after each geometry's last beam

    def __post_init__(self):
        self._angles = None
        self.validate()
        if self.scan_geometry is not None:
            counts = np.isfinite(self.angle_sets).sum(axis=1)
            self._counts = counts.astype(np.int64)
            self._angles = [np.ascontiguousarray(self.angle_sets[g, :counts[g]]) for g in range(len(counts))]

    @property
    def varying_geometry(self) -> bool:
        """The scans change geometry (beam count or angles) from scan to scan."""
        return self.scan_geometry is not None

    def scan_angles(self, k: int) -> np.ndarray:
        """Scan k's beam angles (the same array object for every scan of one geometry)."""
        if self._angles is None:
            return self.lidar.angles
        return self._angles[int(self.scan_geometry[k])]

    def scan_ranges(self, k: int) -> np.ndarray:
        """Scan k's ranges, without the padding of a narrower geometry."""
        if self._angles is None:
            return self.ranges[k]
        return self.ranges[k, :self._counts[int(self.scan_geometry[k])]]

    def beam_counts(self) -> dict:
        """Beams per scan -> number of scans."""
        if not self.has_scans:
            return {}
        if self._angles is None:
            return {int(self.ranges.shape[1]): len(self)}
        n = self._counts[self.scan_geometry]
        vals, cnt = np.unique(n, return_counts=True)
        return {int(v): int(c) for v, c in zip(vals, cnt)}

    def no_return_count(self) -> int:
        """Readings that are no return (at or above the maximum range, or below the minimum)."""
        if not self.has_scans:
            return 0
        r = self.ranges
        bad = (r >= self.lidar.max_range) | (r < self.lidar.min_range)
        if self._angles is not None:
            valid = np.arange(r.shape[1])[None, :] < self._counts[self.scan_geometry][:, None]
            bad &= valid
        return int(bad.sum())

    # ------------------------------------------------------------------ basics
    def __len__(self) -> int:
        return int(len(self.t))

    @property
    def has_scans(self) -> bool:
        return self.ranges is not None and self.lidar is not None

    @property
    def has_landmarks(self) -> bool:
        return self.sightings is not None and self.sight_ptr is not None and self.landmark_sensor is not None

    @property
    def has_ground_truth(self) -> bool:
        return bool(np.isfinite(self.gt).all())

    def provides(self) -> frozenset:
        p = {"odometry"}
        if self.has_scans:
            p.add("scan")
        if self.has_landmarks:
            p.add("landmarks")
        if self.has_ground_truth:
            p.add("ground_truth")
        if self.relations is not None and len(self.relations):
            p.add("relations")
        return frozenset(p)

    def validate(self):
        where = self.source or self.name
        T = len(self.t)
        if T == 0:
            raise DatasetError(located(where, "t", "dataset has no frames"))
        for name, arr, shape in (("odom", self.odom, (T, 3)), ("gt", self.gt, (T, 3))):
            if arr.shape != shape:
                raise DatasetError(located(where, name, f"expected shape {shape}, got {arr.shape}"))
        if not np.isfinite(self.odom).all():
            k = int(np.where(~np.isfinite(self.odom).all(axis=1))[0][0])
            raise DatasetError(located(where, f"odom[{k}]", "odometry must be finite"))
        if self.ranges is not None:
            if self.lidar is None:
                raise DatasetError(located(where, "lidar", "ranges given without sensor geometry"))
            if self.ranges.ndim != 2 or self.ranges.shape[0] != T:
                raise DatasetError(located(where, "ranges", f"expected shape ({T}, beams), got {self.ranges.shape}"))
            if self.ranges.shape[1] == 0:
                raise DatasetError(located(where, "ranges", "empty scans (0 beams)"))
            if self.ranges.shape[1] != self.lidar.beams:
                raise DatasetError(located(where, "ranges", f"{self.ranges.shape[1]} beams but {self.lidar.beams} beam angles"))
            bad = ~np.isfinite(self.ranges)
            if bad.any():
                k, b = (int(v) for v in np.argwhere(bad)[0])
                raise DatasetError(located(where, f"ranges[{k}][{b}]",
                                           f"range is {self.ranges[k, b]}; write no-return as max_range ({self.lidar.max_range:g})"))
            if (self.ranges < 0).any():
                k, b = (int(v) for v in np.argwhere(self.ranges < 0)[0])
                raise DatasetError(located(where, f"ranges[{k}][{b}]", "negative range"))
        if self.scan_geometry is not None:
            sg, a = self.scan_geometry, self.angle_sets
            if self.ranges is None or a is None:
                raise DatasetError(located(where, "scan_geometry", "per-scan geometry needs ranges and angle_sets"))
            if sg.shape != (T,) or not np.issubdtype(sg.dtype, np.integer):
                raise DatasetError(located(where, "scan_geometry", f"expected {T} integers, got shape {sg.shape}"))
            if a.ndim != 2 or a.shape[1] != self.ranges.shape[1] or len(a) == 0:
                raise DatasetError(located(where, "angle_sets", f"expected shape (geometries, {self.ranges.shape[1]}), got {a.shape}"))
            if sg.min() < 0 or sg.max() >= len(a):
                raise DatasetError(located(where, "scan_geometry", f"indices must be in [0, {len(a)})"))
            fin = np.isfinite(a)
            n = fin.sum(axis=1)
            if (n == 0).any() or (fin != (np.arange(a.shape[1])[None, :] < n[:, None])).any():
                raise DatasetError(located(where, "angle_sets", "each geometry needs >= 1 finite angle, then NaN padding only"))
        if self.sight_ptr is not None:
            if self.sight_ptr.shape != (T + 1,) or self.sight_ptr[0] != 0 or (np.diff(self.sight_ptr) < 0).any() \
                    or self.sightings is None or self.sight_ptr[-1] != len(self.sightings):
                raise DatasetError(located(where, "sight_ptr", "inconsistent with sightings"))
            if self.sightings.ndim != 2 or self.sightings.shape[1] != 3 or not np.isfinite(self.sightings).all():
                raise DatasetError(located(where, "sightings", "expected finite rows of (id, range, bearing)"))
        check_bounds(self)  # finite, bounded stamps, poses, sensor and map (bench.data.safe_io)

    # ------------------------------------------------------------------ frames
    def frame(self, k: int) -> Frame:
        sight = None
        if self.has_landmarks:
            sight = self.sightings[self.sight_ptr[k]:self.sight_ptr[k + 1]]
        return Frame(
            index=k,
            t=float(self.t[k]),
            odom=self.odom[k],
            ranges=self.scan_ranges(k) if self.ranges is not None else None,
            angles=self._angles[int(self.scan_geometry[k])] if self._angles is not None else None,
            sightings=sight,
            gt=self.gt[k] if np.isfinite(self.gt[k]).all() else None,
        )

    def frames(self):
        for k in range(len(self)):
            yield self.frame(k)

    @property
    def recorded(self) -> bool:
        """A real recording (a laser log), not a simulation."""
        return self.meta.get("source") not in (None, "", "simulated")

    def setup(self) -> Setup:
        initial = self.gt[0] if np.isfinite(self.gt[0]).all() else self.odom[0]
        n_lm = 0
        if self.landmarks is not None and len(self.landmarks):
            n_lm = len(self.landmarks)
        if self.has_landmarks and len(self.sightings):
            n_lm = max(n_lm, int(self.sightings[:, 0].max()) + 1)
        return Setup(
            initial_pose=np.array(initial, float),
            map_spec=self.map_spec,
            lidar=self.lidar if self.has_scans else None,
            landmark_sensor=self.landmark_sensor if self.has_landmarks else None,
            motion_alphas=tuple(float(a) for a in self.alphas),
            n_landmarks=n_lm,
            recorded=self.recorded,
        )

    def truncated(self, n: int) -> "Dataset":
        """The first n frames (for quick runs and tests)."""
        n = max(1, min(n, len(self)))
        sp = sg = None
        if self.sight_ptr is not None:
            sp = self.sight_ptr[: n + 1].copy()
            sg = self.sightings[: sp[-1]].copy()
        rel = None
        if self.relations is not None:
            keep = (self.relations[:, 0] < n) & (self.relations[:, 1] < n)
            rel = self.relations[keep]
        return Dataset(
            name=self.name, t=self.t[:n], odom=self.odom[:n], gt=self.gt[:n], map_spec=self.map_spec,
            ranges=None if self.ranges is None else self.ranges[:n], lidar=self.lidar, sight_ptr=sp,
            sightings=sg, landmarks=self.landmarks, landmark_sensor=self.landmark_sensor, occ=self.occ,
            alphas=self.alphas, relations=rel, meta={**self.meta, "truncated": n}, source=self.source,
            scan_geometry=None if self.scan_geometry is None else self.scan_geometry[:n], angle_sets=self.angle_sets,
        )

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict:
        xy = self.gt[:, :2] if self.has_ground_truth else self.odom[:, :2]
        path = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0
        d = {
            "name": self.name,
            "source": self.source or self.meta.get("source", ""),
            "frames": len(self),
            "scans": int(len(self)) if self.has_scans else 0,
            "beams": (self.lidar.beams if not self.varying_geometry else
                      ", ".join(f"{b} ({c} scans)" for b, c in self.beam_counts().items())) if self.has_scans else 0,
            "fov_deg": round(math.degrees(self.lidar.fov), 3) if self.has_scans else 0.0,
            "max_range_m": self.lidar.max_range if self.has_scans else None,
            "no_return_readings": self.no_return_count(),
            "duration_s": round(float(self.t.max() - self.t.min()), 3),
            "path_length_m": round(path, 3),
            "path_length_from": "ground truth" if self.has_ground_truth else "odometry",
            "landmarks": int(len(self.landmarks)) if self.landmarks is not None else 0,
            "sightings": int(len(self.sightings)) if self.sightings is not None else 0,
            "ground_truth": "poses" if self.has_ground_truth else ("relations" if self.relations is not None else "none"),
            "relations": int(len(self.relations)) if self.relations is not None else 0,
            "map": f"{self.map_spec.shape[1]} x {self.map_spec.shape[0]} cells at {self.map_spec.resolution:g} m",
        }
        if self.varying_geometry:
            d["scan_geometries"] = "; ".join(
                f"{len(a)} beams from {math.degrees(a[0]):.2f} deg by {math.degrees(a[1] - a[0]) if len(a) > 1 else 0:.3f} deg"
                f" ({int((self.scan_geometry == g).sum())} scans)" for g, a in enumerate(self._angles))
        for k in ("no_return_code", "scene", "sensor", "noise", "seed", "scan_topic", "odometry", "pose_frame"):
            if k in self.meta:
                d[k] = self.meta[k]
        for k, v in (self.meta.get("range_counts") or {}).items():  # ROS bags: REP 117 readings, kept and counted
            d[f"ranges_{k}"] = v
        return d

    # ------------------------------------------------------------------ I/O
    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        ms = self.map_spec
        arrays = {
            "format": np.array(FORMAT),
            "version": np.array(2 if self.varying_geometry else 1),
            "name": np.array(self.name),
            "meta": np.array(json.dumps(self.meta)),
            "t": self.t, "odom": self.odom, "gt": self.gt,
            "map_spec": np.array([ms.resolution, ms.origin[0], ms.origin[1], ms.shape[0], ms.shape[1]], float),
            "alphas": np.array(self.alphas, float),
        }
        if self.has_scans:
            arrays["ranges"] = self.ranges
            arrays["angles"] = np.asarray(self.lidar.angles, float)
            arrays["lidar"] = np.array([self.lidar.max_range, self.lidar.min_range, self.lidar.range_sigma])
        if self.has_landmarks:
            ls = self.landmark_sensor
            arrays["sight_ptr"] = self.sight_ptr
            arrays["sightings"] = self.sightings
            arrays["landmark_sensor"] = np.array([ls.max_range, ls.fov, ls.range_sigma, ls.bearing_sigma])
        if self.landmarks is not None:
            arrays["landmarks"] = self.landmarks
        if self.occ is not None:
            arrays["occ"] = self.occ
        if self.relations is not None:
            arrays["relations"] = self.relations
        if self.varying_geometry:
            arrays["scan_geometry"] = self.scan_geometry
            arrays["angle_sets"] = self.angle_sets
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path) -> "Dataset":
        path = Path(path)
        if not path.exists():
            raise DatasetError(located(path, None, "dataset file not found"))
        try:
            with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:  # closed on any error
                files = set(z.files)
                if "format" not in files or str(z["format"]) != FORMAT:
                    raise DatasetError(located(path, "format", f"not a fastslam-bench dataset (expected format {FORMAT!r})"))
                version = _version(path, z["version"])
                if version > VERSION:
                    raise DatasetError(located(path, "version", f"written by a newer fastslam-bench (version {version} > {VERSION})"))
                a = {k: z[k] for k in _ARRAYS if k in files}
                name = str(z["name"])
                meta = json.loads(str(z["meta"]))
        except DatasetError:
            raise
        except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, NotImplementedError, RuntimeError) as e:
            raise DatasetError(located(path, None, f"damaged or truncated dataset file ({type(e).__name__}: {e})")) from None
        for req in ("t", "odom", "gt", "map_spec"):
            if req not in a:
                raise DatasetError(located(path, req, "missing array"))
        _check_arrays(path, a, meta)
        m = a["map_spec"].astype(float)
        check_map_spec(path, m[0], m[1:3], (m[3], m[4]))  # before the int() of a huge or NaN count
        spec = MapSpec(float(m[0]), (float(m[1]), float(m[2])), (int(m[3]), int(m[4])))
        lidar = None
        if "ranges" in a:
            for req in ("lidar", "angles"):
                if req not in a:
                    raise DatasetError(located(path, req, "missing array: a dataset with ranges needs the lidar's geometry "
                                                     "(lidar = [max_range, min_range, range_sigma], angles)"))
            lv = a["lidar"]
            lidar = LidarSpec(angles=a["angles"], max_range=float(lv[0]), min_range=float(lv[1]), range_sigma=float(lv[2]))
        ls = None
        if "landmark_sensor" in a:
            v = a["landmark_sensor"]
            ls = LandmarkSensorSpec(float(v[0]), float(v[1]), float(v[2]), float(v[3]))
        return cls(
            name=name, t=a["t"], odom=a["odom"], gt=a["gt"], map_spec=spec, ranges=a.get("ranges"), lidar=lidar,
            sight_ptr=a.get("sight_ptr"), sightings=a.get("sightings"), landmarks=a.get("landmarks"),
            landmark_sensor=ls, occ=a.get("occ"), alphas=tuple(a.get("alphas", (0.005, 0.005, 0.01, 0.01))),
            relations=a.get("relations"), meta=meta, source=str(path),
            scan_geometry=a.get("scan_geometry"), angle_sets=a.get("angle_sets"),
        )


# the fixed sizes of a stored dataset's small arrays, and which arrays are one row per frame
_SIZES = {"map_spec": 5, "lidar": 3, "landmark_sensor": 4, "alphas": 4}
_COLUMNS = {"odom": 3, "gt": 3, "ranges": 0, "sightings": 3, "landmarks": 2, "occ": 0, "relations": 5}  # 0: any


def _check_arrays(path, a: dict, meta):
    """Refuse in one line a stored dataset whose arrays are not numbers of the documented shapes
    (a damaged or hand-made file), before anything is built from them."""
    if not isinstance(meta, dict):
        raise DatasetError(located(path, "meta", f"expected a JSON object, got {type(meta).__name__}"))
    for k, v in a.items():
        if not isinstance(v, np.ndarray):  # a member of the archive that is not a .npy array
            raise DatasetError(located(path, k, "not a NumPy array in the archive"))
        if v.dtype.kind not in "biuf":
            raise DatasetError(located(path, k, f"expected numbers, got an array of dtype {v.dtype}"))
        if k in _SIZES and v.shape != (_SIZES[k],):
            raise DatasetError(located(path, k, f"expected {_SIZES[k]} numbers, got shape {v.shape}"))
        if k in ("t", "angles", "sight_ptr") and v.ndim != 1:
            raise DatasetError(located(path, k, f"expected a 1-D array, got shape {v.shape}"))
        if k in _COLUMNS and (v.ndim != 2 or (_COLUMNS[k] and v.shape[1] != _COLUMNS[k])):
            want = f"(rows, {_COLUMNS[k]})" if _COLUMNS[k] else "2-D"
            raise DatasetError(located(path, k, f"expected shape {want}, got {v.shape}"))
        if k == "sight_ptr" and v.dtype.kind not in "iu":
            raise DatasetError(located(path, k, f"expected integer indices, got dtype {v.dtype}"))
        if k in ("map_spec", "lidar", "landmark_sensor", "alphas", "angles", "sightings", "relations") \
                and not np.isfinite(v.astype(float)).all():
            raise DatasetError(located(path, k, "values must be finite"))


def _version(path, v) -> int:
    """The format version of a stored dataset: a whole number."""
    ok = isinstance(v, np.ndarray) and v.shape == () and v.dtype.kind in "iuf" and np.isfinite(v) and float(v) == int(v) and 0 <= float(v) < 1e6
    if not ok:
        raise DatasetError(located(path, "version", f"expected a format version number (1 to {VERSION})"))
    return int(v)
    if "relations" in a and len(a["relations"]):
        ij = a["relations"][:, :2]
        if (ij < 0).any() or (ij >= len(a["t"])).any() or (ij != np.round(ij)).any():
            raise DatasetError(located(path, "relations", f"frame indices must be whole numbers in 0..{len(a['t']) - 1}"))
