"""Grid FastSLAM on real data: a slice of the ACES log that contains its first loop closure
(about 10 s on the 2-core machine).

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
    # seed 1: one whose particles come back beyond the matcher's reach, so the loop search must act
    est.reset(ds.setup(), np.random.default_rng(np.random.SeedSequence([1, 0xE57])))
    snaps = 0
    for f in ds.frames():
        est.step(f)
        snaps += bool(est.diagnostics.get("loop_closed"))
    traj = est.trajectory()
    odo = relation_error(ds.odom, ds.relations)["rel_trans_mean"]
    err = relation_error(traj, ds.relations)
    loop_err = relation_error(traj, loops)["rel_trans_mean"]
    # measured on this slice with seeds 0-9, before the blind-direction fusion: 0.037-0.041 m over
    # all relations (dead reckoning 0.163 m) and 0.11-0.15 m on the loop-closure pairs (dead
    # reckoning 13.3 m), 0.70-0.71 deg; 9 of the 10 seeds closed the loop by the loop search
    # (``loop_closed``), the tenth was close enough for the matcher. Without the search
    # (loop_reach=0) the loop pairs gave 0.11-1.96 m, median 1.0 m (seed 1: 1.96 m): the particles
    # come back a metre or more off and coalesced. With the fusion (the default), seeds 0-2:
    # 0.0365-0.0377 m overall, 0.10-0.13 m on the loop pairs; seeds 1 and 2 closed by the search,
    # seed 0 came back close enough for the matcher (seed 1: 0.0377 m, 0.131 m, one closure). With 10
    # proposal samples at the mode (the default since), seeds 0-3: 0.0365-0.0394 m, 0.110-0.133 m;
    # seeds 0 and 3 closed by the search (seed 0: 0.0387 m, 0.117 m, two closures), 1 and 2 by the matcher.
    # With the free-side test off on recorded data (the default since), seeds 0-7: 0.0374-0.0404 m,
    # 0.108-0.145 m on the loop pairs; 1, 2 and 4-7 closed by the search (seed 1: 0.0374 m, 0.126 m, one
    # closure), 0 and 3 by the matcher
    assert snaps >= 1
    assert err["rel_trans_mean"] < 0.05, err
    assert err["rel_trans_mean"] < 0.6 * odo
    assert loop_err < 0.25, loop_err
    assert err["rel_rot_mean"] < 1.5
