"""Running many specs: duplicates merged, finished runs skipped (or retried), the longest first over
a process pool or a dask cluster, each finished run stored at once.
"""
from __future__ import annotations

import math
import os
import sys

from bench.errors import BenchError, ConfigError
from bench.run.execution import execute
from bench.run.plugins import code_version, load_plugin
from bench.run.signals import critical
from bench.run.store import ResultStore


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
    again = store.unavailable()  # runs whose log could not be had last time: tried again
    todo, seen = [], set()
    failed_done = 0
    for s in specs:
        rid = s.run_id(cv)
        if rid in seen:
            continue
        seen.add(rid)
        if rid in status and rid not in retry and rid not in again:
            failed_done += status[rid] in FAILED_STATUSES
            continue
        todo.append((rid, s))
    todo = order_runs(todo)  # longest first, the runs a report compares side by side
    summary = {"total": len(seen), "duplicates": len(specs) - len(seen), "skipped_done": len(seen) - len(todo),
               "failed_done": failed_done, "retried": sum(1 for rid, _ in todo if rid in retry),
               "ok": 0, "failed": 0, "skipped": 0, "timeout": 0, "unavailable": {}}
    if not todo:
        return summary
    todo, missing, summary["unavailable"] = _available(todo, progress)
    jobs = jobs or os.cpu_count() or 1
    if not scheduler:  # compile once here (and say so), so the workers load the kernels from numba's cache
        from bench.run.execution import warm_up

        warm_up([spec for _, spec in todo], announce=progress)
    from tqdm import tqdm

    tty = sys.stderr.isatty()
    # the bar counts the runs' estimated costs, not runs: the longest go first, so a count of runs
    # would promise, early on, several times the time the suite takes
    costs = {rid: _cost(spec) for rid, spec in todo}
    n_runs = len(todo) + len(missing)
    done = [0]
    bar = tqdm(total=sum(costs.values()) or 1.0, disable=not progress, dynamic_ncols=True, file=sys.stderr,
               mininterval=0.5 if tty else 10.0, bar_format="{percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]")

    def show():
        bar.set_postfix_str(f"{done[0]}/{n_runs} runs, ok={summary['ok']}, failed={summary['failed'] + summary['timeout']}",
                            refresh=False)

    show()

    def record(rid, spec, payload):
        with critical():  # a finished run is stored whole even when a signal comes now
            store.write(rid, spec, payload, code=cv)
        st = payload["record"]["status"]
        summary[st] = summary.get(st, 0) + 1
        done[0] += 1
        show()
        bar.update(costs.get(rid, 0.0))

    from bench.run.execution import unavailable_payload

    for rid, spec in missing:
        reason = summary["unavailable"][spec.data.ref]
        record(rid, spec, unavailable_payload(spec, reason))
    try:
        if scheduler:
            _run_dask(todo, scheduler, record, plugins)
        elif jobs == 1:
            for rid, spec in todo:
                record(rid, spec, execute(spec, plugins=plugins))
        else:
            _run_pool(todo, jobs, record, plugins)
    except KeyboardInterrupt:
        store.remove_own_temporary()  # a run being stored when the signal came: nothing half-written stays
        raise
    finally:
        bar.close()
    return summary


def _available(todo, progress):
    """Fetch (once each, into the user cache) the public logs the runs read by name; returns the
    runs whose data is here, those whose log cannot be had, and why (log name -> reason)."""
    from bench.data.registry import fetch, is_registered
    from bench.errors import DataUnavailable

    names = list(dict.fromkeys(s.data.ref for _, s in todo if s.data.kind == "log" and is_registered(s.data.ref)))
    reasons = {}
    for n in names:
        try:
            fetch(n, progress=progress, notice=True)
        except DataUnavailable as e:
            reasons[n] = str(e)
    here = [(rid, s) for rid, s in todo if s.data.ref not in reasons]
    gone = [(rid, s) for rid, s in todo if s.data.ref in reasons]
    return here, gone, reasons


_SIZES: dict = {}  # (kind, ref, sensor) -> (frames, beams)
LOG_FRAMES, LOG_BEAMS = 10000.0, 180  # a recorded file's, before it is read (a CARMEN log's laser)


def _data_size(d) -> tuple[float, int]:
    """(frames, beams of a scan) of a run's data: a scene's steps and its sensor's beams, read from
    the scene file; a registry log's scans as the registry gives them; a recorded file's typical
    size (no data file is opened for this)."""
    key = (d.kind, d.ref, d.sensor)
    if key not in _SIZES:
        n, b = 1000.0, 20
        if d.kind == "scene":
            try:
                from bench.data.scene import load_scene
                from bench.data.sensors import get_profile

                scene = load_scene(d.ref)
                n = float(scene.steps + 1)
                b = int(get_profile(d.sensor or scene.default_sensor).beams)
            except BenchError:
                pass
        elif d.kind == "log":
            n, b = LOG_FRAMES, LOG_BEAMS
            try:
                from bench.data.registry import get, is_registered

                if is_registered(d.ref):
                    n = float(get(d.ref).scans or LOG_FRAMES)
            except BenchError:
                pass
        _SIZES[key] = (n, b)
    n, b = _SIZES[key]
    return min(n, d.max_frames or math.inf), b


def _cost(spec) -> float:
    """A run's rough relative cost: frames x its estimator's ``relative_cost`` of one frame (in
    units of one FastSLAM particle on 20 beams), for running the longest first and for the progress
    bar's time left. An estimator it cannot look up, or whose cost fails, gets the default
    ``Estimator.relative_cost`` (its ``particles`` parameter)."""
    from algorithms import ESTIMATORS
    from algorithms.base import Estimator

    frames, beams = _data_size(spec.data)
    params = spec.params_dict()
    try:
        entry = ESTIMATORS.get(spec.estimator)
        per_frame = float(entry.cls.relative_cost({**entry.defaults(), **params}, beams))
    except Exception:  # a cost is a hint: an estimator without one (or a broken one) still runs
        per_frame = math.nan
    if not math.isfinite(per_frame) or per_frame <= 0:
        per_frame = Estimator.relative_cost(params, beams)
    return frames * per_frame


def pair_key(spec) -> tuple:
    """What a report pairs runs on (``bench.report.stats.paired``: the dataset, sensor, noise, seed
    and particle count): the runs of one key differ only in their estimator."""
    return spec.data, spec.seed, dict(spec.params).get("particles")


def order_runs(todo, cost=None) -> list:
    """``todo`` ((run id, spec) pairs) in the order a suite runs them: the longest first (the
    pool's tail stays short), but by pair (``pair_key``): the runs a report compares on the same
    data and seed go one after the other, longest first among them, the pairs ordered by their
    longest run. The machine's speed drifts within an hour (by up to 1.5x on the development
    machine), so estimators run at opposite ends of a suite would have their CPU times compared
    across the drift; adjacent, on a pool, they run at nearly the same time."""
    cost = cost or _cost
    c = {rid: cost(spec) for rid, spec in todo}
    groups: dict = {}
    for rid, spec in todo:
        groups.setdefault(pair_key(spec), []).append((rid, spec))
    for g in groups.values():
        g.sort(key=lambda item: -c[item[0]])
    out = []
    for g in sorted(groups.values(), key=lambda g: -c[g[0][0]]):
        out.extend(g)
    return out


def _worker_main(conn, threads, plugins):
    """A pool worker: runs the specs it is sent, one at a time, and sends back their payloads.
    SIGINT is the main process's to handle (it stops the workers itself)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _init_worker(threads, plugins)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        rid, spec = job
        conn.send((rid, execute(spec, None, tuple(plugins))))


def _died(code) -> str:
    """How a worker process ended, as a failed run's error says it."""
    if code is not None and code < 0:
        return f"worker died (signal {-code})"  # 9: the OOM killer or kill -9
    return f"worker died (exit code {code})"


def _run_pool(todo, jobs, record, plugins):
    """Run ``todo`` over ``jobs`` worker processes (spawned), one run per worker at a time, longest
    first. A worker that dies (the OOM killer, ``kill -9``) fails only its own run ("worker died
    (signal 9)") and is replaced. On any exit (SIGINT, SIGTERM, an error) the workers are killed
    before this returns, so nothing keeps computing."""
    import multiprocessing as mp
    from multiprocessing.connection import wait

    from bench.run.execution import failed_payload

    ctx = mp.get_context("spawn")
    threads = max(1, (os.cpu_count() or 1) // jobs)
    queue = list(todo)
    queue.reverse()  # pop() from the end: longest first
    workers = {}  # conn -> [process, (rid, spec) or None]

    def start():
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker_main, args=(child, threads, tuple(plugins)), daemon=True)
        proc.start()
        child.close()
        workers[parent] = [proc, None]
        return parent

    def feed(conn):
        job = queue.pop() if queue else None
        try:
            conn.send(job)
        except OSError:  # the worker died between two runs: its job goes back, a new worker takes it
            proc = workers.pop(conn)[0]
            proc.join(1)
            conn.close()
            if job is not None:
                queue.append(job)
                feed(start())
            return
        workers[conn][1] = job

    try:
        for _ in range(min(jobs, len(queue))):
            feed(start())
        while any(w[1] is not None for w in workers.values()):
            busy = {c: w for c, w in workers.items() if w[1] is not None}
            sentinels = {w[0].sentinel: c for c, w in busy.items()}
            for ready in wait(list(busy) + list(sentinels)):
                conn = sentinels.get(ready, ready)
                if conn not in workers or workers[conn][1] is None:
                    continue
                proc, job = workers[conn]
                try:
                    rid, payload = conn.recv() if conn.poll() else (None, None)
                except Exception:  # noqa: BLE001 - a worker that died while sending
                    rid, payload = None, None
                if payload is None:  # the worker died during the run
                    proc.join(5)
                    del workers[conn]
                    conn.close()
                    record(job[0], job[1], failed_payload(job[1], _died(proc.exitcode)))
                    if queue:
                        feed(start())
                    continue
                workers[conn][1] = None
                record(rid, job[1], payload)
                feed(conn)
    finally:
        _stop(workers)


def _stop(workers):
    """Kill the worker processes and reap them (a second at most)."""
    for proc, _ in workers.values():
        if proc.is_alive():
            proc.kill()
    for conn, (proc, _) in workers.items():
        proc.join(1)
        conn.close()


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
    except BaseException:
        # an interrupt (or any error) here: the cluster must not go on computing runs nobody will
        # store; cancel what has not finished (a run already stored is kept)
        pending = [f for f in futs if not f.done()]
        if pending:
            try:
                client.cancel(pending, force=True)
            except Exception:  # pragma: no cover - the scheduler is gone already
                pass
        raise
    finally:
        if not hasattr(address, "submit"):
            client.close()
