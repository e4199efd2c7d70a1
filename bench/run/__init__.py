"""Run suites: expand, execute in parallel (local processes or a dask.distributed cluster), store.

Every finished run is written at once and atomically by the driver process: ``runs/<id>/`` with
``record.json`` (the flat result row), ``trajectory.tum`` (final estimate), ``online.tum`` (the
per-step estimates), ``map.pgm``/``map.yaml`` (the shared rasteriser's map), ``own_map.*``
(the estimator's own grid, where it has one), ``diagnostics.csv`` (per step) and
``traceback.txt`` for a failed run. The run id hashes the run's full spec and the code version, so
running again skips what is done and re-runs what the code change may have changed.


The modules follow a run: ``specs`` (suite files -> RunSpec), ``plugins`` (user code and the code
version), ``execution`` (one run), ``store`` (the result store), ``schedule`` (many runs).
"""
import importlib

_WHERE = {
    "execute": "execution", "open_run_dataset": "execution", "warm_up": "execution", "RunTimeout": "execution",
    "code_version": "plugins", "load_plugin": "plugins",
    "run_specs": "schedule", "unique_specs": "schedule", "FAILED_STATUSES": "schedule",
    "load_suite": "specs", "Suite": "specs", "RunSpec": "specs", "DataSpec": "specs",
    "ResultStore": "store", "load_results": "store",
}
__all__ = sorted(_WHERE)


def __getattr__(name):  # lazy (PEP 562): importing the store does not import execution or scheduling
    if name in _WHERE:
        return getattr(importlib.import_module(f"bench.run.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'bench.run' has no attribute {name!r}")
