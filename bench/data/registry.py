"""The public laser logs by name: the standard 2D SLAM benchmark set (Kuemmerle et al. 2009),
fetched on first use, verified by sha256, cached per user.

The list is data, ``datasets/registry.toml`` (shipped in the package): for each log its ROS 1 bag
and its relations file, each with a path relative to the source, a size and a sha256. Files are
fetched with pooch (``pooch.retrieve``: a download goes to a temporary file, is hashed, and only
a file whose hash matches is moved into the cache, so a partial or damaged download is never
used) through a downloader that resumes an interrupted download from where it stopped.

Where files come from: ``$FASTSLAM_BENCH_DATA`` when set, a mirror holding the files at the
source's relative paths (``bag/fr079.orig.bag``, ``data/fr079.relations``): a folder, or a base
URL; otherwise the source's base URL. The hashes are checked all the same.

Where they go: ``$FASTSLAM_BENCH_CACHE/logs/<name>/`` when that is set (as the simulated datasets'
cache), otherwise the user cache (``pooch.os_cache("fastslam-bench")/logs``, on Linux
``~/.cache/fastslam-bench/logs``). A cached file is used without the network.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from bench.errors import DataUnavailable, DatasetError, located, read_toml

ENV_MIRROR = "FASTSLAM_BENCH_DATA"
ENV_CACHE = "FASTSLAM_BENCH_CACHE"
ROLES = ("bag", "relations_file")
CONNECT_TIMEOUT_S = 10.0
READ_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class RemoteFile:
    path: str  # relative to the source (or mirror) root
    size: int  # bytes
    sha256: str

    @property
    def basename(self) -> str:
        return self.path.rsplit("/", 1)[-1]


@dataclass(frozen=True)
class LogEntry:
    name: str
    title: str
    description: str
    bag: RemoteFile
    relations_file: RemoteFile
    scans: int | None = None  # laser scans in the recording
    relations: int | None = None  # relations in its relations file

    @property
    def files(self) -> dict[str, RemoteFile]:
        return {"bag": self.bag, "relations_file": self.relations_file}

    @property
    def size(self) -> int:
        return self.bag.size + self.relations_file.size


@dataclass(frozen=True)
class Registry:
    base_url: str
    source: str
    citation: str
    logs: dict  # name -> LogEntry
    path: Path


def registry_file() -> Path:
    """``datasets/registry.toml``: in a checkout its top-level ``datasets/``, in an installed copy
    the copy packaged as ``bench/datasets/``."""
    from bench import PROJECT_ROOT

    here = Path(__file__).resolve().parent
    for cand in ([PROJECT_ROOT / "datasets" / "registry.toml"] if PROJECT_ROOT is not None else []) + \
            [here.parent / "datasets" / "registry.toml"]:
        if cand.exists():
            return cand
    raise DatasetError(f"the dataset registry is missing from this install (looked for datasets/registry.toml beside {here})")


_CACHE: dict = {}


def _file(path, where, v) -> RemoteFile:
    if not isinstance(v, dict) or not {"path", "size", "sha256"} <= set(v):
        raise DatasetError(located(path, where, "expected { path = ..., size = ..., sha256 = ... }"))
    sha = str(v["sha256"]).lower()
    if len(sha) != 64 or any(c not in "0123456789abcdef" for c in sha):
        raise DatasetError(located(path, f"{where}.sha256", "expected 64 hex digits"))
    if not isinstance(v["size"], int) or v["size"] <= 0:
        raise DatasetError(located(path, f"{where}.size", "expected a size in bytes > 0"))
    p = str(v["path"])
    if p.startswith("/") or ".." in p.split("/"):
        raise DatasetError(located(path, f"{where}.path", "expected a path relative to the source root"))
    return RemoteFile(p, int(v["size"]), sha)


def load_registry(path=None) -> Registry:
    """The registry (parsed once per file); a malformed entry is a one-line error naming the field."""
    path = Path(path) if path is not None else registry_file()
    key = str(path)
    if key in _CACHE:
        return _CACHE[key]
    d = read_toml(path, "dataset registry", DatasetError)
    for k in ("base_url", "logs"):
        if k not in d:
            raise DatasetError(located(path, k, "missing"))
    logs = {}
    for name, e in d["logs"].items():
        where = f"logs.{name}"
        if not isinstance(e, dict):
            raise DatasetError(located(path, where, "expected a table"))
        for k in ("title", "bag", "relations_file"):
            if k not in e:
                raise DatasetError(located(path, f"{where}.{k}", "missing"))
        logs[name] = LogEntry(name=name, title=str(e["title"]), description=str(e.get("description", "")),
                              bag=_file(path, f"{where}.bag", e["bag"]),
                              relations_file=_file(path, f"{where}.relations_file", e["relations_file"]),
                              scans=e.get("scans"), relations=e.get("relations"))
    base = str(d["base_url"])
    reg = Registry(base_url=base if base.endswith("/") else base + "/", source=str(d.get("source", "")),
                   citation=str(d.get("relations_citation", "")), logs=logs, path=path)
    _CACHE[key] = reg
    return reg


def names() -> list[str]:
    return list(load_registry().logs)


def is_registered(ref) -> bool:
    """Whether ``ref`` is the name of a registry log (a bare name, not a path)."""
    s = str(ref)
    if "/" in s or os.sep in s or "." in s:
        return False
    try:
        return s in load_registry().logs
    except DatasetError:
        return False


def get(name) -> LogEntry:
    reg = load_registry()
    if name not in reg.logs:
        raise DatasetError(f"unknown log {name!r} (the registry's logs: {', '.join(reg.logs)})")
    return reg.logs[name]


# ----------------------------------------------------------------------------- cache
def cache_root() -> Path:
    """Where fetched logs live: ``$FASTSLAM_BENCH_CACHE/logs``, else the user cache."""
    env = os.environ.get(ENV_CACHE)
    if env:
        return Path(env) / "logs"
    import pooch

    return Path(pooch.os_cache("fastslam-bench")) / "logs"


def local_path(entry: LogEntry, role: str) -> Path:
    return cache_root() / entry.name / entry.files[role].basename


def sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _verified(path: Path, f: RemoteFile) -> bool:
    """The file is there with the registry's size and sha256 (the hash is kept beside it, keyed on
    its size and modification time, so a cached log is not hashed again on every run)."""
    try:
        st = path.stat()
    except OSError:
        return False
    if st.st_size != f.size:
        return False
    stamp = path.with_name(path.name + ".sha256")
    tag = f"{f.sha256} {st.st_size} {st.st_mtime_ns}"
    try:
        if stamp.read_text() == tag:
            return True
    except OSError:
        pass
    if sha256(path) != f.sha256:
        return False
    try:
        stamp.write_text(tag)
    except OSError:
        pass
    return True


def cached(entry: LogEntry) -> bool:
    return all(_verified(local_path(entry, r), f) for r, f in entry.files.items())


def mirror() -> str | None:
    m = os.environ.get(ENV_MIRROR, "").strip()
    return m or None


def _is_url(s: str) -> bool:
    return s.split("://", 1)[0].lower() in ("http", "https", "ftp") and "://" in s


def _how_to_get(entry: LogEntry) -> str:
    return (f"set {ENV_MIRROR} to a mirror (a folder or base URL holding {entry.bag.path} and "
            f"{entry.relations_file.path}), or copy those two files into {cache_root() / entry.name}")


# ----------------------------------------------------------------------------- downloading
class _ResumingDownloader:
    """A pooch downloader over HTTP(S) that keeps what arrived of an interrupted download in
    ``<file>.part`` and asks for the rest (a Range request) the next time."""

    def __init__(self, part: Path, size: int, label: str, progress: bool):
        self.part, self.size, self.label, self.progress = part, size, label, progress

    def __call__(self, url, output_file, pooch_obj=None, check_only=False):
        import requests
        from tqdm import tqdm

        part = self.part
        have = part.stat().st_size if part.exists() else 0
        if have >= self.size:  # whole already (or longer than it should be): start again
            part.unlink()
            have = 0
        headers = {"Range": f"bytes={have}-"} if have else {}
        with requests.get(url, headers=headers, stream=True, timeout=(CONNECT_TIMEOUT_S, READ_TIMEOUT_S)) as r:
            if have and r.status_code != 206:  # the server ignores ranges: the whole file again
                have = 0
            r.raise_for_status()
            bar = tqdm(total=self.size, initial=have, unit="B", unit_scale=True, desc=self.label, file=sys.stderr,
                       disable=not self.progress or None, leave=False)
            try:
                with open(part, "ab" if have else "wb") as fh:
                    for chunk in r.iter_content(1 << 16):
                        fh.write(chunk)
                        bar.update(len(chunk))
            finally:
                bar.close()
        os.replace(part, output_file)


def _fetch_file(entry: LogEntry, role: str, progress: bool) -> tuple[Path, str]:
    """The verified local copy of one file, and where it came from ('cache' or the source)."""
    f = entry.files[role]
    dest = local_path(entry, role)
    if _verified(dest, f):
        return dest, "cache"
    dest.parent.mkdir(parents=True, exist_ok=True)
    m = mirror()
    base = m if m is not None else load_registry().base_url
    if m is not None and not _is_url(m):
        src = Path(m).expanduser() / f.path
        if not src.is_file():
            raise DataUnavailable(f"{entry.name}: the mirror {m} ({ENV_MIRROR}) has no {f.path}")
        tmp = dest.with_name(f".{dest.name}.copy")
        shutil.copyfile(src, tmp)
        got = sha256(tmp)
        if got != f.sha256:
            tmp.unlink()
            raise DataUnavailable(f"{entry.name}: {src}: sha256 {got[:16]}... does not match the registry's "
                                  f"{f.sha256[:16]}...: refused, nothing kept")
        os.replace(tmp, dest)
        _verified(dest, f)
        return dest, str(src)
    import pooch
    import requests

    url = base.rstrip("/") + "/" + f.path
    pooch.get_logger().setLevel("WARNING")
    part = dest.with_name(dest.name + ".part")
    dl = _ResumingDownloader(part, f.size, f"{entry.name}: {f.basename}", progress)
    if dest.exists():  # there, but not the registry's file: never used
        dest.unlink()
    try:
        pooch.retrieve(url, known_hash=f"sha256:{f.sha256}", fname=dest.name, path=dest.parent, downloader=dl)
    except ValueError as e:  # pooch: the hash does not match; its temporary file is gone
        part.unlink(missing_ok=True)
        dest.unlink(missing_ok=True)
        got = str(e).split("Downloaded file has hash")[-1].strip().split()[0].strip("'\"")[:16] if "hash" in str(e) else "?"
        raise DataUnavailable(f"{entry.name}: {url}: sha256 {got}... does not match the registry's {f.sha256[:16]}...: "
                              "refused, nothing kept") from None
    except requests.HTTPError as e:
        code = e.response.status_code if e.response is not None else "?"
        raise DataUnavailable(f"{entry.name}: {url}: HTTP {code}: {_how_to_get(entry)}") from None
    except (requests.RequestException, OSError) as e:  # no network, refused, cut off mid-file
        kept = f" ({part.stat().st_size} of {f.size} bytes kept; the next fetch resumes)" if part.exists() else ""
        why = type(e).__name__
        raise DataUnavailable(f"{entry.name}: cannot download {url} ({why}{kept}): no network here? {_how_to_get(entry)}") from None
    _verified(dest, f)
    return dest, url


def fetch(name: str, progress: bool = True, notice: bool = False) -> dict:
    """The local, verified files of log ``name``: ``{"bag": Path, "relations_file": Path}``, fetched
    into the cache first where they are not there yet (with ``notice``, a line on stderr says so).
    Raises ``DataUnavailable`` with what to do when they cannot be had."""
    entry = get(name)
    out, came = {}, {}
    if notice and not cached(entry):
        src = mirror() or "its source"
        print(f"fastslam-bench: fetching log {name} ({entry.size / 1e6:.1f} MB) from {src} into {cache_root() / name} "
              "(once; verified by sha256)", file=sys.stderr, flush=True)
    for role in ROLES:
        out[role], came[role] = _fetch_file(entry, role, progress)
    fetch.last_sources = came
    return out


fetch.last_sources = {}


def status(name: str) -> dict:
    """One row of ``data list``: what the registry says of the log and whether it is cached here."""
    e = get(name)
    here = cached(e)
    rel = e.relations
    if here and rel is None:
        from bench.data.carmen import read_relations

        rel = len(read_relations(local_path(e, "relations_file")))
    return {"name": e.name, "title": e.title, "size_mb": round(e.size / 1e6, 2), "cached": here, "scans": e.scans,
            "relations": rel, "bag": e.bag.path, "path": str(cache_root() / e.name) if here else ""}


# the modules whose code decides what a bag reads as: a parsed log is kept for one version of them
_READER_FILES = ("rosbag.py", "carmen.py", "dataset.py", "readers.py", "sensors.py", "safe_io.py")


def _parsed_path(entry: LogEntry, resolution: float, options: dict) -> Path:
    """Where the Dataset parsed from ``entry``'s bag with these options is kept: named by a hash of
    the files' sha256 (the registry's: verified on fetch), the options and the reader's code."""
    h = hashlib.sha256()
    for role in sorted(entry.files):
        h.update(f"{role}={entry.files[role].sha256};".encode())
    h.update(repr((float(resolution), sorted((k, repr(v)) for k, v in options.items()))).encode())
    for k in sorted(options):  # an option naming a file (another relations or ground-truth file): its version too
        try:
            st = Path(str(options[k])).stat()
            h.update(f"{k}:{st.st_size}:{st.st_mtime_ns};".encode())
        except (OSError, ValueError):
            pass
    here = Path(__file__).resolve().parent
    for fname in _READER_FILES:
        h.update((here / fname).read_bytes())
    import numpy

    h.update(f"numpy {numpy.__version__}; {sys.version_info[:2]}".encode())
    return cache_root() / entry.name / f"parsed-{h.hexdigest()[:20]}.pkl"


def open_log(name: str, resolution: float = 0.05, **options):
    """The Dataset of log ``name`` from its bag and relations (fetched first where needed).

    Reading a bag deserialises every message (Intel: 67 000 of them, about 3 s); the Dataset it
    gives is kept beside the bag in the cache (``parsed-<hash>.pkl``, 20 MB for Intel) and read from
    there while the bag, the options and the reader's code are the same. A kept file that cannot be
    read is read from the bag again and replaced."""
    import pickle

    from bench.data.rosbag import read_rosbag

    files = fetch(name, notice=True)
    entry = get(name)
    given = dict(options)  # the relations file is the registry's (its sha256 is in the key)
    options.setdefault("relations", str(files["relations_file"]))
    kept = _parsed_path(entry, resolution, given)
    try:
        with open(kept, "rb") as fh:
            ds = pickle.load(fh)
        if getattr(ds, "name", None) == name and len(ds) > 0:
            return ds
    except Exception:  # not kept yet, damaged or from another version: read the bag again, below
        pass
    ds = read_rosbag(files["bag"], resolution=resolution, name=name, **options)
    try:
        tmp = kept.with_name(f"{kept.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:
            pickle.dump(ds, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, kept)
    except OSError:  # a read-only cache: the bag is read on every run, nothing is lost
        try:
            tmp.unlink()
        except OSError:
            pass
    return ds
