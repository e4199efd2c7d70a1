"""The kernels' compile cache is keyed on all their sources (``algorithms.kernels``): numba keys a
cached kernel on its own file only, so a kernel inlining a function from an edited module would
silently keep the old machine code."""
import os
import subprocess
import sys
import time
from pathlib import Path

import numba
import pytest

from algorithms import kernels
from algorithms.kernels import scoring

REPO = Path(__file__).resolve().parents[2]


def _write(pkg: Path, name: str, text: str):
    pkg.mkdir(exist_ok=True)
    (pkg / name).write_text(text)


def _call(root: Path) -> int:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = os.pathsep.join([str(root), str(REPO)])
    out = subprocess.run([sys.executable, "-c", "from kpkg.caller import g; print(g())"], env=env, cwd=root,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return int(out.stdout.split()[-1])


def test_editing_an_inlined_module_recompiles_the_cached_kernels_that_use_it(tmp_path):
    pkg = tmp_path / "kpkg"
    _write(pkg, "__init__.py", "from pathlib import Path\nfrom algorithms.kernels import cache_keyed_on_sources\n"
                               "with cache_keyed_on_sources(Path(__file__).parent):\n    from . import caller\n")
    _write(pkg, "caller.py", "from numba import njit\nfrom .callee import f\n\n@njit(cache=True)\ndef g():\n    return f()\n")
    _write(pkg, "callee.py", "from numba import njit\n\n@njit(cache=True, inline='always')\ndef f():\n    return 1\n")
    assert _call(tmp_path) == 1
    assert _call(tmp_path) == 1  # from the cache
    assert any((pkg / "__pycache__").glob("numba-*/**/*.nbi"))
    # only the inlined module changes: caller.py's own file (numba's key) is untouched
    _write(pkg, "callee.py", "from numba import njit\n\n@njit(cache=True, inline='always')\ndef f():\n    return 2\n")
    assert _call(tmp_path) == 2


def test_the_kernels_cache_under_their_sources_hash_and_leave_numbas_setting_alone():
    if os.environ.get("NUMBA_CACHE_DIR"):
        pytest.skip("NUMBA_CACHE_DIR is set: the user's folder is used as it is")
    folder = Path(kernels.__file__).parent
    assert kernels.CACHE_DIR == folder / "__pycache__" / f"numba-{kernels.source_hash(folder)}"
    assert Path(scoring.scan_match._cache._cache_path).is_relative_to(kernels.CACHE_DIR)
    assert numba.config.CACHE_DIR == ""  # restored after the kernels were decorated


def test_the_sources_hash_sees_any_kernel_file_and_stale_folders_go(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "b.py").write_text("y = 1\n")
    h = kernels.source_hash(tmp_path)
    (tmp_path / "b.py").write_text("y = 2\n")
    h2 = kernels.source_hash(tmp_path)
    assert h2 != h
    (tmp_path / "notes.txt").write_text("not a source")
    assert kernels.source_hash(tmp_path) == h2
    old, young = tmp_path / "__pycache__" / "numba-old", tmp_path / "__pycache__" / "numba-young"
    for d in (old, young):
        (d / "sub").mkdir(parents=True)
        (d / "sub" / "k.nbi").write_text("")
    long_ago = time.time() - 2 * kernels.STALE_AFTER_S
    for p in (old, old / "sub", old / "sub" / "k.nbi"):
        os.utime(p, (long_ago, long_ago))
    env = os.environ.pop("NUMBA_CACHE_DIR", None)
    try:
        with kernels.cache_keyed_on_sources(tmp_path) as path:
            assert numba.config.CACHE_DIR == str(path)
    finally:
        if env is not None:
            os.environ["NUMBA_CACHE_DIR"] = env
    assert path.name == f"numba-{kernels.source_hash(tmp_path)}"
    assert not old.exists() and young.exists()
