"""The odometry motion model: samples and density of an increment, and a turn on the spot."""
import math

import numpy as np
import pytest

from algorithms.kernels.motion import SPOT_TURN, decompose, log_motion_density, motion_stds, sample_motion

ALPHAS = np.array([0.005, 0.005, 0.01, 0.01])


def _draw(o0, o1, n=40000, seed=0):
    prev = np.zeros((n, 3))
    return sample_motion(prev, o0, o1, ALPHAS, np.random.default_rng(seed).standard_normal((n, 3)))


@pytest.mark.parametrize("jitter_dir", [0.0, math.pi / 2, -2.5])
def test_a_turn_on_the_spot_spreads_the_heading_by_its_rotation_only(jitter_dir):
    """A 0.3 rad turn with 4 mm of translation jitter (any direction): the (rot1, trans, rot2)
    reading would make rot1 and rot2 large opposite angles and spread the heading by their noise;
    read as a turn, the heading spreads by sqrt(a1) x 0.3 rad, and the mean is the odometry's."""
    o0 = np.zeros(3)
    o1 = np.array([0.004 * math.cos(jitter_dir), 0.004 * math.sin(jitter_dir), 0.3])
    assert decompose(o0, o1)[1] < SPOT_TURN
    s = _draw(o0, o1)
    np.testing.assert_allclose(s[:, 2].std(), math.sqrt(ALPHAS[0]) * 0.3, rtol=0.03)
    np.testing.assert_allclose(s.mean(axis=0), o1, atol=2e-3)
    s_t = math.sqrt(ALPHAS[2] * 0.004**2 + ALPHAS[3] * 0.3**2)
    np.testing.assert_allclose(s[:, :2].std(axis=0), [s_t, s_t], rtol=0.03)  # isotropic
    # the density agrees with the samples: the odometry's own pose is the mode, and a pose one
    # heading std away loses exactly half a nat
    rot1, trans, rot2 = decompose(o0, o1)
    stds = motion_stds(rot1, trans, rot2, ALPHAS)
    lp = lambda p: log_motion_density(o0, np.asarray(p, float), rot1, trans, rot2, *stds)  # noqa: E731
    assert stds[2] == pytest.approx(math.sqrt(ALPHAS[0]) * 0.3, rel=0.01) and stds[1] == pytest.approx(s_t, rel=0.01)
    assert lp(o1) - lp(o1 + [0, 0, stds[2]]) == pytest.approx(0.5, rel=1e-6)
    assert lp(o1) - lp(o1 + [stds[1], 0, 0]) == pytest.approx(0.5, rel=1e-6)
    assert lp(o1) > lp(o1 + [0.001, 0.001, 0.001])


def test_a_drive_keeps_the_rot_trans_rot_model():
    """0.5 m ahead and a 0.2 rad turn: heading noise from both rotations and the translation."""
    o0 = np.zeros(3)
    o1 = np.array([0.5, 0.0, 0.2])
    s = _draw(o0, o1)
    rot1, trans, rot2 = decompose(o0, o1)
    s_r1, s_t, s_r2 = motion_stds(rot1, trans, rot2, ALPHAS)
    np.testing.assert_allclose(s[:, 2].std(), math.hypot(s_r1, s_r2), rtol=0.03)
    np.testing.assert_allclose(np.hypot(s[:, 0], s[:, 1]).std(), s_t, rtol=0.03)


def test_zero_noise_follows_the_odometry_in_both_regimes():
    prev = np.array([[1.0, 2.0, 0.7]])
    for o1 in ([0.003, -0.002, 0.4], [0.4, 0.1, -0.2]):
        o1 = np.array(o1)
        out = sample_motion(prev, np.zeros(3), o1, ALPHAS, np.zeros((1, 3)))[0]
        c, s = math.cos(0.7), math.sin(0.7)
        np.testing.assert_allclose(out, [1 + c * o1[0] - s * o1[1], 2 + s * o1[0] + c * o1[1], 0.7 + o1[2]], atol=1e-12)
