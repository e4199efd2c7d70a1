"""Reading a ROS bag: ``fastslam-bench info aces.bag`` streams the bag once (7374 scans)."""
import pytest


def test_read_aces_bag(benchmark, shared_data):
    from bench.data.rosbag import read_rosbag

    bag = shared_data / "real" / "aces.bag"
    if not bag.exists():
        pytest.skip("aces.bag not present")
    benchmark.group = "ROS bag reading"
    ds = benchmark.pedantic(read_rosbag, args=(bag,), rounds=5, iterations=1, warmup_rounds=1)
    assert len(ds) == 7374
