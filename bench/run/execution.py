"""One run: open its dataset, run the estimator frame by frame (CPU and wall time, a time limit),
score it (``bench.score.scoring``). ``execute`` never raises: a failure is a record.
"""
from __future__ import annotations

import json
import sys
import threading
import time
import traceback

import numpy as np

from bench.errors import DataUnavailable
from bench.run.memory import RunPeakMemory
from bench.run.plugins import environment, load_plugin, machine


class RunTimeout(Exception):
    pass


ANNOUNCE_AFTER_S = 1.5  # a warm-up longer than this is compiling, not loading from the cache: say so
_WARM: set = set()  # the (estimator, parameters) configurations whose kernels this process has loaded

# what warm_up(None) prepares: every built-in estimator family's kernels
ALL_BUILTIN = (("fastslam", ()), ("fastslam-pso", ()), ("fastslam-de", ()), ("fastslam", (("model", "beam"),)),
               ("fastslam-landmarks-pso", ()), ("graph-slam", ()), ("odometry", ()))


def _configs(specs) -> list:
    """The distinct estimator configurations of ``specs``, the particle count left out (it does not
    change which kernels are compiled)."""
    return list(dict.fromkeys((s.estimator, tuple((k, v) for k, v in s.params if k != "particles")) for s in specs))


def warm_up(specs=None, announce: bool = False, dataset=None):
    """Compile (first use on an install) or load from numba's cache the kernels of the estimators
    that ``specs`` use (every built-in family when None), once per process, so that no run's timing
    includes it and nothing else is compiled. With ``announce``, a compile that takes a while says so
    on stderr while it happens and how long it took.

    By default each estimator runs on the first frames of a built-in scene with a sparse sensor, with
    its defaults and its ``warm_params``, so that what a suite's runs reach on any sensor is
    compiled. With ``dataset`` (the dataset of the one run in ``specs``) it runs on that dataset's
    first frames with the run's own parameters only: a single run compiles what it calls (its
    caller has prepared the kernels its later frames may reach, ``Estimator.kernels``)."""
    todo = [c for c in (ALL_BUILTIN if specs is None else _configs(specs)) if c not in _WARM]
    if not todo:
        return
    _WARM.update(todo)
    from algorithms import ESTIMATORS

    from bench.data.simulate import dataset_for

    def warn(what, e):  # a run's own errors are recorded by the run; here only say what it costs
        print(f"warning: warm-up of {what} failed ({type(e).__name__}: {e}); its first run's time includes "
              "compiling its kernels", file=sys.stderr)

    names = ", ".join(dict.fromkeys(name for name, _ in todo))
    timer = None
    if announce:
        timer = threading.Timer(ANNOUNCE_AFTER_S, lambda: print(f"compiling the numba kernels of {names}: once per install "
                                                   "(a first fastslam run 8-11 s on 2 cores), cached for "
                                                   "later runs ...", file=sys.stderr, flush=True))
        timer.daemon = True
        timer.start()
    t0 = time.perf_counter()
    try:
        try:
            if dataset is not None:
                ds = dataset.truncated(4)
            else:
                ds = dataset_for("scene_1", seed=0, sensor="sparse").truncated(4)  # cached after the first time
        except Exception as e:  # noqa: BLE001 - a warm-up never stops a benchmark
            warn("the kernels", e)
            return
        for name, params in todo:
            label = name + (f"[{', '.join(f'{k}={v}' for k, v in params)}]" if params else "")
            try:
                entry = ESTIMATORS.get(name)
                if set(entry.cls.needs) - set(ds.provides()):
                    continue  # the warm-up scene cannot feed it; its first run compiles what it needs
                kw = dict(params)
                if any(f.name == "particles" for f in entry.config_fields()):
                    kw["particles"] = 4
                for extra in ({},) + (() if dataset is not None else tuple(entry.cls.warm_params)):
                    if any(k in kw for k in extra):
                        continue  # the run's own choice
                    est = ESTIMATORS.create(name, **kw, **extra)
                    est.reset(ds.setup(), np.random.default_rng(0))
                    for f in ds.frames():
                        est.step(f)
                    est.finish()
                    est.map()
            except Exception as e:  # noqa: BLE001 - a warm-up never stops a benchmark
                warn(label, e)
    finally:
        if timer is not None:
            timer.cancel()
            took = time.perf_counter() - t0
            if took > ANNOUNCE_AFTER_S:
                print(f"kernels ready in {took:.0f} s", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- one run
def open_run_dataset(spec):
    from bench.data.sources import open_dataset

    d = spec.data
    return open_dataset(d.ref, seed=spec.seed, sensor=d.sensor, noise=d.noise, odom_noise=d.odom_noise,
                        resolution=d.resolution, max_frames=d.max_frames, **dict(d.options))


UNAVAILABLE = "log not available"  # how a skipped run's error starts when its public log could not be had


def unavailable_payload(spec, reason: str) -> dict:
    """The stored result of a run whose public log cannot be had here: skipped, saying why and how
    to fetch it (a later run of the suite tries again)."""
    rec = base_record(spec)
    rec["status"] = "skipped"
    rec["error"] = f"{UNAVAILABLE}: {reason}"
    return {"record": rec}


def execute(spec, threads: int | None = None, plugins: tuple = (), dataset=None) -> dict:
    """Run one spec; never raises: failures come back as a record with status 'failed'. ``dataset``
    is the spec's Dataset when the caller opened it already (``slam`` does, to refuse bad input
    before a run starts)."""
    if threads:
        try:
            import numba

            numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
        except Exception:
            pass
    for p in plugins:
        load_plugin(p)
    warm_up([spec])
    rec = base_record(spec)
    payload = {"record": rec}
    t_start = time.perf_counter()
    memory = RunPeakMemory()
    memory.start()
    try:
        _execute(spec, rec, payload, t_start, dataset, memory)
    except DataUnavailable as e:
        rec["status"] = "skipped"
        rec["error"] = f"{UNAVAILABLE}: {e}"
    except RunTimeout as e:
        rec["status"] = "timeout"
        rec["error"] = str(e)
    except Exception as e:  # recorded, never raised: the suite goes on
        from bench.run.signals import Interrupted, raised

        if raised() is not None or isinstance(e.__cause__ or e.__context__, KeyboardInterrupt):
            # an interrupt that arrived inside a compiled kernel comes back wrapped (SystemError):
            # it is the user's interrupt, not the run's failure
            raise Interrupted(raised() or 2) from None
        rec["status"] = "failed"
        rec["error"] = f"{type(e).__name__}: {e}".splitlines()[0][:500]
        payload["traceback"] = traceback.format_exc()
    rec["wall_s"] = time.perf_counter() - t_start
    peak = memory.mb()
    if peak is not None:
        rec["run_peak_mb"] = peak
    return payload


def failed_payload(spec, error: str) -> dict:
    """The payload of a run that failed outside ``execute`` (its worker process died)."""
    rec = base_record(spec)
    rec["status"] = "failed"
    rec["error"] = error
    return {"record": rec}


def base_record(spec) -> dict:
    """A run's record before it runs: its names, parameters and dataset; status ok."""
    rec = {
        "suite": spec.suite, "experiment": spec.experiment, "run": spec.name, "estimator": spec.estimator,
        "params": json.dumps(dict(spec.params), default=str), "dataset": spec.data.label, "dataset_kind": spec.data.kind,
        "sensor": spec.data.sensor, "noise": spec.data.noise, "odom_noise": spec.data.odom_noise, "seed": spec.seed,
        "status": "ok", "error": "", "environment": environment(), "machine": machine(),
    }
    for k, v in spec.params:
        rec[f"p_{k}"] = v
    return rec


def _check_pose(name, pose, k, T):
    """An estimator's step must give the pose as three finite numbers: anything else fails the run
    with the frame it happened at, not a broadcasting error or a NaN deep in the scoring."""
    shape = np.shape(pose)
    if shape != (3,):
        raise ValueError(f"{name}: step() returned an array of shape {shape} at frame {k + 1}/{T}; "
                         "it must return the pose (x, y, theta)")
    if not np.isfinite(pose).all():
        raise FloatingPointError(f"{name}: step() returned a non-finite pose {np.asarray(pose).tolist()} "
                                 f"at frame {k + 1}/{T}")


def _execute(spec, rec, payload, t_start, dataset, memory):
    from algorithms import ESTIMATORS

    from bench.schema import check_record
    from bench.score.scoring import RunOutput, score

    ds = open_run_dataset(spec) if dataset is None else dataset
    rec["dataset_name"] = ds.name
    rec["frames"] = len(ds)
    entry = ESTIMATORS.get(spec.estimator)
    missing = set(entry.cls.needs) - set(ds.provides())
    if missing:
        rec["status"] = "skipped"
        rec["error"] = f"dataset {ds.name} has no {', '.join(sorted(missing))} (needed by {spec.estimator})"
        return
    est = entry.create(**spec.params_dict())
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, 0xE57]))
    t0 = time.perf_counter()
    est.reset(ds.setup(), rng)
    rec["reset_s"] = time.perf_counter() - t0
    T = len(ds)
    online = np.empty((T, 3))
    step_t = np.empty(T)
    covs = []
    diag_rows = []
    limit = spec.time_limit
    cpu_t = np.empty(T)
    for k, frame in enumerate(ds.frames()):
        t1 = time.perf_counter()
        c1 = time.process_time()  # the whole process: numba's worker threads included
        pose = est.step(frame)
        cpu_t[k] = time.process_time() - c1
        step_t[k] = time.perf_counter() - t1
        _check_pose(spec.estimator, pose, k, T)
        online[k] = pose
        memory.sample()
        cov = est.covariance()
        covs.append(cov)
        d = dict(getattr(est, "diagnostics", None) or {})  # optional (an __init__ that skips the base's)
        d["t_step"] = step_t[k]
        diag_rows.append(d)
        if limit and time.perf_counter() - t_start > limit:
            raise RunTimeout(f"time limit of {limit:g} s reached at frame {k + 1}/{T}")
    t1, c1 = time.perf_counter(), time.process_time()
    est.finish()  # work done once at the end of the data (a pose graph's final pass): counted as mapping
    finish_cpu = time.process_time() - c1
    rec["finish_s"] = float(time.perf_counter() - t1)
    final = est.trajectory()
    final = online if final is None else np.asarray(final, float)
    rec["mapping_s"] = float(step_t.sum()) + rec["finish_s"]
    rec["cpu_s"] = float(cpu_t.sum()) + finish_cpu
    # a filter that gates its updates says which frames it processed ("updated"); others process every one
    processed = sum(1 for d in diag_rows if d.get("updated", True))
    rec["processed_scans"] = int(processed)
    rec["cpu_ms_per_scan"] = float(rec["cpu_s"] / max(processed, 1) * 1e3)
    rec["step_median_ms"] = float(np.median(step_t) * 1e3)
    rec["step_max_ms"] = float(np.max(step_t) * 1e3)
    payload["t"] = ds.t
    payload["online"] = online
    payload["final"] = final
    payload["diagnostics"] = diag_rows
    if ds.has_ground_truth:
        payload["gt"] = ds.gt
    graph = est.pose_graph()
    if graph is not None:
        payload["pose_graph"] = graph
    out = RunOutput(spec, ds, final, online, covs, diag_rows, own_map=est.map(), about=est.summary())
    rec.update(score(out))
    payload.update(out.artefacts)
    check_record(rec)
