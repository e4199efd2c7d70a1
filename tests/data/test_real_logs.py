"""Grid FastSLAM on real data: a slice of the ACES log that contains its first loop closure
(about 8 s on the 2-core machine).

The first 4300 scans of ACES (about 150 m of travel, 500 filter updates with the defaults for
recorded data) end by re-entering the corridor of frames 158-165: 7 of the slice's relations are
loop-closure pairs about 4000 frames apart. Dead reckoning scores 0.163 m on the slice's
relations; the filter must close the loop, not just track locally."""
import numpy as np
import pytest

from algorithms import ESTIMATORS
from bench.data.carmen import read_carmen
from bench.score.metrics import relation_error

SLICE = 4300


@pytest.fixture
def aces_slice(shared_data):
    return read_carmen(shared_data / "real" / "aces.raw.log.gz").truncated(SLICE)


@pytest.mark.slow
def test_fastslam_closes_the_first_aces_loop_with_default_parameters(aces_slice):
    ds = aces_slice
    loops = ds.relations[(ds.relations[:, 1] - ds.relations[:, 0]) > 300]
    assert len(loops) >= 5  # the slice really holds loop-closure relations
    est = ESTIMATORS.create("fastslam")  # no parameters: 30 particles and the recorded-data defaults
    est.reset(ds.setup(), np.random.default_rng(np.random.SeedSequence([0, 0xE57])))
    for f in ds.frames():
        est.step(f)
    traj = est.trajectory()
    odo = relation_error(ds.odom, ds.relations)["rel_trans_mean"]
    err = relation_error(traj, ds.relations)
    loop_err = relation_error(traj, loops)["rel_trans_mean"]
    # measured on this slice with seeds 0-9: 0.038-0.056 m over all relations (seed 0: 0.040; dead
    # reckoning 0.163 m) and 0.11-1.96 m on the loop-closure pairs (seed 0: 0.32 m, median 1.0 m;
    # dead reckoning 13.3 m), 0.70-0.77 deg: the loop is caught, but half the seeds come back a
    # metre or more short along the corridor (issue 10's notes). With the sensor's 0.05 m likelihood
    # and free_prob 0.35 (before GMapping's 0.15 m and wall test) the slice gave 0.036-0.062 m and
    # loop pairs 0.08-2.9 m (median 1.5 m); before the turn-on-the-spot motion model one seed in
    # ten lost the map (17.3 m)
    assert err["rel_trans_mean"] < 0.065, err
    assert err["rel_trans_mean"] < 0.6 * odo
    assert loop_err < 2.5, loop_err
    assert err["rel_rot_mean"] < 1.5
