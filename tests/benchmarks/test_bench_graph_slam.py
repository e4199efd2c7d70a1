"""Cost of the pose-graph estimator on the Intel log (run: pytest tests/benchmarks --benchmark-only;
add ``--benchmark-timer time.process_time`` for CPU time): one node update (front end, loop search
and iSAM2 update), the back end's optimisation of the whole graph at an accepted loop, and the
final pass at the end of the data."""
import numpy as np
import pytest

from algorithms import ESTIMATORS


def _intel(shared_data, warm_frames):
    from bench.data.carmen import read_carmen

    ds = read_carmen(shared_data / "real" / "intel.raw.log.gz")
    est = ESTIMATORS.create("graph-slam")
    est.reset(ds.setup(), np.random.default_rng(0))
    frames = iter(ds.frames())
    for _, f in zip(range(warm_frames), frames):
        est.step(f)
    return est, frames


def test_intel_node_update(benchmark, shared_data):
    """One node of Intel (the defaults for recorded data) after 600 frames: steps the log until the
    estimator has added one node (gated frames cost microseconds)."""
    est, frames = _intel(shared_data, 600)

    def node():
        for f in frames:
            est.step(f)
            if est.diagnostics.get("updated"):
                return

    benchmark.group = "real log intel, graph-slam, per node"
    benchmark.pedantic(node, rounds=40, iterations=1, warmup_rounds=2)


def test_intel_optimisation_after_a_loop(benchmark, shared_data):
    """Levenberg-Marquardt over the whole graph (every node and factor, the ``lm`` back end's work
    at each accepted loop) at Intel's first accepted loop closure, from the nodes' front-end poses."""
    import gtsam

    est, frames = _intel(shared_data, 0)
    for f in frames:
        est.step(f)
        if est.diagnostics.get("loop_closed"):
            break
    else:
        pytest.fail("no loop closed on Intel")
    initial = gtsam.Values()
    for k, p in enumerate(est.node_front):
        initial.insert(gtsam.symbol("x", k), gtsam.Pose2(*p))

    def optimise():
        return est.batch_optimise(est.graph, initial)

    benchmark.group = "real log intel, graph-slam, optimisation at a loop"
    benchmark.extra_info["nodes"] = est.summary()["nodes"]
    benchmark.pedantic(optimise, rounds=10, iterations=1, warmup_rounds=1)


def test_intel_final_pass(benchmark, shared_data):
    """The final pass (``finish``: every node matched again in its nearest other submaps, then
    Levenberg-Marquardt over the whole graph) after Intel's first 2000 frames; each round starts again
    from the online graph."""
    est, _ = _intel(shared_data, 2000)

    def final_pass():
        est.final_done = False
        if hasattr(est, "_before_final"):
            est.values, est.est = est._before_final
        est.finish()

    benchmark.group = "real log intel, graph-slam, final pass"
    benchmark.pedantic(final_pass, rounds=3, iterations=1, warmup_rounds=1)
    s = est.summary()
    benchmark.extra_info.update(nodes=s["nodes"], constraints_per_round=s["final_constraints"] // 4)
    assert est.final_done and s["final_constraints"] > 0
