"""``fastslam-bench data``: the public logs of the dataset registry (``bench.data.registry``):
``data list`` says what the registry holds and what is cached here, ``data fetch`` fetches and
verifies, ``data path`` prints where a cached log's files are."""
from __future__ import annotations

import json
import sys

from bench.errors import ConfigError


def add_parsers(sub):
    sp = sub.add_parser("data", help="the public logs by name: list, fetch (verified by sha256), path")
    dsub = sp.add_subparsers(dest="data_command", required=True)
    lp = dsub.add_parser("list", help="the registry's logs: size, whether cached here, scans and relations")
    lp.add_argument("--json", action="store_true")
    lp.set_defaults(func=cmd_data_list)
    fp = dsub.add_parser("fetch", help="fetch logs into the user cache and verify them")
    fp.add_argument("names", nargs="*", help="log names (see 'fastslam-bench data list')")
    fp.add_argument("--all", action="store_true", help="every log of the registry")
    fp.add_argument("--quiet", action="store_true", help="no progress bar")
    fp.set_defaults(func=cmd_data_fetch)
    pp = dsub.add_parser("path", help="the cached files of a log (fetched first where needed)")
    pp.add_argument("name")
    pp.set_defaults(func=cmd_data_path)


def cmd_data_list(args):
    from tabulate import tabulate

    from bench.data.registry import ENV_MIRROR, cache_root, load_registry, mirror, status

    reg = load_registry()
    rows = [status(n) for n in reg.logs]
    if args.json:
        print(json.dumps({"cache": str(cache_root()), "mirror": mirror(), "source": reg.base_url, "logs": rows}, indent=2))
        return 0
    keys = ("name", "title", "size_mb", "cached", "scans", "relations")
    print(tabulate([[("yes" if r[k] else "no") if k == "cached" else ("" if r[k] is None else r[k]) for k in keys]
                    for r in rows], headers=["name", "title", "size (MB)", "cached", "scans", "relations"]))
    print(f"\ncache: {cache_root()}" + (f"; mirror ({ENV_MIRROR}): {mirror()}" if mirror() else f"; source: {reg.base_url}"))
    return 0


def cmd_data_fetch(args):
    from bench.data.registry import fetch, get, names
    from bench.errors import DataUnavailable

    todo = names() if args.all else list(dict.fromkeys(args.names))
    if not todo:
        raise ConfigError("data fetch: name the logs to fetch (see 'fastslam-bench data list'), or give --all")
    for n in todo:
        get(n)  # an unknown name fails before anything is fetched
    failed = []
    for n in todo:
        try:
            files = fetch(n, progress=not args.quiet)
        except DataUnavailable as e:
            print(f"fastslam-bench: error: {e}", file=sys.stderr)
            failed.append(n)
            continue
        e = get(n)
        for role, path in files.items():
            f = e.files[role]
            came = fetch.last_sources.get(role, "")
            how = "cached already" if came == "cache" else f"from {came}"
            print(f"{n}: {f.path}: {f.size} bytes, sha256 {f.sha256[:16]}... verified ({how}) -> {path}")
    if failed:
        print(f"fastslam-bench: {len(failed)} of {len(todo)} logs not fetched: {', '.join(failed)}", file=sys.stderr)
        return 2
    return 0


def cmd_data_path(args):
    from bench.data.registry import fetch

    files = fetch(args.name, notice=True)
    for role, path in files.items():
        print(f"{role.replace('_file', '')}\t{path}")
    return 0
