"""CLI commands for estimators, single runs, suites and evaluation (registered into bench.cli).
Libraries are imported inside the commands that use them, so that building the parser (which every
command does, ``--help`` included) loads none of them (tests/run/test_cli_imports.py)."""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

from bench.errors import BenchError, ConfigError, check_writable
from bench.schema import header


def _plugins(args):
    from bench.run import load_plugin

    for p in getattr(args, "plugin", None) or []:
        load_plugin(p)
    return tuple(getattr(args, "plugin", None) or [])


def _estimator_rows():
    from algorithms import ESTIMATORS, OPTIMISERS

    rows = []
    for kind, reg in (("estimator", ESTIMATORS), ("optimiser", OPTIMISERS)):
        for e in reg.entries():
            rows.append({
                "kind": kind, "name": e.name, "description": e.description,
                "needs": sorted(getattr(e.cls, "needs", [])) if kind == "estimator" else [],
                "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in e.defaults().items()},
            })
    return json.loads(json.dumps(rows, default=str))  # as the cache gives them back


def cmd_estimators(args):
    if getattr(args, "plugin", None):  # a plugin file is imported every time: no cache
        _plugins(args)
        rows = _estimator_rows()
    else:  # the built-ins and the installed packages' entry points: answered from the listing cache
        from bench.listing_cache import cached_listing, content_key, estimator_files, import_path_folders

        rows = cached_listing("estimators", content_key(estimator_files(), import_path_folders()), _estimator_rows)
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
        return
    for kind in ("estimator", "optimiser"):
        print(f"\n{kind}s:")
        for r in rows:
            if r["kind"] != kind:
                continue
            needs = f"  [needs: {', '.join(r['needs'])}]" if r["needs"] else ""
            print(f"  {r['name']:<24} {r['description']}{needs}")
            if args.verbose and r["params"]:
                for k, v in r["params"].items():
                    print(f"      {k} = {v}")
    if not args.verbose:
        print("\n(-v lists every parameter with its default)")


def _parse_params(items):
    out = {}
    for it in items or []:
        k, eq, v = it.partition("=")
        if not eq or not k:
            raise ConfigError(f"--param {it!r}: write KEY=VALUE")
        out[k.strip()] = v.strip()
    return out


def _check_counts(args):
    """Options that would give a misleading run rather than an error: refuse them up front."""
    mf = getattr(args, "max_frames", None)
    if mf is not None and mf < 1:
        raise ConfigError(f"--max-frames {mf}: give a number of frames >= 1 (omit it for the whole dataset)")
    tl = getattr(args, "time_limit", None)
    if tl is not None and not tl >= 0:
        raise ConfigError(f"--time-limit {tl:g}: give seconds >= 0 (0: no limit)")
    jobs = getattr(args, "jobs", None)
    if jobs is not None and jobs < 1:
        raise ConfigError(f"--jobs {jobs}: give a number of processes >= 1 (omit it for all cores)")
    top = getattr(args, "profile", None)
    if top is not None and top < 1:
        raise ConfigError(f"--profile {top}: give a number of functions to list >= 1 (--profile alone: 15)")


def _check_estimator(name, params):
    """Build the estimator's configuration and its optimiser's now, so a bad name or value is an
    error before any work is done, not a failed run."""
    from algorithms import ESTIMATORS, OPTIMISERS

    from bench.run.specs import nest_params

    est = ESTIMATORS.create(name, **nest_params(params))
    cfg = getattr(est, "config", None)
    opt = getattr(cfg, "optimiser", None)
    if isinstance(opt, str):
        OPTIMISERS.create(opt, **(getattr(cfg, "optimiser_params", None) or {}))


def _spec_for(args):
    from bench.run.specs import DataSpec, RunSpec, parse_estimator

    _check_counts(args)
    if args.sensor:
        from bench.data.sensors import get_profile

        get_profile(args.sensor)
    if args.noise:
        from bench.data.sensors import NoiseModel

        NoiseModel.parse(args.noise)
    name, inline = parse_estimator(args.estimator)
    params = {**inline, **_parse_params(args.param)}
    ref = str(args.dataset)
    from bench.data.sources import check_dataset_ref

    check_dataset_ref(ref)
    p = Path(ref)
    from bench.cli import _bag_kwargs
    from bench.data.readers import check_options, reader_for
    from bench.data.sources import dataset_kind

    kind = dataset_kind(p)
    from bench.data.sources import _registry_name

    named = _registry_name(ref)  # a public log by name: its runs are keyed on the name, not a cache path
    reader = reader_for(Path(named + ".bag") if named else p)
    opts = check_options(ref, reader, _bag_kwargs(args), ConfigError)
    for k in (reader.path_options if reader else ()):
        if k in opts:
            opts[k] = str(Path(opts[k]).resolve())
    ds = DataSpec(kind=kind, ref=ref if kind == "scene" or named else str(p.resolve()), sensor=args.sensor, noise=args.noise,
                  odom_noise=args.odom_noise, max_frames=args.max_frames, resolution=args.resolution,
                  options=tuple(sorted(opts.items())))
    from algorithms import ESTIMATORS

    from bench.run.specs import normalise_params

    params = normalise_params(ESTIMATORS.get(name), params)  # fails early on a bad parameter
    _check_estimator(name, params)
    return RunSpec(suite="slam", experiment="slam", estimator=name, params=tuple(sorted(params.items())), data=ds,
                   seed=args.seed, time_limit=args.time_limit or 0.0)


# the metrics a single run prints, from the result schema (label and unit in one place)
SLAM_PRINTS = ("ate_rmse", "ate_se2_rmse", "ate_max", "final_error", "odom_final_error", "rpe_trans_rmse", "rpe_rot_rmse",
               "iou", "iou_tol1", "iou_own", "landmark_rmse", "nees_mean", "rel_trans_mean", "rel_trans_std", "rel_rot_mean",
               "rel_rot_std", "ess_frac_mean", "distinct_frac_mean", "resample_rate", "mapping_s", "cpu_ms_per_scan",
               "step_median_ms", "step_max_ms", "run_peak_mb", "map_mb")


def cmd_slam(args):
    from bench.run.signals import exit_code, handling

    try:
        with handling():  # SIGINT and SIGTERM: exit 130 / 143 with nothing half-written
            return _slam(args)
    except KeyboardInterrupt as e:
        print(f"fastslam-bench: interrupted ({e or 'SIGINT'}): no run was recorded", file=sys.stderr)
        return exit_code(e)


def _slam(args):
    from bench.run import ResultStore, execute

    plugins = _plugins(args)
    spec = _spec_for(args)
    out = Path(args.output or f"results/slam/{spec.data.label}-{spec.estimator}-s{spec.seed}")
    check_writable(out, "results folder")
    from bench.cli import precompile
    from bench.run.execution import open_run_dataset

    helper = precompile.start(spec.estimator)  # a first run: the matcher's kernels compile on the other core
    try:
        ds = open_run_dataset(spec)  # a bad dataset is refused here, in one line, before a run is recorded
    except BaseException:
        precompile.abandon(helper)
        raise
    print(f"running {spec.name} on {spec.data.label} (seed {spec.seed}) ...", file=sys.stderr)
    from bench.run.execution import warm_up

    # the kernels this configuration on this sensor can call (None: the estimator cannot say): the
    # others of its family's list are not compiled (scene_1's default run calls neither the sampled
    # proposal nor the blind-direction fusion, 4.9 of its 20 s of serial compile)
    only = precompile.needed(spec, ds)
    if helper is not None:
        if only is not None:
            precompile.skip(helper, set(precompile.signatures(spec.estimator)) - only)
        print(f"compiling the numba kernels of {spec.estimator} on two cores: once per install, cached for later "
              "runs ...", file=sys.stderr, flush=True)
    precompile.finish(helper, spec.estimator, only=only, idle=_late_imports)
    if only is not None:  # loaded from the cache now; a run whose first frames do not reach one has it
        if helper is None and precompile.cold() and precompile.signatures(spec.estimator):
            print(f"compiling the numba kernels of {spec.estimator}: once per install, cached for later runs ...",
                  file=sys.stderr, flush=True)  # one core: here, before the run
        precompile.prepare(spec.estimator, only)
    # only this estimator's kernels, on this run's own data when it named them; says so when it compiles
    warm_up([spec], announce=True, dataset=ds if only is not None else None)
    prof = None
    if args.profile:
        import cProfile

        prof = cProfile.Profile()
        prof.enable()
    try:
        payload = execute(spec, plugins=plugins, dataset=ds)
    finally:
        if prof is not None:
            prof.disable()
    rec = payload["record"]
    store = ResultStore(out)
    from bench.run import code_version
    from bench.run.signals import critical

    cv = code_version(plugins)
    rid = spec.run_id(cv)
    try:
        with critical():
            store.write(rid, spec, payload, code=cv)
            if "final" in payload:  # the picture too, before a signal is taken: the run folder is whole
                png = _run_picture(out / "runs" / rid / "map.png", spec, ds, payload, rec)
            if prof is not None:
                prof.dump_stats(out / "runs" / rid / "profile.pstats")
    except KeyboardInterrupt:
        store.remove_own_temporary()
        raise
    if args.json:
        print(json.dumps({k: v for k, v in rec.items()}, indent=2, default=str))
    else:
        from tabulate import tabulate

        rows = [[header(k), f"{rec[k]:.4g}" if isinstance(rec.get(k), float) else rec.get(k)] for k in SLAM_PRINTS
                if rec.get(k) is not None and not (isinstance(rec.get(k), float) and math.isnan(rec[k]))]
        print(tabulate([["run", rec["run"]], ["dataset", rec["dataset"]], ["frames", rec.get("frames")],
                        ["status", rec["status"]]] + rows, tablefmt="plain"))
        print(f"artefacts: {out / 'runs' / rid}")
    if "final" in payload and not args.json:
        print(f"map: {png}")
    if prof is not None:
        _print_profile(prof, args.profile, out / "runs" / rid / "profile.pstats", sys.stderr if args.json else sys.stdout)
    if rec["status"] == "failed":
        print(f"fastslam-bench: error: run failed: {rec['error']}", file=sys.stderr)
        return 1
    if rec["status"] == "skipped":
        print(f"fastslam-bench: skipped: {rec['error']}", file=sys.stderr)
        return 1
    return 0


def profile_rows(prof, top: int) -> tuple[list, float]:
    """The ``top`` functions of a cProfile profile by their own time (a numba kernel is one call: its
    whole time is its own), as rows (name, calls, seconds, share of the whole, ms per call), and the
    whole profiled time. A function of this project is named by its module path, any other by its
    file's name; the rest is summed into one row."""
    import pstats
    import re

    root = Path(__file__).resolve().parents[2]
    st = pstats.Stats(prof).stats
    total = sum(v[2] for v in st.values()) or 1e-12
    rows = []
    for (fname, _line, func), (_cc, nc, tt, _ct, _callers) in st.items():
        where = ""
        if fname != "~":  # "~": a built-in (its name says what it is)
            path = Path(fname)
            try:
                parts = path.resolve().relative_to(root).with_suffix("").parts
            except (ValueError, OSError):
                parts = ()
            where = ".".join(parts) if parts and parts[0] in ("algorithms", "bench", "scenes") else path.stem
        rows.append((f"{where}.{func}" if where else re.sub(r" at 0x[0-9a-f]+", "", func), nc, tt))
    rows.sort(key=lambda r: -r[2])
    out = [[n, c, t, t / total, 1e3 * t / max(c, 1)] for n, c, t in rows[:top]]
    rest = rows[top:]
    if rest:
        t = sum(r[2] for r in rest)
        out.append([f"the other {len(rest)} functions", sum(r[1] for r in rest), t, t / total, float("nan")])
    return out, total


def _print_profile(prof, top, path, stream):
    from tabulate import tabulate

    rows, total = profile_rows(prof, top)
    print(f"\nwhere the run's {total:.2f} s went (the profiler's own time included; numba kernels are one call "
          f"each):", file=stream)
    print(tabulate([[n, c, f"{t:.3f}", f"{100 * s:.1f} %", "" if m != m else f"{m:.3g}"] for n, c, t, s, m in rows],
                   headers=["function", "calls", "own time (s)", "share", "ms per call"], tablefmt="simple"),
          file=stream)
    print(f"profile: {path} (python -m pstats, snakeviz)", file=stream)


def _duration(seconds: float) -> str:
    """A wall time as a person reads it: '48.2 s', '6 min 43 s', '1 h 02 min'."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    m, sec = divmod(int(round(seconds)), 60)
    if m < 60:
        return f"{m} min {sec} s"
    h, m = divmod(m, 60)
    return f"{h} h {m:02d} min"


def _late_imports():
    """What storing a run (pandas, for its diagnostics) and drawing its map (matplotlib) import:
    done while a first run waits for its helper."""
    import pandas  # noqa: F401

    import bench.report.plots  # noqa: F401


def _run_picture(path, spec, ds, payload, rec):
    """map.png beside the run's artefacts: what a user looks at first."""
    from bench.report.plots import plot_run_map

    prob, mspec = payload.get("map", (None, None))
    score = ""
    if isinstance(rec.get("ate_rmse"), float) and math.isfinite(rec["ate_rmse"]):
        score = f": ATE {rec['ate_rmse']:.3f} m"
    elif isinstance(rec.get("rel_trans_mean"), float) and math.isfinite(rec["rel_trans_mean"]):
        score = f": relation error {rec['rel_trans_mean']:.3f} m, {rec.get('rel_rot_mean', math.nan):.2f} deg"
    lms = ds.landmarks if getattr(ds, "landmarks", None) is not None and not ds.has_scans else None
    graph = payload.get("pose_graph") or {}
    return plot_run_map(path, prob, mspec, payload["final"], gt=payload.get("gt"), odom=ds.odom, landmarks=lms,
                        loops=graph.get("loops"), title=f"{spec.name} on {spec.data.label}, seed {spec.seed}{score}")


def cmd_run(args):
    from bench.run import load_results, run_specs
    from bench.run.specs import load_suite

    _check_counts(args)
    plugins = _plugins(args)
    suite = load_suite(args.suite)
    specs = suite.runs
    if args.max_frames or args.seeds:
        import dataclasses

        try:
            seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else None
        except ValueError:
            raise ConfigError(f"--seeds {args.seeds!r}: give comma-separated integers, e.g. 0,1,2") from None
        specs = [dataclasses.replace(s, data=dataclasses.replace(s.data, max_frames=args.max_frames or s.data.max_frames))
                 for s in specs if seeds is None or s.seed in seeds]
        if not specs:
            have = sorted({s.seed for s in suite.runs})
            raise ConfigError(f"--seeds {args.seeds}: no run of suite {suite.name} has these seeds (its seeds: "
                              f"{', '.join(map(str, have))})")
    out = Path(args.output or f"results/{suite.name}")
    check_writable(out, "results folder")
    report_dir = Path(args.report) if args.report else out / "report"  # the committed reports/ only on request
    if not args.no_report:
        check_writable(report_dir, "report folder")
    from bench.run import unique_specs

    unique, dup = unique_specs(specs, plugins)
    print(f"suite {suite.name}: {len(unique)} runs" + (f" ({dup} duplicate{'s' if dup != 1 else ''} merged)" if dup else "") + f" -> {out}",
          file=sys.stderr)
    from bench.run.signals import exit_code, handling

    if not args.scheduler and (args.jobs is None or args.jobs > 1):
        # a cold compile cache: the listed kernels of the suite's estimators on two processes, as a
        # first slam does, before the suite's warm-up (which then loads them) and its workers
        from bench.cli import precompile

        precompile.compile_listed(sorted({s.estimator for s in unique}),
                                  announce="compiling the numba kernels of {names} on two cores: once per install, "
                                           "cached for later runs ...")
    import time

    t0 = time.perf_counter()
    try:
        with handling():  # SIGINT and SIGTERM: the workers are stopped, finished runs kept, exit 130 / 143
            summary = run_specs(unique, out, jobs=args.jobs, scheduler=args.scheduler, progress=not args.quiet,
                                plugins=plugins, retry_failed=args.retry_failed)
    except KeyboardInterrupt as e:
        done = len(list((out / "runs").glob("*/record.json"))) if (out / "runs").exists() else 0
        print(f"fastslam-bench: interrupted ({e or 'SIGINT'}); {done} finished runs are kept in {out}: run again to resume",
              file=sys.stderr)
        return exit_code(e)
    already = f"{summary['skipped_done']} already done"
    if summary["failed_done"]:
        already += f" ({summary['failed_done']} of them failed or timed out: --retry-failed runs them again)"
    retried = f", {summary['retried']} retried" if summary["retried"] else ""
    print(f"done in {_duration(time.perf_counter() - t0)}: {summary['ok']} ok, {summary['failed']} failed, "
          f"{summary['timeout']} timed out, {summary['skipped']} skipped{retried}, {already}", file=sys.stderr)
    df = load_results(out)
    _print_failures(df, out)
    if not args.quiet:
        _print_summary(df)
    if not args.no_report:
        from bench.report import render_report

        rep = render_report(out, report_dir, title=f"fastslam-bench: {suite.name} suite",
                            suite_description=suite.description)
        print(f"report: {rep['markdown']} and {rep['html']}", file=sys.stderr)
    gone = summary.get("unavailable") or {}
    if gone:  # the last line: which logs were skipped, why, and how to get them
        from bench.data.registry import ENV_MIRROR

        print(f"skipped {len(gone)} log{'s' if len(gone) > 1 else ''} not available here ({'; '.join(gone.values())}); "
              f"fetch {'them' if len(gone) > 1 else 'it'} with `fastslam-bench data fetch {' '.join(gone)}` where there is "
              f"a network, or set {ENV_MIRROR} to a mirror, then run again", file=sys.stderr)
    return 0


def _print_failures(df, out, show: int = 5):
    """Which runs of the folder failed or timed out, and why: the first ``show`` on stderr, one line
    each with where its traceback is, then how many more."""
    if df.empty or "status" not in df:
        return
    bad = df[df["status"].isin(("failed", "timeout", "damaged"))]
    for _, r in bad.head(show).iterrows():
        tb = Path(out) / "runs" / str(r.get("run_id")) / "traceback.txt"
        where = f" (traceback: {tb})" if tb.exists() else ""
        err = str(r.get("error") or "").splitlines()[0][:300] if r.get("error") else r["status"]
        print(f"{r['status']}: {r['run']} on {r['dataset']}, seed {r['seed']}: {err}{where}", file=sys.stderr)
    if len(bad) > show:
        print(f"... and {len(bad) - show} more {'is' if len(bad) - show == 1 else 'are'} failed or timed out "
              f"(the error column of the report's results.csv)", file=sys.stderr)


def _print_summary(df):
    if df.empty:
        return
    cols = [c for c in ("ate_rmse", "rel_trans_mean", "iou", "mapping_s") if c in df]
    ok = df[df["status"] == "ok"]
    if ok.empty or not cols:
        return
    g = ok.groupby(["dataset", "run"])[cols].mean().reset_index()
    from tabulate import tabulate

    print(tabulate(g, headers="keys", showindex=False, floatfmt=".4g"))


def _associate(t_ref, t_est, max_diff):
    import numpy as np

    if len(t_ref) == len(t_est) and np.allclose(t_ref, t_est, atol=max_diff):
        return np.arange(len(t_ref)), np.arange(len(t_est))
    from bench.data.formats import nearest_stamps

    idx, off = nearest_stamps(t_ref, t_est)
    ok = off <= max_diff
    return idx[ok], np.nonzero(ok)[0]


def cmd_evaluate(args):
    import numpy as np
    from tabulate import tabulate

    from bench.score import metrics as M
    from bench.data.formats import read_map, read_tum

    from bench.data.rosbag import is_bag, read_bag_trajectory

    def traj(f):  # a TUM file, or a bag: a SLAM system's /tf (map -> odom -> base) or a /ground_truth topic
        return read_bag_trajectory(f) if is_bag(Path(f)) else read_tum(f)

    if bool(args.ref_map) != bool(args.est_map):
        raise ConfigError("--ref-map and --est-map: give both (the map IoU compares the two), or neither")
    if args.delta_unit == "frames" and not (args.delta >= 1 and float(args.delta).is_integer()):
        raise ConfigError(f"--delta {args.delta:g}: give a whole number of frames >= 1 (or --delta-unit m)")
    if args.delta_unit == "m" and not args.delta > 0:
        raise ConfigError(f"--delta {args.delta:g}: give metres > 0")
    if not args.max_diff >= 0:
        raise ConfigError(f"--max-diff {args.max_diff:g}: give seconds >= 0")
    t_ref, ref = traj(args.reference)
    t_est, est = traj(args.estimate)
    i, j = _associate(t_ref, t_est, args.max_diff)
    if len(i) < 2:
        raise BenchError(f"{args.estimate}: fewer than 2 poses match {args.reference} by timestamp (max diff {args.max_diff} s)")
    ref, est = ref[i], est[j]
    out = {"poses": int(len(i)), "alignment": args.align}
    a = M.ate(ref, est, alignment=args.align)
    out["ate"] = {**a.stats, "unit": a.unit}
    for part in ("translation", "rotation"):
        r = M.rpe(ref, est, delta=args.delta if args.delta_unit == "m" else int(args.delta), unit=args.delta_unit, part=part)
        out[f"rpe_{part}"] = {**r.stats, "unit": r.unit, "delta": args.delta, "delta_unit": args.delta_unit}
    if args.ref_map and args.est_map:
        gt, s1 = read_map(args.ref_map)
        em, s2 = read_map(args.est_map)
        if s1 != s2:
            raise BenchError(f"{args.est_map}: map geometry differs from {args.ref_map} ({s2} vs {s1})")
        occ = np.nan_to_num(gt, nan=0.0) > 0.5
        out["map_iou"] = M.map_iou(em, occ)
        out["map_iou_tol1"] = M.map_iou(em, occ, tolerance=1)
    if args.json:
        print(json.dumps(out, indent=2))
        return
    rows = []
    for k in ("ate", "rpe_translation", "rpe_rotation"):
        s = out[k]
        rows.append([k, s["unit"]] + [f"{s[x]:.6g}" for x in ("rmse", "mean", "median", "std", "min", "max")])
    print(f"{out['poses']} matched poses, alignment {args.align}")
    print(tabulate(rows, headers=["metric", "unit", "rmse", "mean", "median", "std", "min", "max"]))
    if "map_iou" in out:
        print(f"map IoU {out['map_iou']:.4f} (1-cell tolerance {out['map_iou_tol1']:.4f})")


def cmd_report(args):
    from bench.report import render_report

    if args.output:
        check_writable(Path(args.output), "report folder")
    rep = render_report(args.results, args.output, title=args.title)
    print(f"wrote {rep['markdown']} and {rep['html']} ({rep['figures']} figures)")


def cmd_compile(args):
    """Fill the compile cache ahead of the first run (an install step, a container image, a CI
    cache): the listed kernels on two processes as a first ``slam`` would, then every warm-up."""
    import time

    from bench.cli import precompile
    from bench.run.execution import ALL_BUILTIN, warm_up
    from bench.run.specs import DataSpec, RunSpec

    _plugins(args)  # a plugin's estimators can be named, and their kernels compiled too
    if args.estimator:
        from algorithms import ESTIMATORS

        for name in args.estimator:
            ESTIMATORS.get(name)  # an unknown name is refused here, in one line
        names = list(dict.fromkeys(args.estimator))
    else:
        names = list(dict.fromkeys(name for name, _ in ALL_BUILTIN))
    t0 = time.perf_counter()
    print(f"compiling the numba kernels of {', '.join(names)} ...", file=sys.stderr, flush=True)
    precompile.compile_listed(names)
    if args.estimator:
        warm_up([RunSpec(suite="", experiment="", estimator=n, params=(), data=DataSpec(kind="scene", ref="scene_1"),
                         seed=0) for n in names])
    else:
        warm_up(None)  # every built-in family, the beam model's variant included
    from algorithms import kernels

    where = kernels.CACHE_DIR or os.environ.get("NUMBA_CACHE_DIR") or "numba's default location"
    print(f"kernels ready in {time.perf_counter() - t0:.1f} s (cache: {where})", file=sys.stderr)
    return 0


def add_parsers(sub):
    sp = sub.add_parser("compile", help="compile the numba kernels into the cache ahead of the first run")
    sp.add_argument("--estimator", "-e", action="append", help="only this estimator's (repeat; default: every built-in)")
    sp.add_argument("--plugin", action="append", help="a .py file or module that registers estimators/optimisers")
    sp.set_defaults(func=cmd_compile)

    sp = sub.add_parser("estimators", help="list the registered estimators and pose optimisers")
    sp.add_argument("--json", action="store_true")
    sp.add_argument("-v", "--verbose", action="store_true", help="list parameters and defaults")
    sp.add_argument("--plugin", action="append", help="a .py file or module that registers more")
    sp.set_defaults(func=cmd_estimators)

    sp = sub.add_parser("slam", help="run one estimator once on a dataset; print metrics, write artefacts")
    sp.add_argument("dataset", help="scene name or .toml, dataset .npz, or CARMEN log")
    sp.add_argument("--estimator", "-e", required=True, help="registered name, e.g. fastslam-pso or 'fastslam[particles=50]'")
    sp.add_argument("--param", "-p", action="append", help="KEY=VALUE (repeat); optimiser.KEY=VALUE for the optimiser")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--sensor")
    sp.add_argument("--noise")
    sp.add_argument("--odom-noise", type=float, default=1.0)
    sp.add_argument("--max-frames", type=int)
    sp.add_argument("--resolution", type=float, default=0.05, help="map resolution for CARMEN logs and ROS bags (m)")
    from bench.cli import bag_opts

    bag_opts(sp)
    sp.add_argument("--time-limit", type=float, help="seconds")
    sp.add_argument("--plugin", action="append", help="a .py file or module that registers estimators/optimisers")
    sp.add_argument("-o", "--output", help="results folder (default results/slam/...)")
    sp.add_argument("--json", action="store_true")
    sp.add_argument("--profile", type=int, nargs="?", const=15, metavar="TOP",
                    help="profile the run: print the TOP functions (default 15) by their own time and keep "
                         "profile.pstats beside the artefacts")
    sp.set_defaults(func=cmd_slam)

    sp = sub.add_parser("run", help="run a suite (default: paper) in parallel and render its report")
    sp.add_argument("suite", nargs="?", default="paper", help="suite name (bench/suites/NAME.toml) or path")
    sp.add_argument("--jobs", "-j", type=int, help="parallel processes (default: all cores)")
    sp.add_argument("--scheduler", help="dask.distributed scheduler address (tcp://host:8786)")
    sp.add_argument("-o", "--output", help="results folder (default results/SUITE)")
    sp.add_argument("--report", help="report folder (default RESULTS/report; --report reports/SUITE replaces the committed one)")
    sp.add_argument("--no-report", action="store_true")
    sp.add_argument("--max-frames", type=int, help="truncate every dataset (quick looks)")
    sp.add_argument("--seeds", help="comma-separated subset of the suite's seeds")
    sp.add_argument("--retry-failed", action="store_true",
                    help="run again the runs stored as failed, timed out or damaged (after fixing their cause)")
    sp.add_argument("--plugin", action="append", help="a .py file or module that registers estimators/optimisers")
    sp.add_argument("-q", "--quiet", action="store_true")
    sp.set_defaults(func=cmd_run)

    sp = sub.add_parser("evaluate", help="score an estimated trajectory (TUM, or a bag: its /tf map -> odom -> base, or /ground_truth) and map against a reference, like evo_ape / evo_rpe")
    sp.add_argument("reference", help="the reference trajectory: a TUM file, or a bag (its /ground_truth or /tf)")
    sp.add_argument("estimate", help="the estimated trajectory: a TUM file, or a bag (its /tf map -> odom -> base)")
    sp.add_argument("--align", choices=["none", "se2"], default="se2",
                    help="se2 (default): the best rigid motion of the estimate onto the reference first (as evo's "
                         "--align); none: compared as they are (both in the map frame)")
    sp.add_argument("--delta", type=float, default=1,
                    help="the RPE's step: a whole number of frames, or metres of travel with --delta-unit m (default 1)")
    sp.add_argument("--delta-unit", choices=["frames", "m"], default="frames", help="the unit of --delta (default frames)")
    sp.add_argument("--max-diff", type=float, default=0.01,
                    help="timestamp association tolerance (s): poses further apart are not paired (default 0.01)")
    sp.add_argument("--ref-map", help="reference map YAML (map_server); with --est-map: the map IoU too")
    sp.add_argument("--est-map", help="estimated map YAML, of the same geometry as --ref-map")
    sp.add_argument("--json", action="store_true", help="print the figures as JSON")
    sp.set_defaults(func=cmd_evaluate)

    sp = sub.add_parser("report", help="render the Markdown + HTML report of a results folder")
    sp.add_argument("results")
    sp.add_argument("-o", "--output", default=None, help="report folder (default reports/<results name>)")
    sp.add_argument("--title", default=None)
    sp.set_defaults(func=cmd_report)
