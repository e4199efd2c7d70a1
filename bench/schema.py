"""The result schema: every column a run's record may hold, in one table.

A run's record (``record.json``, one row of ``results.csv``) is a flat mapping whose keys are the
``key`` of a row of ``COLUMNS`` or ``p_<parameter>`` (an estimator parameter the spec set). The
runner refuses to write any other key (``check_record``), and the CLI and the report take their
labels, units and the direction that is better from here, so a new metric is one function in
``bench.score.scoring`` and one row below.

``better``: ``"lower"`` or ``"higher"`` for a metric, ``""`` for an identity or bookkeeping column.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Column:
    key: str
    label: str  # as a table header says it, without the unit
    unit: str = ""  # "m", "deg", "s", "ms", "MB" or "" (a number without a unit)
    better: str = ""  # "lower", "higher" or ""
    group: str = "identity"  # identity, accuracy, map, filter, cost, artefact
    type: type = float
    short: str = ""  # a compact table's header, without the unit ("RPE trans"); "" for the label

    @property
    def header(self) -> str:
        """The label with its unit, as a table column is headed: 'ATE RMSE (m)'."""
        return f"{self.label} ({self.unit})" if self.unit else self.label

    @property
    def short_header(self) -> str:
        """The compact header with its unit: 'RPE trans (m)'."""
        s = self.short or self.label
        return f"{s} ({self.unit})" if self.unit else s


_C = Column
COLUMNS: list[Column] = [
    # what ran
    _C("suite", "suite", type=str), _C("experiment", "experiment", type=str), _C("run", "run", type=str),
    _C("estimator", "estimator", type=str), _C("params", "parameters (JSON)", type=str),
    _C("dataset", "dataset", type=str), _C("dataset_kind", "dataset kind", type=str), _C("dataset_name", "dataset name", type=str),
    _C("sensor", "sensor", type=str), _C("noise", "noise model", type=str), _C("odom_noise", "odometry noise scale"),
    _C("seed", "seed", type=int), _C("frames", "frames", type=int),
    _C("status", "status", type=str), _C("error", "error", type=str),
    _C("run_id", "run id", type=str), _C("code_version", "code version (content hash)", type=str),
    _C("git_commit", "git commit", type=str), _C("spec", "run spec (JSON)", type=str),
    _C("environment", "Python and library versions", type=str),
    _C("machine", "processor and usable cores", type=str),
    # trajectory accuracy against a ground-truth trajectory
    _C("ate_rmse", "ATE RMSE", "m", "lower", "accuracy"), _C("ate_mean", "ATE mean", "m", "lower", "accuracy"),
    _C("ate_median", "ATE median", "m", "lower", "accuracy"), _C("ate_max", "ATE max", "m", "lower", "accuracy"),
    _C("ate_se2_rmse", "ATE RMSE, SE(2)-aligned", "m", "lower", "accuracy"),
    _C("ate_se2_mean", "ATE mean, SE(2)-aligned", "m", "lower", "accuracy"),
    _C("ate_se2_median", "ATE median, SE(2)-aligned", "m", "lower", "accuracy"),
    _C("ate_se2_max", "ATE max, SE(2)-aligned", "m", "lower", "accuracy"),
    _C("ate_online_rmse", "ATE RMSE of the online estimates", "m", "lower", "accuracy"),
    _C("final_error", "final position error", "m", "lower", "accuracy"),
    _C("odom_final_error", "odometry final error", "m", "lower", "accuracy"),
    _C("rpe_trans_rmse", "RPE translation, 1 frame", "m", "lower", "accuracy", short="RPE trans"),
    _C("rpe_rot_rmse", "RPE rotation, 1 frame", "deg", "lower", "accuracy", short="RPE rot"),
    _C("rpe_trans_1m_rmse", "RPE translation, 1 m", "m", "lower", "accuracy"),
    _C("nees_mean", "mean NEES", "", "", "accuracy"),  # consistent at 3 (x, y, theta), not lower
    # accuracy on Kuemmerle relations (real logs)
    _C("rel_trans_mean", "relation error, translation mean", "m", "lower", "accuracy", short="relation err."),
    _C("rel_trans_std", "relation error, translation std", "m", "lower", "accuracy"),
    _C("rel_rot_mean", "relation error, rotation mean", "deg", "lower", "accuracy", short="relation err."),
    _C("rel_rot_std", "relation error, rotation std", "deg", "lower", "accuracy"),
    _C("rel_trans2_mean", "squared relation error, translation mean", "m^2", "lower", "accuracy"),
    _C("rel_trans2_std", "squared relation error, translation std", "m^2", "lower", "accuracy"),
    _C("rel_rot2_mean", "squared relation error, rotation mean", "deg^2", "lower", "accuracy"),
    _C("rel_rot2_std", "squared relation error, rotation std", "deg^2", "lower", "accuracy"),
    _C("relations", "relations scored", "", "", "accuracy", int),
    # maps
    _C("iou", "map IoU", "", "higher", "map"), _C("iou_tol1", "map IoU, 1-cell tolerance", "", "higher", "map", short="IoU, 1-cell tol."),
    _C("iou_own", "own-map IoU", "", "higher", "map"),
    _C("landmark_rmse", "landmark RMSE", "m", "lower", "map"),
    _C("landmarks_mapped", "landmarks mapped", "", "higher", "map", int),
    # the particle filter's health (the paper's degeneration claim)
    _C("ess_frac_mean", "mean N_eff / N", "", "higher", "filter", short="N_eff / N"), _C("ess_frac_min", "min N_eff / N", "", "higher", "filter"),
    _C("distinct_frac_mean", "mean distinct particles / N", "", "higher", "filter", short="distinct / N"),
    _C("resample_rate", "resampling rate", "", "", "filter"),
    _C("fit_gain_mean", "mean fitness gain of the move", "", "higher", "filter"),
    _C("spread_mean", "mean particle spread", "m", "", "filter"),
    # cost
    _C("reset_s", "reset time", "s", "lower", "cost"), _C("mapping_s", "mapping time (wall)", "s", "lower", "cost"),
    _C("cpu_s", "mapping time (CPU)", "s", "lower", "cost"),
    _C("finish_s", "end-of-data work (wall; in the mapping time)", "s", "lower", "cost", short="finish"),
    _C("processed_scans", "processed scans", "", "", "cost", int),
    _C("cpu_ms_per_scan", "CPU per processed scan", "ms", "lower", "cost"),
    _C("step_median_ms", "step median", "ms", "lower", "cost"), _C("step_max_ms", "step max", "ms", "lower", "cost"),
    _C("wall_s", "run wall time", "s", "lower", "cost"), _C("run_peak_mb", "run peak memory (RSS above its start)", "MB", "lower", "cost"),
    _C("map_mb", "particle maps", "MB", "lower", "cost"),
    # artefacts beside the record
    _C("trajectory_file", "trajectory (TUM)", group="artefact", type=str), _C("map_file", "map (YAML + PGM)", group="artefact", type=str),
    _C("own_map_file", "estimator's own map", group="artefact", type=str),
    _C("diagnostics_file", "per-step diagnostics (CSV)", group="artefact", type=str),
]
BY_KEY: dict[str, Column] = {c.key: c for c in COLUMNS}


def add_column(col: Column) -> Column:
    """Declare a new record column (a plugin's metric, with its scorer in ``bench.score.scoring``).
    Declaring the same column again is a no-op; another column under a taken key is an error."""
    old = BY_KEY.get(col.key)
    if old is not None:
        if old == col:
            return old
        raise KeyError(f"result column {col.key!r} is already declared ({old.label})")
    COLUMNS.append(col)
    BY_KEY[col.key] = col
    return col
PARAM_PREFIX = "p_"


def column(key: str) -> Column:
    """The row of ``key``; a ``p_<name>`` parameter column gets a generated one."""
    if key in BY_KEY:
        return BY_KEY[key]
    if key.startswith(PARAM_PREFIX):
        return Column(key, f"parameter {key[len(PARAM_PREFIX):]}", type=object)
    raise KeyError(f"{key!r} is not a result column (add a row to bench.schema.COLUMNS)")


def header(key: str) -> str:
    """'ATE RMSE (m)' for 'ate_rmse'."""
    return column(key).header


def short_header(key: str) -> str:
    """'RPE trans (m)' for 'rpe_trans_rmse'."""
    return column(key).short_header


def check_record(rec: dict) -> None:
    """Refuse a record key that is neither a column nor a parameter: a metric added without its row."""
    bad = sorted(k for k in rec if k not in BY_KEY and not k.startswith(PARAM_PREFIX))
    if bad:
        raise KeyError(f"record keys without a row in bench.schema.COLUMNS: {', '.join(bad)}")
