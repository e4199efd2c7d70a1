"""ROS bags as datasets (issue 12): aces.bag reads as aces.raw.log.gz does, ROS 2 sqlite3 and MCAP
copies read the same, a scene exported as a ROS 2 bag reads back, REP 117 ranges are kept and
counted, odometry can come from /tf, and ambiguous topics are a one-line error."""
import math

import numpy as np
import pytest

from algorithms import ESTIMATORS
from bench.errors import DatasetError
from bench.data.rosbag import read_rosbag, write_rosbag2
from conftest import run_cli


@pytest.fixture(scope="module")
def aces_pair():
    from conftest import SHARED

    bag, log = SHARED / "real" / "aces.bag", SHARED / "real" / "aces.raw.log.gz"
    if not bag.exists() or not log.exists():
        pytest.skip("shared ACES bag / log not present")
    from bench.data.carmen import read_carmen

    return bag, read_rosbag(bag), read_carmen(log)


def test_aces_bag_reads_as_the_carmen_log_does(aces_pair):
    from bench.data.carmen import read_carmen
    from conftest import SHARED

    bag, b, c = aces_pair
    assert len(b) == len(c) == 7374
    assert np.abs(b.t - c.t).max() <= 1e-6
    assert np.abs(b.ranges - c.ranges).max() <= 1e-5  # the bag stores float32
    assert np.abs(np.asarray(b.lidar.angles) - np.asarray(c.lidar.angles)).max() <= 1e-6
    assert b.lidar.max_range == c.lidar.max_range
    np.testing.assert_array_equal(b.relations, c.relations)  # the same relation matches
    assert b.recorded and b.meta["pose_frame"] == "base"  # identity mounting on /tf_static
    # odometry: both readers take it at each scan's stamp, between the odometry messages around it
    np.testing.assert_allclose(b.odom, c.odom, rtol=0, atol=1e-9)
    # the CARMEN laser line itself carries the last odometry message the logger received; the bag,
    # read in the order it was written (not by stamp: on 136 scans that gave another message), gives
    # the same message on every scan
    line = read_carmen(SHARED / "real" / "aces.raw.log.gz", odom_at="line")
    latest = read_rosbag(bag, odom_at="latest")
    same = np.abs(latest.odom[:, :2] - line.odom[:, :2]).max(axis=1) < 1e-6
    assert same.all()
    d = np.hypot(*(line.odom[:, :2] - c.odom[:, :2]).T)  # the line's pose is stale by up to 0.38 m
    assert np.median(d) < 0.05 and 0.3 < d.max() < 0.4


def test_the_intel_bag_reads_in_recording_order_as_its_carmen_log(shared_data):
    """Intel's stamps go back 631 times (a clock set back on the logging host). Sorted by stamp,
    2591 of its scans came in another order than the log's and their odometry, interpolated across
    the jumps, was off by up to 0.47 m on 388; read in the order the bag was written, it is the log."""
    from bench.data.carmen import read_carmen

    b = read_rosbag(shared_data / "real" / "intel.bag")
    c = read_carmen(shared_data / "real" / "intel.raw.log.gz")
    np.testing.assert_array_equal(b.t, c.t)
    assert (np.diff(b.t) < 0).sum() == 631
    np.testing.assert_allclose(b.odom, c.odom, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(b.relations, c.relations)
    both = (b.ranges < b.lidar.max_range) & (c.ranges < c.lidar.max_range)
    assert np.abs(b.ranges - c.ranges)[both].max() < 1e-5 and b.no_return_count() == c.no_return_count() == 68313


@pytest.mark.slow
@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_copies_of_the_aces_bag_read_the_same(aces_pair, tmp_path, storage):
    from rosbags.convert import convert

    bag, b, _ = aces_pair
    dst = tmp_path / f"aces_{storage}"
    convert([bag], dst, storage, 8, None, "file", None, None, [], [], [], [])
    r2 = read_rosbag(dst, relations=bag.with_suffix(".relations"))
    np.testing.assert_array_equal(r2.t, b.t)
    np.testing.assert_array_equal(r2.ranges, b.ranges)
    # the ROS 2 copy is read in stamp order, the ROS 1 bag in the order it was written: the same
    # here but for two odometry messages of equal stamp, which leaves a last-bit difference
    np.testing.assert_allclose(r2.odom, b.odom, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(r2.relations, b.relations)
    db = next(dst.glob("*.db3" if storage == "sqlite3" else "*.mcap"))
    np.testing.assert_array_equal(read_rosbag(db, relations=None).ranges, b.ranges)  # the storage file works too


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_a_scene_exported_as_a_ros2_bag_reads_back(tmp_path, capsys, storage):
    from bench.data.simulate import dataset_for

    ds = dataset_for("scene_1", seed=0, sensor="lidar-2d")
    out = tmp_path / "bag"
    rc, so, err = run_cli(capsys, "export", "scene_1", "--sensor", "lidar-2d", "--format", "rosbag2", "--storage", storage,
                          "-o", out)
    assert rc == 0, err
    back = read_rosbag(out)
    assert len(back) == len(ds)
    np.testing.assert_allclose(back.t, ds.t, atol=1e-9)
    np.testing.assert_allclose(back.ranges, np.minimum(ds.ranges, ds.lidar.max_range), atol=1e-5)
    np.testing.assert_allclose(back.odom, ds.odom, atol=1e-9)
    np.testing.assert_allclose(back.gt, ds.gt, atol=1e-9)  # ground truth on /ground_truth
    assert back.meta["range_counts"]["no_return"] == int((ds.ranges >= ds.lidar.max_range).sum())
    rc, _, err = run_cli(capsys, "export", "scene_1", "--format", "rosbag2", "-o", out)
    assert rc == 2 and "exists already" in err and len(err.strip().splitlines()) == 1


def _write_bag(path, scans, odom=True, extra_scan_topic=False):
    """A small ROS 2 bag: scans (list of range lists) 0.1 s apart, straight-line odometry on /odom
    or on /tf."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    Scan, Odom, TF = T["sensor_msgs/msg/LaserScan"], T["nav_msgs/msg/Odometry"], T["tf2_msgs/msg/TFMessage"]
    P, Pose, PC = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/PoseWithCovariance"]
    Tw, TC = T["geometry_msgs/msg/Twist"], T["geometry_msgs/msg/TwistWithCovariance"]
    Tr, TS = T["geometry_msgs/msg/Transform"], T["geometry_msgs/msg/TransformStamped"]
    with Writer(path, version=8) as w:
        cs = w.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        cs2 = w.add_connection("/scan_rear", "sensor_msgs/msg/LaserScan", typestore=ts) if extra_scan_topic else None
        co = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts) if odom else None
        ct = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        for k, r in enumerate(scans):
            ns = 1_000_000_000 + k * 100_000_000
            st = Time(sec=ns // 10**9, nanosec=ns % 10**9)
            x = 0.1 * k
            q = Q(x=0.0, y=0.0, z=0.0, w=1.0)
            if co is not None:
                o = Odom(header=Header(stamp=st, frame_id="odom"), child_frame_id="base_link",
                         pose=PC(pose=Pose(position=P(x=x, y=0.0, z=0.0), orientation=q), covariance=np.zeros(36)),
                         twist=TC(twist=Tw(linear=V(x=0.0, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=0.0)), covariance=np.zeros(36)))
                w.write(co, ns, ts.serialize_cdr(o, "nav_msgs/msg/Odometry"))
            else:
                m = TF(transforms=[TS(header=Header(stamp=st, frame_id="odom"), child_frame_id="base_link",
                                      transform=Tr(translation=V(x=x, y=0.0, z=0.0), rotation=q))])
                w.write(ct, ns, ts.serialize_cdr(m, "tf2_msgs/msg/TFMessage"))
            msg = Scan(header=Header(stamp=st, frame_id="laser"), angle_min=-1.0, angle_max=1.0, angle_increment=2.0 / (len(r) - 1),
                       time_increment=0.0, scan_time=0.0, range_min=0.2, range_max=10.0, ranges=np.array(r, np.float32),
                       intensities=np.zeros(0, np.float32))
            w.write(cs, ns, ts.serialize_cdr(msg, "sensor_msgs/msg/LaserScan"))
            if cs2 is not None:
                w.write(cs2, ns, ts.serialize_cdr(msg, "sensor_msgs/msg/LaserScan"))


def test_rep117_ranges_are_kept_and_counted(tmp_path, capsys):
    scans = [[1.0, math.inf, -math.inf, math.nan, 12.0, 0.1, 2.0]] * 4
    bag = tmp_path / "rep117"
    _write_bag(bag, scans)
    ds = read_rosbag(bag)
    assert ds.meta["range_counts"] == {"no_return": 8, "too_close": 8, "invalid": 4}  # +inf and 12 > 10; -inf and 0.1 < 0.2
    r = ds.ranges[0]
    assert r[0] == pytest.approx(1.0) and r[1] == r[4] == 10.0  # no return: at the maximum range
    assert r[2] == r[3] == r[5] == 0.0 and ds.lidar.min_range == pytest.approx(0.2)  # below the minimum: skipped
    rc, out, _ = run_cli(capsys, "info", bag)
    assert rc == 0 and "ranges_invalid" in out and "ranges_too_close" in out


def test_odometry_from_tf_when_there_is_no_odometry_topic(tmp_path):
    bag = tmp_path / "tf_only"
    _write_bag(bag, [[1.0] * 5] * 6, odom=False)
    ds = read_rosbag(bag)
    np.testing.assert_allclose(ds.odom[:, 0], 0.1 * np.arange(6), atol=1e-12)
    assert ds.meta["odometry"].startswith("/tf")


def test_two_scan_topics_need_a_choice(tmp_path, capsys):
    bag = tmp_path / "two"
    _write_bag(bag, [[1.0] * 5] * 3, extra_scan_topic=True)
    with pytest.raises(DatasetError, match="--scan-topic"):
        read_rosbag(bag)
    assert read_rosbag(bag, scan_topic="/scan_rear").meta["scan_topic"] == "/scan_rear"
    rc, _, err = run_cli(capsys, "info", bag)
    assert rc == 2 and "/scan_rear" in err and len(err.strip().splitlines()) == 1
    rc, out, _ = run_cli(capsys, "info", bag, "--scan-topic", "/scan")
    assert rc == 0


def test_ground_truth_from_a_tum_file_by_timestamp(tmp_path):
    bag = tmp_path / "b"
    _write_bag(bag, [[1.0] * 5] * 5)
    tum = tmp_path / "gt.tum"
    tum.write_text("".join(f"{1.0 + 0.1 * k + 0.002:.6f} {0.1 * k + 0.01} 0 0 0 0 0 1\n" for k in range(5)))
    ds = read_rosbag(bag, gt=tum)
    np.testing.assert_allclose(ds.gt[:, 0], 0.1 * np.arange(5) + 0.01)
    far = tmp_path / "far.tum"
    far.write_text("".join(f"{5.0 + k:.6f} 0 0 0 0 0 0 1\n" for k in range(5)))
    with pytest.raises(DatasetError, match="no pose within"):
        read_rosbag(bag, gt=far)


@pytest.mark.slow
def test_a_bag_in_a_suite_and_in_slam(aces_pair, tmp_path, capsys):
    bag, _, _ = aces_pair
    p = tmp_path / "s.toml"
    p.write_text(f'name = "s"\nseeds = [0]\n[[experiment]]\nname = "e"\nlogs = ["{bag}"]\nestimators = ["odometry"]\n'
                 'max_frames = 300\nscan_topic = "/scan"\n')
    rc, _, err = run_cli(capsys, "run", p, "-o", tmp_path / "r", "--no-report", "-q")
    assert rc == 0 and "1 ok" in err, err
    rc, out, err = run_cli(capsys, "slam", bag, "-e", "odometry", "--max-frames", "300", "-o", tmp_path / "o", "--json")
    assert rc == 0, err
    rec = __import__("json").loads(out)
    assert rec["frames"] == 300 and rec["rel_trans_mean"] > 0


def test_evaluate_scores_a_slam_systems_tf_in_a_bag_against_our_ground_truth(tmp_path, capsys):
    """The round trip of the README: our scene as a ROS 2 bag is the reference (its /ground_truth);
    another system's output bag holds /tf map -> odom (its correction) and odom -> base_link."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from bench.data.simulate import dataset_for

    ds = dataset_for("scene_1", seed=0, sensor="lidar-2d")
    ref = tmp_path / "ours"
    write_rosbag2(ds, ref)
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    V, Q, Tr, TS = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Transform"], \
        T["geometry_msgs/msg/TransformStamped"]
    Time, Header, TF = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"], T["tf2_msgs/msg/TFMessage"]

    def tfm(ns, parent, child, p):
        st = Time(sec=ns // 10**9, nanosec=ns % 10**9)
        tr = Tr(translation=V(x=float(p[0]), y=float(p[1]), z=0.0), rotation=Q(x=0.0, y=0.0, z=math.sin(p[2] / 2), w=math.cos(p[2] / 2)))
        return ts.serialize_cdr(TF(transforms=[TS(header=Header(stamp=st, frame_id=parent), child_frame_id=child, transform=tr)]),
                                "tf2_msgs/msg/TFMessage")

    est = tmp_path / "theirs"
    with Writer(est, version=8) as w:
        c = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        for k in range(len(ds)):
            ns = int(round(ds.t[k] * 1e9))
            g, o = ds.gt[k], ds.odom[k]  # correction = gt * odom^-1, so map -> base is the ground truth itself
            dth = g[2] - o[2]
            cx = g[0] - (math.cos(dth) * o[0] - math.sin(dth) * o[1])
            cy = g[1] - (math.sin(dth) * o[0] + math.cos(dth) * o[1])
            w.write(c, ns, tfm(ns, "map", "odom", (cx, cy, dth)))
            w.write(c, ns + 1, tfm(ns, "odom", "base_link", o))
    rc, out, err = run_cli(capsys, "evaluate", ref, est, "--align", "none", "--json")
    assert rc == 0, err
    res = __import__("json").loads(out)
    assert res["poses"] == len(ds) and res["ate"]["rmse"] < 1e-6
    rc, out, err = run_cli(capsys, "evaluate", ref, ref, "--json")  # a bag with no map frame: its /ground_truth
    assert rc == 0 and __import__("json").loads(out)["ate"]["rmse"] < 1e-9


def test_a_fixed_seed_run_on_the_bag_equals_the_log_run_where_their_numbers_agree(aces_pair):
    """The bag and the CARMEN log differ in two documented ways: the beam angles (the bag's
    angle_min / angle_increment are float32: 1.7e-7 rad) and the map grid, which follows from the
    odometry's extent (the odometry itself agrees: both readers take it at the scan's stamp). With
    those numbers the same, a fixed-seed fastslam run
    scores the same relation error to 1e-9: the ranges (float32), stamps, relation matches and every
    other step of the pipeline agree."""
    import dataclasses

    from bench.score.metrics import relation_error

    bag, b, c = aces_pair
    n = 600
    c, b = c.truncated(n), b.truncated(n)
    same = dataclasses.replace(b, odom=c.odom, lidar=c.lidar, map_spec=c.map_spec)

    def err(ds):
        est = ESTIMATORS.create("fastslam")
        est.reset(ds.setup(), np.random.default_rng(np.random.SeedSequence([0, 0xE57])))
        for f in ds.frames():
            est.step(f)
        return relation_error(est.trajectory(), ds.relations)["rel_trans_mean"]

    e_log, e_bag = err(c), err(same)
    assert abs(e_log - e_bag) <= 1e-9, (e_log, e_bag)


def test_relations_from_anywhere_for_a_bag_and_a_log(aces_pair, tmp_path, capsys):
    """--relations (and the suite key) names a relations file that does not sit beside the data."""
    import json
    import shutil

    bag, b, _ = aces_pair
    moved = tmp_path / "elsewhere" / "truth.txt"
    moved.parent.mkdir()
    shutil.copy(bag.with_suffix(".relations"), moved)
    lone = tmp_path / "lone.bag"
    lone.symlink_to(bag)  # no lone.relations beside it
    rc, out, err = run_cli(capsys, "info", lone, "--json")
    assert rc == 0 and json.loads(out).get("relations", 0) in (0, None)
    rc, out, err = run_cli(capsys, "info", lone, "--relations", moved, "--json")
    assert rc == 0, err
    assert json.loads(out)["relations"] == len(b.relations)
    rc, out, err = run_cli(capsys, "slam", lone, "-e", "odometry", "--relations", moved, "--max-frames", "400",
                           "-o", tmp_path / "s", "--json")
    assert rc == 0, err
    assert json.loads(out)["rel_trans_mean"] > 0
    rc, out, err = run_cli(capsys, "info", lone, "--relations", tmp_path / "missing.relations")
    assert rc == 2 and "relations file not found" in err and len(err.strip().splitlines()) == 1
