"""CPU time of fastslam-bench's filter on a whole log, beside OpenSLAM GMapping's, back to back.

    python scripts/speed_vs_gmapping.py                      # Intel, seed 0, defaults
    python scripts/speed_vs_gmapping.py --logs intel aces --gfs /path/to/gfs_nogui
    python scripts/speed_vs_gmapping.py --gfs /path/to/gfs_nogui --repeat 3 -p proposal_samples=5

For each log it runs ``fastslam-bench slam LOG -e fastslam --seed 0`` (after an untimed short run
that loads or compiles the kernels) and measures the whole command's CPU time (user + system, as
the operating system counts it for the child process), its wall time, the estimator's own update
CPU and the relation error from the run's record. Given ``--gfs`` (the offline runner of
OpenSLAM-org/openslam_gmapping), it then runs GMapping on the same log's CARMEN file with 30
particles and measures it the same way; without it, it compares with the GMapping figures measured
back to back on the development machine (bench/report/reference.toml, ``gmapping_30_whole_log``),
and says so: a figure from another machine, so a rough one.

gfs_nogui runs the filter in a thread of its own while its main thread, once it has read the log,
polls that thread's events without sleeping: its process CPU is about twice the filter's work. So
GMapping's threads are sampled from ``/proc`` ten times a second, and both figures are given: the
whole process (what the operating system counts) and GMapping's own work (the main thread's CPU
until the filter thread starts, its configuration read, plus the filter thread's, which reads the
log as it goes; sampled, so within a tenth of a second). The ratio is
given against each; the second is the fair one. Its processed scans are the ``FRAME`` records of
the ``.gfs`` file it writes.

A shared machine's speed drifts by a quarter within minutes, so one pair says little about a change of
a few percent: ``--repeat N`` runs the pair N times per log, interleaved (ours, GMapping, ours, ...),
and gives each pair's ratio and their median. ``-p KEY=VALUE`` passes a setting to ``fastslam`` (as
``fastslam-bench slam -p``), to measure an alternative back to back with the same GMapping.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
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


def run_ours(log: str, seed: int, out: Path, params: tuple = ()) -> dict:
    exe = [sys.executable, "-m", "bench.cli"]
    settings = [a for kv in params for a in ("-p", kv)]
    subprocess.run(exe + ["slam", log, "-e", "fastslam", *settings, "--max-frames", "60", "-o", str(out / "warm")],
                   check=True, capture_output=True, text=True)
    cpu, wall, p = timed(exe + ["slam", log, "-e", "fastslam", *settings, "--seed", str(seed), "--json",
                                "-o", str(out / "run")])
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


def _thread_cpu(pid: int) -> dict[int, float]:
    """{thread id: user + system CPU s} of a running process's threads (empty once it is gone)."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            rest = Path(f"/proc/{pid}/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        out[int(tid)] = (int(rest[11]) + int(rest[12])) / tick  # utime, stime: fields 14 and 15
    return out


def run_gmapping(gfs: str, log: str, carmen: str | None, extra: list[str], out: Path) -> dict:
    carmen = Path(carmen) if carmen else carmen_for(log, out)
    gfs_out = out / f"{log}.gfs"
    cmd = [str(Path(gfs).resolve()), "-filename", str(Path(carmen).resolve()), "-outfilename", str(gfs_out.resolve()),
           "-particles", "30", *extra]
    work = out / f"{log}-gfs-cwd"  # it writes rawpath.dat and one file per particle where it runs
    work.mkdir(parents=True, exist_ok=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    log_file = (work / "gfs_nogui.err").open("w+")  # a file, not a pipe: it writes much, and a full pipe stalls it
    p = subprocess.Popen(cmd, cwd=work, stdout=subprocess.DEVNULL, stderr=log_file, text=True)
    loading = None  # the main thread's CPU when the filter thread first shows: its configuration read
    seen: dict[int, float] = {}  # each thread's CPU at its last sample (the filter thread ends before the process)
    while p.poll() is None:
        now = _thread_cpu(p.pid)
        if loading is None and len(now) > 1:
            loading = now.get(p.pid, 0.0)
        seen.update(now)
        time.sleep(0.1)
    log_file.seek(0)
    err = log_file.read()
    log_file.close()
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{err[-2000:]}")
    filter_thread = max((v for t, v in seen.items() if t != p.pid), default=float("nan"))
    own = (loading or 0.0) + filter_thread
    frames = sum(1 for line in gfs_out.open(errors="replace") if line.startswith("FRAME")) if gfs_out.exists() else None
    return {"cpu_s": cpu, "wall_s": wall, "own_cpu_s": own, "loading_cpu_s": loading, "filter_thread_cpu_s": filter_thread,
            "processed_scans": frames, "source": "measured now: " + " ".join(cmd)}


def reference_gmapping(log: str) -> dict | None:
    ref = tomllib.loads((ROOT / "bench" / "report" / "reference.toml").read_text()).get("gmapping_30_whole_log", {})
    r = ref.get(log)
    if r is None:
        return None
    return {"cpu_s": r["CPU (s)"], "own_cpu_s": r.get("own work CPU (s)"), "wall_s": r["wall (s)"],
            "processed_scans": r["processed scans"], "loading_cpu_s": None, "filter_thread_cpu_s": None,
            "source": f"reference figure ({r['measured']}), not rerun: pass --gfs to measure it here"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", nargs="+", default=["intel"], help="registry log names (default: intel)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gfs", help="a gfs_nogui binary: run GMapping here, back to back")
    ap.add_argument("--carmen", help="the CARMEN log GMapping reads (default: the registry's bag written as one)")
    ap.add_argument("--gfs-arg", action="append", default=[], help="an extra argument for gfs_nogui (repeat)")
    ap.add_argument("--json", help="write the figures here as JSON")
    ap.add_argument("--repeat", type=int, default=1, help="pairs per log, interleaved (default 1)")
    ap.add_argument("-p", "--param", action="append", default=[], help="KEY=VALUE for fastslam (repeat)")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        raise SystemExit("speed_vs_gmapping: --repeat must be at least 1")
    from bench.cli.runs import _parse_params  # the CLI's own check, before the long runs
    from bench.errors import ConfigError

    try:
        _parse_params(args.param)
    except ConfigError as e:
        raise SystemExit(f"speed_vs_gmapping: {e}") from None
    os.chdir(ROOT)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for log in args.logs:
            pairs = []
            # the log GMapping reads, written once for all the pairs
            carmen = args.carmen or (str(carmen_for(log, Path(tmp))) if args.gfs else None)
            for k in range(args.repeat):
                row = _pair(args, log, carmen, Path(tmp) / f"{log}-{k}", k)
                rows.append(row)
                pairs.append(row)
            if args.repeat > 1:
                for key, what in (("ratio_own", "GMapping's own work"), ("ratio", "GMapping's process's CPU")):
                    got = [r[key] for r in pairs if r[key] is not None]
                    if got:
                        print(f"{log}: median ratio to {what} over {len(got)} pairs {statistics.median(got):.2f}x "
                              f"(pairs: {', '.join(f'{g:.2f}x' for g in got)})")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


def _pair(args, log: str, carmen: str | None, out: Path, k: int) -> dict:
    """One pair, ours then GMapping's (or the stored figure), printed and returned as a row."""
    ours = run_ours(log, args.seed, out, tuple(args.param))
    gm = run_gmapping(args.gfs, log, carmen, args.gfs_arg, out) if args.gfs else reference_gmapping(log)
    row = {"log": log, "seed": args.seed, "pair": k, "params": list(args.param), "fastslam": ours, "gmapping": gm,
           "ratio": ours["cpu_s"] / gm["cpu_s"] if gm else None,
           "ratio_own": ours["cpu_s"] / gm["own_cpu_s"] if gm and gm.get("own_cpu_s") else None}
    _print_pair(row, args.seed)
    return row


def _print_pair(row: dict, seed: int) -> None:
    log, ours, gm = row["log"], row["fastslam"], row["gmapping"]
    name = "fastslam" + (f"[{','.join(row['params'])}]" if row["params"] else "")
    print(f"{log}: fastslam-bench slam -e {name} (seed {seed}): {ours['cpu_s']:.1f} CPU s for the whole command "
          f"({ours['update_cpu_s']:.1f} s in its {ours['processed_scans']} updates), {ours['wall_s']:.1f} s wall, "
          f"relation error {ours['rel_trans_mean']:.4f} m, {ours['rel_rot_mean']:.2f} deg")
    if gm:
        print(f"{log}: GMapping, 30 particles: {gm['cpu_s']:.1f} CPU s, {gm['wall_s']:.1f} s wall ({gm['source']})")
        if row["ratio_own"] is not None:
            how = (f"its set-up {gm['loading_cpu_s'] or 0:.1f} s, its filter thread {gm['filter_thread_cpu_s']:.1f} s, "
                   if gm.get("filter_thread_cpu_s") is not None else "")
            print(f"{log}: GMapping's own work {gm['own_cpu_s']:.1f} CPU s ({how}{gm['processed_scans']} processed "
                  f"scans; the rest is gfs_nogui's main thread polling)")
            print(f"{log}: ratio {row['ratio_own']:.2f}x GMapping's own work, {row['ratio']:.2f}x its process's CPU")
        else:
            print(f"{log}: ratio {row['ratio']:.2f}x GMapping's CPU time for the whole log")
    else:
        print(f"{log}: no GMapping figure for this log: pass --gfs to measure one")


if __name__ == "__main__":
    sys.exit(main())
