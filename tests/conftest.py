import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("FASTSLAM_BENCH_SHARED", ROOT.parent / "shared" / "data"))


@pytest.fixture(autouse=True, scope="session")
def _isolated_cache(tmp_path_factory):
    """Keep the dataset cache of the test session out of the checkout."""
    d = tmp_path_factory.mktemp("cache")
    old = os.environ.get("FASTSLAM_BENCH_CACHE")
    os.environ["FASTSLAM_BENCH_CACHE"] = str(d)
    yield
    if old is None:
        os.environ.pop("FASTSLAM_BENCH_CACHE", None)
    else:
        os.environ["FASTSLAM_BENCH_CACHE"] = old


@pytest.fixture
def shared_data():
    if not (SHARED / "real").exists():
        pytest.skip(f"shared data not found at {SHARED}")
    return SHARED


def run_cli(capsys, *argv):
    """Run the CLI in-process; returns (exit code, stdout, stderr)."""
    from bench.cli import main

    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def run_estimator(name, ds, seed=0, **params):
    """Run a registered estimator over a dataset from a Generator seeded with ``seed``: (estimator, poses (T, 3))."""
    from algorithms import ESTIMATORS

    est = ESTIMATORS.create(name, **params)
    est.reset(ds.setup(), np.random.default_rng(seed))
    poses = np.array([est.step(f) for f in ds.frames()])
    est.finish()
    return est, poses
