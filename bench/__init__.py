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

#: Root of the source checkout (scenes/, datasets/, reports/ live beside the packages).
PROJECT_ROOT = Path(__file__).resolve().parents[1]
