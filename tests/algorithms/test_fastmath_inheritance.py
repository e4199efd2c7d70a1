"""A kernel's floating point does not depend on which kernel compiled it first.

numba compiles a callee that does not state ``fastmath`` with its caller's flags, and keeps that
one machine code for the signature (in the process and in the compile cache): the simulator's ray
caster then computed with fast math or not depending on whether the scan matcher (fastmath) or the
simulator compiled the shared traversal helper first, and a simulated dataset differed in its last
bits with the order of the first commands on an install. Each check runs in a fresh process with a
fresh compile cache, so nothing is loaded from an earlier compile."""
import json
import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(r"""
    import hashlib, json, sys
    import numpy as np
    from numba.core.registry import CPUDispatcher
    from algorithms import kernels
    from algorithms.kernels import raycast, scoring as sc, tilemap

    def matcher_first():
        # the fastmath kernels: a likelihood of each model against a small tiled map
        pool = np.zeros((2, tilemap.CHANNELS, tilemap.TILE, tilemap.TILE), np.float32)
        pool[1, tilemap.LOGODDS, 3:9, 5] = 2.0
        table = np.ones((1, 2, 2), np.int32)
        mp = np.zeros(sc.N_PARAMS)
        mp[sc.RES], mp[sc.ROWS], mp[sc.COLS], mp[sc.MAXR] = 0.1, 32, 32, 3.0
        mp[sc.SIGMA], mp[sc.ZHIT], mp[sc.ZRAND], mp[sc.WIN] = 0.1, 0.9, 0.1, 2
        ang = np.linspace(-1.0, 1.0, 7)
        for model in (sc.MODEL_FIELD, sc.MODEL_BEAM):
            mp[sc.MODEL] = model
            sc.score_poses(pool, table, np.zeros(1, np.int64), np.array([[0.2, 0.6, 0.1]]), np.full(7, 0.5),
                           np.cos(ang), np.sin(ang), np.arange(7), mp, True)

    def simulate():
        rng = np.random.default_rng(3)
        occ = rng.random((120, 140)) < 0.04
        poses = np.column_stack([rng.uniform(1, 13, 300), rng.uniform(1, 11, 300), rng.uniform(-3.1, 3.1, 300)])
        angles = np.linspace(-np.pi, np.pi, 361)[:-1] + 1e-3
        r = raycast.raycast(occ, 0.013, -0.007, 0.1, poses, angles, 21.0)
        return hashlib.sha256(np.ascontiguousarray(r).tobytes()).hexdigest()

    if sys.argv[1] == "matcher-first":
        matcher_first()
        digest = simulate()
    else:
        digest = simulate()
        matcher_first()
    # every compiled kernel whose decorator does not ask for fast math: fast-math instructions in its IR
    inherited = []
    for mod in (kernels.raycast, kernels.tilemap, kernels.scoring, kernels.motion, kernels.loopsearch,
                kernels.degeneracy, kernels.resample, kernels.landmarks):
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.targetoptions.get("fastmath") is not True:
                for sig, cres in obj.overloads.items():
                    ir = cres.library.get_llvm_str()
                    # the kernel's own body (its library also holds the callees it links)
                    at = ir.find(f"@{cres.fndesc.mangled_name}(", ir.find("define "))
                    if at < 0:  # no body to judge: say so rather than pass
                        inherited.append(f"{mod.__name__}.{name} (its body not found in its IR)")
                        continue
                    start = ir.rfind("define ", 0, at)
                    ir = ir[start:ir.find("\n}\n", at)]
                    if any(f"{op} fast" in ir or f"{op} reassoc" in ir for op in ("fadd", "fsub", "fmul", "fdiv")):
                        inherited.append(f"{mod.__name__}.{name}")
    print(json.dumps({"digest": digest, "inherited": sorted(set(inherited))}))
""")


def _run(order, tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / f"cache-{order}"))
    out = subprocess.run([sys.executable, "-c", SCRIPT, order], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_compile_order_changes_no_bit(tmp_path):
    first = _run("matcher-first", tmp_path)
    second = _run("simulator-first", tmp_path)
    assert first["inherited"] == [], f"kernels compiled with a caller's fast math: {first['inherited']}"
    assert first["digest"] == second["digest"], "the simulated ranges depend on which kernel compiled first"
