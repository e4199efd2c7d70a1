"""Scans that change geometry from scan to scan (the Freiburg clinic log: 180 or 181 beams from
four start angles) keep their own beam angles through every reader, the Dataset, the estimators
and the map; no-return readings are read as such by every reader."""
import math
import shutil

import numpy as np
import pytest

from bench.data.carmen import no_return_code, read_carmen, write_carmen
from bench.data.dataset import Dataset
from bench.data.simulate import simulate

from conftest import run_estimator


@pytest.fixture(scope="module")
def changing():
    return simulate("scene_1", seed=0, sensor="sick-changing")


def _expected_angles(k):
    n, first = [(180, -89.75), (181, -90.0), (180, -89.5), (180, -89.25)][k % 4]
    return np.radians(first + np.arange(n))


def test_a_changing_scanner_gives_each_frame_its_own_angles(changing):
    ds = changing
    assert ds.varying_geometry and ds.beam_counts() == {180: 209, 181: 70}
    for k in range(8):
        f = ds.frame(k)
        np.testing.assert_allclose(f.angles, _expected_angles(k), atol=1e-12)
        assert len(f.ranges) == len(f.angles)
    assert ds.frame(0).angles is ds.frame(4).angles  # one array per geometry: estimators cache by identity
    s = ds.summary()
    assert s["beams"] == "180 (209 scans), 181 (70 scans)" and "181 beams from -90.00 deg" in s["scan_geometries"]


def test_a_fixed_scanner_gives_no_per_frame_angles():
    ds = simulate("scene_1", seed=0, sensor="sick-181").truncated(5)
    assert not ds.varying_geometry and ds.frame(3).angles is None and ds.summary()["beams"] == 181


@pytest.mark.parametrize("how", ["npz", "carmen", "rosbag2-sqlite3", "rosbag2-mcap", "rosbag1"])
def test_every_format_keeps_each_scans_geometry(changing, tmp_path, how):
    ds = changing.truncated(40)
    if how == "npz":
        back = Dataset.load(ds.save(tmp_path / "d.npz"))
    elif how == "carmen":
        back = read_carmen(write_carmen(ds, tmp_path / "d.log"))
    elif how.startswith("rosbag2"):
        from bench.data.rosbag import read_rosbag, write_rosbag2

        back = read_rosbag(write_rosbag2(ds, tmp_path / "bag", storage=how.split("-")[1]))
    else:
        from bench.data.rosbag import read_rosbag

        back = read_rosbag(_write_rosbag1(ds, tmp_path / "d.bag"))
    assert back.varying_geometry
    for k in range(len(ds)):
        np.testing.assert_allclose(back.frame(k).angles, ds.frame(k).angles, atol=1e-6)
        np.testing.assert_allclose(back.frame(k).ranges, ds.frame(k).ranges, atol=1e-5)


def _write_rosbag1(ds, path):
    """A ROS 1 bag of ``ds`` as the public logs are: /scan (each message its own angle_min and
    beam count) and /odom."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Quat, Point, Pose = T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Pose"]
    Vec3, Twist = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Twist"]
    PoseCov, TwistCov = T["geometry_msgs/msg/PoseWithCovariance"], T["geometry_msgs/msg/TwistWithCovariance"]
    Odom, Scan = T["nav_msgs/msg/Odometry"], T["sensor_msgs/msg/LaserScan"]
    with Writer(path) as w:
        cs = w.add_connection("/scan", Scan.__msgtype__, typestore=ts)
        co = w.add_connection("/odom", Odom.__msgtype__, typestore=ts)
        for k in range(len(ds)):
            ns = int(round((100.0 + ds.t[k]) * 1e9))
            st = Time(sec=ns // 10**9, nanosec=ns % 10**9)
            x, y, th = ds.odom[k]
            pose = Pose(position=Point(x=float(x), y=float(y), z=0.0), orientation=Quat(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2)))
            tw = Twist(linear=Vec3(x=0.0, y=0.0, z=0.0), angular=Vec3(x=0.0, y=0.0, z=0.0))
            o = Odom(header=Header(seq=k, stamp=st, frame_id="odom"), child_frame_id="base_link",
                     pose=PoseCov(pose=pose, covariance=np.zeros(36)), twist=TwistCov(twist=tw, covariance=np.zeros(36)))
            w.write(co, ns, ts.serialize_ros1(o, Odom.__msgtype__))
            a = ds.scan_angles(k)
            r = np.asarray(ds.scan_ranges(k), np.float32)
            s = Scan(header=Header(seq=k, stamp=st, frame_id="laser"), angle_min=float(a[0]), angle_max=float(a[-1]),
                     angle_increment=float(a[1] - a[0]), time_increment=0.0, scan_time=0.0, range_min=0.0,
                     range_max=float(ds.lidar.max_range), ranges=r, intensities=np.zeros(0, np.float32))
            w.write(cs, ns, ts.serialize_ros1(s, Scan.__msgtype__))
    return path


def test_a_robotlaser1_log_with_changing_geometry_is_read_not_refused(tmp_path):
    lines = []
    for k, (n, first) in enumerate([(180, -89.75), (181, -90.0), (180, -89.5), (180, -89.25)] * 2):
        rr = " ".join(["2.5"] * n)
        ts = f"{k * 0.1:.3f}"
        lines.append(f"ODOM 0 0 0 0 0 0 {ts} h {ts}")
        lines.append(f"ROBOTLASER1 0 {math.radians(first)!r} {math.radians(n - 1)!r} {math.radians(1)!r} 81.9 0.01 0 {n} {rr} 0 "
                     f"0 0 0 0 0 0 0 0 0 0 0 {ts} h {ts}")
    p = tmp_path / "clinic.log"
    p.write_text("\n".join(lines) + "\n")
    ds = read_carmen(p)
    assert ds.beam_counts() == {180: 6, 181: 2}
    np.testing.assert_allclose(ds.frame(2).angles, _expected_angles(2), atol=1e-9)


def test_per_scan_geometry_keeps_the_accuracy_of_a_fixed_scanner():
    """Over seeds, fastslam on the alternating scanner is as accurate as on a fixed 181-beam one.

    Nine seeds: with five particles on 150 frames one seed's ATE varies by 2-3x. Measured with the
    blind-direction fusion (the default): fixed 0.041 m, alternating 0.050 m (seeds 0-2 alone:
    0.038 and 0.073 m, seeds 3-8: 0.043 and 0.038 m); without it 0.053 and 0.053 m on seeds 0-2."""
    def ate(sensor):
        out = []
        for s in range(9):
            ds = simulate("scene_1", seed=s, sensor=sensor).truncated(150)
            _, traj = run_estimator("fastslam", ds, seed=s, particles=5)
            out.append(float(np.sqrt(np.mean(np.sum((traj[:, :2] - ds.gt[:, :2]) ** 2, axis=1)))))
        return np.array(out)

    fixed, own = ate("sick-181"), ate("sick-changing")
    assert own.mean() < 1.5 * fixed.mean() + 0.01 and fixed.mean() < 1.5 * own.mean() + 0.01, (own, fixed)


def test_each_scan_is_mapped_with_its_own_angles_not_a_common_grid():
    """From the true poses and exact ranges, the map of the alternating scanner's scans is the
    scene's (IoU 0.99); giving every scan the widest geometry's angles, as a common beam grid
    would (a beam moved by up to 0.75 deg), loses it (0.56)."""
    from algorithms.rasterise import rasterise
    from bench.score import metrics as M

    ds = simulate("scene_1", seed=0, sensor="sick-changing", noise="none")
    widest = ds.lidar.angles

    def iou(angles_of):
        scans = lambda k: (ds.scan_ranges(k), angles_of(k))  # noqa: E731
        return M.map_iou(rasterise(ds.gt, ds.ranges, ds.lidar, ds.map_spec, scans=scans), ds.occ)

    own = iou(ds.scan_angles)
    common = iou(lambda k: widest[:len(ds.scan_ranges(k))])
    assert own > 0.95 and common < own - 0.2, (own, common)


def test_a_frame_whose_ranges_do_not_match_its_angles_is_refused(changing):
    from algorithms import ESTIMATORS

    est = ESTIMATORS.create("fastslam", particles=2)
    est.reset(changing.setup(), np.random.default_rng(0))
    f = changing.frame(0)
    f.ranges = f.ranges[:-3]
    with pytest.raises(ValueError, match="177 ranges for 180 beam angles"):
        est.step(f)


# ----------------------------------------------------------------------------- no return
def test_the_no_return_code_is_a_value_that_recurs_at_the_top():
    rng = np.random.default_rng(0)
    real = np.round(rng.uniform(0.2, 40.0, 100_000), 2)
    assert no_return_code(np.concatenate([real, np.full(2000, 81.91)])) == 81.91
    assert no_return_code(real) is None  # the top reading of scattered ranges is not a code
    near = np.concatenate([real, np.full(300, 39.99)])  # a value that recurs, but no more than its neighbours would
    assert no_return_code(np.concatenate([near, np.full(20, 40.0)])) is None


def test_real_logs_show_their_no_return_codes(shared_data, capsys):
    from conftest import run_cli

    import json

    for log, code, count in (("intel", 81.83, 68313), ("aces", 50.0, 11139)):
        rc, out, _ = run_cli(capsys, "info", shared_data / "real" / f"{log}.raw.log.gz", "--json")
        s = json.loads(out)
        assert rc == 0 and s["no_return_code"] == code and s["no_return_readings"] == count and s["max_range_m"] == code


def test_a_carmen_log_without_a_code_reads_every_reading_as_a_return(tmp_path):
    p = tmp_path / "a.log"
    p.write_text("".join(f"FLASER 3 1.0 {2 + k * 0.01:.2f} 3.0 0 0 0 0 0 0 {k}.0 h {k}.0\n" for k in range(5)))
    ds = read_carmen(p)
    assert ds.meta["no_return_code"] is None and ds.no_return_count() == 0


def test_a_bag_reading_at_range_max_is_no_return(tmp_path):
    from bench.data.rosbag import read_rosbag, write_rosbag2

    ds = simulate("scene_1", seed=0, sensor="lidar-2d").truncated(10)
    back = read_rosbag(write_rosbag2(ds, tmp_path / "b"))
    n = int((ds.ranges >= ds.lidar.max_range).sum())
    assert n > 0 and back.meta["range_counts"]["no_return"] == n and back.no_return_count() == n
