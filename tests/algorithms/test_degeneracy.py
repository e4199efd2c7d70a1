"""The blind directions of a scan match (algorithms/kernels/degeneracy.py, docs/corridors.md)."""
import math

import numpy as np
import pytest
from PIL import Image, ImageDraw

from algorithms import ESTIMATORS
from algorithms.kernels import degeneracy as dg
from bench.data.simulate import simulate


def _scan(walls_y=(-1.2, 1.2), end_x=None, beams=360, max_range=12.0):
    """Ranges of a 360-degree scan from the origin between the walls y = walls_y (and an end wall
    x = end_x), no return beyond max_range."""
    ang = np.linspace(-math.pi, math.pi, beams, endpoint=False)
    r = np.full(beams, np.inf)
    c, s = np.cos(ang), np.sin(ang)
    for wy in walls_y:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(s * wy > 0, wy / s, np.inf)
        r = np.minimum(r, t)
    if end_x is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.minimum(r, np.where(c * end_x > 0, end_x / c, np.inf))
    r = np.where(r < max_range, r, max_range)
    return ang, r


def _info(ang, r, max_range=12.0):
    bidx = np.arange(len(r))
    H, used = dg.scan_information(r, np.cos(ang), np.sin(ang), bidx, max_range, 0.0, 3, 0.5, 0.1)
    return H, used


def test_a_blank_corridor_leaves_the_along_track_direction_blind_and_an_end_wall_constrains_it():
    ang, r = _scan()
    H, used = _info(ang, r)
    assert used > 100
    assert H[0, 0] < 1e-6 * H[1, 1]  # along the corridor (x) the scan says nothing
    assert np.linalg.eigvalsh(H)[-1] > 1e4
    ang, r = _scan(end_x=6.0)
    H, _ = _info(ang, r)
    assert H[0, 0] > 100.0  # an end wall in range fixes it


def test_blind_fuse_keeps_the_motion_sample_along_the_blind_direction_only():
    ang, r = _scan()
    H, _ = _info(ang, r)
    o0, o1 = np.array([0.0, 0.0, 0.0]), np.array([0.2, 0.0, 0.0])
    alphas = np.array([0.005, 0.005, 0.01, 0.01])
    matched = np.array([[0.2, 0.0, 0.0], [0.2, 0.0, 0.3]])
    sampled = np.array([[0.23, 0.01, 0.002], [0.17, -0.01, 0.302]])
    lo, hi = np.array([-50.0, -50.0, -math.pi]), np.array([50.0, 50.0, math.pi])
    out, mu = dg.blind_fuse(matched, sampled, H, o0, o1, alphas, 1.0, lo, hi)
    assert (mu < 1e-3).all()
    # particle 0 heads along the corridor: x is the sample's, y and the heading stay matched
    assert out[0, 0] == pytest.approx(0.23, abs=1e-4)
    assert out[0, 1] == 0.0 and out[0, 2] == 0.0
    # particle 1's heading turns its frame: the blind direction is its own x axis, turned by 0.3 rad
    d = out[1, :2] - matched[1, :2]
    assert abs(d[0] * math.sin(0.3) - d[1] * math.cos(0.3)) < 1e-4  # no move across its corridor
    assert np.dot(d, [math.cos(0.3), math.sin(0.3)]) < -0.02
    assert out[1, 2] == 0.3
    off, _ = dg.blind_fuse(matched, sampled, H, o0, o1, alphas, 0.0, lo, hi)
    np.testing.assert_array_equal(off, matched)


@pytest.fixture(scope="module")
def blank_corridor(tmp_path_factory):
    """A 2.4 m corridor 70 m long with blank walls, driven 24 m east from x = 14 m: no end within
    the 12 m range of lidar-2d on the whole drive."""
    d = tmp_path_factory.mktemp("corridor")
    W, H, res = 70.0, 3.2, 0.1
    im = Image.new("RGB", (int(W / res), int(H / res)), "white")
    dr = ImageDraw.Draw(im)
    dr.rectangle([0, 0, int(W / res) - 1, 3], fill="grey")
    dr.rectangle([0, int(H / res) - 4, int(W / res) - 1, int(H / res) - 1], fill="grey")
    dr.rectangle([0, 0, 3, int(H / res) - 1], fill="grey")
    dr.rectangle([int(W / res) - 4, 0, int(W / res) - 1, int(H / res) - 1], fill="grey")
    im.save(d / "corridor.png")
    (d / "corridor.toml").write_text('''title = "blank corridor"
description = "test"
image = "corridor.png"
resolution = 0.1
start = [14.0, 1.6, 0]

[motion]
alphas = [0.005, 0.005, 0.01, 0.01]

[sensor]
default = "lidar-2d"

[route]
controls = [''' + "[0.2, 0], " * 120 + "]\n")
    return simulate(str(d / "corridor.toml"), seed=0, sensor="lidar-2d")


@pytest.mark.parametrize("blind", [True, False])
def test_in_a_blank_corridor_the_along_track_spread_is_the_motion_models(blank_corridor, blind):
    ds = blank_corridor
    params = {} if blind else {"blind_ratio": 0.0}  # the default (-1) is the sensor rule: on for lidar-2d
    est = ESTIMATORS.create("fastslam", particles=30, resample_threshold=0.0, **params)
    est.reset(ds.setup(), np.random.default_rng(1))
    for f in ds.frames():
        est.step(f)
    assert est.blind_ratio == (0.1 if blind else 0.0)
    spread = float(np.std(est.poses[:, 0]))
    # the motion model's along-track std over the drive: a3 trans^2 per 0.2 m step, 120 steps
    motion = math.sqrt(120 * 0.01 * 0.2 ** 2)
    err = abs(float(np.mean(est.poses[:, 0])) - ds.gt[-1, 0])
    if blind:
        assert 0.5 * motion <= spread <= 2.0 * motion, (spread, motion)
        assert est.diagnostics["blind"] == 1.0
    else:  # where each particle's climb stopped along the corridor: a random walk metres wide
        assert spread > 2.0 * motion, (spread, motion)
