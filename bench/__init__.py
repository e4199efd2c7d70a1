"""fastslam-bench harness: scenes, simulation, datasets, metrics, runner, reports, CLI."""
import os as _os

# numba's OpenMP threads wait for work passively. With OpenMP's default (active: spinning) a
# parallel region on a machine whose other cores are busy waits for a descheduled thread: one busy
# process beside a 2-thread scene_1 run made a step 6.5 ms median, 56 ms at worst (passive: 4.5 ms,
# 7.4 ms). Passive costs about 0.5 ms a step on a quiet machine (3.0 against 2.6 ms); set
# OMP_WAIT_POLICY=ACTIVE yourself for timings on a dedicated machine. Set before numba loads OpenMP.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
from pathlib import Path

__version__ = "0.1.0"

#: The folder holding the ``bench`` and ``algorithms`` packages: a checkout's root, or site-packages.
PACKAGES_ROOT = Path(__file__).resolve().parents[1]
#: The source checkout when running from one (reports/, datasets/ beside the packages), else None.
PROJECT_ROOT = PACKAGES_ROOT if (PACKAGES_ROOT / "pyproject.toml").exists() else None
#: The built-in scene files: the checkout's top-level scenes/, which a wheel carries as bench/scenes/.
SCENES = PROJECT_ROOT / "scenes" if PROJECT_ROOT is not None else Path(__file__).resolve().parent / "scenes"
#: The built-in suites, shipped inside the package.
SUITES = Path(__file__).resolve().parent / "suites"


def scenes_dir() -> Path:
    """The scene folder: ``$FASTSLAM_BENCH_SCENES``, else the built-in scenes."""
    return Path(_os.environ.get("FASTSLAM_BENCH_SCENES", SCENES))


def user_cache() -> Path:
    """Where simulated datasets are cached: ``$FASTSLAM_BENCH_CACHE``, a checkout's datasets/cache, or
    the user's cache folder (``$XDG_CACHE_HOME/fastslam-bench``) for an installed copy."""
    env = _os.environ.get("FASTSLAM_BENCH_CACHE")
    if env:
        return Path(env)
    if PROJECT_ROOT is not None:
        return PROJECT_ROOT / "datasets" / "cache"
    return Path(_os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "fastslam-bench"
