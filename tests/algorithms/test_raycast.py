import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from algorithms.kernels.raycast import raycast, visible_landmarks

RES = 0.1
ROWS, COLS = 60, 90  # a 9 m x 6 m room with 1-cell walls
OCC = np.zeros((ROWS, COLS), dtype=bool)
OCC[0, :] = OCC[-1, :] = True
OCC[:, 0] = OCC[:, -1] = True
X0, Y0, X1, Y1 = RES, RES, (COLS - 1) * RES, (ROWS - 1) * RES  # free interior


def analytic(x, y, a):
    c, s = math.cos(a), math.sin(a)
    ts = []
    if c > 1e-12:
        ts.append((X1 - x) / c)
    if c < -1e-12:
        ts.append((X0 - x) / c)
    if s > 1e-12:
        ts.append((Y1 - y) / s)
    if s < -1e-12:
        ts.append((Y0 - y) / s)
    return min(ts)


@settings(max_examples=300, deadline=None)
@given(
    x=st.floats(X0 + 1e-3, X1 - 1e-3),
    y=st.floats(Y0 + 1e-3, Y1 - 1e-3),
    th=st.floats(-math.pi, math.pi),
    beams=st.lists(st.floats(-math.pi, math.pi), min_size=1, max_size=16),
)
def test_raycast_matches_analytic_distance_in_a_rectangular_room(x, y, th, beams):
    angles = np.array(beams)
    r = raycast(OCC, 0.0, 0.0, RES, np.array([[x, y, th]]), angles, 100.0)[0]
    want = np.array([analytic(x, y, th + a) for a in angles])
    assert np.all(np.abs(r - want) <= RES), (r, want)
    # the traversal is exact, not merely within a cell
    assert np.allclose(r, want, atol=1e-6)


def test_raycast_max_range_and_inside_obstacle():
    r = raycast(OCC, 0.0, 0.0, RES, np.array([[4.5, 3.0, 0.0], [0.05, 0.05, 0.0]]), np.array([0.0]), 1.0)
    assert r[0, 0] == 1.0  # wall is 3.9 m away: no return within 1 m
    assert r[1, 0] == 0.0  # the pose is inside the wall


def test_landmark_visibility_respects_walls_range_and_fov():
    occ = OCC.copy()
    occ[10:50, 45] = True  # an inner wall at x = 4.5 m
    lm = np.array([[6.0, 3.0], [3.0, 3.0], [1.5, 3.0], [3.0, 5.0]])
    pose = np.array([2.0, 3.0, 0.0])
    vis = visible_landmarks(occ, 0.0, 0.0, RES, pose, lm, 10.0, math.radians(150), 0.2)
    assert vis.tolist() == [False, True, False, True]  # behind the wall; seen; behind the robot; seen
    vis = visible_landmarks(occ, 0.0, 0.0, RES, pose, lm, 1.5, 2 * math.pi, 0.2)
    assert vis.tolist() == [False, True, True, False]  # range 1.5 m
