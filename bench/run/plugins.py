"""Plugins (a user's estimators, optimisers, readers) and the code version that names a run's
results: a hash of the code that decides them, plugin files included.
"""
from __future__ import annotations

import functools
import hashlib
import sys
from pathlib import Path

from bench import PACKAGES_ROOT, SCENES
from bench.errors import ConfigError


# the code that decides a run's result, relative to the installed packages' folder (a checkout's
# root or site-packages), and the built-in scene files (bench.SCENES: a checkout's top-level scenes/,
# an install's bench/scenes/, hashed under the name scenes/<file> in both): their hash is part of
# every run id
_CODE_FILES = ("algorithms", "bench/data", "bench/run", "bench/score", "bench/schema.py")


@functools.lru_cache(maxsize=1)
def _plugin_source(p: str) -> Path | None:
    """The file a plugin (a .py path or an importable module) is loaded from."""
    if str(p).endswith(".py"):
        return Path(p)
    import importlib.util

    try:
        spec = importlib.util.find_spec(str(p))
    except (ImportError, ValueError):
        return None
    return Path(spec.origin) if spec is not None and spec.origin else None


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The checkout's git commit, '+dirty' when the tracked code that decides results (the code
    version's files) differs from it; None outside a git checkout (an installed package) or
    without git. Recorded beside the code version, which is a content hash and not a commit."""
    import subprocess

    from bench import PROJECT_ROOT

    if PROJECT_ROOT is None or not (Path(PROJECT_ROOT) / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(PROJECT_ROOT), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(PROJECT_ROOT), "status", "--porcelain", "--untracked-files=no", "--",
                                *_CODE_FILES, "scenes"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")


# the installed libraries a run's result can depend on (numerics, the graph back end, the baselines)
ENVIRONMENT_PACKAGES = ("numpy", "scipy", "numba", "llvmlite", "gtsam", "kiss-icp", "filterpy")


@functools.lru_cache(maxsize=1)
def environment() -> str:
    """The Python and library versions a run ran with ('python 3.11.7; numpy 2.4.6; ...'), read from
    the installed packages' metadata (nothing is imported). The code version does not cover them:
    the same code on another gtsam release can give another pose graph, so every record says which."""
    import platform
    from importlib import metadata

    parts = [f"python {platform.python_version()}"]
    for name in ENVIRONMENT_PACKAGES:
        try:
            parts.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            parts.append(f"{name} -")
    return "; ".join(parts)


def compiler_cpu() -> str:
    """The processor numba compiles the kernels for: the target a user set (``NUMBA_CPU_NAME``, e.g.
    'generic'), else LLVM's name of the host ('znver5', 'skylake-avx512'); '' where neither can tell.
    Its machine code, and so the last digits of a result, can differ between two processors that
    ``/proc/cpuinfo`` names alike ('AMD EPYC')."""
    try:
        import numba
        from llvmlite import binding

        return str(numba.config.CPU_NAME or binding.get_host_cpu_name() or "")
    except Exception:  # an llvmlite without the call: the model name alone
        return ""


@functools.lru_cache(maxsize=1)
def machine() -> str:
    """The processor a run ran on, the processor numba compiled for, and the cores the run could use
    ('AMD EPYC (znver5), 2 cores'): CPU times compare only within one machine, a result's last digits
    only within one compiler target, and the code version and library versions say neither."""
    import os
    import platform

    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    model = line.partition(":")[2].strip()
                    break
    except OSError:
        pass
    model = " ".join((model or platform.processor() or platform.machine() or "unknown processor").split())
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 0
    target = compiler_cpu()
    if target and target.lower() not in model.lower():
        model = f"{model} ({target})"
    return f"{model}, {cores} core{'s' if cores != 1 else ''}"


def code_version(plugins: tuple = ()) -> str:
    """Hash of the code and scene files that determine a run's result, and of the plugin files the
    runs load (an edited plugin makes its runs new ones)."""
    h = hashlib.sha1()
    for plug in plugins:
        f = _plugin_source(plug)
        if f is not None and f.is_file():
            h.update(b"plugin:" + f.name.encode())
            h.update(f.read_bytes())
    for path, label in [(PACKAGES_ROOT / rel, rel) for rel in _CODE_FILES] + [(SCENES, "scenes")]:
        files = sorted(path.rglob("*")) if path.is_dir() else [path]
        for f in files:
            if f.is_file() and f.suffix in (".py", ".toml", ".png") and "__pycache__" not in f.parts:
                h.update(str(Path(label) / f.relative_to(path)).encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:12]


# ----------------------------------------------------------------------------- plugins
def load_plugin(path_or_module: str):
    """Import a user file or module that registers estimators or optimisers."""
    import importlib
    import importlib.util

    p = Path(path_or_module)
    if p.suffix == ".py":
        if not p.exists():
            raise ConfigError(f"{p}: plugin file not found")
        target = p.resolve()
        for mod in list(sys.modules.values()):  # already imported under its package name?
            f = getattr(mod, "__file__", None)
            if f and Path(f).resolve() == target:
                return mod
        name = "fsb_plugin_" + hashlib.sha1(str(target).encode()).hexdigest()[:8]
        if name in sys.modules:
            return sys.modules[name]
        spec = importlib.util.spec_from_file_location(name, p)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        return mod
    return importlib.import_module(path_or_module)
