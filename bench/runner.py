"""Run suites: expand, execute in parallel (local processes or a dask.distributed cluster), store.

Every finished run is written at once and atomically by the driver process: ``runs/<id>/`` with
``record.json`` (the flat result row), ``trajectory.tum`` (final estimate), ``online.tum`` (the
per-step estimates), ``map.pgm``/``map.yaml`` (the shared rasteriser's map), ``own_map.*``
(the estimator's own grid, where it has one), ``diagnostics.csv`` (per step) and
``traceback.txt`` for a failed run. The run id hashes the run's full spec and the code version, so
running again skips what is done and re-runs what the code change may have changed.
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import resource
import shutil
import sys
import time
import traceback
from dataclasses import asdict
from pathlib import Path

import numpy as np

from . import PROJECT_ROOT
from .errors import BenchError, ConfigError

_CODE_FILES = ("algorithms", "bench/simulate.py", "bench/scene.py", "bench/sensors.py", "bench/dataset.py",
               "bench/carmen.py", "bench/rosbag.py", "bench/metrics.py", "bench/scoring.py", "bench/schema.py", "bench/readers.py",
               "bench/runner.py",
               "bench/sources.py", "scenes")


@functools.lru_cache(maxsize=1)
def _plugin_source(p: str) -> Path | None:
    """The file a plugin (a .py path or an importable module) is loaded from."""
    if str(p).endswith(".py"):
        return Path(p)
    import importlib.util

    try:
        spec = importlib.util.find_spec(str(p))
    except (ImportError, ValueError):
        return None
    return Path(spec.origin) if spec is not None and spec.origin else None


def code_version(plugins: tuple = ()) -> str:
    """Hash of the code and scene files that determine a run's result, and of the plugin files the
    runs load (an edited plugin makes its runs new ones)."""
    h = hashlib.sha1()
    for plug in plugins:
        f = _plugin_source(plug)
        if f is not None and f.is_file():
            h.update(b"plugin:" + f.name.encode())
            h.update(f.read_bytes())
    for rel in _CODE_FILES:
        p = PROJECT_ROOT / rel
        files = sorted(p.rglob("*")) if p.is_dir() else [p]
        for f in files:
            if f.is_file() and f.suffix in (".py", ".toml", ".png") and "__pycache__" not in f.parts:
                h.update(str(f.relative_to(PROJECT_ROOT)).encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:12]


class RunTimeout(Exception):
    pass


_WARM = False


def warm_up():
    """Load every compiled kernel once per process, so that no run's timing includes it."""
    global _WARM
    if _WARM:
        return
    _WARM = True
    from algorithms import ESTIMATORS

    from .simulate import simulate

    def warn(what, e):  # a run's own errors are recorded by the run; here only say what it costs
        print(f"warning: warm-up of {what} failed ({type(e).__name__}: {e}); its first run's time includes "
              "compiling its kernels", file=sys.stderr)

    try:
        ds = simulate("scene_1", seed=0, sensor="sparse").truncated(4)
    except Exception as e:  # noqa: BLE001 - a warm-up never stops a benchmark
        warn("the kernels", e)
        return
    for name, params in (("fastslam", {"particles": 4}), ("fastslam-pso", {"particles": 4}), ("fastslam-de", {"particles": 4}),
                         ("fastslam[model=beam]", {"particles": 4, "model": "beam"}), ("fastslam-landmarks-pso", {"particles": 4}),
                         ("odometry", {})):
        try:
            est = ESTIMATORS.create(name.split("[")[0], **params)
            est.reset(ds.setup(), np.random.default_rng(0))
            for f in ds.frames():
                est.step(f)
            est.map()
        except Exception as e:  # noqa: BLE001 - a warm-up never stops a benchmark
            warn(name, e)


# ----------------------------------------------------------------------------- one run
def open_run_dataset(spec):
    from .sources import open_dataset

    d = spec.data
    return open_dataset(d.ref, seed=spec.seed, sensor=d.sensor, noise=d.noise, odom_noise=d.odom_noise,
                        resolution=d.resolution, max_frames=d.max_frames, **dict(d.options))


def execute(spec, threads: int | None = None, plugins: tuple = ()) -> dict:
    """Run one spec; never raises: failures come back as a record with status 'failed'."""
    if threads:
        try:
            import numba

            numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
        except Exception:
            pass
    for p in plugins:
        load_plugin(p)
    warm_up()
    rec = {
        "suite": spec.suite, "experiment": spec.experiment, "run": spec.name, "estimator": spec.estimator,
        "params": json.dumps(dict(spec.params), default=str), "dataset": spec.data.label, "dataset_kind": spec.data.kind,
        "sensor": spec.data.sensor, "noise": spec.data.noise, "odom_noise": spec.data.odom_noise, "seed": spec.seed,
        "status": "ok", "error": "",
    }
    for k, v in spec.params:
        rec[f"p_{k}"] = v
    payload = {"record": rec}
    t_start = time.perf_counter()
    try:
        _execute(spec, rec, payload, t_start)
    except RunTimeout as e:
        rec["status"] = "timeout"
        rec["error"] = str(e)
    except Exception as e:  # recorded, never raised: the suite goes on
        rec["status"] = "failed"
        rec["error"] = f"{type(e).__name__}: {e}".splitlines()[0][:500]
        payload["traceback"] = traceback.format_exc()
    rec["wall_s"] = time.perf_counter() - t_start
    rec["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return payload


def _execute(spec, rec, payload, t_start):
    from algorithms import ESTIMATORS

    from .schema import check_record
    from .scoring import RunOutput, score

    ds = open_run_dataset(spec)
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
        online[k] = est.step(frame)
        cpu_t[k] = time.process_time() - c1
        step_t[k] = time.perf_counter() - t1
        cov = est.covariance()
        covs.append(cov)
        d = dict(est.diagnostics)
        d["t_step"] = step_t[k]
        diag_rows.append(d)
        if limit and time.perf_counter() - t_start > limit:
            raise RunTimeout(f"time limit of {limit:g} s reached at frame {k + 1}/{T}")
    if not np.isfinite(online).all():
        raise FloatingPointError("estimator returned non-finite poses")
    final = est.trajectory()
    final = online if final is None else np.asarray(final, float)
    rec["mapping_s"] = float(step_t.sum())
    rec["cpu_s"] = float(cpu_t.sum())
    # a filter that gates its updates says which frames it processed ("updated"); others process every one
    processed = sum(1 for d in diag_rows if d.get("updated", True))
    rec["processed_scans"] = int(processed)
    rec["cpu_ms_per_scan"] = float(cpu_t.sum() / max(processed, 1) * 1e3)
    rec["step_median_ms"] = float(np.median(step_t) * 1e3)
    rec["step_max_ms"] = float(np.max(step_t) * 1e3)
    payload["t"] = ds.t
    payload["online"] = online
    payload["final"] = final
    payload["diagnostics"] = diag_rows
    if ds.has_ground_truth:
        payload["gt"] = ds.gt
    out = RunOutput(spec, ds, final, online, covs, diag_rows, own_map=est.map(), about=est.summary())
    rec.update(score(out))
    payload.update(out.artefacts)
    check_record(rec)


# ----------------------------------------------------------------------------- storage
def _clean(v):
    if isinstance(v, (np.floating,)):
        v = float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, tuple):
        return list(v)
    return v


class ResultStore:
    """A results folder: ``runs/<run_id>/`` per finished run (see the module doc)."""

    def __init__(self, root):
        self.root = Path(root)
        self.runs = self.root / "runs"

    def done(self) -> set[str]:
        if not self.runs.exists():
            return set()
        return {p.parent.name for p in _records(self.runs)}

    def statuses(self) -> dict[str, str]:
        """Run id -> status of every stored run; 'damaged' where its record cannot be read."""
        out = {}
        for p in _records(self.runs) if self.runs.exists() else ():
            try:
                out[p.parent.name] = str(json.loads(p.read_text()).get("status", "damaged"))
            except (OSError, ValueError):
                out[p.parent.name] = "damaged"
        return out

    def clean_stale(self) -> int:
        """Remove the half-written run folders of writers that no longer exist (a run killed
        between writing its files and moving them into place); returns how many."""
        n = 0
        for tmp in self.runs.glob(".tmp-*") if self.runs.exists() else ():
            try:
                pid = int(tmp.name.rsplit("-", 1)[1])
            except (IndexError, ValueError):
                continue
            if not _alive(pid):
                shutil.rmtree(tmp, ignore_errors=True)
                n += 1
        return n

    def write(self, run_id: str, spec, payload: dict, code: str | None = None):
        from .formats import write_map, write_tum

        rec = dict(payload["record"])
        rec["run_id"] = run_id
        rec["code_version"] = code or code_version()
        rec["spec"] = json.dumps({**asdict(spec), "params": [list(p) for p in spec.params]}, default=str)
        self.runs.mkdir(parents=True, exist_ok=True)
        tmp = self.runs / f".tmp-{run_id}-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        if "final" in payload:
            write_tum(tmp / "trajectory.tum", payload["t"], payload["final"])
            write_tum(tmp / "online.tum", payload["t"], payload["online"])
            rec["trajectory_file"] = f"runs/{run_id}/trajectory.tum"
        if "gt" in payload:
            write_tum(tmp / "ground_truth.tum", payload["t"], payload["gt"])
        if "map" in payload:
            write_map(tmp / "map", *payload["map"])
            rec["map_file"] = f"runs/{run_id}/map.yaml"
        if "own_map" in payload:
            write_map(tmp / "own_map", *payload["own_map"])
            rec["own_map_file"] = f"runs/{run_id}/own_map.yaml"
        if payload.get("diagnostics"):
            import pandas as pd

            pd.DataFrame(payload["diagnostics"]).to_csv(tmp / "diagnostics.csv", index_label="frame")
            rec["diagnostics_file"] = f"runs/{run_id}/diagnostics.csv"
        if payload.get("traceback"):
            (tmp / "traceback.txt").write_text(payload["traceback"])
        with open(tmp / "record.json", "w") as fh:
            json.dump({k: _clean(v) for k, v in rec.items()}, fh, indent=1, default=str)
            fh.flush()
            os.fsync(fh.fileno())
        final = self.runs / run_id
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)

    def load(self):
        return load_results(self.root)


def _records(runs: Path):
    """record.json of every finished run: a run folder, not a writer's hidden temporary one."""
    return sorted(p for p in runs.glob("*/record.json") if not p.parent.name.startswith("."))


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def load_results(root):
    """All runs of a results folder as one pandas DataFrame, one flat row per run."""
    import pandas as pd

    root = Path(root)
    if root.is_file() and root.suffix == ".csv":
        return pd.read_csv(root)
    runs = root / "runs"
    if not runs.exists():
        raise BenchError(f"{root}: no results here (expected a runs/ folder)")
    rows = []
    for p in _records(runs):
        try:
            rows.append(json.loads(p.read_text()))
        except (json.JSONDecodeError, OSError) as e:
            raise BenchError(f"{p}: damaged record ({e})") from None
    df = pd.DataFrame(rows)
    df.attrs["root"] = str(root)
    return df


# ----------------------------------------------------------------------------- plugins
def load_plugin(path_or_module: str):
    """Import a user file or module that registers estimators or optimisers."""
    import importlib
    import importlib.util

    p = Path(path_or_module)
    if p.suffix == ".py":
        if not p.exists():
            raise ConfigError(f"{p}: plugin file not found")
        target = p.resolve()
        for mod in list(sys.modules.values()):  # already imported under its package name?
            f = getattr(mod, "__file__", None)
            if f and Path(f).resolve() == target:
                return mod
        name = "fsb_plugin_" + hashlib.sha1(str(target).encode()).hexdigest()[:8]
        if name in sys.modules:
            return sys.modules[name]
        spec = importlib.util.spec_from_file_location(name, p)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        return mod
    return importlib.import_module(path_or_module)


# ----------------------------------------------------------------------------- suites
def _init_worker(threads, plugins):
    try:
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    except Exception:
        pass
    for p in plugins:
        load_plugin(p)


FAILED_STATUSES = ("failed", "timeout", "damaged")


def unique_specs(specs, plugins: tuple = ()) -> tuple[list, int]:
    """The specs with duplicates (the same run id) merged, and how many were merged."""
    cv = code_version(plugins)
    seen, out = set(), []
    for s in specs:
        rid = s.run_id(cv)
        if rid not in seen:
            seen.add(rid)
            out.append(s)
    return out, len(specs) - len(out)


def run_specs(specs, out, jobs: int | None = None, scheduler: str | None = None, progress: bool = True,
              plugins: tuple = (), retry_failed: bool = False) -> dict:
    """Run the specs not yet in ``out``; returns counts. Finished runs are kept on any exit. A run
    stored as failed, timed out or damaged counts as done (and is counted in ``failed_done``)
    unless ``retry_failed``, which runs it again."""
    store = ResultStore(out)
    cv = code_version(plugins)
    store.clean_stale()
    status = store.statuses()
    retry = {r for r, s in status.items() if s in FAILED_STATUSES} if retry_failed else set()
    todo, seen = [], set()
    failed_done = 0
    for s in specs:
        rid = s.run_id(cv)
        if rid in seen:
            continue
        seen.add(rid)
        if rid in status and rid not in retry:
            failed_done += status[rid] in FAILED_STATUSES
            continue
        todo.append((rid, s))
    todo.sort(key=lambda item: -_cost(item[1]))  # longest first: the pool's tail stays short
    summary = {"total": len(seen), "duplicates": len(specs) - len(seen), "skipped_done": len(seen) - len(todo),
               "failed_done": failed_done, "retried": sum(1 for rid, _ in todo if rid in retry),
               "ok": 0, "failed": 0, "skipped": 0, "timeout": 0}
    if not todo:
        return summary
    jobs = jobs or os.cpu_count() or 1
    from tqdm import tqdm

    tty = sys.stderr.isatty()
    bar = tqdm(total=len(todo), disable=not progress, unit="run", dynamic_ncols=True, file=sys.stderr,
               mininterval=0.5 if tty else 10.0)

    def record(rid, spec, payload):
        store.write(rid, spec, payload, code=cv)
        st = payload["record"]["status"]
        summary[st] = summary.get(st, 0) + 1
        bar.update(1)
        bar.set_postfix(failed=summary["failed"] + summary["timeout"], ok=summary["ok"])

    try:
        if scheduler:
            _run_dask(todo, scheduler, record, plugins)
        elif jobs == 1:
            for rid, spec in todo:
                record(rid, spec, execute(spec, plugins=plugins))
        else:
            _run_pool(todo, jobs, record, plugins)
    finally:
        bar.close()
    return summary


_FRAMES: dict = {}


def _cost(spec) -> float:
    """A rough relative cost of a run (frames x particles) for scheduling longest runs first."""
    d = spec.data
    if d.ref not in _FRAMES:
        n = 1000.0
        if d.kind == "scene":
            try:
                from .scene import load_scene

                n = float(load_scene(d.ref).steps + 1)
            except BenchError:
                pass
        elif d.kind == "log":
            n = 10000.0
        _FRAMES[d.ref] = n
    frames = min(_FRAMES[d.ref], d.max_frames or math.inf)
    particles = dict(spec.params).get("particles", 1)
    try:
        particles = float(particles)
    except (TypeError, ValueError):
        particles = 1.0
    return frames * max(particles, 1.0)


def _run_pool(todo, jobs, record, plugins):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    threads = max(1, (os.cpu_count() or 1) // jobs)
    ex = ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                             initargs=(threads, tuple(plugins)))
    try:
        futs = {ex.submit(execute, spec, None, tuple(plugins)): (rid, spec) for rid, spec in todo}
        for f in as_completed(futs):
            rid, spec = futs[f]
            record(rid, spec, f.result())
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown()


def _run_dask(todo, address, record, plugins):
    try:
        from distributed import Client, as_completed
    except ImportError as e:  # pragma: no cover
        raise ConfigError(f"dask.distributed is needed for --scheduler ({e})") from None
    client = address if hasattr(address, "submit") else Client(address)
    try:
        futs = []
        index = {}
        for rid, spec in todo:
            f = client.submit(execute, spec, 1, tuple(plugins), pure=False, key=f"fsb-{rid}")
            futs.append(f)
            index[f.key] = (rid, spec)
        for f in as_completed(futs):
            rid, spec = index[f.key]
            record(rid, spec, f.result())
    finally:
        if not hasattr(address, "submit"):
            client.close()
