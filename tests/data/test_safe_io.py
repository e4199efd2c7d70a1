"""The input classes a mutation fuzzer found (issue 26), each refused in one line naming the file."""
import gzip
import shutil

import numpy as np
import pytest

from bench.data.safe_io import MAX_MAP_CELLS, map_spec_around
from bench.data.sources import open_dataset
from bench.errors import DatasetError

FLASER = "FLASER 3 1.0 2.0 3.0 {x} {y} 0.0 {x} {y} 0.0 {t} host {t}\n"
ODOM = "ODOM {x} {y} 0.0 0 0 0 {t} host {t}\n"


def _log(tmp_path, lines, name="a.log"):
    p = tmp_path / name
    p.write_text("".join(lines))
    return p


def _ok_lines(n=4):
    out = []
    for k in range(n):
        out += [ODOM.format(x=0.1 * k, y=0.0, t=10.0 + k), FLASER.format(x=0.1 * k, y=0.0, t=10.0 + k)]
    return out


def _one_line(e, path):
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg
    return msg


def test_relations_with_a_byte_that_is_not_utf8(tmp_path):
    log = _log(tmp_path, _ok_lines())
    rel = tmp_path / "a.relations"
    rel.write_bytes(b"10.0 11.0 0.1 0 0 0 0 0\n11.0 12.0 0.1 0 0 0 0 \xff0\n")
    with pytest.raises(DatasetError) as e:
        open_dataset(log, relations=str(rel))
    assert "a.relations:2" in _one_line(e, rel) and "0xff" in str(e.value) and "UTF-8" in str(e.value)


def test_gz_log_damaged_inside_the_stream(tmp_path):
    data = bytearray(gzip.compress("".join(_ok_lines(200)).encode(), mtime=0))
    for k in range(40, len(data) - 8, 97):
        data[k] ^= 0x55
    p = tmp_path / "a.log.gz"
    p.write_bytes(bytes(data))
    with pytest.raises(DatasetError) as e:
        open_dataset(p, relations=None)
    assert "damaged or truncated" in _one_line(e, p)


def test_flaser_with_nothing_after_the_tag(tmp_path):
    p = _log(tmp_path, _ok_lines() + ["FLASER\n"])
    with pytest.raises(DatasetError, match="no fields after the tag") as e:
        open_dataset(p, relations=None)
    _one_line(e, p)


@pytest.mark.parametrize("value", ["1e308", "99999999999", "-1e308"])
def test_huge_pose_values_are_refused_before_any_arithmetic(tmp_path, value, recwarn):
    lines = _ok_lines()
    lines[2] = ODOM.format(x=value, y=0.0, t=11.0)
    p = _log(tmp_path, lines)
    with pytest.raises(DatasetError, match="beyond the bound") as e:
        open_dataset(p, relations=None)
    _one_line(e, p)
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_finite_but_far_odometry_asks_for_too_big_a_map(tmp_path):
    lines = _ok_lines()
    lines[-1] = FLASER.format(x=9e5, y=9e5, t=14.0)
    lines[-2] = ODOM.format(x=9e5, y=9e5, t=14.0)
    p = _log(tmp_path, lines)
    with pytest.raises(DatasetError, match="map extent") as e:
        open_dataset(p, relations=None)
    _one_line(e, p)


def test_map_bound_is_checked_before_the_map_exists():
    with pytest.raises(DatasetError, match=f"{MAX_MAP_CELLS:,}"):
        map_spec_around("x", np.array([[0.0, 0.0], [600.0, 600.0]]), 0.0, 0.05)
    spec = map_spec_around("x", np.array([[0.0, 0.0], [400.0, 400.0]]), 20.0, 0.05)
    assert spec.shape == (8800, 8800) and spec.shape[0] * spec.shape[1] <= MAX_MAP_CELLS


def test_damaged_ros1_bag_is_one_short_line(tmp_path, shared_data):
    src = shared_data / "real" / "aces.bag"
    p = tmp_path / "aces.bag"
    data = bytearray(src.read_bytes()[:400_000])
    for k in range(5000, len(data), 1999):
        data[k] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(DatasetError) as e:
        open_dataset(p)
    msg = _one_line(e, p)
    assert len(msg) - len(str(p)) < 200


def test_truncated_ros1_bag_is_one_short_line(tmp_path, shared_data):
    p = tmp_path / "aces.bag"
    with open(shared_data / "real" / "aces.bag", "rb") as fh:
        p.write_bytes(fh.read(20_000))
    with pytest.raises(DatasetError) as e:
        open_dataset(p)
    msg = _one_line(e, p)
    assert len(msg) - len(str(p)) < 200


def test_text_files_are_utf8_everywhere(tmp_path):
    from bench.data.formats import read_tum

    p = tmp_path / "t.tum"
    p.write_bytes(b"0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1 \xe9\n")
    with pytest.raises(DatasetError, match=r"t.tum:2: not a text file \(byte 0xe9 at column 17"):
        read_tum(p)
    log = _log(tmp_path, _ok_lines())
    log.write_bytes(log.read_bytes() + "# caf\u00e9 comment in UTF-8\n".encode())
    assert len(open_dataset(log, relations=None)) == 4  # UTF-8 text is text


def test_copy_of_a_real_log_still_reads(tmp_path, shared_data):
    p = tmp_path / "aces.raw.log.gz"
    shutil.copy(shared_data / "real" / "aces.raw.log.gz", p)
    ds = open_dataset(p, relations=None, max_frames=5)
    assert len(ds) == 5 and np.isfinite(ds.odom).all()


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_with_a_huge_odometry_value(tmp_path, storage, recwarn):
    from bench.data.rosbag import write_rosbag2
    from bench.data.simulate import simulate

    ds = simulate("scene_1", seed=0, sensor="sparse").truncated(5)
    ds.odom[2, 0] = 1e308  # after validation: what a damaged or hand-made bag holds
    bag = write_rosbag2(ds, tmp_path / "bag", storage=storage)
    with pytest.raises(DatasetError, match="beyond the bound") as e:
        open_dataset(bag)
    _one_line(e, bag)
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]
