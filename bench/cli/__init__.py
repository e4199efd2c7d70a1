"""The ``fastslam-bench`` command line. Every user-facing error becomes one line on stderr and a
non-zero exit status; ``FASTSLAM_BENCH_DEBUG=1`` shows tracebacks. A command imports what it needs
when it runs, so ``--help``, ``scenes`` and ``estimators`` answer at once (no numba, scipy, pandas,
matplotlib, filterpy, ...: tests/run/test_cli_imports.py)."""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from bench.errors import BenchError, check_writable


def _print_table(rows: list[dict], as_json: bool, keys=None):
    if as_json:
        print(json.dumps(rows, indent=2, default=str))
        return
    if not rows:
        print("(none)")
        return
    from tabulate import tabulate

    keys = keys or list(rows[0])
    print(tabulate([[r.get(k, "") for k in keys] for r in rows], headers=keys))


# ----------------------------------------------------------------------------- scenes and data
def _scene_rows():
    from bench.data.scene import list_scenes, load_scene

    rows = []
    for name in list_scenes():
        s = load_scene(name).summary()
        rows.append({k: s[k] for k in ("name", "width_m", "height_m", "resolution_m", "steps", "path_length_m", "landmarks", "title")})
    return rows


def cmd_scenes(args):
    from bench import scenes_dir
    from bench.listing_cache import cached_listing, content_key, scene_files

    folder = scenes_dir()
    rows = cached_listing("scenes", content_key(scene_files(folder), [folder]), _scene_rows)
    _print_table(rows, args.json)


def cmd_simulate(args):
    from bench.data.simulate import dataset_for, simulate

    _load_plugins(args)
    if args.output:
        check_writable(Path(args.output).parent, "output folder")
    ds = simulate(args.scene, seed=args.seed, sensor=args.sensor, noise=args.noise, odom_noise=args.odom_noise) if args.no_cache \
        else dataset_for(args.scene, seed=args.seed, sensor=args.sensor, noise=args.noise, odom_noise=args.odom_noise)
    out = args.output or f"{ds.name}-{ds.meta['sensor']}-s{args.seed}.npz"
    out = Path(out)
    if out.suffix in (".log", ".gz", ".clf"):
        from bench.data.carmen import write_carmen

        write_carmen(ds, out)
    else:
        ds.save(out)
    print(f"wrote {out}: {len(ds)} frames, {ds.lidar.beams} beams, {len(ds.sightings)} landmark sightings "
          f"(scene {ds.meta['scene']}, sensor {ds.meta['sensor']}, noise {ds.meta['noise']}, seed {args.seed})")


def _load_plugins(args):
    from bench.run import load_plugin

    for p in getattr(args, "plugin", None) or []:
        load_plugin(p)


def cmd_info(args):
    from bench.data.sources import open_dataset

    _load_plugins(args)

    ds = open_dataset(args.dataset, seed=args.seed, sensor=args.sensor, noise=args.noise, **_bag_kwargs(args))
    s = ds.summary()
    if args.json:
        print(json.dumps(s, indent=2, default=str))
    else:
        from tabulate import tabulate

        print(tabulate([[k, v] for k, v in s.items()], tablefmt="plain"))


def cmd_plot_scenes(args):
    from bench.report.plots import plot_scenes

    out = plot_scenes(args.scenes or ("scene_1", "scene_2", "scene_3"), out=args.output)
    print(f"wrote {out}")


def cmd_export(args):
    from bench.data.carmen import write_carmen
    from bench.data.formats import write_map, write_tum
    from bench.data.sources import open_dataset

    _load_plugins(args)

    out = Path(args.output)
    if args.format == "rosbag2":
        from bench.data.rosbag import write_rosbag2

        check_writable(out.parent if str(out.parent) else Path("."), "output folder")
        if out.exists():
            raise BenchError(f"{out}: exists already: a ROS 2 bag is written into a new folder")
        ds = open_dataset(args.dataset, seed=args.seed, sensor=args.sensor, noise=args.noise, **_bag_kwargs(args))
        write_rosbag2(ds, out, storage=args.storage)
        print(f"wrote {out}: ROS 2 bag ({args.storage}), {len(ds)} scans on /scan, /odom, /tf, /tf_static, /clock"
              + (", /ground_truth" if ds.has_ground_truth else ""))
        return
    check_writable(out, "export folder")
    ds = open_dataset(args.dataset, seed=args.seed, sensor=args.sensor, noise=args.noise, **_bag_kwargs(args))
    written = [write_carmen(ds, out / f"{ds.name}.log")]
    if ds.has_ground_truth:
        written.append(write_tum(out / f"{ds.name}.gt.tum", ds.t, ds.gt))
    written.append(write_tum(out / f"{ds.name}.odom.tum", ds.t, ds.odom))
    if ds.occ is not None:
        written += list(write_map(out / f"{ds.name}.gt_map", ds.occ.astype(float), ds.map_spec))
    for w in written:
        print(f"wrote {w}")


def bag_opts(sp):
    sp.add_argument("--scan-topic", help="ROS bags: the sensor_msgs/LaserScan topic (default: the only one)")
    sp.add_argument("--odom-topic", help="ROS bags: the nav_msgs/Odometry topic (default: the only one; none: /tf)")
    sp.add_argument("--gt", help="ROS bags: ground truth as a TUM trajectory, associated to the scans by timestamp")
    sp.add_argument("--relations", help="logs and bags: a Kuemmerle relations file (default: <stem>.relations beside it)")


def _bag_kwargs(args) -> dict:
    return {k: getattr(args, k) for k in ("scan_topic", "odom_topic", "gt", "relations") if getattr(args, k, None)}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fastslam-bench", description="Benchmark harness for 2D LiDAR SLAM (FastSLAM, FastSLAM-PSO, FastSLAM-DE and baselines).")
    sub = p.add_subparsers(dest="command", required=True)

    def data_opts(sp, bags=True):
        if bags:  # a command that reads a recorded dataset (simulate makes one from a scene)
            bag_opts(sp)
        sp.add_argument("--plugin", action="append", help="a .py file or module that registers more (a dataset reader, ...)")
        sp.add_argument("--seed", type=int, default=0, help="simulation seed (default 0)")
        sp.add_argument("--sensor", default=None, help="sensor profile (default: the scene's; see 'fastslam-bench sensors')")
        sp.add_argument("--noise", default=None, help="noise model NAME[:LEVEL]: none, gaussian, student-t, outliers, dropouts (default gaussian:1)")

    sp = sub.add_parser("scenes", help="list the scenes")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_scenes)

    sp = sub.add_parser("sensors", help="list the sensor profiles and noise models")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_sensors)

    sp = sub.add_parser("simulate", help="simulate a dataset from a scene")
    sp.add_argument("scene", help="scene name or path to a scene .toml")
    data_opts(sp, bags=False)
    sp.add_argument("--odom-noise", type=float, default=1.0, help="scale of the odometry noise (0 = exact odometry)")
    sp.add_argument("--no-cache", action="store_true", help="do not read or write datasets/cache")
    sp.add_argument("-o", "--output", help="output file: .npz dataset (default) or .log / .log.gz CARMEN log")
    sp.set_defaults(func=cmd_simulate)

    sp = sub.add_parser("info", help="summarise a dataset (scene name, .npz file or CARMEN log)")
    sp.add_argument("dataset")
    data_opts(sp)
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_info)

    sp = sub.add_parser("export", help="write a dataset as a CARMEN log, TUM trajectories and a PGM+YAML map")
    sp.add_argument("dataset")
    data_opts(sp)
    sp.add_argument("-o", "--output", default="export", help="output folder")
    sp.add_argument("--format", choices=["carmen", "rosbag2"], default="carmen",
                    help="carmen: CARMEN log + TUM + PGM/YAML map (default); rosbag2: a ROS 2 bag folder")
    sp.add_argument("--storage", choices=["sqlite3", "mcap"], default="sqlite3", help="ROS 2 bag storage (default sqlite3)")
    sp.set_defaults(func=cmd_export)

    sp = sub.add_parser("plot-scenes", help="render the scenes side by side (the paper's Figure 1)")
    sp.add_argument("scenes", nargs="*", help="scene names (default: scene_1 scene_2 scene_3)")
    sp.add_argument("-o", "--output", default="reports/figures/fig1_scenes.png")
    sp.set_defaults(func=cmd_plot_scenes)

    for extra in _EXTRA_PARSERS:
        extra(sub)
    return p


def cmd_sensors(args):
    from bench.data.sensors import NOISE_KINDS, PROFILES

    rows = [{"profile": p.name, "beams": p.beams, "fov_deg": p.fov_deg, "max_range": p.max_range,
             "sigma": p.range_sigma, "units": "px (x scene resolution)" if p.in_pixels else "m", "description": p.description}
            for p in PROFILES.values()]
    if args.json:
        print(json.dumps({"profiles": rows, "noise_models": {k: v for k, v in NOISE_KINDS.items()}}, indent=2))
        return
    _print_table(rows, False)
    print("\nnoise models (NAME[:LEVEL], default level): " + ", ".join(f"{k}" + (f" ({v:g})" if v is not None else "") for k, v in NOISE_KINDS.items()))


def _extra(sub):
    from bench.cli.data import add_parsers as data_parsers
    from bench.cli.runs import add_parsers

    add_parsers(sub)
    data_parsers(sub)


_EXTRA_PARSERS = [_extra]


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
        return int(rc or 0)
    except BrokenPipeError:  # the reader of our output went away (| head): nothing more to say
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except Exception as e:
        # a registry error can only come from a command that loaded the registry: the describing
        # commands never import it (not even to name the class caught here)
        registry = sys.modules.get("algorithms.registry")
        if not (isinstance(e, BenchError) or (registry is not None and isinstance(e, registry.RegistryError))):
            raise
        if os.environ.get("FASTSLAM_BENCH_DEBUG"):
            raise
        print(f"fastslam-bench: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fastslam-bench: interrupted", file=sys.stderr)
        return 130


def _exit(rc: int):
    """End the process with ``rc``. Once numba has loaded compiled kernels, the interpreter's own
    teardown (disposing of every kernel's LLVM library) took 0.5-1.0 s of a ``slam``'s wall time:
    then the exit handlers run, the streams are flushed and the process ends without it. With a
    thread of ours still running the ordinary exit waits for it as always."""
    import threading

    others = [t for t in threading.enumerate() if t is not threading.main_thread() and t.is_alive() and not t.daemon]
    if "numba" not in sys.modules or others:
        sys.exit(rc)
    import atexit

    try:
        atexit._run_exitfuncs()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(rc)


def cli():
    """The ``fastslam-bench`` command (``python -m bench.cli``): ``main``, then ``_exit``."""
    _exit(main())


if __name__ == "__main__":
    sys.exit(main())
