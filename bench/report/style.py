"""How estimators are named and coloured in every figure and table."""
from __future__ import annotations


FASTSLAM_VARIANTS = ["fastslam", "fastslam-pso", "fastslam-de"]


CORRECTED = "fastslam-pso-cw"  # the paper's move with the weights corrected for it


LABELS = {"fastslam": "FastSLAM", "fastslam-pso": "FastSLAM-PSO", "fastslam-de": "FastSLAM-DE", "ekf-slam": "EKF-SLAM",
          "fastslam-pso-cw": "FastSLAM-PSO, weights corrected",
          "kiss-icp": "KISS-ICP", "odometry": "odometry", "fastslam-landmarks": "FastSLAM 1.0 (landmarks)",
          "fastslam-landmarks-pso": "FastSLAM 1.0-PSO", "fastslam-landmarks-de": "FastSLAM 1.0-DE",
          "graph-slam": "graph SLAM (gtsam)"}


# estimators shown beside the paper's for reference (a modern ceiling), in no claim of the paper:
# their rows are marked so in the tables, and no claim or comparison test reads them
REFERENCE_ESTIMATORS = ["graph-slam"]
REFERENCE_NOTE = " (reference, not a claim)"


_PALETTE = ["#2ca02c", "#1f77b4", "#d62728", "#9467bd", "#ff7f0e", "#7f7f7f", "#8c564b", "#e377c2", "#17becf", "#bcbd22"]


REAL_ESTIMATORS = ["fastslam", "fastslam-pso", "fastslam-de", "graph-slam", "kiss-icp", "odometry"]


_COLOURS = {"fastslam": "#2ca02c", "fastslam-pso": "#1f77b4", "fastslam-de": "#d62728", "fastslam-pso-cw": "#9467bd",
            "fastslam-landmarks": "#8c564b", "fastslam-landmarks-pso": "#17becf", "fastslam-landmarks-de": "#e377c2",
            "odometry": "#7f7f7f", "kiss-icp": "#bcbd22", "ekf-slam": "#ff7f0e", "graph-slam": "#17becf"}


def colour(estimator: str) -> str:
    """One colour per estimator, the same in every figure and every process (green for plain
    FastSLAM, as the paper); an estimator without one gets a colour from a stable hash of its name."""
    if estimator in _COLOURS:
        return _COLOURS[estimator]
    import hashlib

    return _PALETTE[int(hashlib.sha1(estimator.encode()).hexdigest(), 16) % len(_PALETTE)]


def label(estimator: str) -> str:
    return LABELS.get(estimator, estimator)


ESTIMATORS_ORDER = ["fastslam", "fastslam-pso", "fastslam-pso-cw", "fastslam-de", "graph-slam", "ekf-slam", "kiss-icp",
                    "odometry"]


def run_label(run: str, estimator: str) -> str:
    """A table's run name, marked when the estimator is a reference row (``REFERENCE_ESTIMATORS``)."""
    return run + REFERENCE_NOTE if estimator in REFERENCE_ESTIMATORS else run
