"""Write bench/cli/kernel_signatures.json: the numba kernels each built-in estimator family's
warm-up compiles, with their argument types, for bench/cli/precompile.py.

    python scripts/kernel_signatures.py          # rewrite the file
    python scripts/kernel_signatures.py --check  # exit 1 when it is not current

Each family is warmed up in a fresh interpreter (``bench.run.execution.warm_up``, the estimator
with its defaults on four frames), so its list holds what it uses and nothing another family
compiled. What simulating the warm-up's dataset compiles (the ray caster, the odometry
decomposition) is left out: whether that happens depends on whether the dataset was cached, and a
run compiles it while it opens its own dataset.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "cli" / "kernel_signatures.json"
FAMILIES = ("fastslam", "fastslam-pso", "fastslam-de", "graph-slam")

_PROBE = r"""
import importlib, json, pkgutil, sys
from bench.run.execution import warm_up
from bench.run.specs import RunSpec, DataSpec
from bench.data.simulate import dataset_for
from bench.cli.precompile import encode
import algorithms.kernels as K
from numba.core.registry import CPUDispatcher

def compiled():
    out = {}
    for m in pkgutil.iter_modules(K.__path__):
        mod = importlib.import_module("algorithms.kernels." + m.name)
        for name, d in vars(mod).items():
            if isinstance(d, CPUDispatcher) and d.__module__ == mod.__name__:
                out[f"{m.name}.{name}"] = list(d.signatures)
    return out

dataset_for("scene_1", seed=0, sensor="sparse")  # the warm-up's dataset: what simulating it compiles is not the estimator's
before = compiled()
warm_up([RunSpec(suite="", experiment="", estimator=sys.argv[1], params=(), data=DataSpec(kind="scene", ref="scene_1"), seed=0)])
out = {}
for key, sigs in compiled().items():
    new = [encode(s) for s in sigs if s not in before.get(key, [])]
    if new:
        out[key] = new
print(json.dumps(out, sort_keys=True))
"""


def family_signatures(family: str) -> dict:
    p = subprocess.run([sys.executable, "-c", _PROBE, family], capture_output=True, text=True, cwd=ROOT, timeout=900)
    if p.returncode != 0:
        raise SystemExit(f"kernel_signatures: the warm-up of {family} failed:\n{p.stderr}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def current() -> dict:
    import numba

    # a kernel compiled afresh also lists the helpers it calls, one loaded from the compile cache
    # only itself: a first pass fills the cache, so that the list does not depend on its state
    for f in FAMILIES:
        family_signatures(f)
    return {"numba": numba.__version__, "families": {f: family_signatures(f) for f in FAMILIES}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="compare with the committed file instead of writing it")
    args = ap.parse_args(argv)
    data = current()
    if args.check:
        old = json.loads(OUT.read_text())
        same = old.get("families") == data["families"]
        print("current" if same else f"{OUT} is out of date: run python scripts/kernel_signatures.py")
        return 0 if same else 1
    OUT.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {OUT} ({', '.join(f'{f}: {len(s)} kernels' for f, s in data['families'].items())})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
