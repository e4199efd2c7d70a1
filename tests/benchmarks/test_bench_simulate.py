"""Simulation speed: 100 steps of scene_2 with 360 beams (run with --benchmark-only)."""
import pytest

from bench.data.scene import load_scene
from bench.data.simulate import simulate


@pytest.fixture(scope="module")
def scene_2_short():
    s = load_scene("scene_2")
    s.controls = s.controls[:100]
    simulate(s, seed=0, sensor="lidar-2d")  # compile the kernels outside the timing
    return s


def test_simulate_scene_2_100_steps_360_beams(benchmark, scene_2_short):
    ds = benchmark(simulate, scene_2_short, 0, "lidar-2d")
    assert len(ds) == 101 and ds.lidar.beams == 360
