"""A test plugin: a dataset reader for '.npzlog' files (a stored dataset under another name), to
check that a new format is one registered reader and nothing else."""
from bench.data.dataset import Dataset
from bench.data.readers import Reader, register_reader


def read_npzlog(path, resolution=0.05, robot=None):
    ds = Dataset.load(path)
    if robot is not None:
        ds.meta["robot"] = robot
    return ds


register_reader(Reader("npzlog", "a test log (.npzlog)", lambda p: p.name.endswith(".npzlog"), read_npzlog,
                       options=("robot",), noun="test log"))
