import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.score.metrics import ate, grow_square, landmark_rmse, map_iou, nees, relation_error, rpe, surface


def random_traj(rng, n=200):
    th = np.cumsum(rng.normal(0, 0.1, n))
    step = rng.uniform(0.05, 0.3, n)
    x = np.cumsum(step * np.cos(th))
    y = np.cumsum(step * np.sin(th))
    return np.column_stack([x, y, np.angle(np.exp(1j * th))])


def to_evo(poses, t=None):
    from evo.core.trajectory import PoseTrajectory3D

    n = len(poses)
    t = np.arange(n, dtype=float) if t is None else t
    xyz = np.column_stack([poses[:, 0], poses[:, 1], np.zeros(n)])
    q = np.column_stack([np.cos(poses[:, 2] / 2), np.zeros(n), np.zeros(n), np.sin(poses[:, 2] / 2)])  # w x y z
    return PoseTrajectory3D(positions_xyz=xyz, orientations_quat_wxyz=q, timestamps=t)


def noisy(rng, ref):
    est = ref + rng.normal(0, [0.05, 0.05, 0.02], ref.shape)
    c, s = math.cos(0.3), math.sin(0.3)
    out = est.copy()
    out[:, 0] = c * est[:, 0] - s * est[:, 1] + 2.0  # a rigid offset that alignment must remove
    out[:, 1] = s * est[:, 0] + c * est[:, 1] - 1.0
    out[:, 2] = np.angle(np.exp(1j * (est[:, 2] + 0.3)))
    return out


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_ate_equals_evo(seed):
    from evo.core import metrics

    rng = np.random.default_rng(seed)
    ref = random_traj(rng)
    est = noisy(rng, ref)
    for how in ("se2", "none"):
        r = ate(ref, est, alignment=how)
        tr, te = to_evo(ref), to_evo(est)
        if how == "se2":
            te.align(tr, correct_scale=False)
        m = metrics.APE(metrics.PoseRelation.translation_part)
        m.process_data((tr, te))
        s = m.get_all_statistics()
        for k in ("rmse", "mean", "median", "std", "min", "max", "sse"):
            assert r.stats[k] == pytest.approx(s[k], abs=1e-9, rel=1e-9), (how, k)
        assert np.allclose(r.errors, m.error, atol=1e-9)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), delta=st.sampled_from([1, 3, 10]), metres=st.booleans())
def test_rpe_equals_evo(seed, delta, metres):
    from evo.core import metrics

    rng = np.random.default_rng(seed)
    ref = random_traj(rng)
    est = noisy(rng, ref)
    unit = "m" if metres else "frames"
    d = float(delta) if metres else delta
    for part, rel in (("translation", metrics.PoseRelation.translation_part), ("rotation", metrics.PoseRelation.rotation_angle_deg)):
        r = rpe(ref, est, delta=d, unit=unit, part=part)
        m = metrics.RPE(rel, delta=d, delta_unit=metrics.Unit.meters if metres else metrics.Unit.frames, all_pairs=False)
        m.process_data((to_evo(ref), to_evo(est)))
        assert len(r.errors) == len(m.error)
        assert np.allclose(r.errors, m.error, atol=1e-9), part
        assert r.stats["rmse"] == pytest.approx(m.get_statistic(metrics.StatisticsType.rmse), abs=1e-9)


def test_ate_is_zero_for_a_rigidly_moved_copy():
    ref = random_traj(np.random.default_rng(0))
    c, s = math.cos(1.0), math.sin(1.0)
    moved = np.column_stack([c * ref[:, 0] - s * ref[:, 1] + 3, s * ref[:, 0] + c * ref[:, 1], ref[:, 2] + 1.0])
    assert ate(ref, moved).stats["max"] < 1e-9
    assert ate(ref, moved, alignment="none").stats["min"] > 0.1


@settings(max_examples=80, deadline=None)
@given(h=st.integers(1, 14), w=st.integers(1, 14), k=st.integers(1, 20), density=st.floats(0.0, 1.0),
       seed=st.integers(0, 2**32 - 1))
def test_the_iou_tolerance_grows_the_cells_scipy_grows(h, w, k, density, seed):
    from scipy.ndimage import binary_dilation

    mask = np.random.default_rng(seed).random((h, w)) < density
    expect = binary_dilation(mask, np.ones((3, 3), bool), iterations=k)
    got = grow_square(mask, k)
    assert got.dtype == bool and got.shape == mask.shape
    np.testing.assert_array_equal(got, expect)


def test_iou_on_hand_made_grids():
    gt = np.zeros((10, 10), bool)
    gt[2, 2:8] = True  # a one-cell-thick wall: its own surface
    est = np.full((10, 10), np.nan)
    est[2, 2:6] = 0.9  # 4 of 6 found
    est[5, 5] = 0.8  # one false cell
    est[3, 2:8] = 0.1  # free cells do not count
    assert map_iou(est, gt) == pytest.approx(4 / 7)
    shifted = np.full((10, 10), np.nan)
    shifted[3, 2:8] = 0.9  # the whole wall one cell off
    assert map_iou(shifted, gt) == 0.0
    assert map_iou(shifted, gt, tolerance=1) == pytest.approx(1.0)
    thick = np.zeros((10, 10), bool)
    thick[2:6, 2:6] = True
    assert surface(thick).sum() == 12  # a 4x4 block shows its 12 border cells


def test_relation_error_on_a_hand_made_case():
    poses = np.array([[0, 0, 0], [1, 0, math.pi / 2], [1, 1, math.pi]], float)
    rel = np.array([
        [0, 1, 1.0, 0.0, math.pi / 2],  # exact
        [1, 2, 1.0, 0.1, math.pi / 2 + math.radians(2)],  # pose 2 from pose 1 is (1, 0, 90 deg)
    ])
    r = relation_error(poses, rel)
    assert r["rel_trans_mean"] == pytest.approx(0.05)
    assert r["rel_trans_std"] == pytest.approx(0.05)
    assert r["rel_rot_mean"] == pytest.approx(1.0)
    assert r["rel_trans2_mean"] == pytest.approx(0.005)
    assert r["relations"] == 2


def test_landmark_rmse_by_id_and_by_assignment():
    gt = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    est = np.array([[0.1, 0.0], [np.nan, np.nan], [0.0, 5.2]])
    r = landmark_rmse(est, gt)
    assert r.info["mapped"] == 2 and r.stats["rmse"] == pytest.approx(math.sqrt((0.01 + 0.04) / 2))
    shuffled = np.array([[0.0, 5.2], [0.1, 0.0], [9.0, 9.0], [5.0, 0.3]])
    r = landmark_rmse(shuffled, gt, by_id=False)
    assert r.info["mapped"] == 3 and r.info["spurious"] == 1
    assert r.stats["max"] == pytest.approx(0.3)


def test_nees():
    ref = np.zeros((3, 3))
    est = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 0.5]])
    P = [np.eye(3), np.eye(3) * 4, np.eye(3) * 0.25]
    assert np.allclose(nees(ref, est, P).errors, [1.0, 1.0, 1.0])


def test_relation_breakdown_splits_local_and_loop_errors_and_measures_the_along_track_scale():
    import importlib.util

    from conftest import ROOT

    spec = importlib.util.spec_from_file_location("relation_breakdown", ROOT / "scripts" / "relation_breakdown.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    T = 400
    truth = np.c_[np.arange(T) * 0.05, np.zeros(T), np.zeros(T)]  # straight, 5 cm per frame
    rel = [(k, k + 6, 0.3, 0.0, 0.0) for k in range(0, T - 6, 7)] + [(5, 390, 19.25, 0.0, 0.0)]
    rel = np.array(rel, float)
    short = truth.copy()
    short[:, 0] *= 0.98  # 2 % short along track
    b = mod.breakdown(short, rel, local_frames=50)
    assert b["along_track_per_m"] == pytest.approx(-0.02)
    assert b["loops"] == 1 and b["loop_mean"] == pytest.approx(0.02 * 19.25)
    assert b["local"] == len(rel) - 1 and b["local_mean"] == pytest.approx(0.02 * 0.3)
    assert mod.breakdown(truth, rel)["mean"] == pytest.approx(0.0, abs=1e-12)
