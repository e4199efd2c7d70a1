"""Open any dataset reference: a scene name or file (simulated, cached), a dataset ``.npz`` file or
a CARMEN log (``.log``, ``.clf``, optionally ``.gz``)."""
from __future__ import annotations

from pathlib import Path

from .carmen import read_carmen
from .dataset import Dataset
from .errors import DatasetError
from .rosbag import is_bag, read_rosbag
from .scene import is_scene_ref, list_scenes
from .simulate import dataset_for

LOG_SUFFIXES = (".log", ".clf", ".carmen")


def is_log(path: Path) -> bool:
    name = path.name.lower()
    if name.endswith(".gz"):
        name = name[:-3]
    return name.endswith(LOG_SUFFIXES)


def _check_kind(p: Path):
    if is_bag(p):
        return
    if p.is_dir() and p.suffix != ".toml":
        raise DatasetError(f"{p}: is a folder, expected a scene .toml, a dataset .npz or a CARMEN log (.log/.clf[.gz])")
    if p.exists() and p.suffix not in (".toml", ".npz") and not is_log(p):
        raise DatasetError(f"{p}: cannot tell the format: expected a scene .toml, a dataset .npz or a CARMEN log (.log/.clf[.gz])")


def check_dataset_ref(ref) -> None:
    """Fail now, in one line, on a dataset reference that cannot be opened (a folder, a picture, a
    missing file, a malformed scene), without reading a whole log or simulating a scene."""
    p = Path(str(ref))
    _check_kind(p)
    if is_bag(p) and not p.exists():
        raise DatasetError(f"{p}: bag not found")
    if is_bag(p):
        return
    if p.suffix == ".npz" or is_log(p):
        if not p.exists():
            raise DatasetError(f"{p}: {'dataset file' if p.suffix == '.npz' else 'log file'} not found")
        if p.is_dir():
            raise DatasetError(f"{p}: is a folder, expected a file")
        return
    if not is_scene_ref(ref):
        raise DatasetError(f"{ref}: no such scene, dataset file or log (scenes: {', '.join(list_scenes())})")
    from .scene import load_scene

    load_scene(ref)


def open_dataset(ref, seed: int = 0, sensor: str | None = None, noise: str | None = None, odom_noise: float = 1.0,
                 resolution: float = 0.05, max_frames: int | None = None, scan_topic: str | None = None,
                 odom_topic: str | None = None, gt: str | None = None) -> Dataset:
    p = Path(str(ref))
    _check_kind(p)
    if (scan_topic or odom_topic or gt) and not is_bag(p):
        raise DatasetError(f"{p}: --scan-topic, --odom-topic and --gt apply to ROS bags (.bag, .db3, .mcap or a ROS 2 bag folder)")
    if is_bag(p):
        ds = read_rosbag(p, scan_topic=scan_topic, odom_topic=odom_topic, gt=gt, resolution=resolution)
    elif p.suffix == ".npz":
        ds = Dataset.load(p)
    elif is_log(p):
        ds = read_carmen(p, resolution=resolution)
    elif is_scene_ref(ref):
        ds = dataset_for(ref, seed=seed, sensor=sensor, noise=noise, odom_noise=odom_noise)
    elif p.exists():
        raise DatasetError(f"{p}: cannot tell the format: expected a scene .toml, a dataset .npz or a CARMEN log (.log/.clf[.gz])")
    else:
        raise DatasetError(f"{ref}: no such scene, dataset file or log (scenes: {', '.join(list_scenes())})")
    if max_frames is not None:
        ds = ds.truncated(int(max_frames))
    return ds
