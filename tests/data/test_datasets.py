import gzip

import numpy as np
import pytest

from bench.data.carmen import read_carmen, read_relations, relations_to_frames, write_carmen
from bench.data.dataset import Dataset
from bench.errors import DatasetError
from bench.data.formats import read_map, read_tum, write_map, write_tum
from bench.data.simulate import simulate


@pytest.mark.slow
def test_carmen_reader_counts_on_the_real_logs(shared_data):
    intel = read_carmen(shared_data / "real" / "intel.raw.log.gz")
    aces = read_carmen(shared_data / "real" / "aces.raw.log.gz")
    assert len(intel) == 13631 and intel.lidar.beams == 180
    assert len(aces) == 7374 and aces.lidar.beams == 180
    assert intel.lidar.max_range == pytest.approx(81.83)
    assert aces.lidar.max_range == pytest.approx(50.0)
    assert intel.lidar.angles[1] - intel.lidar.angles[0] == pytest.approx(0.017551, abs=1e-6)
    # relations found beside the logs and mapped onto scan indices
    assert len(intel.relations) == 2984 and len(aces.relations) == 1279
    i, j = intel.relations[0, :2].astype(int)
    assert intel.t[i] == pytest.approx(976052905.167303) and intel.t[j] == pytest.approx(976052911.885496)
    # file order is kept although timestamps go backwards in places
    assert (np.diff(intel.t) < 0).sum() > 100


def test_relations_reader(shared_data):
    rel = read_relations(shared_data / "real" / "aces.relations")
    assert rel.shape == (1279, 5)


def test_relations_printed_with_fewer_decimals_match_the_nearest_scan(shared_data, tmp_path):
    """A relations file whose stamps are rounded to 5 decimals maps onto the same scans as the
    original (all within 1e-4 s); a stamp with no scan that near is a one-line error."""
    src = shared_data / "real" / "aces.relations"
    lines = [ln.split() for ln in src.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    rounded = tmp_path / "aces.relations"
    rounded.write_text("".join(f"{float(a[0]):.5f} {float(a[1]):.5f} {' '.join(a[2:])}\n" for a in lines))
    exact = read_carmen(shared_data / "real" / "aces.raw.log.gz")
    five = read_carmen(shared_data / "real" / "aces.raw.log.gz", relations=rounded)
    assert np.array_equal(exact.relations, five.relations)
    far = tmp_path / "far.relations"
    far.write_text(f"{float(lines[0][0]) + 0.01:.6f} {' '.join(lines[0][1:])}\n")
    with pytest.raises(DatasetError, match=r"far.relations.*relation 1.*matches no scan of the log within 0.0001 s"):
        read_carmen(shared_data / "real" / "aces.raw.log.gz", relations=far)


def test_a_relation_stamp_equally_near_two_scans_is_refused():
    t = np.array([10.0, 10.00004, 10.5])
    rel = np.array([[10.00002, 10.5, 0.1, 0.0, 0.0]])
    with pytest.raises(DatasetError, match="equally near two scans"):
        relations_to_frames(rel, t, "r.relations")
    # file order decides for a stamp the log repeats (the Intel log repeats some)
    t2 = np.array([3.0, 1.0, 3.0, 2.0])
    out = relations_to_frames(np.array([[3.0, 2.0, 0, 0, 0], [1.00001, 3.0, 0, 0, 0]]), t2)
    assert out[:, :2].tolist() == [[0, 3], [1, 0]]


def test_npz_round_trip_keeps_every_number(tmp_path):
    ds = simulate("scene_3", seed=3, sensor="lidar-2d", noise="student-t:1")
    path = ds.save(tmp_path / "d.npz")
    back = Dataset.load(path)
    for name in ("t", "odom", "gt", "ranges", "sight_ptr", "sightings", "landmarks", "occ"):
        assert np.array_equal(getattr(ds, name), getattr(back, name)), name
    assert np.array_equal(ds.lidar.angles, back.lidar.angles)
    assert back.lidar.max_range == ds.lidar.max_range
    assert back.landmark_sensor == ds.landmark_sensor
    assert back.map_spec == ds.map_spec and back.meta == ds.meta


def test_carmen_export_round_trip(tmp_path):
    ds = simulate("scene_1", seed=1, sensor="sick-lms200").truncated(40)
    p = write_carmen(ds, tmp_path / "s1.log.gz")
    back = read_carmen(p, relations=None)
    assert len(back) == len(ds)
    assert np.array_equal(back.ranges, ds.ranges)
    assert np.array_equal(back.odom, ds.odom)
    assert np.array_equal(back.t, ds.t)
    assert np.allclose(back.lidar.angles, ds.lidar.angles, atol=1e-12)


def test_tum_and_map_round_trip(tmp_path):
    ds = simulate("scene_1", seed=0)
    write_tum(tmp_path / "gt.tum", ds.t, ds.gt)
    t, poses = read_tum(tmp_path / "gt.tum")
    assert np.allclose(t, ds.t) and np.allclose(poses[:, :2], ds.gt[:, :2], atol=1e-9)
    assert np.allclose(np.angle(np.exp(1j * (poses[:, 2] - ds.gt[:, 2]))), 0, atol=1e-8)
    prob = ds.occ.astype(float)
    prob[:5, :5] = np.nan
    write_map(tmp_path / "m", prob, ds.map_spec)
    back, spec = read_map(tmp_path / "m.yaml")
    assert spec == ds.map_spec
    assert np.isnan(back[:5, :5]).all()
    k = np.isfinite(prob)
    assert np.array_equal(back[k] > 0.5, prob[k] > 0.5)


def test_evo_reads_our_tum_files(tmp_path):
    from evo.tools import file_interface

    ds = simulate("scene_1", seed=0)
    write_tum(tmp_path / "gt.tum", ds.t, ds.gt)
    traj = file_interface.read_tum_trajectory_file(str(tmp_path / "gt.tum"))
    assert traj.num_poses == len(ds)
    assert np.allclose(traj.positions_xyz[:, :2], ds.gt[:, :2])


def test_truncated_dataset_file_is_a_clear_error(tmp_path):
    ds = simulate("scene_1", seed=0)
    p = ds.save(tmp_path / "d.npz")
    data = p.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="cut.npz.*(damaged|truncated)"):
        Dataset.load(tmp_path / "cut.npz")
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    with pytest.raises(DatasetError, match="foreign.npz: format"):
        Dataset.load(tmp_path / "foreign.npz")


def test_nan_ranges_and_empty_scans_are_rejected():
    ds = simulate("scene_1", seed=0).truncated(5)
    r = ds.ranges.copy()
    r[2, 3] = np.nan
    with pytest.raises(DatasetError, match=r"ranges\[2\]\[3\]"):
        Dataset(name="x", t=ds.t, odom=ds.odom, gt=ds.gt, map_spec=ds.map_spec, ranges=r, lidar=ds.lidar)
    with pytest.raises(DatasetError, match="empty scans"):
        Dataset(name="x", t=ds.t, odom=ds.odom, gt=ds.gt, map_spec=ds.map_spec, ranges=np.zeros((5, 0)), lidar=ds.lidar)


def test_carmen_bad_lines(tmp_path):
    p = tmp_path / "bad.log"
    p.write_text("ODOM 0 0 0 0 0 0 1.0 h 1.0\nFLASER 3 1.0 2.0 0 0 0 0 0 0 2.0 h 2.0\n")
    with pytest.raises(DatasetError, match=r"bad.log:2: FLASER: expected 14 fields for 3 readings, got 13"):
        read_carmen(p)
    p.write_text("FLASER 2 1.0 nan 0 0 0 0 0 0 2.0 h 2.0\n")
    with pytest.raises(DatasetError, match=r"bad.log:1: FLASER ranges"):
        read_carmen(p)
    p.write_text("ODOM 0 0 0 0 0 0 1.0 h 1.0\n")
    with pytest.raises(DatasetError, match="no laser lines"):
        read_carmen(p)
    g = tmp_path / "trunc.log.gz"
    g.write_bytes(gzip.compress(b"FLASER 2 1.0 2.0 0 0 0 0 0 0 2.0 h 2.0\n" * 100)[:-20])
    with pytest.raises(DatasetError, match="trunc.log.gz"):
        read_carmen(g)


def test_a_new_format_is_one_registered_reader(tmp_path, capsys):
    """A plugin that registers a reader serves info, slam and suites; nothing else changes."""
    import json

    from bench.data.readers import READERS
    from bench.data.simulate import dataset_for
    from conftest import ROOT, run_cli

    plugin = ROOT / "tests" / "plugins" / "npzlog_reader.py"
    log = tmp_path / "robot.npzlog"
    dataset_for("scene_1", seed=0, sensor="sparse").truncated(20).save(tmp_path / "robot.npz").rename(log)
    if not any(r.name == "npzlog" for r in READERS):  # before the plugin: a one-line error naming the formats
        rc, out, err = run_cli(capsys, "info", log)
        assert rc == 2 and "cannot tell the format" in err and "CARMEN log" in err and len(err.strip().splitlines()) == 1
    rc, out, err = run_cli(capsys, "info", log, "--plugin", plugin, "--json")
    assert rc == 0, err
    assert json.loads(out)["frames"] == 20
    suite = tmp_path / "s.toml"
    suite.write_text(f'name = "s"\nseeds = [0]\n[[experiment]]\nname = "e"\nlogs = ["{log}"]\nrobot = "r2"\n'
                     'estimators = ["odometry"]\n')
    rc, out, err = run_cli(capsys, "run", suite, "-o", tmp_path / "res", "--no-report", "-q", "--plugin", plugin)
    assert rc == 0, err
    from bench.run import load_results

    df = load_results(tmp_path / "res")
    assert list(df["status"]) == ["ok"] and list(df["dataset_kind"]) == ["log"] and list(df["frames"]) == [20]
    # an option the reader does not take is refused in one line
    rc, out, err = run_cli(capsys, "info", log, "--scan-topic", "/scan")
    assert rc == 2 and "--scan-topic do not apply to a test log (.npzlog)" in err


def test_carmen_headings_are_wrapped_as_the_types_promise(tmp_path):
    """(-pi, pi], as algorithms.types.wrap_angle: a heading of exactly -pi reads as +pi."""
    import math

    from bench.data.carmen import read_carmen

    log = tmp_path / "w.log"
    pi = repr(-math.pi)
    log.write_text("".join(f"FLASER 2 1.0 1.0 {k * 0.1} 0 {pi} {k * 0.1} 0 {pi} {k}.0 h {k}.0\n" for k in range(3)))
    ds = read_carmen(log, relations=None)
    assert len(ds) == 3 and (ds.odom[:, 2] == math.pi).all()


def test_carmen_odometry_is_taken_at_each_scans_timestamp(tmp_path):
    """A laser line gets the ODOM lines' pose interpolated at its own timestamp (heading on the
    shorter arc), also when the ODOM line written just before it is stamped after it; where no two
    ODOM lines bracket it, and with odom_at="line", it keeps its own (stale) pose."""
    import math

    from bench.data.carmen import read_carmen

    def flaser(t, x, th):
        return f"FLASER 2 1.0 1.0 {x} 0 {th} {x} 0 {th} {t} h {t}\n"

    log = tmp_path / "stale.log"
    log.write_text("ODOM 0 0 3.0 0 0 0 1.0 h 1.0\n" + flaser(0.5, 0.0, 3.0)  # before any bracket: its own pose
                   + "ODOM 1 0 -3.0 0 0 0 2.0 h 2.0\n" + flaser(1.25, 0.0, 3.0)  # a quarter of the way
                   + "ODOM 2 0 -3.0 0 0 0 3.0 h 3.0\n" + flaser(2.5, 1.0, -3.0)  # the ODOM before it is later
                   + "ODOM 3 0 -3.0 0 0 0 2.75 h 2.75\n")
    ds = read_carmen(log, relations=None)
    np.testing.assert_allclose(ds.odom[:, 0], [0.0, 0.25, 1.5], atol=1e-12)
    turn = math.remainder(-3.0 - 3.0, 2 * math.pi)  # +0.283 rad through pi, not -6 rad
    assert ds.odom[1, 2] == pytest.approx(math.remainder(3.0 + 0.25 * turn, 2 * math.pi))
    assert ds.odom[0, 2] == pytest.approx(3.0) and ds.odom[2, 2] == pytest.approx(-3.0)
    line = read_carmen(log, relations=None, odom_at="line")
    np.testing.assert_allclose(line.odom[:, 0], [0.0, 0.0, 1.0])
    with pytest.raises(DatasetError, match="odom_at 'nearest': choose interpolate or line"):
        read_carmen(log, odom_at="nearest")


def test_the_aces_relations_are_a_grid_search_around_the_odometry(shared_data):
    """What the README says the ACES relations can resolve: each is the log's odometry increment
    (the laser lines' own poses) plus a correction whose length is a 5 cm lattice length in 86 % of
    the 1279 relations (37 % are the odometry itself) and whose heading is a multiple of 0.25 deg
    (plus 0.04 deg) in 87 %."""
    from bench.score.metrics import _between

    ds = read_carmen(shared_data / "real" / "aces.raw.log.gz", odom_at="line")
    R = ds.relations
    d = _between(ds.odom[R[:, 0].astype(int)], ds.odom[R[:, 1].astype(int)])
    n = np.hypot(*(R[:, 2:4] - d[:, :2]).T)
    lengths = 0.05 * np.sqrt(np.array(sorted({a * a + b * b for a in range(40) for b in range(40)})))
    on_lattice = np.abs(n[:, None] - lengths[None, :]).min(axis=1) < 1e-4
    turn = np.degrees(np.angle(np.exp(1j * (R[:, 4] - d[:, 2])))) - 0.04
    on_steps = np.abs(turn / 0.25 - np.round(turn / 0.25)) < 0.02
    assert len(R) == 1279 and (n < 1e-4).sum() == 467
    assert on_lattice.mean() > 0.85 and on_steps.mean() > 0.85
