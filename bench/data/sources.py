"""Open any dataset reference: a scene name or file (simulated, cached), or a file or folder that a
registered reader (``bench.data.readers``: dataset ``.npz``, CARMEN logs, ROS bags, any plugin's) reads."""
from __future__ import annotations

from pathlib import Path

from bench.data.dataset import Dataset
from bench.errors import DatasetError
from bench.data.readers import check_options, formats, read, reader_for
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


def dataset_kind(ref) -> str:
    """'scene', or the kind of the reader that reads ``ref`` ('log' for a recording, 'file' for a
    stored dataset)."""
    r = reader_for(ref)
    return r.kind if r is not None else "scene"


def check_dataset_ref(ref) -> None:
    """Fail now, in one line, on a dataset reference that cannot be opened (a folder, a picture, a
    missing file, a malformed scene), without reading a whole log or simulating a scene."""
    p = Path(str(ref))
    r = _check_kind(p)
    if r is not None:
        if not p.exists():
            raise DatasetError(f"{p}: {r.noun} not found")
        return
    if not is_scene_ref(ref):
        raise DatasetError(f"{ref}: no such scene, dataset file or log (scenes: {', '.join(list_scenes())})")
    from bench.data.scene import load_scene

    load_scene(ref)


def open_dataset(ref, seed: int = 0, sensor: str | None = None, noise: str | None = None, odom_noise: float = 1.0,
                 resolution: float = 0.05, max_frames: int | None = None, **options) -> Dataset:
    """The Dataset for ``ref``; ``options`` go to the format's reader (a ROS bag's ``scan_topic``,
    ``odom_topic``, ``gt``) and are refused in one line by a reader that takes none of them."""
    p = Path(str(ref))
    r = _check_kind(p)
    if r is not None:
        if not p.exists():
            raise DatasetError(f"{p}: {r.noun} not found")
        ds = read(p, resolution=resolution, **options)
    elif is_scene_ref(ref):
        check_options(ref, None, options)
        ds = dataset_for(ref, seed=seed, sensor=sensor, noise=noise, odom_noise=odom_noise)
    else:
        raise DatasetError(f"{ref}: no such scene, dataset file or log (scenes: {', '.join(list_scenes())})")
    if max_frames is not None:
        ds = ds.truncated(int(max_frames))
    return ds
