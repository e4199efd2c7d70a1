"""How many likelihood evaluations the scan matcher spends per particle and update, and on what.

    python scripts/match_evaluations.py intel --start 3000 --updates 20
    python scripts/match_evaluations.py scene_1 -e fastslam-pso --updates 10 --json

Runs the estimator (30 particles unless ``-p particles=N``) through the first ``--start`` frames as
usual, then replays the matcher of the next ``--updates`` filter updates with numba's JIT off for
its control flow (``kernels.scoring.scan_match``, its levels and climbs) and counts every call of
the likelihood (``score_one``, itself compiled). Each replayed update is checked against the compiled
matcher on the same arguments: the matches must be equal, or the script fails. Per particle and
update it prints:

- the evaluations by model (scored beams, window in cells, sigma): on recorded data the first level
  (30 beams, a 4-cell window), the middle ones (30 beams, 3 cells) and the last one (90 beams);
- the share of them the climb's bound stopped early (``score_one``'s ``bound``);
- the net moves of the climbs at each step size, and the share that used every allowed move;
- the distinct (window, end-point cell) pairs the evaluations read, and the beams read per pair
  (every beam of an evaluation the bound stopped counted): what a per-cell cache could share;
- how far the matches moved from the matcher's start poses (m, rad).

The loop search's re-match goes through the same matcher and is counted with it. The proposal's
evaluations are not (``proposal_samples`` scored beams each, per particle and update).
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# the matcher's helpers that are compiled without Python wrappers: the replay calls their Python
# versions (the motion model's kernels it calls compiled, as they have wrappers)
_PY_HELPERS = ("_levels", "_climb", "_clamp_pose", "_wrap")


def measure(ref: str, estimator: str = "fastslam", seed: int = 0, start: int = 0, updates: int = 10,
            params: dict | None = None, sensor: str | None = None) -> dict:
    """The counts for ``updates`` filter updates after frame ``start`` (see the module's docstring)."""
    from numba import njit

    import algorithms.kernels.scoring as sc
    from algorithms import ESTIMATORS
    from bench.data.sources import open_dataset

    from bench.run.specs import nest_params

    ds = open_dataset(ref, seed=seed, sensor=sensor)
    params = {"particles": 30, **(params or {})}
    est = ESTIMATORS.create(estimator, **nest_params(params))  # as `fastslam-bench slam -p` builds it
    est.reset(ds.setup(), np.random.default_rng(seed))
    frames = iter(ds.frames())
    k = 0
    for f in itertools.islice(frames, start):
        est.step(f)
        k += 1

    score = njit(fastmath=True)(sc.score_one.py_func)  # the same likelihood, callable from Python
    evals: Counter = Counter()
    stopped: Counter = Counter()
    cells: set = set()
    moves: dict = {}
    state = {"beams": 0, "particles": 0, "mismatch": 0, "dxy": [], "dth": [], "max_iter": 0}

    def counting(pool, table, p, x, y, th, ranges, ca, sa, bidx, mp, want_log, bound):
        r = score(pool, table, p, x, y, th, ranges, ca, sa, bidx, mp, want_log, bound)
        key = (len(bidx), int(mp[sc.WIN]), round(float(mp[sc.SIGMA]), 4))
        evals[key] += 1
        if r[3] < 0:
            stopped[key] += 1
        c, s = math.cos(th), math.sin(th)
        res, ox, oy = mp[sc.RES], mp[sc.OX], mp[sc.OY]
        rr = ranges[bidx]
        ok = (rr < mp[sc.MAXR]) & (rr >= mp[sc.MINR])  # (NaN fails both) the beams score_one scores
        b = bidx[ok]
        rr = rr[ok]
        state["beams"] += len(b)
        ci = np.floor((y + rr * (s * ca[b] + c * sa[b]) - oy) / res).astype(np.int64)
        cj = np.floor((x + rr * (c * ca[b] - s * sa[b]) - ox) / res).astype(np.int64)
        cells.update(zip([p] * len(b), [key[1]] * len(b), ci.tolist(), cj.tolist()))
        return r

    climb_py = sc._climb.py_func

    def climb(*a):
        out = climb_py(*a)
        bx, by, bt, sxy, sth, max_iter = a[3], a[4], a[5], a[14], a[15], a[16]
        dt = abs(math.remainder(out[2] - bt, 2 * math.pi))
        n = int(round((abs(out[0] - bx) + abs(out[1] - by)) / sxy + dt / sth))
        moves.setdefault(round(float(sxy), 6), []).append(n)
        state["max_iter"] = max(state["max_iter"], int(max_iter))
        return out

    compiled = sc.scan_match
    match_py = compiled.py_func

    def replay(*a):
        a = list(a)
        ref_out = compiled(*[x.copy() if isinstance(x, np.ndarray) else x for x in a])
        mine = match_py(*a)
        if not all(np.array_equal(u, v) for u, v in zip(ref_out, mine)):
            state["mismatch"] += 1
        start_poses = a[2]
        state["particles"] += start_poses.shape[0]
        d = ref_out[0] - start_poses
        state["dxy"].extend(np.hypot(d[:, 0], d[:, 1]).tolist())
        state["dth"].extend(np.abs(np.remainder(d[:, 2] + math.pi, 2 * math.pi) - math.pi).tolist())
        return ref_out

    saved = {name: getattr(sc, name) for name in ("score_one", "scan_match", *_PY_HELPERS)}
    try:
        sc.score_one = counting
        for name in _PY_HELPERS:
            setattr(sc, name, getattr(sc, name).py_func)
        sc._climb = climb
        sc.scan_match = replay
        done = 0
        u0 = est.updates
        for f in frames:
            est.step(f)
            k += 1
            done = est.updates - u0
            if done >= updates:
                break
    finally:
        for name, fn in saved.items():
            setattr(sc, name, fn)
    n = max(1, state["particles"])
    total = sum(evals.values())
    cap = state["max_iter"]
    return {
        "dataset": str(ref), "estimator": estimator, "seed": seed, "start": start, "updates": done,
        "frames_read": k, "particle_updates": state["particles"],
        "evaluations_per_particle_update": total / n,
        "by_model": [{"beams": b, "window": w, "sigma": s, "evaluations": evals[(b, w, s)] / n,
                      "stopped_by_bound": stopped[(b, w, s)] / max(1, evals[(b, w, s)])}
                     for (b, w, s) in sorted(evals, key=lambda t: (-t[1], t[0], -t[2]))],
        "stopped_by_bound": sum(stopped.values()) / max(1, total),
        "distinct_cells_per_particle_update": len(cells) / n,
        "beams_per_distinct_cell": state["beams"] / max(1, len(cells)),
        "climbs": [{"step_xy": s, "climbs": len(v), "mean_moves": float(np.mean(v)),
                    "used_every_move": float(np.mean(np.array(v) >= cap)) if cap else 0.0}
                   for s, v in sorted(moves.items(), reverse=True)],
        "max_moves_per_climb": cap,
        "match_shift_m": float(np.mean(state["dxy"])) if state["dxy"] else 0.0,
        "match_turn_rad": float(np.mean(state["dth"])) if state["dth"] else 0.0,
        "replay_mismatches": state["mismatch"],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", help="scene name, registry log (intel, aces), or a log / bag path")
    ap.add_argument("-e", "--estimator", default="fastslam")
    ap.add_argument("-p", "--param", action="append", default=[],
                    help="KEY=VALUE for the estimator (repeat; optimiser.KEY=VALUE for its optimiser), as slam -p")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sensor", default=None, help="a scene's sensor (e.g. lidar-2d); logs have their own")
    ap.add_argument("--start", type=int, default=0, help="frames run as usual before the counted updates")
    ap.add_argument("--updates", type=int, default=10, help="filter updates counted")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.updates < 1 or args.start < 0:
        raise SystemExit("match_evaluations: need --updates >= 1 and --start >= 0")
    from algorithms.registry import RegistryError
    from bench.cli.runs import _parse_params
    from bench.errors import BenchError

    try:
        r = measure(args.dataset, args.estimator, args.seed, args.start, args.updates, _parse_params(args.param),
                    args.sensor)
    except (BenchError, RegistryError, ValueError) as e:  # a bad dataset, estimator or setting: one line
        print(f"match_evaluations: error: {e}", file=sys.stderr)
        return 2
    if r["replay_mismatches"]:
        print(f"match_evaluations: the replayed matcher differs from the compiled one in {r['replay_mismatches']} "
              "calls", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    from tabulate import tabulate

    print(f"{r['dataset']}, {r['estimator']}, seed {r['seed']}: {r['updates']} updates after frame {r['start']}, "
          f"{r['particle_updates']} particle updates (the replay matched the compiled matcher in every one)")
    print(f"likelihood evaluations per particle and update: {r['evaluations_per_particle_update']:.1f}, "
          f"{100 * r['stopped_by_bound']:.0f} % stopped by the climb's bound")
    print(tabulate([[m["beams"], m["window"], m["sigma"], f"{m['evaluations']:.1f}",
                     f"{100 * m['stopped_by_bound']:.0f} %"] for m in r["by_model"]],
                   headers=["scored beams", "window (cells)", "sigma (m)", "evaluations", "stopped"]))
    print(tabulate([[c["step_xy"], c["climbs"], f"{c['mean_moves']:.2f}", f"{100 * c['used_every_move']:.0f} %"]
                    for c in r["climbs"]],
                   headers=["climb step (m)", "climbs", "net moves", f"used all {r['max_moves_per_climb']}"]))
    print(f"distinct (window, end cell) read per particle and update: {r['distinct_cells_per_particle_update']:.0f} "
          f"({r['beams_per_distinct_cell']:.1f} beam reads per cell, every beam of a stopped evaluation counted)")
    print(f"the matches moved {r['match_shift_m']:.3f} m and {r['match_turn_rad']:.4f} rad from their start poses")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
