"""Dataset readers: one registered ``Reader`` per file format.

``bench.data.sources.open_dataset`` (and through it ``info``, ``slam``, ``export``, ``evaluate`` and
suites) resolves a path with ``reader_for``; nothing else in the harness names a format. A new
format is one module with a read function and one ``register_reader`` call::

    from bench.data.readers import Reader, register_reader

    def read_mylog(path, resolution=0.05, **options) -> Dataset: ...

    register_reader(Reader("mylog", "my robot's logs (.mylog)", lambda p: p.suffix == ".mylog", read_mylog))

Loaded from a ``--plugin`` file, such a reader serves every command and suite.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from bench.errors import DatasetError


@dataclass(frozen=True)
class Reader:
    name: str
    description: str  # what it reads, with its suffixes, as an error message lists it
    matches: Callable[[Path], bool]  # whether a path is this format (by its name; it may not exist yet)
    read: Callable  # read(path, resolution=..., **options) -> Dataset
    options: tuple[str, ...] = ()  # keyword options it takes (CLI flags and suite keys of the same names)
    path_options: tuple[str, ...] = ()  # the options that are paths (resolved against a suite's folder)
    kind: str = "log"  # "log" (a recording) or "file" (a stored Dataset)
    folder: bool = False  # the format can be a folder (a ROS 2 bag)
    noun: str = "file"  # what a message calls one: "log file", "bag"
    parser_errors: bool = False  # it parses through a third-party library: what that raises means a damaged file


READERS: list[Reader] = []


def register_reader(reader: Reader) -> Reader:
    if any(r.name == reader.name for r in READERS):
        READERS[:] = [r for r in READERS if r.name != reader.name]  # a plugin loaded again replaces itself
    READERS.append(reader)
    return reader


def reader_for(path) -> Reader | None:
    _builtin()
    p = Path(str(path))
    return next((r for r in READERS if r.matches(p)), None)


def formats() -> str:
    """The readable formats, as an error message lists them."""
    _builtin()
    return ", ".join(r.description for r in READERS)


def reader_options() -> set[str]:
    """Every option some reader takes (the suite keys and CLI flags that pass through to readers)."""
    _builtin()
    return {o for r in READERS for o in r.options}


def check_options(ref, reader: Reader | None, options: dict, error: type = DatasetError) -> dict:
    """The options that are set (not None), after refusing in one line any that ``reader`` (None:
    a simulated scene) does not take."""
    given = {k: v for k, v in options.items() if v is not None}
    takes = reader.options if reader is not None else ()
    bad = sorted(k for k in given if k not in takes)
    if bad:
        flag = lambda k: "--" + k.replace("_", "-")  # noqa: E731
        what = reader.description if reader is not None else "a simulated scene"
        raise error(f"{ref}: {', '.join(map(flag, bad))} do not apply to {what} "
                    f"(its options: {', '.join(map(flag, takes)) or 'none'})")
    return given


def read(path, resolution: float = 0.05, **options):
    r = reader_for(path)
    if r is None:
        raise DatasetError(f"{path}: cannot tell the format: expected a scene .toml or one of: {formats()}")
    from bench.data.safe_io import read_errors

    opts = check_options(path, r, options)
    with read_errors(path, r.noun, parser_errors=r.parser_errors):  # decompression and library errors: one line
        return r.read(Path(str(path)), resolution=resolution, **opts)


_LOADED = False


def _builtin():
    """Register the built-in readers (on first use, so that importing this module stays cheap)."""
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    from bench.data.carmen import is_log, read_carmen
    from bench.data.dataset import Dataset
    from bench.data.rosbag import BAG_SUFFIXES, is_bag, read_rosbag

    def read_npz(path, resolution=0.05):
        return Dataset.load(path)

    builtin = [
        Reader("npz", "a dataset .npz (fastslam-bench export)", lambda p: p.suffix == ".npz", read_npz, kind="file",
               noun="dataset file"),
        Reader("carmen", "a CARMEN log (.log/.clf/.carmen, optionally .gz)", is_log, read_carmen, options=("relations",),
               path_options=("relations",), noun="log file"),
        Reader("rosbag", f"a ROS bag ({', '.join(BAG_SUFFIXES)} or a ROS 2 bag folder)", is_bag, read_rosbag,
               options=("scan_topic", "odom_topic", "gt", "relations"), path_options=("gt", "relations"), folder=True,
               noun="bag", parser_errors=True),
    ]
    READERS[:0] = [b for b in builtin if not any(r.name == b.name for r in READERS)]
