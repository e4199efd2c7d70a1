"""Estimators and pose optimisers for 2D SLAM; usable from any robot program.

    from algorithms import ESTIMATORS
    est = ESTIMATORS.create("fastslam-pso", particles=50)
    est.reset(setup, np.random.default_rng(0))
    for frame in frames:
        pose = est.step(frame)

Importing the package registers every estimator and optimiser with its ``Config`` (so they can be
listed and configured) and loads only numpy: the numba kernels (``algorithms.kernels``, compiled
into their source-keyed cache), scipy, filterpy and kiss-icp load in an estimator's ``reset()``.
"""
import os as _os

# numba's OpenMP threads wait for work passively. With OpenMP's default (active: spinning) a
# parallel region on a machine whose other cores are busy waits for a descheduled thread: one busy
# process beside a 2-thread scene_1 run made a step 6.5 ms median, 56 ms at worst (passive: 4.5 ms,
# 7.4 ms). Passive costs about 0.5 ms a step on a quiet machine (3.0 against 2.6 ms); set
# OMP_WAIT_POLICY=ACTIVE yourself for timings on a dedicated machine. Set before numba loads OpenMP.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
from . import optimisers  # noqa: F401  (registers none, pso, de)
from . import grid_fastslam  # noqa: F401  (registers fastslam, fastslam-pso, fastslam-de)
from . import landmark_fastslam  # noqa: F401  (registers fastslam-landmarks[-pso|-de])
from . import baselines  # noqa: F401  (registers odometry, kiss-icp, ekf-slam)
from . import graph_slam  # noqa: F401  (registers graph-slam)
from .base import Estimator, MapEstimate  # noqa: F401
from .optimisers import OptimiseResult, PoseOptimiser  # noqa: F401
from .registry import ESTIMATORS, OPTIMISERS, Registry, RegistryError, instance_name  # noqa: F401
from .types import Frame, LandmarkSensorSpec, LidarSpec, MapSpec, Setup, wrap_angle  # noqa: F401
