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
from bench.run.execution import RunTimeout, execute, open_run_dataset, warm_up
from bench.run.plugins import code_version, load_plugin
from bench.run.schedule import FAILED_STATUSES, run_specs, unique_specs
from bench.run.specs import DataSpec, RunSpec, Suite, load_suite
from bench.run.store import ResultStore, load_results

__all__ = ["execute", "open_run_dataset", "warm_up", "RunTimeout", "code_version", "load_plugin", "run_specs",
           "unique_specs", "FAILED_STATUSES", "load_suite", "Suite", "RunSpec", "DataSpec", "ResultStore", "load_results"]
