"""Scenes: an occupancy image with metric scale, a start pose, a route and point landmarks.

A scene is ``scenes/<name>.toml`` (format in docs/datasets.md). Any non-white pixel of the image is an
obstacle; the image's top row is the map's top (largest y): the grid is stored with row 0 at the
bottom, so cell (i, j) covers ``x in [ox + j res, ox + (j+1) res)``, ``y in [oy + i res, ...)``.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from algorithms.types import MapSpec, wrap_angle

from bench import scenes_dir  # noqa: F401  (where the scenes are; used here and by callers)
from bench.errors import SceneError, located, read_toml, resolve_named_toml

SCENE_KEYS = {"title", "description", "image", "size", "resolution", "origin", "start", "landmarks",
              "route", "motion", "sensor", "source"}
ROUTE_KEYS = {"controls", "waypoints", "speed", "max_turn", "tolerance", "dt", "max_steps"}
MOTION_KEYS = {"alphas"}
SENSOR_KEYS = {"default", "landmark_range", "landmark_fov", "landmark_range_sigma",
               "landmark_bearing_sigma"}

DEFAULT_ALPHAS = (0.005, 0.005, 0.01, 0.01)
MAX_SCENE_NUMBER = 1.0e6  # every number of a scene file (metres, radians, steps): bench.data.safe_io's bound


@dataclass
class Scene:
    name: str
    path: Path
    title: str
    description: str
    occ: np.ndarray  # (rows, cols) bool, row 0 = bottom
    map_spec: MapSpec
    start: np.ndarray  # (3,) x, y (m), theta (rad)
    controls: np.ndarray  # (S, 2): forward (m), turn (rad); turn is applied first
    landmarks: np.ndarray  # (L, 2)
    dt: float = 0.1
    alphas: tuple = DEFAULT_ALPHAS
    default_sensor: str = "reference"
    landmark_sensor: dict = field(default_factory=dict)
    source: str = ""

    @property
    def steps(self) -> int:
        return len(self.controls)

    def ground_truth(self) -> np.ndarray:
        """Poses (S+1, 3) after each control, starting at ``start``."""
        return integrate_controls(self.start, self.controls)

    def path_length(self) -> float:
        return float(np.abs(self.controls[:, 0]).sum())

    def summary(self) -> dict:
        return {
            "name": self.name,
            "title": self.title,
            "width_m": round(self.map_spec.width, 3),
            "height_m": round(self.map_spec.height, 3),
            "resolution_m": self.map_spec.resolution,
            "steps": self.steps,
            "path_length_m": round(self.path_length(), 3),
            "landmarks": int(len(self.landmarks)),
            "file": str(self.path),
        }


def integrate_controls(start, controls) -> np.ndarray:
    start = np.asarray(start, float)
    out = np.empty((len(controls) + 1, 3))
    out[0] = start
    x, y, th = start
    for k, (f, turn) in enumerate(controls):
        th = float(wrap_angle(th + turn))
        x += f * math.cos(th)
        y += f * math.sin(th)
        out[k + 1] = (x, y, th)
    return out


def list_scenes() -> list[str]:
    d = scenes_dir()
    return sorted(p.stem for p in d.glob("*.toml"))


def resolve_scene_path(name_or_path: str | os.PathLike) -> Path:
    return resolve_named_toml(name_or_path, scenes_dir(), "scene", SceneError)


def is_scene_ref(name_or_path) -> bool:
    try:
        resolve_scene_path(name_or_path)
        return True
    except SceneError:
        return False


def _num_list(path, key, v, n=None, positive=False):
    if not isinstance(v, (list, tuple)) or not all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in v):
        raise SceneError(located(path, key, f"expected a list of numbers, got {str(v)[:60]}"))
    if n is not None and len(v) != n:
        raise SceneError(located(path, key, f"expected {n} numbers, got {len(v)}"))
    if not all(math.isfinite(a) for a in v):
        raise SceneError(located(path, key, "numbers must be finite"))
    if not all(abs(a) <= MAX_SCENE_NUMBER for a in v):
        raise SceneError(located(path, key, f"numbers must be within +-{MAX_SCENE_NUMBER:g}"))
    if positive and not all(a > 0 for a in v):
        raise SceneError(located(path, key, "numbers must be positive"))
    return [float(a) for a in v]


def _number(path, key, v, positive=False, minimum=None):
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
        raise SceneError(located(path, key, f"expected a number, got {str(v)[:40]}"))
    if abs(v) > MAX_SCENE_NUMBER:
        raise SceneError(located(path, key, f"must be within +-{MAX_SCENE_NUMBER:g}, got {v:g}"))
    if positive and v <= 0:
        raise SceneError(located(path, key, f"must be positive, got {v}"))
    if minimum is not None and v < minimum:
        raise SceneError(located(path, key, f"must be at least {minimum}, got {v}"))
    return float(v)


def _check_keys(path, table, allowed, prefix=""):
    for k in table:
        if k not in allowed:
            raise SceneError(located(path, prefix + k, f"unknown key (allowed: {', '.join(sorted(allowed))})"))


def read_occupancy_image(path: Path) -> np.ndarray:
    """Boolean grid (rows, cols) from an image, row 0 = the image's bottom row."""
    from PIL import Image

    with Image.open(path) as im:
        im = im.convert("RGBA")
        a = np.asarray(im)
    rgb = a[..., :3]
    alpha = a[..., 3]
    occ = (rgb != 255).any(axis=-1) & (alpha > 0)
    return np.ascontiguousarray(occ[::-1])


def load_scene(name_or_path) -> Scene:
    path = resolve_scene_path(name_or_path)
    data = read_toml(path, "scene file (.toml)", SceneError)
    _check_keys(path, data, SCENE_KEYS)
    for req in ("resolution", "start", "route"):
        if req not in data:
            raise SceneError(located(path, req, "missing required key"))
    res = _number(path, "resolution", data["resolution"], positive=True)
    origin = _num_list(path, "origin", data.get("origin", [0.0, 0.0]), 2)

    if "image" in data and "size" in data:
        raise SceneError(located(path, "image", "give either 'image' or 'size', not both"))
    if "image" in data:
        if not isinstance(data["image"], str):
            raise SceneError(located(path, "image", "expected a file name"))
        img = (path.parent / data["image"]).resolve()
        if not img.exists():
            raise SceneError(located(path, "image", f"image file not found: {img}"))
        try:
            occ = read_occupancy_image(img)
        except Exception as e:  # PIL raises many types
            raise SceneError(located(path, "image", f"cannot read image {img.name}: {e}")) from None
    elif "size" in data:
        w, h = _num_list(path, "size", data["size"], 2, positive=True)
        occ = np.zeros((int(round(h / res)), int(round(w / res))), dtype=bool)
    else:
        raise SceneError(located(path, "image", "missing: give an 'image' file or a 'size' [width, height] in metres"))
    spec = MapSpec(res, (origin[0], origin[1]), (int(occ.shape[0]), int(occ.shape[1])))

    sx, sy, sdeg = _num_list(path, "start", data["start"], 3)
    start = np.array([sx, sy, float(wrap_angle(math.radians(sdeg)))])
    _check_inside(path, "start", spec, occ, start[None, :2], what="start pose")

    motion = data.get("motion", {})
    _check_keys(path, motion, MOTION_KEYS, "motion.")
    alphas = tuple(_num_list(path, "motion.alphas", motion.get("alphas", list(DEFAULT_ALPHAS)), 4))
    if any(a < 0 for a in alphas):
        raise SceneError(located(path, "motion.alphas", "must be non-negative"))

    sensor = data.get("sensor", {})
    _check_keys(path, sensor, SENSOR_KEYS, "sensor.")
    lm_sensor = {k: _number(path, "sensor." + k, v, positive=True) for k, v in sensor.items() if k != "default"}
    default_sensor = sensor.get("default", "reference")

    route = data["route"]
    if not isinstance(route, dict):
        raise SceneError(located(path, "route", "expected a table"))
    _check_keys(path, route, ROUTE_KEYS, "route.")
    dt = _number(path, "route.dt", route.get("dt", 0.1), positive=True)
    if ("controls" in route) == ("waypoints" in route):
        raise SceneError(located(path, "route", "give exactly one of 'controls' or 'waypoints'"))
    if "controls" in route:
        ctl = route["controls"]
        if not isinstance(ctl, list) or not ctl:
            raise SceneError(located(path, "route.controls", "expected a non-empty list of [forward_m, turn_deg]"))
        rows = [_num_list(path, f"route.controls[{k}]", c, 2) for k, c in enumerate(ctl)]
        controls = np.array(rows, dtype=float)
        controls[:, 1] = np.radians(controls[:, 1])
    else:
        wps = route["waypoints"]
        if not isinstance(wps, list) or not wps:
            raise SceneError(located(path, "route.waypoints", "expected a non-empty list of [x, y]"))
        pts = np.array([_num_list(path, f"route.waypoints[{k}]", w, 2) for k, w in enumerate(wps)])
        controls = waypoint_controls(
            start, pts,
            speed=_number(path, "route.speed", route.get("speed", 0.2), positive=True),
            max_turn=math.radians(_number(path, "route.max_turn", route.get("max_turn", 15.0), positive=True)),
            tolerance=_number(path, "route.tolerance", route.get("tolerance", 0.3), positive=True),
            max_steps=int(_number(path, "route.max_steps", route.get("max_steps", 20000), positive=True)),
            path=path,
        )
    gt = integrate_controls(start, controls)
    _check_inside(path, "route", spec, occ, gt[:, :2], what="route")

    lms = data.get("landmarks", [])
    if not isinstance(lms, list):
        raise SceneError(located(path, "landmarks", "expected a list of [x, y]"))
    lm = np.array([_num_list(path, f"landmarks[{k}]", v, 2) for k, v in enumerate(lms)], dtype=float).reshape(-1, 2)
    if len(lm):
        x0, y0, x1, y1 = spec.bounds
        bad = np.where((lm[:, 0] < x0) | (lm[:, 0] >= x1) | (lm[:, 1] < y0) | (lm[:, 1] >= y1))[0]
        if len(bad):
            raise SceneError(located(path, f"landmarks[{bad[0]}]", f"{lm[bad[0]].tolist()} lies outside the map {spec.bounds}"))

    for key in ("title", "description", "source"):
        if key in data and not isinstance(data[key], str):
            raise SceneError(located(path, key, "expected a string"))
    return Scene(
        name=path.stem, path=path, title=data.get("title", path.stem), description=data.get("description", ""),
        occ=occ, map_spec=spec, start=start, controls=controls, landmarks=lm, dt=dt, alphas=alphas,
        default_sensor=default_sensor, landmark_sensor=lm_sensor, source=data.get("source", ""),
    )


def _check_inside(path, key, spec: MapSpec, occ, xy, what):
    x0, y0, x1, y1 = spec.bounds
    out = np.where((xy[:, 0] < x0) | (xy[:, 0] >= x1) | (xy[:, 1] < y0) | (xy[:, 1] >= y1))[0]
    if len(out):
        k = out[0]
        step = f" at step {k}" if len(xy) > 1 else ""
        raise SceneError(located(path, key, f"{what} leaves the map{step}: ({xy[k, 0]:.3f}, {xy[k, 1]:.3f}) "
                                            f"is outside x [{x0:g}, {x1:g}), y [{y0:g}, {y1:g})"))
    i, j = spec.world_to_cell(xy)
    hit = np.where(occ[i, j])[0]
    if len(hit):
        k = hit[0]
        step = f" at step {k}" if len(xy) > 1 else ""
        raise SceneError(located(path, key, f"{what} is inside an obstacle{step}: ({xy[k, 0]:.3f}, {xy[k, 1]:.3f})"))


def waypoint_controls(start, waypoints, speed, max_turn, tolerance, max_steps=20000, path=None) -> np.ndarray:
    """Controls of a unicycle that turns toward each waypoint (at most ``max_turn`` per step) and
    drives ``speed`` metres per step, slowing down as it reaches the waypoint."""
    x, y, th = (float(v) for v in start)
    out = []
    for wi, (wx, wy) in enumerate(waypoints):
        while True:
            dx, dy = wx - x, wy - y
            dist = math.hypot(dx, dy)
            if dist <= tolerance:
                break
            err = float(wrap_angle(math.atan2(dy, dx) - th))
            turn = max(-max_turn, min(max_turn, err))
            fwd = min(speed, dist) if abs(err - turn) < 1e-12 and abs(err) < math.radians(45) else (
                0.25 * speed if abs(err) < math.radians(90) else 0.0)
            th = float(wrap_angle(th + turn))
            x += fwd * math.cos(th)
            y += fwd * math.sin(th)
            out.append((fwd, turn))
            if len(out) > max_steps:
                raise SceneError(located(path or "scene", f"route.waypoints[{wi}]",
                                         f"not reached within {max_steps} steps (unreachable with speed/max_turn?)"))
    return np.array(out, dtype=float).reshape(-1, 2)
