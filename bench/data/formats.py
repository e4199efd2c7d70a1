"""Trajectory and map files: TUM trajectories (read by evo) and ROS map_server PGM + YAML maps."""
from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from algorithms.types import MapSpec

from bench.errors import DatasetError, located, read_text


def write_tum(path, t, poses) -> Path:
    """Write ``t x y z qx qy qz qw`` lines for planar poses (N, 3) (yaw about z)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    poses = np.asarray(poses, float)
    half = poses[:, 2] / 2.0
    z = np.zeros(len(poses))
    data = np.column_stack([np.asarray(t, float), poses[:, 0], poses[:, 1], z, z, z, np.sin(half), np.cos(half)])
    tmp = path.with_name(path.name + ".tmp")
    np.savetxt(tmp, data, fmt="%.9f", header="timestamp x y z qx qy qz qw", comments="# ")
    tmp.replace(path)
    return path


def yaw_of_quaternion(qx, qy, qz, qw):
    """Heading (rad) of a unit quaternion (numbers or arrays)."""
    return np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))


def nearest_stamps(t_ref, t) -> tuple[np.ndarray, np.ndarray]:
    """For each time in ``t``: the index into ``t_ref`` of the nearest stamp (the earlier one on a
    tie; evo's association) and how far it is (s)."""
    t_ref, t = np.asarray(t_ref, float), np.asarray(t, float)
    order = np.argsort(t_ref, kind="stable")
    tr = t_ref[order]
    if len(tr) == 1:
        pick = np.zeros(len(t), dtype=int)
    else:
        pos = np.clip(np.searchsorted(tr, t), 1, len(tr) - 1)
        pick = np.where(np.abs(t - tr[pos - 1]) <= np.abs(tr[pos] - t), pos - 1, pos)
    return order[pick], np.abs(tr[pick] - t)


def read_tum(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM file: (t (N,), planar poses (N, 3)); yaw from the quaternion."""
    path = Path(path)
    text = read_text(path, "trajectory file (TUM)", DatasetError)
    rows = []
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        tok = s.replace(",", " ").split()
        if len(tok) != 8:
            raise DatasetError(located(f"{path}:{lineno}", "TUM line", f"expected 8 numbers 't x y z qx qy qz qw', got {len(tok)}: {s[:60]!r}"))
        try:
            v = [float(x) for x in tok]
        except ValueError:
            raise DatasetError(located(f"{path}:{lineno}", "TUM line", f"not a number in {s[:60]!r}")) from None
        if not all(math.isfinite(x) for x in v):
            raise DatasetError(located(f"{path}:{lineno}", "TUM line", "value is not finite"))
        qn = math.sqrt(sum(q * q for q in v[4:8]))
        if qn < 1e-9:
            raise DatasetError(located(f"{path}:{lineno}", "quaternion", "qx qy qz qw is zero: it gives no rotation"))
        v[4:8] = [q / qn for q in v[4:8]]  # as evo: a quaternion is a rotation up to its scale
        rows.append(v)
    if not rows:
        raise DatasetError(located(path, None, "no poses in trajectory file"))
    a = np.array(rows)
    from bench.data.safe_io import MAX_COORD_M, MAX_TIME_S, check_values

    check_values(path, "TUM t", a[:, 0], MAX_TIME_S, "s")
    check_values(path, "TUM x y", a[:, 1:3], MAX_COORD_M)
    qx, qy, qz, qw = a[:, 4], a[:, 5], a[:, 6], a[:, 7]
    yaw = yaw_of_quaternion(qx, qy, qz, qw)
    return a[:, 0], np.column_stack([a[:, 1], a[:, 2], yaw])


def write_map(stem, prob: np.ndarray, spec: MapSpec, occupied_thresh=0.65, free_thresh=0.196) -> tuple[Path, Path]:
    """Write ``stem.pgm`` + ``stem.yaml`` (ROS map_server). ``prob``: occupancy probability
    (rows, cols), row 0 = bottom, NaN = unknown."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    p = np.asarray(prob, float)
    img = np.full(p.shape, 205, dtype=np.uint8)  # unknown
    known = np.isfinite(p)
    img[known] = np.clip(np.round((1.0 - p[known]) * 254), 0, 254).astype(np.uint8)
    img = img[::-1]  # image top row = largest y
    pgm = stem.with_suffix(".pgm")
    with open(pgm, "wb") as fh:
        fh.write(f"P5\n# fastslam-bench map\n{img.shape[1]} {img.shape[0]}\n255\n".encode())
        fh.write(np.ascontiguousarray(img).tobytes())
    yml = stem.with_suffix(".yaml")
    yml.write_text(
        f"image: {pgm.name}\nmode: trinary\nresolution: {spec.resolution}\n"
        f"origin: [{spec.origin[0]}, {spec.origin[1]}, 0.0]\nnegate: 0\n"
        f"occupied_thresh: {occupied_thresh}\nfree_thresh: {free_thresh}\n"
    )
    return pgm, yml


def read_map(yaml_path) -> tuple[np.ndarray, MapSpec]:
    """Read a map_server map: (occupancy probability (rows, cols) row 0 = bottom, NaN unknown; spec)."""
    yaml_path = Path(yaml_path)
    if not yaml_path.exists():
        raise DatasetError(located(yaml_path, None, "map file not found"))
    meta = {}
    for lineno, line in enumerate(read_text(yaml_path, "map file (YAML)", DatasetError).splitlines(), 1):
        if ":" in line and not line.strip().startswith("#"):
            k, _, v = line.partition(":")
            meta[k.strip()] = v.strip()
    for req in ("image", "resolution", "origin"):
        if req not in meta:
            raise DatasetError(located(yaml_path, req, "missing key"))
    try:
        res = float(meta["resolution"])
        origin = [float(v) for v in meta["origin"].strip("[]").split(",")]
        negate = int(meta.get("negate", "0"))
    except ValueError:
        raise DatasetError(located(yaml_path, "resolution/origin/negate", "not numbers")) from None
    if len(origin) < 2:
        raise DatasetError(located(yaml_path, "origin", f"expected [x, y, yaw], got {meta['origin'][:60]!r}"))
    from bench.data.safe_io import MAX_MAP_CELLS, check_map_spec, short

    check_map_spec(yaml_path, res, origin[:2], (1, 1))
    pgm = yaml_path.parent / meta["image"]
    try:
        found = pgm.is_file()
    except (OSError, ValueError):  # a name too long, or with a NUL byte
        found = False
    if not found:
        raise DatasetError(located(yaml_path, "image", f"map image {meta['image'][:60]!r} not found beside it"))
    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)  # a bound, not a warning
            with Image.open(pgm) as im:
                if im.width * im.height > MAX_MAP_CELLS:
                    raise DatasetError(located(pgm, None, f"map image of {im.width} x {im.height} pixels is over the bound "
                                                          f"of {MAX_MAP_CELLS:,} cells"))
                img = np.asarray(im.convert("L"), dtype=float)[::-1]
    except DatasetError:
        raise
    except Exception as e:  # noqa: BLE001 - Pillow raises many types on a damaged image
        raise DatasetError(located(pgm, None, f"cannot read map image: {short(e, 120)}")) from None
    if negate == 1:
        img = 255 - img
    prob = 1.0 - img / 254.0
    prob[img == 205] = np.nan
    spec = MapSpec(res, (origin[0], origin[1]), (img.shape[0], img.shape[1]))
    return np.clip(prob, 0, 1), spec
