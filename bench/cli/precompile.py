"""A first run's kernels compiled on two cores: the scan matcher's in a helper process, the rest here.

numba compiles one kernel at a time and holds its compiler lock while it does, so a first
``slam`` on an install spends most of its time compiling, on one core. The kernels of an estimator
family and their argument types are listed in ``kernel_signatures.json`` (made by
``python scripts/kernel_signatures.py`` from a warm-up of each family; a test checks it is current).
When the compile cache is cold, ``start`` launches a helper process that compiles the
``kernels.scoring`` group into the cache, the matcher first (it compiles the likelihood every
scoring kernel calls), and ``finish`` compiles the other kernels here meanwhile, then waits for
the helper. The kernels of ``SHARED`` (the proposals, the fitness) go to whichever side reaches them
first, each claimed by creating a file in a folder the two share: the helper after its group,
this process after its own (by then the helper has cached the likelihood, which this process
loads instead of compiling it again). Which side is done first changes from run to run on a
machine whose speed drifts (the helper first by 4.7 s in one cold run, this process first by
3.7 s in another): whichever it is takes the proposal, so neither waits for the other longer than
one kernel's compile. (Three interleaved cold pairs of ``scripts/first_run.py`` read 13.9 / 16.2 /
19.9 s with the proposal always here and 14.2 / 19.0 / 15.2 s claimed: the machine's drift is
larger than the difference.) The run that follows loads everything from the cache. Nothing here changes what a kernel computes: the same
functions are compiled for the same types, earlier. Whatever goes wrong (no list for the family,
a signature the list does not have, a helper that fails) only costs the parallelism: the run then
compiles what it needs as before.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

SIGNATURES_FILE = Path(__file__).with_name("kernel_signatures.json")
HELPER_GROUP = "scoring"  # the kernels module the helper compiles; the caller compiles the others
HELPER_FIRST = "scoring.scan_match"  # compiled first: the likelihood it calls is the others' too
# of the helper's module, compiled by the side that reaches them first: the proposals and the fitness
# (by then the helper has cached the likelihood they call)
SHARED = ("scoring.gaussian_proposal", "scoring.laplace_proposal", "scoring.score_poses")
HELPER_TIMEOUT_S = 600


def encode(sig) -> list:
    """A numba signature (a tuple of types) as JSON: 'float64', 'int64', 'bool' or
    ['array', dtype, ndim, layout]."""
    from numba.core import types

    out = []
    for t in sig:
        if isinstance(t, types.Array):
            out.append(["array", str(t.dtype), int(t.ndim), t.layout])
        elif isinstance(t, (types.Float, types.Integer, types.Boolean)):
            out.append(str(t))
        else:
            raise TypeError(f"no JSON form for the numba type {t!r}")
    return out


def decode(spec: list) -> tuple:
    from numba.core import types

    def one(s):
        if isinstance(s, list) and s and s[0] == "array":
            return types.Array(getattr(types, s[1]) if s[1] != "bool" else types.boolean, int(s[2]), s[3])
        return types.boolean if s == "bool" else getattr(types, s)

    return tuple(one(s) for s in spec)


def _families() -> dict:
    try:
        return json.loads(SIGNATURES_FILE.read_text()).get("families", {})
    except (OSError, ValueError, AttributeError):
        return {}


def listed() -> list[str]:
    """The estimator families whose kernels are listed."""
    return sorted(_families())


def signatures(family) -> dict:
    """{'module.function': [signature spec, ...]} of ``family`` (an estimator name, or several: the
    union of their lists); {} when unlisted."""
    fams = _families()
    out: dict = {}
    for name in ([family] if isinstance(family, str) else family):
        for key, specs in fams.get(name, {}).items():
            have = out.setdefault(key, [])
            have.extend(sp for sp in specs if sp not in have)
    return out


def _dispatcher(key: str):
    import importlib

    mod, fn = key.split(".", 1)
    return getattr(importlib.import_module(f"algorithms.kernels.{mod}"), fn)


def _share(sigs: dict, helper_group: bool) -> list:
    """The (kernel, signatures) pairs one side compiles, in its order: the helper the
    ``HELPER_GROUP`` module's, ``HELPER_FIRST`` first; the caller the other modules'; each then
    ``SHARED`` (claimed: only one side compiles it)."""
    mine = [(k, v) for k, v in sigs.items()
            if k not in SHARED and (k.split(".", 1)[0] == HELPER_GROUP) == helper_group]
    if helper_group:
        mine.sort(key=lambda kv: kv[0] != HELPER_FIRST)
    return mine + [(k, sigs[k]) for k in SHARED if k in sigs]


def _claim(claims, key: str) -> bool:
    """Whether this side compiles the shared kernel ``key``: the first to create its file in the
    folder ``claims`` does."""
    try:
        os.close(os.open(os.path.join(claims, key), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        return True
    except OSError:  # FileExistsError: the other side was first
        return False


def compile_group(family, helper_group: bool, claims=None, only=None) -> int:
    """Compile (or load from the cache) the listed kernels of ``family``: those of the helper's
    module when ``helper_group``, else the others, and the ``SHARED`` ones this side claims in the
    folder ``claims`` (the caller compiles them all without one). The helper claims each of its
    kernels after ``HELPER_FIRST``, so the caller can take one off its list (``skip``). ``only``: a
    set of names, the others left out. Returns how many signatures were prepared."""
    n = 0
    for key, specs in _share(signatures(family), helper_group):
        if only is not None and key not in only:
            continue
        if claims is None:
            if helper_group and key in SHARED:
                continue  # no folder to claim in: the caller compiles them
        elif (key in SHARED or (helper_group and key != HELPER_FIRST)) and not _claim(claims, key):
            continue  # the other side has it, or the run needs it not
        try:
            disp = _dispatcher(key)
            for spec in specs:
                disp.compile(decode(spec))
                n += 1
        except Exception:  # noqa: BLE001 - only the parallelism is lost; the run compiles what it needs
            continue
    return n


def cold() -> bool:
    """Whether the compile cache holds no matcher yet (a first run on this install or code version)."""
    try:
        from algorithms.kernels import scoring

        return not Path(scoring.scan_match._cache._cache_file._index_path).exists()
    except Exception:  # noqa: BLE001 - numba's cache internals: unknown means do not start anything
        return False


def start(family):
    """Launch the helper when the cache is cold, the family's kernels (or the families', a list)
    are listed and there is a second core; returns its process, or None."""
    families = [family] if isinstance(family, str) else list(family)
    if (os.cpu_count() or 1) < 2 or not signatures(families) or not cold():
        return None
    import shutil
    import tempfile

    claims = None
    try:
        claims = tempfile.mkdtemp(prefix="fsb-precompile-")
        helper = subprocess.Popen([sys.executable, "-m", "bench.cli.precompile", claims, *families],
                                  stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        if claims:
            shutil.rmtree(claims, ignore_errors=True)
        return None
    helper.fsb_claims = claims  # the folder the two sides claim the shared kernels in
    return helper


def skip(helper, keys) -> None:
    """Take ``keys`` (kernel names) off the helper's list: the run will not call them. The helper
    claims each kernel after its first before compiling it, so one claimed here is left out, unless
    the helper has begun it already."""
    claims = getattr(helper, "fsb_claims", None)
    if claims is None:
        return
    for key in keys:
        _claim(claims, key)


def needed(spec, dataset) -> frozenset | None:
    """The kernels the run of ``spec`` on ``dataset`` can call (``Estimator.kernels`` of the
    estimator reset on the dataset's setup), or None when it cannot say (every listed one is
    then prepared)."""
    try:
        import numpy as np

        from algorithms import ESTIMATORS
        from algorithms.base import Estimator

        if ESTIMATORS.get(spec.estimator).cls.kernels is Estimator.kernels:
            return None  # it does not say: no reset spent on asking
        est = ESTIMATORS.create(spec.estimator, **dict(spec.params))
        est.reset(dataset.setup(), np.random.default_rng(0))
        ks = est.kernels()
        return None if ks is None else frozenset(ks)
    except Exception:  # noqa: BLE001 - the run itself reports what is wrong with its parameters
        return None


def prepare(family, only=None) -> int:
    """Compile (or load from the cache) the listed kernels of ``family`` here, of ``only`` (a set of
    names) when given: the warm-up of a single run, whose later updates may call a kernel its first
    frames do not. Returns how many signatures were prepared."""
    return (compile_group(family, helper_group=False, only=only)
            + compile_group(family, helper_group=True, only=only))


def abandon(helper) -> None:
    """Stop a helper whose run will not happen (its folder of claims goes with it)."""
    if helper is None:
        return
    import shutil

    helper.kill()
    if getattr(helper, "fsb_claims", None):
        shutil.rmtree(helper.fsb_claims, ignore_errors=True)


def compile_listed(families, announce: str | None = None) -> bool:
    """On a cold cache, the listed kernels of ``families`` (estimator names; the unlisted are left
    to the warm-up) on two processes, at once; ``announce`` is said on stderr when it happens.
    Returns whether a helper ran."""
    families = [f for f in families if f in set(listed())]
    helper = start(families) if families else None
    if helper is None:
        return False
    if announce:
        print(announce.format(names=", ".join(families)), file=sys.stderr, flush=True)
    finish(helper, families)
    return True


def finish(helper, family, only=None, idle=None) -> None:
    """Compile the non-helper kernels here (of ``only``, a set of names, when given), then wait for
    the helper (a helper that fails or hangs is given up on: the run compiles what is missing).
    ``idle``: a callable run here when this side is done first (an import the run needs later)."""
    if helper is None:
        return
    import shutil

    claims = getattr(helper, "fsb_claims", None)
    try:
        compile_group(family, helper_group=False, claims=claims, only=only)
        if idle is not None and helper.poll() is None:
            try:
                idle()
            except Exception:  # noqa: BLE001 - only a head start: the run does it again and reports
                pass
        helper.wait(timeout=HELPER_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        helper.kill()
    except BaseException:
        helper.kill()
        raise
    finally:
        if claims:
            shutil.rmtree(claims, ignore_errors=True)


if __name__ == "__main__":
    compile_group(sys.argv[2:], helper_group=True, claims=sys.argv[1])
