#!/usr/bin/env python
"""Fuzz campaign over every input format of fastslam-bench (docs/robustness.md).

    python scripts/fuzz.py                       # 10 000 inputs per format family
    python scripts/fuzz.py --inputs 500 --families carmen,rosbag1 --keep fuzz-findings

Prints a table (inputs, clean refusals, reads, crashes, hangs, bad refusals, invalid reads,
warnings) and exits 1 when any input broke the rule. Runs on one core (one worker process at a
time); the inputs of findings are kept under --keep to reproduce them.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "fuzz"))

import fuzzing  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=10_000, help="mutated inputs per family (default 10000)")
    ap.add_argument("--families", default="all", help="comma-separated families (default all)")
    ap.add_argument("--seed", type=int, default=0, help="campaign seed (input k of a family is reproducible from it)")
    ap.add_argument("--timeout", type=float, default=30.0, help="seconds an input may take before it counts as a hang")
    ap.add_argument("--memory-mb", type=int, default=2048, help="memory a read may add (RLIMIT_AS), MB")
    ap.add_argument("--keep", help="folder for the inputs that broke the rule")
    ap.add_argument("--json", help="write the tallies and findings as JSON here")
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="fsb-fuzz-"))
    os.environ.setdefault("FASTSLAM_BENCH_CACHE", str(work / "cache"))
    fams = fuzzing.build_seeds(work / "seeds")
    names = list(fams) if args.families == "all" else args.families.split(",")
    unknown = [n for n in names if n not in fams]
    if unknown:
        ap.error(f"unknown families {unknown} (known: {', '.join(fams)})")
    last = [0.0]
    started = {}
    partial = {}

    def progress(name, i, tally):
        started.setdefault(name, time.monotonic())
        partial[name] = tally
        if time.monotonic() - last[0] > 30 or i + 1 == args.inputs:
            last[0] = time.monotonic()
            tally.seconds = time.monotonic() - started[name]
            bad = sum(tally.counts.get(k, 0) for k in fuzzing.PROBLEMS)
            print(f"{name}: {i + 1}/{args.inputs} inputs, {bad} findings", file=sys.stderr, flush=True)
            if args.json:  # the figures so far, should the campaign be stopped
                Path(args.json).write_text(fuzzing.to_json(partial))

    t = fuzzing.campaign(fams, names, args.inputs, seed=args.seed, timeout=args.timeout, memory_mb=args.memory_mb,
                         work=work / "inputs", keep=Path(args.keep) if args.keep else None, progress=progress)
    print(fuzzing.summary_table(t))
    if args.json:
        Path(args.json).write_text(fuzzing.to_json(t))
    for name, tally in t.items():
        for f in tally.findings[:5]:
            print(f"{name} #{f['input']} {f['outcome']} ({f['mutation']}): {f['detail']}")
    return 1 if any(f for tl in t.values() for f in tl.findings) else 0


if __name__ == "__main__":
    sys.exit(main())
