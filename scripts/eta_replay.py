"""How well a suite's progress bar foretells its end: the finished runs of a results folder replayed
on J workers in the order ``fastslam-bench run`` gives them (``bench.run.schedule.order_runs``: the
longest first by their estimated cost, the runs a report pairs one after the other), each taking the wall time it took. At fractions of the replayed suite's wall time it prints
the end the bar would show then (elapsed x total / done), over the real end: 1.00 is exact.

    python scripts/eta_replay.py results/paper results/noise
    python scripts/eta_replay.py results/paper --jobs 2 --json

Two bars are compared: one counting runs (what the bar counted before), one counting each run's
estimated cost (``bench.run.schedule._cost``, what it counts now). The replay leaves out what a
real suite adds (its warm-up, the pool starting, other load on the machine).
"""
from __future__ import annotations

import argparse
import heapq
import json
import sys
from pathlib import Path

FRACTIONS = (0.05, 0.1, 0.25, 0.5, 0.75)


def load_runs(folder: Path):
    """(spec, wall s) of every finished run stored in ``folder``."""
    from bench.run.specs import DataSpec, RunSpec

    out = []
    for f in sorted(folder.glob("runs/*/record.json")):
        rec = json.loads(f.read_text())
        if rec.get("status") != "ok" or not rec.get("spec"):
            continue
        d = json.loads(rec["spec"])
        data = dict(d["data"])
        data["options"] = tuple(tuple(o) for o in data.get("options") or ())
        spec = RunSpec(d["suite"], d["experiment"], d["estimator"], tuple(tuple(p) for p in d["params"]),
                       DataSpec(**data), int(d["seed"]), float(d.get("time_limit") or 0.0))
        out.append((spec, float(rec["wall_s"])))
    return out


def replay(runs, jobs: int, weight) -> list[tuple[float, float]]:
    """(elapsed, foretold end) at each run's end, both over the replayed suite's wall time."""
    from bench.run.schedule import order_runs

    wall_of = {k: w for k, (_, w) in enumerate(runs)}
    order = [(spec, wall_of[k]) for k, spec in order_runs([(k, spec) for k, (spec, _) in enumerate(runs)])]
    free = [0.0] * jobs
    ends = []
    for spec, wall in order:  # each run goes to the worker free first
        t = heapq.heappop(free) + wall
        heapq.heappush(free, t)
        ends.append((t, weight(spec)))
    ends.sort()
    total_w = sum(w for _, w in ends)
    span = ends[-1][0]
    done, out = 0.0, []
    for t, w in ends:
        done += w
        out.append((t / span, t * total_w / done / span))
    return out


def at(points, frac):
    return next(e for f, e in points if f >= frac)


def main(argv=None) -> int:
    from bench.run.schedule import _cost

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    rows = []
    for folder in a.folders:
        runs = load_runs(folder)
        if not runs:
            print(f"{folder}: no finished runs", file=sys.stderr)
            return 2
        for name, weight in (("runs", lambda s: 1.0), ("cost", _cost)):
            pts = replay(runs, a.jobs, weight)
            rows.append({"folder": str(folder), "runs": len(runs), "bar counts": name,
                         **{f"{f:.0%}": round(at(pts, f), 2) for f in FRACTIONS}})
    if a.json:
        print(json.dumps(rows, indent=2))
    else:
        from tabulate import tabulate

        print(f"the end each bar foretells over the real end, at a fraction of the suite's wall time ({a.jobs} workers)")
        print(tabulate(rows, headers="keys"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
