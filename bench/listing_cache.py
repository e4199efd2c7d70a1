"""The describing commands' answers (``scenes``, ``estimators``), kept in a small JSON file keyed on
the content of everything they describe, so that asking again loads neither numpy nor the
estimators.

A listing's key is a hash of the bytes of the files it is computed from (the scene files; the
estimator and scene modules) and of the modification times of the import path's folders (a package
installed or removed there can add an estimator through an entry point). Any change gives a new
key, and the listing is computed afresh and stored again. The cache lives in
``<user cache>/listings/`` (see :func:`bench.user_cache`); a folder that cannot be written only
means the listing is computed each time.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

from bench import PACKAGES_ROOT, user_cache

FORMAT = 1


def content_key(files, folders=()) -> str:
    """sha1 over the names and bytes of ``files`` and the modification times of ``folders``."""
    h = hashlib.sha1(f"listing {FORMAT} {sys.version_info[:2]}".encode())
    for f in sorted(Path(p) for p in files):
        h.update(str(f).encode() + b"\0")
        try:
            h.update(f.read_bytes())
        except OSError:
            h.update(b"<missing>")
        h.update(b"\0")
    for d in folders:
        try:
            h.update(f"{d}:{os.stat(d).st_mtime_ns}\0".encode())
        except OSError:
            h.update(f"{d}:-\0".encode())
    return h.hexdigest()


def cached_listing(kind: str, key: str, compute):
    """The rows stored for ``kind`` under ``key``, or ``compute()``'s rows, stored for next time."""
    path = user_cache() / "listings" / f"{kind}.json"
    try:
        data = json.loads(path.read_text())
        if data.get("key") == key:
            return data["rows"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        pass
    rows = compute()
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps({"key": key, "rows": rows}, default=str))
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)  # nothing half-written stays behind (a full disk, say)
    return rows


def scene_files(folder: Path) -> list[Path]:
    """Every file of the scene folder (the TOMLs and the images they name) and the scene code."""
    here = PACKAGES_ROOT
    code = [here / "bench" / "data" / "scene.py", here / "algorithms" / "types.py"]
    try:
        own = [p for p in Path(folder).iterdir() if p.is_file()]
    except OSError:
        own = []
    return own + code


def estimator_files() -> list[Path]:
    """The modules that define and register the built-in estimators and optimisers."""
    root = PACKAGES_ROOT / "algorithms"
    return sorted(root.glob("*.py"))


def import_path_folders() -> list[str]:
    """The import path's folders: a package installed there changes its folder's time."""
    return [p for p in sys.path if p and os.path.isdir(p)]
