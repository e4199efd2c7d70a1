"""Per-update cost of the FastSLAM estimators (run: pytest tests/benchmarks --benchmark-only).

Each benchmark warms the filter up on the first 40 frames, then times one update per round on the
frames that follow (the filter's state moves on, as in a real run)."""
import itertools

import numpy as np
import pytest

from algorithms import ESTIMATORS
from bench.data.simulate import dataset_for

CASES = list(itertools.product(["scene_1", "scene_2"], ["reference", "lidar-2d"], [10, 30, 100]))


def _stepper(name, scene, sensor, n, **params):
    ds = dataset_for(scene, seed=0, sensor=sensor)
    est = ESTIMATORS.create(name, particles=n, **params)
    est.reset(ds.setup(), np.random.default_rng(0))
    frames = list(ds.frames())
    for f in frames[:40]:
        est.step(f)
    it = itertools.cycle(frames[40:])
    return lambda: est.step(next(it))


@pytest.mark.parametrize("name", ["fastslam", "fastslam-pso", "fastslam-de"])
@pytest.mark.parametrize("scene,sensor,n", CASES, ids=[f"{s}-{p}-N{n}" for s, p, n in CASES])
def test_update_cost(benchmark, name, scene, sensor, n):
    step = _stepper(name, scene, sensor, n)
    benchmark.group = f"{scene} {sensor} N={n}"
    benchmark.pedantic(step, rounds=40, iterations=1, warmup_rounds=2)


@pytest.mark.parametrize("name", ["fastslam-landmarks", "fastslam-landmarks-pso", "fastslam-landmarks-de"])
def test_landmark_update_cost(benchmark, name):
    step = _stepper(name, "scene_2", "reference", 100)
    benchmark.group = "landmarks scene_2 N=100"
    benchmark.pedantic(step, rounds=60, iterations=1, warmup_rounds=2)


def _processed_scan_stepper(shared_data, log, name, warm, rng, per_scan_angles=False):
    """A callable that steps the CARMEN log ``log`` until the filter has made one update (gated
    frames cost microseconds), after ``warm`` frames of warm-up: 30 particles, the defaults for
    recorded data. ``per_scan_angles``: every frame carries its beam angles (as a log whose
    scanner changes geometry does), one array for the log's one geometry."""
    from bench.data.carmen import read_carmen

    ds = read_carmen(shared_data / "real" / f"{log}.raw.log.gz")
    est = ESTIMATORS.create(name, particles=30)
    est.reset(ds.setup(), rng)
    frames = iter(ds.frames())
    if per_scan_angles:
        angles = np.array(ds.lidar.angles, float)

        def own(fs):
            for f in fs:
                f.angles = angles
                yield f

        frames = own(frames)
    for _, f in zip(range(warm), frames):
        est.step(f)

    def processed_scan():
        for f in frames:
            est.step(f)
            if est.diagnostics.get("updated") and "ess" in est.diagnostics:
                return

    return processed_scan


@pytest.mark.parametrize("name", ["fastslam", "fastslam-pso", "fastslam-de"])
@pytest.mark.parametrize("log", ["aces", "intel"])
def test_real_log_cost_per_processed_scan(benchmark, shared_data, name, log):
    """One processed scan of a real CARMEN log (30 particles, 180 beams, 0.05 m cells, the defaults
    for recorded data), after 600 frames that build a map to match against. For CPU time rather
    than wall time, as GMapping's figure is given, run with ``--benchmark-timer time.process_time``."""
    step = _processed_scan_stepper(shared_data, log, name, 600, np.random.default_rng(0))
    benchmark.group = f"real log {log}, N=30, per processed scan"
    benchmark.pedantic(step, rounds=40, iterations=1, warmup_rounds=2)


@pytest.mark.parametrize("per_scan", [False, True], ids=["setup-angles", "per-scan-angles"])
def test_per_scan_geometry_costs_nothing_on_a_fixed_geometry_log(benchmark, shared_data, per_scan):
    """Intel's processed scans with the setup's beam angles, and with each frame handing its own
    (the same array every time): the estimator looks its geometry up by the array's identity, so
    the two medians must agree within the machine's noise."""
    step = _processed_scan_stepper(shared_data, "intel", "fastslam", 600, np.random.default_rng(0), per_scan)
    benchmark.group = "real log intel, N=30: per-scan beam angles or not"
    benchmark.pedantic(step, rounds=40, iterations=1, warmup_rounds=2)


def test_real_log_cost_per_processed_scan_at_a_loop(benchmark, shared_data):
    """The same, on the 40 processed scans of ACES from frame 3880, where the robot comes back to
    its start after 160 m: the best particle's match explains under half its beams by old cells,
    so the correlative loop search (2 m, 10 degrees) runs on most of these updates, the worst case
    of its cost. Run with ``--benchmark-timer time.process_time`` for CPU time."""
    step = _processed_scan_stepper(shared_data, "aces", "fastslam", 3880,
                                   np.random.default_rng(np.random.SeedSequence([0, 0xE57])))
    benchmark.group = "real log aces at its first loop, N=30, per processed scan"
    benchmark.pedantic(step, rounds=40, iterations=1, warmup_rounds=2)


@pytest.mark.parametrize("busy", [0, 1], ids=["quiet", "one-busy-process"])
@pytest.mark.parametrize("threads", [1, 2])
def test_step_cost_on_a_quiet_and_a_busy_machine(benchmark, threads, busy):
    """One scene_1 update (30 particles) with 1 or 2 numba threads, alone or beside a process that
    keeps one core busy: with OMP_WAIT_POLICY=PASSIVE (set by the package) two threads must not
    fall far behind one thread when a core is taken. The kernels use threads only when compiled
    with ``FASTSLAM_BENCH_PARALLEL=1`` (docs/reproducibility.md); serial, both cases run one."""
    import subprocess
    import sys

    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
    try:
        step = _stepper("fastslam", "scene_1", None, 30)
        benchmark.group = f"scene_1 N=30, {'one busy process beside' if busy else 'quiet machine'}"
        benchmark.pedantic(step, rounds=60, iterations=1, warmup_rounds=3)
    finally:
        for p in procs:
            p.kill()
        numba.set_num_threads(before)
