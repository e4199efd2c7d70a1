"""CARMEN log reader and writer, and Kuemmerle et al. (2009) relation files.

Read: ``ODOM``, ``FLASER`` (180 deg front laser), ``ROBOTLASER1`` and ``RAWLASER1..4`` lines; one
frame per laser line, in file order (timestamps may go backwards: file order is kept). A laser
line's odometry is the ``ODOM`` lines' pose at its timestamp: interpolated between the two
consecutive ODOM lines next to it in the file whose stamps bracket it (heading on the shorter
arc), as the bag reader takes odometry at a scan's stamp. Where none do (no ODOM before or after
it, time going backwards), or with ``odom_at="line"``, it is the line's own pose triple
(FLASER, ROBOTLASER1) or the latest ODOM (RAWLASER). A logger that writes the latest ODOM into
each laser line makes that pose stale: on ``aces.raw.log.gz`` by 0.11 s at the median, and by
2.9 s across a gap in the laser while the robot turned 60 degrees.
Ranges at or above the log's no-return value read as no return.

Write: ``ODOM`` and ``ROBOTLASER1`` lines (which carry the beam geometry), so that other SLAM
tools can run on simulated scenes.
"""
from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np

from algorithms.types import LidarSpec, MapSpec, wrap_angle

from bench.data.dataset import Dataset, pad_geometries, scan_geometries
from bench.data.safe_io import MAX_COORD_M, MAX_TIME_S, check_values, map_spec_around, text_lines
from bench.errors import DatasetError, located

LOG_SUFFIXES = (".log", ".clf", ".carmen")


def is_log(path) -> bool:
    """A CARMEN log by its name: .log, .clf or .carmen, optionally gzipped."""
    name = Path(path).name.lower()
    if name.endswith(".gz"):
        name = name[:-3]
    return name.endswith(LOG_SUFFIXES)


LASER_TAGS = ("FLASER", "ROBOTLASER1", "RAWLASER1", "RAWLASER2", "RAWLASER3", "RAWLASER4")


def _floats(path, lineno, tag, field, tokens):
    try:
        vals = [float(v) for v in tokens]
    except ValueError:
        raise DatasetError(located(f"{path}:{lineno}", f"{tag} {field}", f"not a number in {' '.join(tokens)[:60]!r}")) from None
    if not all(math.isfinite(v) for v in vals):
        raise DatasetError(located(f"{path}:{lineno}", f"{tag} {field}", "value is not finite (NaN or inf)"))
    return vals


def _count(path, lineno, tag, field, tok):
    try:
        n = int(tok)
    except ValueError:
        raise DatasetError(located(f"{path}:{lineno}", f"{tag} {field}", f"expected an integer count, got {tok!r}")) from None
    if n < 0:
        raise DatasetError(located(f"{path}:{lineno}", f"{tag} {field}", "negative count"))
    return n


def read_carmen(path, resolution: float = 0.05, max_range: float | None = None, relations: str | Path | None = "auto",
                map_margin: float = 20.0, name: str | None = None, odom_at: str = "interpolate") -> Dataset:
    """Read a CARMEN log into a Dataset.

    ``max_range``: the no-return value (readings at or above it are no return); by default the
    log's no-return code where it has one (``no_return_code``: a value that recurs exactly at the
    top of the readings), capped by the maximum a ROBOTLASER1 / RAWLASER line states; with neither,
    every reading is a return. A laser line keeps its own geometry (FLASER: its reading count over
    180 degrees; ROBOTLASER1 / RAWLASER: its start angle, field of view and resolution): a log
    whose scans change geometry gives a Dataset with per-scan angles. ``relations``: a Kuemmerle relations file, ``"auto"`` for
    ``<log stem>.relations`` beside the log, or None. The map spec spans the odometry plus
    ``map_margin`` metres at ``resolution``. ``odom_at``: ``"interpolate"`` (the ODOM lines' pose at
    each laser line's timestamp, see the module doc) or ``"line"`` (the laser line's own pose).
    """
    if odom_at not in ("interpolate", "line"):
        raise DatasetError(f"odom_at {odom_at!r}: choose interpolate or line")
    path = Path(path)
    if not path.exists():
        raise DatasetError(located(path, None, "log file not found"))
    t, odom, scans = [], [], []
    odo_lines, odo_before = [], []  # every ODOM line's (t, x, y, theta); the last ODOM before each laser line
    geom = None
    geoms = []  # each laser line's geometry: (tag, readings, start angle, fov, max range, resolution)
    last_odom = None
    try:
        for lineno, line in text_lines(path, "CARMEN log"):
            tok = line.split()
            if not tok or tok[0].startswith("#"):
                continue
            tag = tok[0]
            if tag == "ODOM":
                if len(tok) < 8:
                    raise DatasetError(located(f"{path}:{lineno}", "ODOM", f"expected at least 8 fields (ODOM x y theta tv rv accel timestamp ...), got {len(tok)}"))
                last_odom = _floats(path, lineno, tag, "x y theta", tok[1:4])
                odo_lines.append((*_floats(path, lineno, tag, "timestamp", [tok[7]]), *last_odom))
                continue
            if tag not in LASER_TAGS:
                continue
            if len(tok) < 2:
                raise DatasetError(located(f"{path}:{lineno}", tag, "no fields after the tag"))
            if tag == "FLASER":
                n = _count(path, lineno, tag, "num_readings", tok[1])
                need = n + 11
                if len(tok) != need:
                    raise DatasetError(located(f"{path}:{lineno}", "FLASER", f"expected {need} fields for {n} readings, got {len(tok)}"))
                rr = _floats(path, lineno, tag, "ranges", tok[2:2 + n])
                pose = _floats(path, lineno, tag, "odom_x odom_y odom_theta", tok[2 + n + 3:2 + n + 6])
                ts = _floats(path, lineno, tag, "ipc_timestamp", [tok[2 + n + 6]])[0]
                g = ("FLASER", n, -math.pi / 2, math.pi)
            else:
                if len(tok) < 10:
                    raise DatasetError(located(f"{path}:{lineno}", tag, f"too few fields ({len(tok)})"))
                hdr = _floats(path, lineno, tag, "laser_type start_angle fov angular_res max_range accuracy remission_mode", tok[1:8])
                n = _count(path, lineno, tag, "num_readings", tok[8])
                if len(tok) < 9 + n + 1:
                    raise DatasetError(located(f"{path}:{lineno}", tag, f"expected {n} readings, line has {len(tok)} fields"))
                rr = _floats(path, lineno, tag, "ranges", tok[9:9 + n])
                nrem = _count(path, lineno, tag, "num_remissions", tok[9 + n])
                k = 10 + n + nrem
                if tag == "ROBOTLASER1":
                    need = k + 11 + 3
                    if len(tok) != need:
                        raise DatasetError(located(f"{path}:{lineno}", tag, f"expected {need} fields for {n} readings and {nrem} remissions, got {len(tok)}"))
                    pose = _floats(path, lineno, tag, "robot_x robot_y robot_theta", tok[k + 3:k + 6])
                    ts = _floats(path, lineno, tag, "timestamp", [tok[k + 11]])[0]
                else:
                    need = k + 3
                    if len(tok) != need:
                        raise DatasetError(located(f"{path}:{lineno}", tag, f"expected {need} fields for {n} readings and {nrem} remissions, got {len(tok)}"))
                    if last_odom is None:
                        raise DatasetError(located(f"{path}:{lineno}", tag, "laser line before any ODOM line: no pose for it"))
                    pose = list(last_odom)
                    ts = _floats(path, lineno, tag, "timestamp", [tok[k]])[0]
                g = (tag, n, hdr[1], hdr[2], hdr[4], hdr[3])
            if n == 0:
                raise DatasetError(located(f"{path}:{lineno}", f"{tag} num_readings", "empty scan (0 readings)"))
            if geom is None:
                geom = g
            elif g[0] != geom[0]:
                raise DatasetError(located(f"{path}:{lineno}", tag, f"{tag} lines after {geom[0]} lines: a log holds one laser"))
            geoms.append(g)
            t.append(ts)
            odom.append(pose)
            odo_before.append(len(odo_lines) - 1)
            scans.append(rr)
    except (OSError, EOFError, gzip.BadGzipFile) as e:
        raise DatasetError(located(path, None, f"cannot read log ({type(e).__name__}: {e})")) from None
    if not scans:
        raise DatasetError(located(path, None, "no laser lines (FLASER, ROBOTLASER1, RAWLASER) in the log"))
    index, distinct = scan_geometries(geoms)
    angle_list = [_beam_angles(g) for g in distinct]
    B = max(len(a) for a in angle_list)
    flat = np.concatenate([np.asarray(r, float) for r in scans])
    if (flat < 0).any():
        k = next(i for i, r in enumerate(scans) if min(r) < 0)
        raise DatasetError(located(path, f"scan {k} ranges", "negative range"))
    code = no_return_code(flat)
    stated = [g[4] for g in distinct if g[0] != "FLASER" and g[4] > 0]
    if max_range is not None:
        mr = float(max_range)
    elif stated:  # ROBOTLASER1 / RAWLASER state the sensor's maximum; a recurring top value below it is the code
        mr = min(min(stated), code) if code is not None else min(stated)
    elif code is not None:
        mr = code
    else:  # no code in the log: every reading is a return
        mr = float(np.nextafter(flat.max(), np.inf))
    ranges = np.full((len(scans), B), mr)
    for k, r in enumerate(scans):
        ranges[k, :len(r)] = r
    ranges = np.minimum(ranges, mr)
    angles = angle_list[int(np.argmax([len(a) for a in angle_list]))]
    lidar = LidarSpec(angles=angles, max_range=mr, min_range=0.0, range_sigma=0.01)
    odom = np.array(odom, float)
    tt = np.array(t, float)
    check_values(path, "laser timestamps", tt, MAX_TIME_S, "s")  # bounded before any arithmetic on them
    check_values(path, "laser line poses", odom[:, :2], MAX_COORD_M)
    if odo_lines:
        check_values(path, "ODOM timestamps", np.array(odo_lines, float)[:, 0], MAX_TIME_S, "s")
        check_values(path, "ODOM x y", np.array(odo_lines, float)[:, 1:3], MAX_COORD_M)
    if odom_at == "interpolate" and len(odo_lines) > 1:
        odom = _odometry_at(odom, tt, np.array(odo_lines, float), np.array(odo_before, np.int64))
    odom[:, 2] = wrap_angle(odom[:, 2])  # (-pi, pi], as algorithms.types promises
    spec = map_spec_around(path, odom[:, :2], map_margin, resolution)
    rel = None
    rel_path = None
    if relations == "auto":
        stem = path.name.split(".")[0]
        cand = path.with_name(stem + ".relations")
        rel_path = cand if cand.exists() else None
    elif relations is not None:
        rel_path = Path(relations)
    if rel_path is not None:
        rel = relations_to_frames(read_relations(rel_path), tt, rel_path)
    nm = name or path.name.split(".")[0]
    varying = len(distinct) > 1
    return Dataset(
        name=nm, t=tt, odom=odom, gt=np.full_like(odom, np.nan), map_spec=spec, ranges=ranges, lidar=lidar,
        relations=rel, meta={"source": "carmen", "log": str(path), "relations_file": str(rel_path) if rel_path else None,
                             "laser": geom[0], "no_return_code": code if code is not None and code >= mr else None},
        source=str(path), scan_geometry=index if varying else None,
        angle_sets=pad_geometries(angle_list) if varying else None,
    )


def _beam_angles(g) -> np.ndarray:
    """The beam angles of a laser line's geometry (``geoms`` in ``read_carmen``)."""
    if g[0] == "FLASER":  # 180 degrees in front, first beam at -90
        return np.linspace(-math.pi / 2, math.pi / 2, g[1])
    n, start, fov, angres = g[1], g[2], g[3], g[5]
    return start + np.arange(n) * (angres if angres > 0 else fov / max(n - 1, 1))


NO_RETURN_MIN_SHARE = 1e-4  # the code must be at least this share of the readings (and 10 of them) ...
NO_RETURN_DOMINANCE = 10.0  # ... and this many times as frequent as any other reading within 10 % below it


def no_return_code(ranges) -> float | None:
    """The value a laser log writes for no return, if it has one: the largest reading, when it
    recurs exactly and far more often than any reading near it (81.83 m in the Intel log, 2.8 % of
    its readings; 50.0 m in ACES, 0.8 %, where the next most frequent reading above 45 m occurs 40
    times against 11139). Real ranges near the top of a scanner's range scatter; a code repeats."""
    r = np.asarray(ranges, float).ravel()
    if r.size == 0:
        return None
    top = float(r.max())
    n_top = int((r == top).sum())
    if n_top < max(10, NO_RETURN_MIN_SHARE * r.size):
        return None
    near = r[(r >= 0.9 * top) & (r < top)]
    if near.size:
        _, counts = np.unique(near, return_counts=True)
        if n_top < NO_RETURN_DOMINANCE * counts.max():
            return None
    return top


def _odometry_at(odom, t, odo, before):
    """The laser lines' odometry (T, 3) at their timestamps ``t``: between two consecutive ODOM
    lines (``odo`` rows: t, x, y, theta) that bracket ``t[k]`` in time, the last one before laser
    line k in the file (``before[k]``) or its neighbour (a logger may write an ODOM line stamped
    just after the scan before the scan); else ``odom[k]``, the line's own pose."""
    out = odom.copy()
    done = np.zeros(len(t), dtype=bool)
    for shift in (0, -1, 1, -2):
        j = before + shift
        ok = ~done & (j >= 0) & (j + 1 < len(odo))
        i = np.where(ok)[0]
        a, b = odo[j[i]], odo[j[i] + 1]
        inside = (b[:, 0] > a[:, 0]) & (a[:, 0] <= t[i]) & (t[i] <= b[:, 0])
        i, a, b = i[inside], a[inside], b[inside]
        f = (t[i] - a[:, 0]) / (b[:, 0] - a[:, 0])
        out[i, 0] = a[:, 1] + f * (b[:, 1] - a[:, 1])
        out[i, 1] = a[:, 2] + f * (b[:, 2] - a[:, 2])
        out[i, 2] = a[:, 3] + f * wrap_angle(b[:, 3] - a[:, 3])
        done[i] = True
    return out


def read_relations(path) -> np.ndarray:
    """Kuemmerle relations: rows (t1, t2, x, y, yaw) from lines ``t1 t2 x y z roll pitch yaw``."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(located(path, None, "relations file not found"))
    rows = []
    for lineno, line in text_lines(path, "relations file"):
        tok = line.split()
        if not tok or tok[0].startswith("#"):
            continue
        if len(tok) != 8:
            raise DatasetError(located(f"{path}:{lineno}", "relation", f"expected 8 fields (t1 t2 x y z roll pitch yaw), got {len(tok)}"))
        v = _floats(path, lineno, "relation", "t1 t2 x y z roll pitch yaw", tok)
        rows.append((v[0], v[1], v[2], v[3], v[7]))
    if not rows:
        raise DatasetError(located(path, None, "no relations in file"))
    rows = np.array(rows, float)
    check_values(path, "relation t1 t2", rows[:, :2], MAX_TIME_S, "s")
    check_values(path, "relation x y", rows[:, 2:4], MAX_COORD_M)
    return rows


RELATION_STAMP_TOLERANCE = 1e-4  # s: relation files often print fewer decimals than the log


def relations_to_frames(rel: np.ndarray, t: np.ndarray, path=None, tol: float = RELATION_STAMP_TOLERANCE) -> np.ndarray:
    """Map relation timestamps to frame indices: the scan whose stamp is nearest, within ``tol``
    seconds (public relation files print as few as 5 decimals). A stamp with no scan that near,
    or with two scans equally near (a stamp the log repeats resolves to its first scan), is a
    one-line error naming the relation."""
    t = np.asarray(t, float)
    order = np.argsort(t, kind="stable")
    ts = t[order]
    out = np.empty((len(rel), 5))
    for r, (t1, t2, x, y, yaw) in enumerate(rel):
        idx = []
        for q in (t1, t2):
            k = int(np.searchsorted(ts, q))
            cands = [c for c in (k - 1, k) if 0 <= c < len(ts)]
            if not cands:
                raise DatasetError(located(path or "relations", f"relation {r + 1}", "the log has no scans"))
            d = [abs(ts[c] - q) for c in cands]
            best = min(d)
            if best > tol:
                raise DatasetError(located(path or "relations", f"relation {r + 1}",
                                           f"timestamp {q:.6f} matches no scan of the log within {tol:g} s "
                                           f"(nearest {ts[cands[int(np.argmin(d))]]:.6f})"))
            near = [c for c, dd in zip(cands, d) if dd - best <= 1e-9]  # ties within a nanosecond
            if len(near) > 1 and ts[near[0]] != ts[near[1]]:
                raise DatasetError(located(path or "relations", f"relation {r + 1}",
                                           f"timestamp {q:.6f} is equally near two scans ({ts[near[0]]:.6f} and {ts[near[1]]:.6f})"))
            # a repeated stamp: its first scan in file order (the sort is stable)
            idx.append(int(order[np.searchsorted(ts, ts[near[0]], "left")]))
        out[r] = (idx[0], idx[1], x, y, yaw)
    return out


def write_carmen(ds: Dataset, path) -> Path:
    """Write ODOM + ROBOTLASER1 lines (plain text, or gzip when the name ends in .gz)."""
    if not ds.has_scans:
        raise DatasetError(located(ds.source or ds.name, "ranges", "dataset has no scans to write as a CARMEN log"))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lid = ds.lidar

    def header(a):  # start angle, field of view, resolution of one geometry (every line carries its own)
        a = np.asarray(a, float)
        inc = float((a[-1] - a[0]) / (len(a) - 1)) if len(a) > 1 else 0.0
        return float(a[0]), float(a[-1] - a[0]) if len(a) > 1 else 0.0, inc

    heads = {}
    opener = gzip.open if path.suffix == ".gz" else open
    tmp = path.with_name(path.name + ".tmp")
    with opener(tmp, "wt") as fh:
        fh.write(f"# fastslam-bench CARMEN export of {ds.name} ({ds.meta.get('source', '')})\n")
        fh.write("# ODOM x y theta tv rv accel timestamp host logger_timestamp\n")
        fh.write("# ROBOTLASER1 type start_angle fov angular_res max_range accuracy remission_mode n ranges... 0 "
                 "laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv fwd_safety side_safety turn_axis timestamp host logger_timestamp\n")
        for k in range(len(ds)):
            x, y, th = (repr(float(v)) for v in ds.odom[k])
            ts = repr(float(ds.t[k]))
            fh.write(f"ODOM {x} {y} {th} 0 0 0 {ts} fastslam-bench {ts}\n")
            a = ds.scan_angles(k)
            h = heads.get(id(a)) or heads.setdefault(id(a), header(a))
            r = ds.scan_ranges(k)
            rr = " ".join(repr(float(v)) for v in r)
            fh.write(f"ROBOTLASER1 0 {h[0]!r} {h[1]!r} {h[2]!r} {lid.max_range!r} 0.01 0 {len(r)} {rr} 0 "
                     f"{x} {y} {th} {x} {y} {th} 0 0 0 0 0 {ts} fastslam-bench {ts}\n")
    tmp.replace(path)
    return path
