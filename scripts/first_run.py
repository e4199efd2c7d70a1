"""How long a user's first run takes on an install: ``fastslam-bench slam scene_1 -e fastslam``
from an empty compile cache, then the same command again (the kernels loaded from the cache).

    python scripts/first_run.py               # three cold and three warm runs
    python scripts/first_run.py --repeat 1 --json

Each cold run gets fresh folders for numba's compile cache (``NUMBA_CACHE_DIR``) and for the
dataset cache (``FASTSLAM_BENCH_CACHE``), as an install has them; its warm run reuses them. Wall
time and CPU time (user + system of the child process, as the operating system counts it) are
measured around the whole command, imports and the map picture included. The machine's load
changes both: run it on a quiet machine and say which.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def timed(cmd, env) -> tuple[float, float, subprocess.CompletedProcess]:
    """(wall s, CPU s of the child: user + system, the completed process)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), p


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="cold/warm pairs (default 3)")
    ap.add_argument("--scene", default="scene_1")
    ap.add_argument("--estimator", default="fastslam")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    exe = shutil.which("fastslam-bench")
    cmd = [exe] if exe else [sys.executable, "-m", "bench.cli"]
    rows = []
    for i in range(args.repeat):
        tmp = Path(tempfile.mkdtemp(prefix="fsb-first-run-"))
        try:
            env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / "numba"), FASTSLAM_BENCH_CACHE=str(tmp / "data"),
                       MPLBACKEND="Agg")
            for kind in ("cold", "warm"):
                wall, cpu, p = timed(cmd + ["slam", args.scene, "-e", args.estimator, "-o", str(tmp / kind)], env)
                if p.returncode != 0:
                    print(p.stderr, file=sys.stderr)
                    raise SystemExit(f"first_run: the {kind} run failed (exit {p.returncode})")
                rows.append({"pair": i, "kind": kind, "wall_s": round(wall, 2), "cpu_s": round(cpu, 2)})
                if not args.json:
                    print(f"{kind}: {wall:6.2f} s wall, {cpu:6.2f} s CPU", flush=True)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    summary = {kind: {"wall_s_median": statistics.median(r["wall_s"] for r in rows if r["kind"] == kind),
                      "cpu_s_median": statistics.median(r["cpu_s"] for r in rows if r["kind"] == kind)}
               for kind in ("cold", "warm")}
    info = {"command": f"slam {args.scene} -e {args.estimator}", "cores": os.cpu_count(),
            "machine": platform.processor() or platform.machine(), "runs": rows, "median": summary}
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        for kind, s in summary.items():
            print(f"median {kind}: {s['wall_s_median']:.2f} s wall, {s['cpu_s_median']:.2f} s CPU "
                  f"({os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
