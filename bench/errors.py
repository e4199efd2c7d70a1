"""Exception types of the harness. Each carries a message a user can act on: the CLI prints it as
one line and exits non-zero."""
from __future__ import annotations

from pathlib import Path


class BenchError(Exception):
    """Base class of every user-facing error of fastslam-bench."""


class SceneError(BenchError):
    """A scene file is missing, malformed or inconsistent."""


class DatasetError(BenchError):
    """A dataset file or log cannot be read or is inconsistent."""


class DataUnavailable(DatasetError):
    """A named public log is neither cached nor to be had here (no network, no mirror, or a file
    whose hash does not match): a suite skips its runs, saying why and how to fetch it."""


class ConfigError(BenchError):
    """A command-line option, sensor profile, noise model or suite is malformed."""


def located(path, field: str | None, message: str) -> str:
    """Format ``path: field: message`` (the one-line error shape used everywhere)."""
    where = str(path)
    if field:
        where += f": {one_line(field, 60)}"
    return f"{where}: {one_line(message, 220)}"


def one_line(text, limit: int) -> str:
    """``text`` on one line (line breaks written as \\n) and at most ``limit`` characters: what a
    file holds (a key, a value) is quoted in errors this way, however long or odd it is."""
    s = str(text).replace("\r", "\\r").replace("\n", "\\n")
    return s if len(s) <= limit else s[: limit - 3] + "..."


def not_utf8(data: bytes, start: int, what: str) -> str:
    """The one message of the harness's decoding rule (text files are UTF-8): which byte of the
    line ``data`` is not (``start``: its offset in ``data``)."""
    col = start - (data.rfind(b"\n", 0, start) + 1) + 1
    return f"not a text file (byte 0x{data[start]:02x} at column {col} is not UTF-8): expected a {what}"


def read_text(path, what: str, error: type = BenchError) -> str:
    """The text of ``path``; a one-line ``error`` naming it when it is missing, a folder, unreadable
    or not text (a PNG given where a suite or a log is expected). Text is UTF-8 (the one decoding
    rule of every reader; ``bench.data.safe_io.text_lines`` reads line by line by the same rule)."""
    p = Path(path)
    if not p.exists():
        raise error(located(p, None, f"{what} not found"))
    if p.is_dir():
        raise error(located(p, None, f"is a folder, expected a {what}"))
    try:
        data = p.read_bytes()
    except OSError as e:
        raise error(located(p, None, f"cannot read the {what}: {e.strerror or e}")) from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise error(located(f"{p}:{line}", None, not_utf8(data, e.start, what))) from None


def read_toml(path, what: str, error: type = BenchError) -> dict:
    """The parsed TOML of ``path`` (read as ``read_text`` does); invalid TOML is a one-line ``error``."""
    import tomllib

    try:
        return tomllib.loads(read_text(path, what, error))
    except tomllib.TOMLDecodeError as e:
        raise error(located(path, None, f"not valid TOML: {e}")) from None


def resolve_named_toml(name_or_path, folder: Path, what: str, error: type = BenchError) -> Path:
    """A ``.toml`` path as given, or ``<folder>/<name>.toml`` for a built-in name; a one-line error
    naming the known ones otherwise (``what``: "scene", "suite")."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise error(located(p, None, f"{what} file not found"))
        return p
    cand = folder / f"{name_or_path}.toml"
    if not cand.exists():
        known = ", ".join(sorted(q.stem for q in folder.glob("*.toml"))) or "none"
        raise error(f"unknown {what} {str(name_or_path)!r} (known: {known}; or give a path to a .toml file)")
    return cand


def check_writable(path, what: str = "output folder") -> None:
    """Make sure ``path`` is a folder this process can write, or one it can create, before any work
    is done; nothing is created (a refused run leaves no empty folder behind)."""
    import tempfile
    p = Path(path)
    probe = p
    while not probe.exists():  # the nearest folder that exists must take the new one
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise ConfigError(located(probe, None, f"is a file, expected a {what}" if probe == p
                                  else f"is a file, so the {what} {p} cannot be made"))
    try:
        with tempfile.NamedTemporaryFile(dir=probe, prefix=".write-test-"):
            pass
    except OSError as e:
        raise ConfigError(located(p, None, f"cannot write the {what}: {e.strerror or e}")) from None
