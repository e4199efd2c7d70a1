"""Open any dataset reference: a scene name or file (simulated, cached), the name of a public log of
the registry (``bench.data.registry``: fetched on first use), or a file or folder that a registered
reader (``bench.data.readers``: dataset ``.npz``, CARMEN logs, ROS bags, any plugin's) reads."""
from __future__ import annotations

from pathlib import Path

from bench.data.dataset import Dataset
from bench.errors import DatasetError
from bench.data.readers import check_options, formats, read, reader_for
from bench.data.registry import is_registered
from bench.data.scene import is_scene_ref, list_scenes
from bench.data.simulate import dataset_for


def _check_kind(p: Path):
    r = reader_for(p)
    if r is not None:
        if p.exists() and p.is_dir() and not r.folder:
            raise DatasetError(f"{p}: is a folder, expected a file ({r.description})")
        return r
    if p.is_dir() and p.suffix != ".toml":
        raise DatasetError(f"{p}: is a folder, expected a scene .toml or one of: {formats()}")
    if p.exists() and p.suffix != ".toml":
        raise DatasetError(f"{p}: cannot tell the format: expected a scene .toml or one of: {formats()}")
    return None


def _registry_name(ref) -> str | None:
    """``ref`` when it names a registry log (and no file of that name is here)."""
    return str(ref) if is_registered(ref) and not Path(str(ref)).exists() and not is_scene_ref(ref) else None


def dataset_kind(ref) -> str:
    """'scene', or the kind of the reader that reads ``ref`` ('log' for a recording or a registry
    log, 'file' for a stored dataset)."""
    if _registry_name(ref):
        return "log"
    r = reader_for(ref)
    return r.kind if r is not None else "scene"


def check_dataset_ref(ref) -> None:
    """Fail now, in one line, on a dataset reference that cannot be opened (a folder, a picture, a
    missing file, a malformed scene), without reading a whole log or simulating a scene."""
    name = _registry_name(ref)
    if name:
        from bench.data.registry import fetch

        fetch(name, notice=True)
        return
    p = Path(str(ref))
    r = _check_kind(p)
    if r is not None:
        if not p.exists():
            raise DatasetError(f"{p}: {r.noun} not found")
        return
    if not is_scene_ref(ref):
        raise DatasetError(f"{ref}: {_unknown(ref)}")
    from bench.data.scene import load_scene

    load_scene(ref)


def open_dataset(ref, seed: int = 0, sensor: str | None = None, noise: str | None = None, odom_noise: float = 1.0,
                 resolution: float = 0.05, max_frames: int | None = None, **options) -> Dataset:
    """The Dataset for ``ref``; ``options`` go to the format's reader (a ROS bag's ``scan_topic``,
    ``odom_topic``, ``gt``) and are refused in one line by a reader that takes none of them. A
    registry log's name reads its bag (fetched first where it is not cached: ``DataUnavailable``
    when it cannot be)."""
    p = Path(str(ref))
    name = _registry_name(ref)
    r = None if name else _check_kind(p)
    if name:
        from bench.data.registry import open_log

        open_options = check_options(ref, reader_for(Path(name + ".bag")), options)
        ds = open_log(name, resolution=resolution, **open_options)
    elif r is not None:
        if not p.exists():
            raise DatasetError(f"{p}: {r.noun} not found")
        ds = read(p, resolution=resolution, **options)
    elif is_scene_ref(ref):
        check_options(ref, None, options)
        ds = dataset_for(ref, seed=seed, sensor=sensor, noise=noise, odom_noise=odom_noise)
    else:
        raise DatasetError(f"{ref}: {_unknown(ref)}")
    if max_frames is not None:
        ds = ds.truncated(int(max_frames))
    return ds


def _unknown(ref) -> str:
    from bench.data.registry import names

    try:
        logs = ", ".join(names())
    except DatasetError:
        logs = "none"
    return f"no such scene, public log, dataset file or log file (scenes: {', '.join(list_scenes())}; logs: {logs})"
