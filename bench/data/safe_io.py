"""Reading untrusted files safely: one decoding rule, one error wrapper, stated bounds.

Every reader of the harness goes through these, so that any input either reads into a valid
``Dataset`` or fails with one ``DatasetError`` line that names the file (``docs/robustness.md``):

- **one decoding rule** (``text_lines``, and ``bench.errors.read_text`` for whole files): text is
  UTF-8; a byte that is not is refused, naming the file, the line and the column. A line longer
  than ``MAX_LINE_BYTES`` is refused too (a damaged stream must not be read into memory whole);
- **one error wrapper** (``read_errors``): what a decompressor (gzip/zlib, bz2, lz4, zstd) or the
  bag library (``rosbags``) raises on a damaged or truncated file becomes one ``DatasetError``
  line naming the file, the exception's type and the first part of its message;
- **bounds**, checked before anything is allocated from them: coordinates within
  ``MAX_COORD_M`` metres of the origin, timestamps within ``MAX_TIME_S`` seconds of the epoch,
  ranges at most ``MAX_RANGE_M``, and a map of at most ``MAX_MAP_CELLS`` cells
  (``map_spec_around``, ``check_bounds``).
"""
from __future__ import annotations

import gzip
import math
import struct
import zlib
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from bench.errors import DatasetError, located, not_utf8

MAX_COORD_M = 1.0e6  # |x|, |y| of any pose: 1000 km, beyond any indoor or outdoor 2D log
MAX_TIME_S = 1.0e11  # |t|: year 5138 as UNIX time; ROS and CARMEN stamps are far below
MAX_RANGE_M = 1.0e4  # a range or a sensor's max range: 10 km, beyond every 2D LiDAR
MAX_MAP_CELLS = 100_000_000  # rows x cols of a map: 10 000 x 10 000 cells (500 m square at 5 cm)
MAX_BEAMS = 100_000  # beams per scan
MAX_LINE_BYTES = 1 << 20  # one text line: 1 MiB (a 1081-beam ROBOTLASER1 line is about 10 KiB)
MAX_MESSAGE = 200  # characters of a library's message kept in a one-line error


def short(msg, limit: int = MAX_MESSAGE) -> str:
    """The first line of ``msg``, at most ``limit`` characters (an ellipsis where cut)."""
    s = str(msg).strip().splitlines()[0] if str(msg).strip() else ""
    return s if len(s) <= limit else s[: limit - 3] + "..."


# ----------------------------------------------------------------------------- decoding
def _open_binary(path: Path):
    if path.name.lower().endswith(".gz"):
        return gzip.open(path, "rb")
    return open(path, "rb")


def text_lines(path, what: str = "file"):
    """Yield ``(lineno, line)`` of a text file (gzip-compressed when its name ends in ``.gz``),
    decoded as UTF-8 line by line: a byte that is not UTF-8, or a line over ``MAX_LINE_BYTES``, is
    a one-line ``DatasetError`` naming ``path:lineno``. Decompression errors are turned into
    ``DatasetError`` by ``read_errors``."""
    path = Path(path)
    with read_errors(path, what), _open_binary(path) as fh:
        lineno = 0
        while True:
            raw = fh.readline(MAX_LINE_BYTES + 1)
            if not raw:
                return
            lineno += 1
            if len(raw) > MAX_LINE_BYTES:
                raise DatasetError(located(f"{path}:{lineno}", None, f"line longer than {MAX_LINE_BYTES} bytes: "
                                                                   f"not a {what}"))
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError as e:
                raise DatasetError(located(f"{path}:{lineno}", None, not_utf8(raw, e.start, what))) from None
            yield lineno, line


# ----------------------------------------------------------------------------- errors
def _library_errors() -> tuple:
    """The exceptions that decompressors and the bag library raise on damaged input."""
    import bz2  # noqa: F401 - bz2 raises OSError
    import lzma
    import sqlite3

    errs = [OSError, EOFError, zlib.error, gzip.BadGzipFile, lzma.LZMAError, struct.error, sqlite3.Error]
    try:
        from rosbags.highlevel.anyreader import AnyReaderError
        from rosbags.rosbag1 import ReaderError as Bag1Error
        from rosbags.rosbag2 import ReaderError as Bag2Error

        errs += [AnyReaderError, Bag1Error, Bag2Error]
    except ImportError:  # pragma: no cover - rosbags is a dependency
        pass
    try:
        import apsw  # rosbags' sqlite3 storage (ROS 2 .db3)

        errs.append(apsw.Error)
    except ImportError:
        pass
    try:
        from rosbags.serde import SerdeError

        errs.append(SerdeError)
    except ImportError:  # pragma: no cover
        pass
    return tuple(errs)


# what a bag library raises from inside its parsers on a damaged bag (a length field that points
# past the end, a type hash that does not match, a bad UTF-8 topic name, ...)
_PARSER_ERRORS = (AssertionError, IndexError, KeyError, ValueError, TypeError, OverflowError, RuntimeError,
                  UnicodeDecodeError)


@contextmanager
def read_errors(path, what: str = "file", parser_errors: bool = False):
    """Turn decompression and I/O errors (and, with ``parser_errors``, what a third-party parser
    such as the bag library raises on damaged input) into one ``DatasetError`` line naming
    ``path``. A ``BenchError`` passes through as it is."""
    from bench.errors import BenchError

    catch = _library_errors() + (_PARSER_ERRORS if parser_errors else ())
    try:
        yield
    except BenchError:
        raise
    except MemoryError:
        raise DatasetError(located(path, None, f"cannot read the {what}: it asks for more memory than there is "
                                               "(a damaged length field?)")) from None
    except catch as e:
        detail = short(e, 120) or "no message"
        raise DatasetError(located(path, None, f"cannot read the {what}: damaged or truncated "
                                               f"({type(e).__name__}: {detail})")) from None


# ----------------------------------------------------------------------------- bounds
def check_values(where, name: str, values, bound: float, unit: str = "m"):
    """Refuse in one line a value of ``values`` that is not finite or beyond ``bound`` in magnitude
    (the first one, with its index)."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(a) | (np.abs(a) > bound)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        at = "".join(f"[{i}]" for i in idx) if a.ndim else ""
        v = float(a[idx]) if a.ndim else float(a)
        what = "not finite" if not math.isfinite(v) else f"beyond the bound of {bound:g} {unit}"
        raise DatasetError(located(where, f"{name}{at}", f"value {v:g} is {what}"))


def check_map_spec(where, resolution, origin, shape):
    """Refuse a map that is not a positive, finite grid of at most ``MAX_MAP_CELLS`` cells within
    ``MAX_COORD_M`` of the origin."""
    res = float(resolution)
    if not (math.isfinite(res) and res > 0):
        raise DatasetError(located(where, "map resolution", f"{res:g} m: expected a positive number"))
    check_values(where, "map origin", origin, MAX_COORD_M)
    check_values(where, "map shape", shape, MAX_MAP_CELLS, "cells")
    rows, cols = (int(v) for v in shape)
    if rows < 1 or cols < 1:
        raise DatasetError(located(where, "map shape", f"{rows} x {cols} cells: expected at least one cell"))
    if rows * cols > MAX_MAP_CELLS:
        raise DatasetError(located(where, "map extent", f"{cols} x {rows} cells at {res:g} m is over the bound of "
                                                        f"{MAX_MAP_CELLS:,} cells (odometry far away or damaged?)"))


def map_spec_around(where, xy, margin: float, resolution: float):
    """The MapSpec spanning the points ``xy`` (N, 2) plus ``margin`` metres at ``resolution``,
    after checking the points and the map against the bounds (one-line ``DatasetError``)."""
    from algorithms.types import MapSpec

    res = float(resolution)
    if not (math.isfinite(res) and res > 0):
        raise DatasetError(located(where, "resolution", f"{res:g} m: expected a positive number"))
    xy = np.asarray(xy, dtype=float)
    check_values(where, "odometry x y", xy, MAX_COORD_M)
    lo = xy.min(axis=0) - margin
    hi = xy.max(axis=0) + margin
    with np.errstate(over="ignore"):
        size = np.ceil((hi - lo) / res)  # (cols, rows), as floats: a tiny resolution gives inf, not an error
    if not (np.isfinite(size).all() and (size <= MAX_MAP_CELLS).all() and float(size[0]) * float(size[1]) <= MAX_MAP_CELLS):
        raise DatasetError(located(where, "map extent", f"{hi[0] - lo[0]:.6g} x {hi[1] - lo[1]:.6g} m at {res:g} m is over "
                                                        f"the bound of {MAX_MAP_CELLS:,} cells (odometry far away or damaged?)"))
    rows, cols = int(size[1]), int(size[0])
    check_map_spec(where, res, (lo[0], lo[1]), (rows, cols))
    return MapSpec(res, (float(lo[0]), float(lo[1])), (rows, cols))


def check_bounds(ds):
    """The bounds of a valid Dataset (called by ``Dataset.validate``): finite, bounded stamps and
    poses, a bounded sensor, a bounded map."""
    where = ds.source or ds.name
    check_values(where, "t", ds.t, MAX_TIME_S, "s")
    check_values(where, "odom", ds.odom[:, :2], MAX_COORD_M)
    gt = np.asarray(ds.gt, float)
    part = np.isnan(gt).any(axis=1) & ~np.isnan(gt).all(axis=1)
    if part.any():
        raise DatasetError(located(where, f"gt[{int(np.flatnonzero(part)[0])}]",
                                   "partly unknown: a ground-truth pose is known whole (x, y, theta) or NaN whole"))
    check_values(where, "gt", np.where(np.isnan(gt), 0.0, gt), MAX_COORD_M)
    ms = ds.map_spec
    check_map_spec(where, ms.resolution, ms.origin, ms.shape)
    if ds.lidar is not None:
        lid = ds.lidar
        if len(lid.angles) > MAX_BEAMS:
            raise DatasetError(located(where, "angles", f"{len(lid.angles)} beams: over the bound of {MAX_BEAMS}"))
        check_values(where, "angles", lid.angles, 100.0, "rad")
        check_values(where, "lidar max_range", lid.max_range, MAX_RANGE_M)
        check_values(where, "lidar min_range", lid.min_range, MAX_RANGE_M)
        if not lid.max_range > 0:
            raise DatasetError(located(where, "lidar max_range", f"{lid.max_range:g} m: expected a positive range"))
        if ds.ranges is not None:
            check_values(where, "ranges", ds.ranges, MAX_RANGE_M)
