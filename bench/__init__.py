"""fastslam-bench harness: scenes, simulation, datasets, metrics, runner, reports, CLI."""
from pathlib import Path

__version__ = "0.1.0"

#: Root of the source checkout (scenes/, datasets/, reports/ live beside the packages).
PROJECT_ROOT = Path(__file__).resolve().parents[1]
