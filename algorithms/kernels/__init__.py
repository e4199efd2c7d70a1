"""Numba kernels: every hot loop of the project lives here, batched over poses, particles and beams.

Modules:
- ``raycast``: exact grid ray casting (DDA) on dense grids, used by the simulator and tests.
- ``tilemap``: copy-on-write tiled occupancy grids shared between particles.
- ``scoring``: measurement likelihoods of batches of poses against particles' own maps,
  hill-climbing scan matching and the FastSLAM 2.0 Gaussian proposal.
- ``loopsearch``: the correlative loop search over a particle's old cells.
- ``motion``: the odometry motion model (sampling and density).
- ``resample``: low-variance resampling.
- ``swarm``: the PSO and DE iteration steps of the built-in pose optimisers.
- ``landmarks``: per-particle landmark EKF updates (FastSLAM 1.0).

Random numbers never come from numba's global generator: callers draw them from a seeded
``numpy.random.Generator`` and pass the arrays in.
"""
import hashlib as _hashlib
import os as _os
import shutil as _shutil
import time as _time
from contextlib import contextmanager as _contextmanager
from pathlib import Path as _Path

import numba as _numba

CACHE_PREFIX = "numba-"
STALE_AFTER_S = 86400.0  # other versions' cache folders untouched this long are removed


def source_hash(folder=None) -> str:
    """Content hash (12 hex digits) of every ``*.py`` file in ``folder`` (default: this package)."""
    folder = _Path(__file__).parent if folder is None else _Path(folder)
    h = _hashlib.sha1()
    for f in sorted(folder.glob("*.py")):
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def _newest_mtime(folder: _Path) -> float:
    return max([folder.stat().st_mtime] + [f.stat().st_mtime for f in folder.rglob("*")])


@_contextmanager
def cache_keyed_on_sources(folder):
    """Compile-cache the ``cache=True`` kernels decorated inside this block in
    ``folder/__pycache__/numba-<hash of folder's sources>``; other hashes' folders that no process
    has written to for a day are removed (a younger one may belong to a run still going).

    numba keys a cached kernel on its own file only: a kernel that inlines or calls a function
    of another module keeps the old machine code after that module is edited (or checked out at
    another commit), silently. Keying the folder on all the sources makes any edit a fresh cache.
    A ``NUMBA_CACHE_DIR`` set by the user is left alone; where the folder cannot be written numba
    falls back to its own locations."""
    if _os.environ.get("NUMBA_CACHE_DIR"):
        yield None
        return
    root = _Path(folder) / "__pycache__"
    from ._jit import PARALLEL

    path = root / f"{CACHE_PREFIX}{source_hash(folder)}{'-parallel' if PARALLEL else ''}"
    now = _time.time()
    for old in root.glob(f"{CACHE_PREFIX}*"):
        try:
            stale = old != path and old.is_dir() and now - _newest_mtime(old) > STALE_AFTER_S
        except OSError:
            continue
        if stale:
            _shutil.rmtree(old, ignore_errors=True)
    before = _numba.config.CACHE_DIR
    _numba.config.CACHE_DIR = str(path)
    try:
        yield path
    finally:
        _numba.config.CACHE_DIR = before


with cache_keyed_on_sources(_Path(__file__).parent) as CACHE_DIR:
    from . import degeneracy, landmarks, loopsearch, motion, raycast, resample, scoring, swarm, tilemap  # noqa: F401,E402
