"""Estimators and pose optimisers for 2D SLAM; usable from any robot program.

    from algorithms import ESTIMATORS
    est = ESTIMATORS.create("fastslam-pso", particles=50)
    est.reset(setup, np.random.default_rng(0))
    for frame in frames:
        pose = est.step(frame)
"""
from . import optimisers  # noqa: F401  (registers none, pso, de)
from . import grid_fastslam  # noqa: F401  (registers fastslam, fastslam-pso, fastslam-de)
from . import landmark_fastslam  # noqa: F401  (registers fastslam-landmarks[-pso|-de])
from . import baselines  # noqa: F401  (registers odometry, kiss-icp, ekf-slam)
from .base import Estimator, MapEstimate  # noqa: F401
from .optimisers import OptimiseResult, PoseOptimiser  # noqa: F401
from .registry import ESTIMATORS, OPTIMISERS, Registry, RegistryError, instance_name  # noqa: F401
from .types import Frame, LandmarkSensorSpec, LidarSpec, MapSpec, Setup, wrap_angle  # noqa: F401
