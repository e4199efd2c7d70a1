"""The pose-graph estimator (algorithms.graph_slam): loop closure, robustness to a false loop,
the back end against the front end, the graph as a file, gtsam as an install dependency."""
import tomllib
from pathlib import Path

import numpy as np
import pytest

from algorithms import ESTIMATORS
from bench.data.simulate import dataset_for

ROOT = Path(__file__).resolve().parents[2]


def _run(ds, **params):
    est = ESTIMATORS.create("graph-slam", **params)
    est.reset(ds.setup(), np.random.default_rng(0))
    online = np.array([est.step(f) for f in ds.frames()])
    return est, online, est.trajectory()


def _ate(path, gt):
    return float(np.sqrt(np.mean(np.sum((path[:, :2] - gt[:, :2]) ** 2, axis=1))))


@pytest.fixture(scope="module")
def scene_1():
    """scene_1 (a 20 m x 10 m loop), the reference sensor (20 beams, 0.3 m noise): one run with
    loop closure and one without, shared by the tests below."""
    ds = dataset_for("scene_1", seed=0)
    with_loops = _run(ds)
    without = _run(ds, loop=False)
    return ds, with_loops, without


def test_gtsam_is_an_install_dependency():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    assert any(d.split(">")[0].split("=")[0].strip() == "gtsam" for d in deps)
    import gtsam

    assert hasattr(gtsam, "ISAM2") and "graph-slam" in ESTIMATORS


def test_a_loop_dead_reckoning_cannot_close_is_closed_by_the_loop_factor(scene_1):
    ds, (est, _, path), (est0, _, path0) = scene_1
    gt = ds.gt
    odom_end = float(np.hypot(*(ds.odom[-1, :2] - gt[-1, :2])))
    end0 = float(np.hypot(*(path0[-1, :2] - gt[-1, :2])))
    end = float(np.hypot(*(path[-1, :2] - gt[-1, :2])))
    assert odom_end > 2.0  # dead reckoning ends metres from where the loop closes
    assert end0 > 2.0 and est0.summary()["loops_accepted"] == 0  # so does the front end alone
    s = est.summary()
    assert s["loops_accepted"] > 0 and s["loops_tried"] >= s["loops_accepted"]
    assert end < 0.25 * end0 and end < 1.0
    assert any(k == "loop" for _, _, k in est.edges)


def test_the_optimised_trajectory_is_no_worse_than_the_front_end_alone(scene_1):
    ds, (est, online, path), (_, _, path0) = scene_1
    gt = ds.gt
    # the front end alone: the same estimator with no loop factor, its chain of match and odometry factors
    assert _ate(path, gt) <= _ate(path0, gt)
    assert _ate(path, gt) < 0.5 * _ate(ds.odom, gt)


def test_a_wrong_loop_factor_moves_the_result_by_less_than_a_bound_under_the_robust_kernel(scene_1):
    """A false loop (two nodes 10 m apart said to be 1 m apart, as certain as a typical accepted
    loop) moves the optimised nodes by under BOUND m under the default Cauchy kernel and by more
    without a robust kernel; Huber with the same parameter (bounded influence, not redescending)
    moves them more than Cauchy. Measured (docs/graph-slam.md): Cauchy / Huber / none 0.004 /
    0.18 / 7.2 m with gtsam 4.3.0, 0.015 / 1.19 / 12.5 m with 4.3a2: how far Huber holds
    depends on the gtsam release, so only its order against Cauchy is asserted."""
    import gtsam

    BOUND = 0.3
    ds, (est, _, _), _ = scene_1
    base, _ = est.batch_optimise()
    nodes = est.pose_graph()["nodes"]
    n = len(nodes)
    d = np.hypot(*(nodes[:, None, :2] - nodes[None, :, :2]).transpose(2, 0, 1))
    i, j = np.unravel_index(np.argmin(np.abs(d - 10.0) + 1e9 * (np.arange(n)[None, :] - np.arange(n)[:, None] < n // 4)),
                            d.shape)
    assert abs(d[i, j] - 10.0) < 1.0
    assert est.loop_factors
    info = est.loop_factors[len(est.loop_factors) // 2][3]  # as certain as a typical accepted loop

    def shift(robust):
        graph = gtsam.NonlinearFactorGraph(est.graph)
        graph.add(gtsam.BetweenFactorPose2(gtsam.symbol("x", int(i)), gtsam.symbol("x", int(j)),
                                           gtsam.Pose2(1.0, 0.0, 0.0), est.loop_noise(info, robust)))
        moved, _ = est.batch_optimise(graph, base, max_iterations=100)
        return max(np.hypot(base.atPose2(gtsam.symbol("x", k)).x() - moved.atPose2(gtsam.symbol("x", k)).x(),
                            base.atPose2(gtsam.symbol("x", k)).y() - moved.atPose2(gtsam.symbol("x", k)).y())
                   for k in range(n))

    cauchy, huber, none = shift("cauchy"), shift("huber"), shift("none")
    assert cauchy < BOUND, (cauchy, huber, none)
    assert none > BOUND, (cauchy, huber, none)
    assert cauchy < huber < none, (cauchy, huber, none)


def test_the_pose_graph_is_a_g2o_file_gtsam_reads(scene_1, tmp_path):
    import gtsam

    _, (est, _, _), _ = scene_1
    g = est.pose_graph()
    f = tmp_path / "graph.g2o"
    f.write_text(g["g2o"])
    graph, values = gtsam.readG2o(str(f), False)
    assert values.size() == est.summary()["nodes"] == len(g["nodes"])
    assert graph.size() >= len(g["nodes"]) - 1
    assert g["loops"].shape == (est.summary()["loops_accepted"], 4)


def test_run_artefacts_hold_the_graph_and_map_png_draws_its_loops(tmp_path):
    from bench.report.plots import plot_run_map
    from bench.run.execution import execute
    from bench.run.specs import DataSpec, RunSpec
    from bench.run.store import ResultStore

    spec = RunSpec(suite="t", experiment="t", estimator="graph-slam", params=(),
                   data=DataSpec(kind="scene", ref="scene_1", max_frames=60), seed=0)
    payload = execute(spec)
    assert payload["record"]["status"] == "ok", payload["record"]["error"]
    ResultStore(tmp_path).write("r", spec, payload)
    text = (tmp_path / "runs" / "r" / "pose_graph.g2o").read_text()
    assert text.count("VERTEX_SE2") == len(payload["pose_graph"]["nodes"])
    png = plot_run_map(tmp_path / "map.png", *payload["map"], payload["final"],
                       loops=np.array([[1.0, 1.0, 5.0, 5.0]]))
    assert png.exists()


def test_nodes_follow_the_travel_gating():
    ds = dataset_for("scene_1", seed=0).truncated(60)
    est, _, path = _run(ds, linear_update=1.0, angular_update=0.5)
    d = np.hypot(*np.diff(ds.odom[:, :2], axis=0).T).sum()
    turn = np.abs(np.angle(np.exp(1j * np.diff(ds.odom[:, 2])))).sum()
    assert 1 < est.summary()["nodes"] <= d / 1.0 + turn / 0.5 + 2 < 60
    assert path.shape == (60, 3) and np.isfinite(path).all()


def test_a_loop_enters_the_graph_only_when_the_next_one_to_the_same_submap_agrees():
    """Loop confirmation (recorded data's default): a loop match waits until a loop to the same
    submap from one of the next ``loop_confirm`` nodes implies the same correction; then both
    enter. A lone match, or one that implies another correction (a look-alike place), never does."""
    from algorithms.types import se2_between, se2_compose

    est = ESTIMATORS.create("graph-slam", loop_confirm=2)
    est.loop_confirm = 2  # what reset() resolves it to; the method needs no data for this
    est.recent_loops, est.loops_unconfirmed = [], 0
    est.est = np.array([[0.0, 0.0, 0.0]] + [[10.0 + 0.5 * k, 0.0, 0.0] for k in range(8)])  # node 0: the anchor
    info = np.eye(3)

    def loop(node, shift):  # the node measured `shift` (dx, dy, dtheta) away from its estimate
        meas = se2_compose(est.est[node], np.array(shift))
        return (0, node, se2_between(est.est[0], meas), info)

    assert est._confirmed([loop(1, (0.3, 0.0, 0.0))], 1) == []  # alone: it waits
    got = est._confirmed([loop(2, (0.32, 0.01, 0.005))], 2)  # the same correction: both enter
    assert [j for _, j, _, _ in got] == [1, 2]
    got = est._confirmed([loop(3, (-0.6, 0.4, 0.0))], 3)  # another correction: it waits
    assert got == []
    assert est._confirmed([loop(6, (-0.6, 0.4, 0.0))], 6) == []  # too late to confirm node 3's
    assert est.loops_unconfirmed == 1  # node 3's left the window unconfirmed
    est.loop_confirm = 0  # simulation's default: every match enters at once
    assert [j for _, j, _, _ in est._confirmed([loop(7, (1.0, 0.0, 0.0))], 7)] == [7]


def test_submap_factors_tie_each_match_to_the_first_node_of_its_submap():
    """With ``submap_factors`` a node's match is a factor from the first node of the submap it was
    matched in (the grid's frame moves with that node), and the odometry is its own factor from the
    previous node; without, the match is one factor from the previous node."""
    ds = dataset_for("scene_1", seed=0).truncated(80)
    est, _, path = _run(ds, submap_factors=1, submap_nodes=10, loop=False)
    n = est.summary()["nodes"]
    anchors = {s.anchor for s in est.submaps}
    match = [(a, b) for a, b, k in est.edges if k == "match"]
    odom = {(a, b) for a, b, k in est.edges if k == "odom"}
    assert len(match) > n // 2
    assert all(a in anchors and a < b for a, b in match)
    assert sum(b - a > 1 for a, b in match) > len(match) // 2  # most anchors are not the node before
    assert {(i - 1, i) for i in range(1, n)} <= odom
    plain, _, plain_path = _run(ds, submap_factors=0, submap_nodes=10, loop=False)
    assert all(b - a == 1 for a, b, k in plain.edges if k in ("match", "odom"))
    # the paper's 20-beam sensor is a poor front end either way (0.53 m against 0.57 m here)
    assert np.isfinite(path).all() and _ate(path, ds.gt) <= 1.2 * _ate(plain_path, ds.gt)


def test_a_precise_sensor_gets_submap_factors_and_the_final_pass_a_noisy_one_neither():
    """The defaults follow the sensor: a precise one (range sigma under a cell: every recorded log, the
    360-beam lidar-2d) gets node-to-submap factors with the odometry as its own factor at the motion
    model's information (weight 1), and the final pass; the paper's noisy 20-beam sensor one factor
    per node with ten times the odometry's, and no final pass. Either is overridable, and
    submap_factors=1 brings weight 1 with it; without the factors recorded data weighs the odometry 0.1."""
    import dataclasses

    from algorithms import ESTIMATORS

    lidar = dataset_for("scene_1", seed=0, sensor="lidar-2d").setup()
    noisy = dataset_for("scene_1", seed=0, sensor="reference").setup()
    real = dataclasses.replace(lidar, recorded=True)
    assert lidar.lidar.range_sigma < lidar.map_spec.resolution < noisy.lidar.range_sigma
    for setup, params, factors, weight, final in ((real, {}, True, 1.0, True), (lidar, {}, True, 1.0, True),
                                                  (noisy, {}, False, 10.0, False),
                                                  (real, {"submap_factors": 0}, False, 0.1, True),
                                                  (noisy, {"submap_factors": 1}, True, 1.0, False),
                                                  (lidar, {"final_pass": 0}, True, 1.0, False),
                                                  (real, {"odom_weight": 2.0}, True, 2.0, True)):
        est = ESTIMATORS.create("graph-slam", **params)
        est.reset(setup, np.random.default_rng(0))
        got = (est.submap_factors, est.odom_weight, est.final_pass)
        assert got == (factors, weight, final), (setup.recorded, setup.lidar.range_sigma, params)


def test_the_final_pass_ties_each_node_to_its_other_submaps_and_closes_what_the_online_graph_missed():
    """``finish()`` with the final pass (a precise sensor's default): every node matched again, from its
    optimised pose, in the nearest submaps that do not hold its scan; the matches that stay within the
    gates become constraints from those submaps' first nodes. With the online loop search off,
    scene_1's loop (the 360-beam LiDAR, seed 0) is left open by about 0.1 m, within the gates, and
    the final pass closes it: ATE 0.108 -> 0.066 m, end error 0.099 -> 0.055 m when measured. It
    runs once, its constraints are in the g2o file, and a step after it goes back to the online graph."""
    ds = dataset_for("scene_1", seed=0, sensor="lidar-2d")
    est = ESTIMATORS.create("graph-slam", loop=False)
    est.reset(ds.setup(), np.random.default_rng(0))
    online = np.array([est.step(f) for f in ds.frames()])
    assert est.final_pass and est.summary()["loops_accepted"] == 0
    before = est.trajectory().copy()
    edges_before = est.pose_graph()["g2o"].count("EDGE_SE2")
    est.finish()
    after = est.trajectory()
    s = est.summary()
    assert s["final_tried"] >= s["final_constraints"] > s["nodes"]
    n = est.submap_nodes
    assert all(not (a <= i < a + n) for a, i, _ in est.final_added)  # never the node's own submaps
    assert {a for a, _, _ in est.final_added} <= {sm.anchor for sm in est.submaps}

    def end(p):
        return float(np.hypot(*(p[-1, :2] - ds.gt[-1, :2])))

    assert _ate(after, ds.gt) < 0.75 * _ate(before, ds.gt) and end(after) < 0.75 * end(before)
    assert np.abs(after - before)[:, :2].max() < 0.5  # a refinement, not another solution
    g = est.pose_graph()
    assert g["g2o"].count("EDGE_SE2") == edges_before + s["final_constraints"]
    np.testing.assert_allclose(g["nodes"][:, :2], after[est.node_frame, :2], atol=1e-9)
    est.finish()  # once only
    assert est.summary()["final_constraints"] == s["final_constraints"]
    est.step(next(iter(ds.truncated(1).frames())))  # more data: the online graph again
    assert not est.final_done and est.trajectory().shape == (len(online) + 1, 3)
    off = ESTIMATORS.create("graph-slam", loop=False, final_pass=0)
    off.reset(ds.setup(), np.random.default_rng(0))
    for f in ds.truncated(30).frames():
        off.step(f)
    off.finish()  # off: nothing happens
    assert off.summary()["final_tried"] == 0 and not off.final_done
