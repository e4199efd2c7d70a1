"""A test plugin: a new metric in one file (the estimate's path length against the ground truth's)."""
import numpy as np

from bench.schema import Column, add_column
from bench.score.scoring import scorer

add_column(Column("path_length_ratio", "path length, estimate / ground truth", "", "", "accuracy"))


@scorer
def path_length_ratio(out):
    gt = out.dataset.gt
    if not out.dataset.has_ground_truth:
        return {}
    length = lambda p: float(np.hypot(*np.diff(p[:, :2], axis=0).T).sum())  # noqa: E731
    return {"path_length_ratio": length(out.final) / max(length(gt), 1e-12)}
