"""A mutation fuzzer for every input format fastslam-bench reads (see docs/robustness.md).

It builds small seed inputs of each format family (excerpts of the real Intel and ACES logs and
bag, and files written by the harness's own writers), mutates them (special-value tokens,
truncation, deleted / duplicated / swapped lines, byte flips inside compressed streams, truncated
and bit-flipped bags, damaged arrays) and opens each the way the CLI does. The rule checked: an
input either reads into a valid result (finite values, a bounded map) or fails with one
``BenchError`` line that names the file; no other exception, no warning, no hang.

Each input is opened in a forked worker process under a memory limit (``RLIMIT_AS``) and a time
limit; a worker that runs past it is killed and the input counted as a hang. Every random draw
comes from a ``numpy.random.Generator`` seeded by (campaign seed, family, input number), so a
finding is reproduced by its number.
"""
from __future__ import annotations

import gzip
import io
import json
import math
import os
import re
import shutil
import signal
import sys
import time
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SHARED = Path(os.environ.get("FASTSLAM_BENCH_SHARED", ROOT.parent / "shared" / "data"))
REAL = SHARED / "real"

# the rule's bounds, stated here independently of bench.data.safe_io (so the check can fail)
MAX_CELLS = 100_000_000
MAX_ABS = 1.0e6
MAX_REFUSAL_CHARS = 300  # a refusal's length besides the file's path
MAX_BAG_REFUSAL_CHARS = 200  # a bag's refusal (the bound)

SPECIALS = ["nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e308", "-1e308", "1e400", "99999999999",
            "-99999999999", "9" * 40, "-1", "-0", "0", "0.0", "1e-320", "", " ", "é", "\u2212" + "1", "\x00",
            "\x00\x00", "1\x002", "0x10", "1_000", "+", "--", "1e", ".", "a" * 300, "\ufeff", "true", "[]", "{}",
            '"', "'", "#", "=", "[", "]", ",", "\t", "\r", "2147483648", "-2147483649", "18446744073709551616"]
RAW_SPECIALS = [b"\xff", b"\xfe\xfe", b"\xc3", b"\x80", b"\xed\xa0\x80"]  # bytes that are not UTF-8


# ----------------------------------------------------------------------------- mutators
def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True) or [b""]


def m_token(rng, data: bytes) -> bytes:
    """Replace one whitespace-separated token (or a number inside a line) with a special value."""
    lines = _lines(data)
    i = int(rng.integers(len(lines)))
    line = lines[i]
    spans = [m.span() for m in re.finditer(rb"[^\s\[\],=]+", line)]
    if not spans:
        return data
    a, b = spans[int(rng.integers(len(spans)))]
    if rng.random() < 0.15:
        new = RAW_SPECIALS[int(rng.integers(len(RAW_SPECIALS)))]
    else:
        new = SPECIALS[int(rng.integers(len(SPECIALS)))].encode("utf-8")
    lines[i] = line[:a] + new + line[b:]
    return b"".join(lines)


def m_number(rng, data: bytes) -> bytes:
    """Replace one number anywhere with a special numeric value."""
    spans = [m.span() for m in re.finditer(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?", data)]
    if not spans:
        return m_token(rng, data)
    a, b = spans[int(rng.integers(len(spans)))]
    new = [b"nan", b"inf", b"-inf", b"1e308", b"-1e308", b"99999999999", b"-1", b"0", b"1e-300", b"1e30",
           b"123456789012345678901234567890", b"-0.0"][int(rng.integers(12))]
    return data[:a] + new + data[b:]


def m_truncate(rng, data: bytes) -> bytes:
    return data[: int(rng.integers(len(data) + 1))] if data else data


def m_delete_line(rng, data: bytes) -> bytes:
    lines = _lines(data)
    del lines[int(rng.integers(len(lines)))]
    return b"".join(lines)


def m_duplicate_line(rng, data: bytes) -> bytes:
    lines = _lines(data)
    i = int(rng.integers(len(lines)))
    lines.insert(i, lines[i])
    return b"".join(lines)


def m_swap_lines(rng, data: bytes) -> bytes:
    lines = _lines(data)
    i, j = (int(v) for v in rng.integers(len(lines), size=2))
    lines[i], lines[j] = lines[j], lines[i]
    return b"".join(lines)


def m_tag_only(rng, data: bytes) -> bytes:
    """Cut one line after its first token (``FLASER`` with nothing after the tag)."""
    lines = _lines(data)
    i = int(rng.integers(len(lines)))
    tok = lines[i].split()
    lines[i] = (tok[0] if tok else b"") + (b"\n" if rng.random() < 0.8 else b"")
    return b"".join(lines)


def m_cut_line(rng, data: bytes) -> bytes:
    """Drop the tokens of one line from a random token on."""
    lines = _lines(data)
    i = int(rng.integers(len(lines)))
    tok = lines[i].split()
    lines[i] = b" ".join(tok[: int(rng.integers(len(tok) + 1))]) + b"\n"
    return b"".join(lines)


def m_insert_line(rng, data: bytes) -> bytes:
    lines = _lines(data)
    extra = [b"PARAM robot_front_laser_max 81.9 host 0\n", b"FLASER\n", b"ODOM\n", b"ROBOTLASER1 0\n",
             b"RAWLASER1 0 -1.57 3.14 0.0174 81.9 0.01 0 0 0\n", b"ODOM 1e308 0 0 0 0 0 1 h 1\n",
             b"FLASER 2 1 1 0 0 0 0 0 0 1e308 h 1\n", b"# \xff comment\n", b"\x00\n", b"[x]\n", b"a = [\n",
             b"NEWTAG 1 2 3\n", b"0 0 0 0 0 0 0 0\n"]
    lines.insert(int(rng.integers(len(lines) + 1)), extra[int(rng.integers(len(extra)))])
    return b"".join(lines)


def _span(data: bytes, lo: int, hi: int | None) -> tuple[int, int]:
    """The byte range [lo, hi) a mutation may touch: the whole input when none is given or it is empty."""
    hi = len(data) if hi is None else hi
    return (0, len(data)) if hi <= lo else (lo, hi)


def m_flip_bits(rng, data: bytes, lo: int = 0, hi: int | None = None) -> bytes:
    if not data:
        return data
    lo, hi = _span(data, lo, hi)
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 9))):
        k = int(rng.integers(lo, hi))
        b[k] ^= 1 << int(rng.integers(8))
    return bytes(b)


def m_set_bytes(rng, data: bytes, lo: int = 0, hi: int | None = None) -> bytes:
    if not data:
        return data
    lo, hi = _span(data, lo, hi)
    b = bytearray(data)
    k = int(rng.integers(lo, hi))
    n = int(rng.integers(1, 17))
    v = [0x00, 0xFF, 0x7F, 0x80][int(rng.integers(4))]
    b[k:k + n] = bytes([v]) * len(b[k:k + n])
    return bytes(b)


def m_splice(rng, data: bytes) -> bytes:
    """Duplicate or delete a run of bytes."""
    if len(data) < 2:
        return data
    a = int(rng.integers(len(data)))
    n = int(rng.integers(1, min(4096, len(data) - a) + 1))
    return data[:a] + data[a:a + n] * 2 + data[a + n:] if rng.random() < 0.5 else data[:a] + data[a + n:]


TEXT_MUTATORS = [m_token, m_token, m_token, m_number, m_number, m_truncate, m_delete_line, m_duplicate_line,
                 m_swap_lines, m_tag_only, m_cut_line, m_insert_line, m_flip_bits, m_set_bytes]
BINARY_MUTATORS = [m_flip_bits, m_flip_bits, m_set_bytes, m_truncate, m_splice]


def mutate_text(rng, data: bytes) -> tuple[bytes, str]:
    n = 1 + int(rng.random() < 0.3) + int(rng.random() < 0.1)
    names = []
    for _ in range(n):
        m = TEXT_MUTATORS[int(rng.integers(len(TEXT_MUTATORS)))]
        data = m(rng, data)
        names.append(m.__name__[2:])
    return data, "+".join(names)


def mutate_binary(rng, data: bytes) -> tuple[bytes, str]:
    m = BINARY_MUTATORS[int(rng.integers(len(BINARY_MUTATORS)))]
    return m(rng, data), m.__name__[2:]


def mutate_gzip(rng, data: bytes) -> tuple[bytes, str]:
    """A gzip stream: its text mutated and compressed again, or bytes flipped inside the
    compressed stream (after the 10-byte header, before the 8-byte trailer), or cut short."""
    r = rng.random()
    if r < 0.35:
        text, how = mutate_text(rng, gzip.decompress(data))
        return gzip.compress(text, mtime=0), "text:" + how
    if r < 0.8:
        f = m_flip_bits if rng.random() < 0.6 else m_set_bytes
        return f(rng, data, 10, max(11, len(data) - 8)), "stream:" + f.__name__[2:]
    if r < 0.9:
        return m_truncate(rng, data), "truncate"
    return m_flip_bits(rng, data), "anywhere:flip_bits"


# ----------------------------------------------------------------------------- seeds
@dataclass
class Seed:
    """One seed input: its files (name -> bytes), which of them the mutator changes (name ->
    "text" / "binary" / "gzip" / "npz" / "bag"), and the name that is opened."""
    files: dict
    mutable: dict
    target: str


@dataclass
class Family:
    name: str
    description: str
    seeds: list
    open: Callable  # open(target_path) -> result, raising BenchError on bad input
    check: Callable  # check(result) -> "" when valid, else what is wrong


def _excerpt_carmen(src: Path, lasers: int, skip: int = 0) -> bytes:
    """The first ``lasers`` laser lines (after ``skip``) of a CARMEN log with the ODOM lines
    among them, and its comment lines."""
    out, n = [], 0
    with gzip.open(src, "rb") as fh:
        for line in fh:
            tag = line.split(b" ", 1)[0]
            if tag.startswith(b"#"):
                out.append(line)
                continue
            if tag == b"FLASER":
                n += 1
            if n <= skip:
                continue
            if n > skip + lasers:
                break
            out.append(line)
    return b"".join(out)


def _relations_for(log: bytes, rel_src: Path, limit: int = 40) -> bytes:
    stamps = []
    for line in log.splitlines():
        tok = line.split()
        if tok and tok[0] == b"FLASER":
            stamps.append(float(tok[-3]))
    lo, hi = min(stamps), max(stamps)
    keep = []
    for line in rel_src.read_bytes().splitlines(keepends=True):
        tok = line.split()
        if len(tok) == 8 and lo <= float(tok[0]) <= hi and lo <= float(tok[1]) <= hi:
            keep.append(line)
        if len(keep) >= limit:
            break
    return b"".join(keep)


def _bag1_excerpt(src: Path, out: Path, scans: int, compression: str | None):
    """The messages of the first ``scans`` scans of a ROS 1 bag (with /tf_static), rewritten."""
    from rosbags.rosbag1 import Reader, Writer

    with Reader(src) as r:
        w = Writer(out)
        if compression == "bz2":
            w.set_compression(Writer.CompressionFormat.BZ2)
        elif compression == "lz4":
            w.set_compression(Writer.CompressionFormat.LZ4)
        w.chunk_threshold = 16 * 1024  # several chunks: damage in one of them
        with w:
            conns = {}
            for c in r.connections:
                conns[c.id] = w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
            n = 0
            for c, t, raw in r.messages():
                w.write(conns[c.id], t, raw)
                if c.topic == "/scan":
                    n += 1
                    if n >= scans:
                        break


def build_seeds(work: Path) -> dict[str, Family]:
    """The format families and their seed inputs (built once into ``work``)."""
    os.environ.setdefault("FASTSLAM_BENCH_CACHE", str(work / "cache"))
    from bench.data.carmen import write_carmen
    from bench.data.formats import read_map, read_tum, write_map, write_tum
    from bench.data.rosbag import write_rosbag2
    from bench.data.simulate import simulate
    from bench.data.sources import open_dataset
    from bench.data.scene import load_scene
    from bench.run.specs import load_suite
    from bench import SCENES, SUITES

    work.mkdir(parents=True, exist_ok=True)
    sim = simulate("scene_1", seed=0, sensor="sparse").truncated(12)
    fam: dict[str, Family] = {}

    # CARMEN logs: excerpts of Intel and ACES (FLASER, ODOM), a PARAM header, and a ROBOTLASER1 export
    intel = _excerpt_carmen(REAL / "intel.raw.log.gz", 25)
    aces = _excerpt_carmen(REAL / "aces.raw.log.gz", 20, skip=200)
    params = b"PARAM robot_front_laser_max 81.9 nohost 0.0\nPARAM laser_front_laser_resolution 1.0 nohost 0.0\n"
    sim_log = work / "sim.log"
    write_carmen(sim, sim_log)
    carmen_seeds = [Seed({"log.log": params + intel}, {"log.log": "text"}, "log.log"),
                    Seed({"log.log": aces}, {"log.log": "text"}, "log.log"),
                    Seed({"log.log": sim_log.read_bytes()}, {"log.log": "text"}, "log.log")]
    fam["carmen"] = Family("carmen", "CARMEN logs (FLASER, ODOM, ROBOTLASER1, PARAM)", carmen_seeds,
                           lambda p: open_dataset(p, relations=None), check_dataset)
    fam["carmen-gz"] = Family("carmen-gz", "gzip-compressed CARMEN logs (.log.gz)",
                              [Seed({"log.log.gz": gzip.compress(s.files["log.log"], mtime=0)}, {"log.log.gz": "gzip"},
                                    "log.log.gz") for s in carmen_seeds], lambda p: open_dataset(p, relations=None),
                              check_dataset)
    rel_log = _excerpt_carmen(REAL / "intel.raw.log.gz", 120, skip=190)  # where the relations begin
    rel = _relations_for(rel_log, REAL / "intel.relations")
    fam["relations"] = Family("relations", "Kuemmerle relations files (with an Intel excerpt)",
                              [Seed({"intel.log": rel_log, "intel.relations": rel}, {"intel.relations": "text"}, "intel.log")],
                              lambda p: open_dataset(p), check_dataset)
    tum = work / "gt.tum"
    write_tum(tum, sim.t, sim.gt)
    fam["tum"] = Family("tum", "TUM trajectories", [Seed({"traj.tum": tum.read_bytes()}, {"traj.tum": "text"}, "traj.tum")],
                        read_tum, check_tum)

    scene_toml = (SCENES / "scene_1.toml").read_bytes()
    scene_png = (SCENES / "scene_1.png").read_bytes()
    fam["scene"] = Family("scene", "scene TOML files and their images",
                          [Seed({"scene_x.toml": scene_toml, "scene_1.png": scene_png},
                                {"scene_x.toml": "text", "scene_1.png": "binary"}, "scene_x.toml")],
                          load_scene, check_scene)
    suites = [Seed({"suite.toml": (SUITES / f"{n}.toml").read_bytes().replace(
        b"../shared/data/real/", str(REAL).encode() + b"/")}, {"suite.toml": "text"}, "suite.toml") for n in ("smoke", "real")]
    fam["suite"] = Family("suite", "suite TOML files", suites, load_suite, check_suite)

    occ = sim.occ.astype(float)
    write_map(work / "map", occ, sim.map_spec)
    fam["map"] = Family("map", "map_server maps (YAML + PGM)",
                        [Seed({"map.yaml": (work / "map.yaml").read_bytes(), "map.pgm": (work / "map.pgm").read_bytes()},
                              {"map.yaml": "text", "map.pgm": "binary"}, "map.yaml")], read_map, check_map)

    sim.save(work / "sim.npz")
    (work / "aces.log").write_bytes(aces)
    open_dataset(work / "aces.log", relations=None, max_frames=10).save(work / "real.npz")
    fam["npz"] = Family("npz", "dataset .npz files (fastslam-bench export)",
                        [Seed({"d.npz": (work / n).read_bytes()}, {"d.npz": "npz"}, "d.npz") for n in ("sim.npz", "real.npz")],
                        lambda p: open_dataset(p), check_dataset)

    bag_seeds = []
    for comp in ("bz2", None, "lz4"):
        out = work / f"aces-{comp}.bag"
        if not out.exists():
            _bag1_excerpt(REAL / "aces.bag", out, 8, comp)
        bag_seeds.append(Seed({"aces.bag": out.read_bytes()}, {"aces.bag": "bag"}, "aces.bag"))
    fam["rosbag1"] = Family("rosbag1", "ROS 1 bags (excerpts of ACES: bz2, lz4 and uncompressed chunks)", bag_seeds,
                            lambda p: open_dataset(p), check_dataset)
    for storage, suffix in (("sqlite3", "db3"), ("mcap", "mcap")):
        out = work / f"bag-{storage}"
        if not out.exists():
            write_rosbag2(sim.truncated(6), out, storage=storage)
        files = {f"bag/{p.name}": p.read_bytes() for p in out.iterdir()}
        store = next(k for k in files if k.endswith(suffix))
        fam[f"rosbag2-{storage}"] = Family(
            f"rosbag2-{storage}", f"ROS 2 bags ({storage})",
            [Seed(files, {store: "bag", "bag/metadata.yaml": "text"}, "bag")], lambda p: open_dataset(p), check_dataset)
    return fam


# ----------------------------------------------------------------------------- checks of a read
def _finite(a) -> bool:
    return bool(np.isfinite(np.asarray(a, float)).all())


def check_dataset(ds) -> str:
    from bench.data.dataset import Dataset

    if not isinstance(ds, Dataset):
        return f"not a Dataset: {type(ds).__name__}"
    if not (_finite(ds.t) and _finite(ds.odom)):
        return "non-finite t or odom"
    if np.abs(ds.odom[:, :2]).max() > MAX_ABS:
        return "odometry beyond the bound"
    gt = np.asarray(ds.gt, float)
    if not (np.isnan(gt).all(axis=1) | np.isfinite(gt).all(axis=1)).all():
        return "ground truth partly NaN or infinite"
    ms = ds.map_spec
    rows, cols = ms.shape
    if not (ms.resolution > 0 and math.isfinite(ms.resolution) and 1 <= rows and 1 <= cols and rows * cols <= MAX_CELLS):
        return f"map spec out of bounds: {ms}"
    if not _finite(ms.origin) or max(abs(v) for v in ms.origin) > MAX_ABS:
        return f"map origin out of bounds: {ms.origin}"
    if ds.ranges is not None:
        if not _finite(ds.ranges) or (ds.ranges < 0).any() or ds.ranges.shape[1] != len(ds.lidar.angles):
            return "ranges not finite, negative, or not one per beam"
        if not (0 < ds.lidar.max_range <= 1e4) or not _finite(ds.lidar.angles):
            return "lidar geometry out of bounds"
    if ds.relations is not None and len(ds.relations):
        r = np.asarray(ds.relations)
        if not _finite(r) or (r[:, :2] < 0).any() or (r[:, :2] >= len(ds)).any():
            return "relations not finite or not frame indices"
    return ""


def check_tum(res) -> str:
    t, poses = res
    if not (_finite(t) and _finite(poses)) or len(t) != len(poses) or poses.shape[1] != 3:
        return "non-finite or misshapen trajectory"
    if np.abs(poses[:, :2]).max() > MAX_ABS:
        return "trajectory beyond the bound"
    return ""


def check_scene(sc) -> str:
    rows, cols = sc.occ.shape
    if rows * cols > MAX_CELLS or sc.map_spec.shape != sc.occ.shape:
        return f"scene grid out of bounds or inconsistent: {sc.occ.shape} vs {sc.map_spec}"
    if not (_finite(sc.start) and _finite(sc.controls) and _finite(sc.map_spec.origin)):
        return "non-finite scene values"
    if len(sc.controls) > 10_000_000:
        return "route too long"
    return ""


def check_suite(su) -> str:
    return "" if len(su.runs) <= 10_000_000 else "suite too large"


def check_map(res) -> str:
    prob, spec = res
    if prob.shape != spec.shape or prob.size > MAX_CELLS:
        return "map shape out of bounds"
    p = prob[np.isfinite(prob)]
    if ((p < 0) | (p > 1)).any() or np.isinf(prob).any():
        return "occupancy outside [0, 1]"
    if not (spec.resolution > 0 and math.isfinite(spec.resolution) and _finite(spec.origin)):
        return "map spec not finite"
    return ""


# ----------------------------------------------------------------------------- one input
def mutate_npz(rng, data: bytes) -> tuple[bytes, str]:
    """A dataset archive: bytes damaged, or one array's values, shape or type changed."""
    if rng.random() < 0.45:
        return mutate_binary(rng, data)
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    keys = sorted(arrays)
    k = keys[int(rng.integers(len(keys)))]
    a = arrays[k]
    r = rng.random()
    if r < 0.1:
        del arrays[k]
        how = f"drop {k}"
    elif r < 0.55 and a.dtype.kind in "fiub" and a.size:
        a = a.astype(float).copy()
        flat = a.reshape(-1)
        v = [np.nan, np.inf, -np.inf, 1e308, -1e308, 99999999999.0, -1.0, 0.0, 1e30, 2 ** 62][int(rng.integers(10))]
        flat[int(rng.integers(flat.size))] = v
        arrays[k] = a.astype(arrays[k].dtype) if arrays[k].dtype.kind == "f" else a
        how = f"{k}[.]={v}"
    elif r < 0.75:
        arrays[k] = a.reshape(-1)[: int(rng.integers(a.size + 1))] if a.size else np.zeros((2, 2))
        how = f"reshape {k}"
    elif r < 0.85:
        arrays[k] = np.array(["x"] * max(1, min(a.size, 4)))
        how = f"{k} as strings"
    else:
        arrays[k] = np.array(a.reshape(-1)[:1] if a.size else 0).reshape(())
        how = f"{k} as a scalar"
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue(), "array:" + how


def make_input(seed_input: Seed, rng) -> tuple[dict, str]:
    """The files of one mutated input and a short description of the mutation."""
    files = dict(seed_input.files)
    names = sorted(seed_input.mutable)
    weights = np.array([1.0 if seed_input.mutable[n] == "binary" or n.endswith("metadata.yaml") else 3.0 for n in names])
    name = names[int(rng.choice(len(names), p=weights / weights.sum()))]
    kind = seed_input.mutable[name]
    data = files[name]
    if kind == "text":
        data, how = mutate_text(rng, data)
    elif kind == "gzip":
        data, how = mutate_gzip(rng, data)
    elif kind == "npz":
        data, how = mutate_npz(rng, data)
    else:  # binary, bag
        data, how = mutate_binary(rng, data)
    files[name] = data
    return files, f"{name}: {how}"


def write_input(folder: Path, files: dict):
    if folder.exists():
        shutil.rmtree(folder)
    for name, data in files.items():
        p = folder / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)


def classify(fam: Family, target: Path) -> tuple[str, str]:
    """Open one input in this process: ("read" | "refused" | "crash" | "bad-refusal" | "invalid"
    | "warning", detail)."""
    from bench.errors import BenchError

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res = fam.open(target)
            outcome, detail = "read", ""
            bad = fam.check(res)
            if bad:
                outcome, detail = "invalid", bad
        except BenchError as e:
            msg = str(e)
            folder = str(target.parent)  # the input's folder: every file of the input is in it
            extra = len(msg) - (len(folder) + 20 if folder in msg else 0)  # besides the path (and a file name)
            if "\n" in msg or "\r" in msg:
                outcome, detail = "bad-refusal", "more than one line: " + msg[:300]
            elif folder not in msg:
                outcome, detail = "bad-refusal", "does not name the file: " + msg[:300]
            elif extra > (MAX_BAG_REFUSAL_CHARS if fam.name.startswith("rosbag") else MAX_REFUSAL_CHARS):
                outcome, detail = "bad-refusal", f"{len(msg)} characters: " + msg[:300]
            else:
                outcome, detail = "refused", msg
        except Exception as e:  # noqa: BLE001 - the finding
            outcome = "crash"
            tb = traceback.extract_tb(e.__traceback__)
            where = f"{Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else "?"
            detail = f"{type(e).__name__} at {where}: {str(e)[:200]}"
    if caught and outcome in ("read", "refused"):
        w = caught[0]
        outcome, detail = "warning", f"{len(caught)} warnings, first {w.category.__name__}: {str(w.message)[:200]}"
    return outcome, detail


# ----------------------------------------------------------------------------- bounded worker
class Worker:
    """A forked process that opens inputs one at a time under a memory limit; killed and
    replaced when an input runs past the time limit."""

    def __init__(self, families: dict, memory_mb: int):
        self.families = families
        self.memory_mb = memory_mb
        self.proc = None
        self.conn = None

    def _start(self):
        import multiprocessing as mp

        ctx = mp.get_context("fork")
        parent, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child, self.families, self.memory_mb), daemon=True)
        self.proc.start()
        child.close()
        self.conn = parent

    def run(self, family: str, target: Path, timeout: float) -> tuple[str, str, float]:
        if self.proc is None or not self.proc.is_alive():
            self._start()
        t0 = time.monotonic()
        self.conn.send((family, str(target)))
        if not self.conn.poll(timeout):
            self.stop()
            return "hang", f"no answer within {timeout:g} s", time.monotonic() - t0
        try:
            outcome, detail = self.conn.recv()
        except EOFError:
            code = self.proc.exitcode if self.proc is not None else None
            self.proc.join(1)
            code = self.proc.exitcode
            self.proc = None
            return "crash", f"worker died (exit code {code})", time.monotonic() - t0
        return outcome, detail, time.monotonic() - t0

    def stop(self):
        if self.proc is not None:
            self.proc.kill()
            self.proc.join(5)
        self.proc = None


def _serve(conn, families, memory_mb):
    import resource

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if memory_mb:
        try:
            vm = int(re.search(r"VmSize:\s+(\d+)", Path("/proc/self/status").read_text()).group(1)) * 1024
        except (OSError, AttributeError):
            vm = 0
        limit = vm + memory_mb * 1024 * 1024
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    while True:
        try:
            family, target = conn.recv()
        except EOFError:
            return
        try:
            res = classify(families[family], Path(target))
        except MemoryError:
            res = ("crash", "MemoryError outside the reader")
        conn.send(res)


# ----------------------------------------------------------------------------- campaigns
@dataclass
class Tally:
    inputs: int = 0
    counts: dict = field(default_factory=dict)
    findings: list = field(default_factory=list)
    seconds: float = 0.0

    def add(self, outcome, detail, index, how):
        self.inputs += 1
        self.counts[outcome] = self.counts.get(outcome, 0) + 1
        if outcome not in ("read", "refused"):
            self.findings.append({"input": index, "outcome": outcome, "mutation": how, "detail": detail})


PROBLEMS = ("crash", "hang", "bad-refusal", "invalid", "warning")


def campaign(families: dict, names, inputs: int, seed: int = 0, timeout: float = 30.0, memory_mb: int = 2048,
             work: Path | None = None, keep: Path | None = None, progress=None) -> dict[str, Tally]:
    """Run ``inputs`` mutated inputs per family of ``names``; returns a Tally per family. The
    inputs of findings are copied into ``keep`` (``<family>/<number>/``) to reproduce them."""
    import tempfile

    work = Path(work or tempfile.mkdtemp(prefix="fsb-fuzz-"))
    out = {}
    worker = Worker(families, memory_mb)
    try:
        for fi, name in enumerate(names):
            fam = families[name]
            tally = Tally()
            t0 = time.monotonic()
            for i in range(inputs):
                rng = np.random.default_rng([seed, fi, i])
                sd = fam.seeds[int(rng.integers(len(fam.seeds)))]
                files, how = make_input(sd, rng)
                folder = work / name / "input"
                write_input(folder, files)
                outcome, detail, _ = worker.run(name, folder / sd.target, timeout)
                tally.add(outcome, detail, i, how)
                if outcome in PROBLEMS and keep is not None:
                    dst = Path(keep) / name / str(i)
                    shutil.rmtree(dst, ignore_errors=True)
                    shutil.copytree(folder, dst)
                if progress:
                    progress(name, i, tally)
            tally.seconds = time.monotonic() - t0
            out[name] = tally
    finally:
        worker.stop()
    return out


def summary_table(tallies: dict[str, Tally]) -> str:
    rows = ["| family | inputs | refused | read | crash | hang | bad refusal | invalid | warning | s |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, t in tallies.items():
        c = t.counts
        rows.append(f"| {name} | {t.inputs} | {c.get('refused', 0)} | {c.get('read', 0)} | {c.get('crash', 0)} | "
                    f"{c.get('hang', 0)} | {c.get('bad-refusal', 0)} | {c.get('invalid', 0)} | {c.get('warning', 0)} | "
                    f"{t.seconds:.0f} |")
    return "\n".join(rows)


def to_json(tallies: dict[str, Tally]) -> str:
    return json.dumps({n: {"inputs": t.inputs, "counts": t.counts, "seconds": round(t.seconds, 1),
                           "findings": t.findings[:200]} for n, t in tallies.items()}, indent=1)


if __name__ == "__main__":  # pragma: no cover - the campaign script is scripts/fuzz.py
    sys.exit("run scripts/fuzz.py")
