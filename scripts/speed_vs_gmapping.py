"""CPU time of fastslam-bench's filter on a whole log, beside OpenSLAM GMapping's, back to back.

    python scripts/speed_vs_gmapping.py                      # Intel, seed 0, defaults
    python scripts/speed_vs_gmapping.py --logs intel aces --gfs /path/to/gfs_nogui

For each log it runs ``fastslam-bench slam LOG -e fastslam --seed 0`` (after an untimed short run
that loads or compiles the kernels) and measures the whole command's CPU time (user + system, as
the operating system counts it for the child process), its wall time, the estimator's own update
CPU and the relation error from the run's record. Given ``--gfs`` (the offline runner of
OpenSLAM-org/openslam_gmapping), it then runs GMapping on the same log's CARMEN file with 30
particles and measures it the same way; without it, it compares with the GMapping figure measured
on the development machine (bench/report/reference.toml, ``gmapping_30_whole_log``), and says so.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def timed(cmd, **kw) -> tuple[float, float, subprocess.CompletedProcess]:
    """(CPU s of the child: user + system, wall s, the completed process)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, **kw)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, wall, p


def run_ours(log: str, seed: int, out: Path) -> dict:
    exe = [sys.executable, "-m", "bench.cli"]
    subprocess.run(exe + ["slam", log, "-e", "fastslam", "--max-frames", "60", "-o", str(out / "warm")],
                   check=True, capture_output=True, text=True)
    cpu, wall, p = timed(exe + ["slam", log, "-e", "fastslam", "--seed", str(seed), "--json", "-o", str(out / "run")])
    if p.returncode != 0:
        raise SystemExit(f"fastslam-bench slam {log} failed:\n{p.stderr}")
    rec = json.loads(p.stdout)
    return {"cpu_s": cpu, "wall_s": wall, "update_cpu_s": rec.get("cpu_s"), "processed_scans": rec.get("processed_scans"),
            "rel_trans_mean": rec.get("rel_trans_mean"), "rel_rot_mean": rec.get("rel_rot_mean")}


def carmen_for(log: str, out: Path) -> Path:
    """The registry's bag of ``log`` written as a plain CARMEN log (FLASER + ODOM), which
    gfs_nogui reads: the same scans and odometry in the same order as the run reads them."""
    from bench.data.carmen import write_carmen
    from bench.data.sources import open_dataset

    path = out / f"{log}.log"
    write_carmen(open_dataset(log), path)
    return path


def run_gmapping(gfs: str, log: str, carmen: str | None, extra: list[str], out: Path) -> dict:
    carmen = Path(carmen) if carmen else carmen_for(log, out)
    cmd = [gfs, "-filename", str(carmen), "-outfilename", str(out / f"{log}.gfs"), "-particles", "30", *extra]
    cpu, wall, p = timed(cmd)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return {"cpu_s": cpu, "wall_s": wall, "source": "measured now: " + " ".join(cmd)}


def reference_gmapping(log: str) -> dict | None:
    ref = tomllib.loads((ROOT / "bench" / "report" / "reference.toml").read_text()).get("gmapping_30_whole_log", {})
    r = ref.get(log)
    if r is None:
        return None
    return {"cpu_s": r["CPU (s)"], "wall_s": r["wall (s)"], "processed_scans": r["processed scans"],
            "source": f"reference figure ({r['measured']}), not rerun: pass --gfs to measure it here"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", nargs="+", default=["intel"], help="registry log names (default: intel)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gfs", help="a gfs_nogui binary: run GMapping here, back to back")
    ap.add_argument("--carmen", help="the CARMEN log GMapping reads (default: the registry's bag written as one)")
    ap.add_argument("--gfs-arg", action="append", default=[], help="an extra argument for gfs_nogui (repeat)")
    ap.add_argument("--json", help="write the figures here as JSON")
    args = ap.parse_args(argv)
    os.chdir(ROOT)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for log in args.logs:
            ours = run_ours(log, args.seed, Path(tmp) / log)
            gm = run_gmapping(args.gfs, log, args.carmen, args.gfs_arg, Path(tmp)) if args.gfs else reference_gmapping(log)
            row = {"log": log, "seed": args.seed, "fastslam": ours, "gmapping": gm,
                   "ratio": ours["cpu_s"] / gm["cpu_s"] if gm else None}
            rows.append(row)
            print(f"{log}: fastslam-bench slam -e fastslam (seed {args.seed}): {ours['cpu_s']:.1f} CPU s for the whole command "
                  f"({ours['update_cpu_s']:.1f} s in its {ours['processed_scans']} updates), {ours['wall_s']:.1f} s wall, "
                  f"relation error {ours['rel_trans_mean']:.4f} m, {ours['rel_rot_mean']:.2f} deg")
            if gm:
                print(f"{log}: GMapping, 30 particles: {gm['cpu_s']:.1f} CPU s, {gm['wall_s']:.1f} s wall ({gm['source']})")
                print(f"{log}: ratio {row['ratio']:.2f}x GMapping's CPU time for the whole log")
            else:
                print(f"{log}: no GMapping figure for this log: pass --gfs to measure one")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
