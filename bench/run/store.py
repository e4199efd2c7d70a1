"""The result store: ``<out>/runs/<run_id>/`` with ``record.json`` and the run's artefacts, written
atomically (a temporary folder moved into place), and loading it as one table.
"""
from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import asdict
from pathlib import Path

import numpy as np

from bench.errors import BenchError
from bench.run.plugins import code_version, git_commit


# ----------------------------------------------------------------------------- storage
def _clean(v):
    if isinstance(v, (np.floating,)):
        v = float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, tuple):
        return list(v)
    return v


class ResultStore:
    """A results folder: ``runs/<run_id>/`` per finished run (see the module doc)."""

    def __init__(self, root):
        self.root = Path(root)
        self.runs = self.root / "runs"

    def done(self) -> set[str]:
        if not self.runs.exists():
            return set()
        return {p.parent.name for p in _records(self.runs)}

    def statuses(self) -> dict[str, str]:
        """Run id -> status of every stored run; 'damaged' where its record cannot be read."""
        out = {}
        for p in _records(self.runs) if self.runs.exists() else ():
            try:
                out[p.parent.name] = str(json.loads(p.read_text()).get("status", "damaged"))
            except (OSError, ValueError):
                out[p.parent.name] = "damaged"
        return out

    def unavailable(self) -> set[str]:
        """Run ids stored as skipped because their public log could not be had (tried again by the
        next run of the suite)."""
        from bench.run.execution import UNAVAILABLE

        out = set()
        for p in _records(self.runs) if self.runs.exists() else ():
            try:
                r = json.loads(p.read_text())
            except (OSError, ValueError):
                continue
            if r.get("status") == "skipped" and str(r.get("error", "")).startswith(UNAVAILABLE):
                out.add(p.parent.name)
        return out

    def clean_stale(self) -> int:
        """Remove the half-written run folders of writers that no longer exist (a run killed
        between writing its files and moving them into place); returns how many."""
        n = 0
        for tmp in self.runs.glob(".tmp-*") if self.runs.exists() else ():
            try:
                pid = int(tmp.name.rsplit("-", 1)[1])
            except (IndexError, ValueError):
                continue
            if not _alive(pid):
                shutil.rmtree(tmp, ignore_errors=True)
                n += 1
        return n

    def remove_own_temporary(self) -> int:
        """Remove this process's half-written run folders (on an interruption); returns how many."""
        n = 0
        for tmp in self.runs.glob(f".tmp-*-{os.getpid()}") if self.runs.exists() else ():
            shutil.rmtree(tmp, ignore_errors=True)
            n += 1
        return n

    def write(self, run_id: str, spec, payload: dict, code: str | None = None):
        from bench.data.formats import write_map, write_tum

        rec = dict(payload["record"])
        rec["run_id"] = run_id
        rec["code_version"] = code or code_version()
        commit = git_commit()
        if commit:
            rec["git_commit"] = commit
        rec["spec"] = json.dumps({**asdict(spec), "params": [list(p) for p in spec.params]}, default=str)
        self.runs.mkdir(parents=True, exist_ok=True)
        tmp = self.runs / f".tmp-{run_id}-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        if "final" in payload:
            write_tum(tmp / "trajectory.tum", payload["t"], payload["final"])
            write_tum(tmp / "online.tum", payload["t"], payload["online"])
            rec["trajectory_file"] = f"runs/{run_id}/trajectory.tum"
        if "gt" in payload:
            write_tum(tmp / "ground_truth.tum", payload["t"], payload["gt"])
        if "map" in payload:
            write_map(tmp / "map", *payload["map"])
            rec["map_file"] = f"runs/{run_id}/map.yaml"
        if "own_map" in payload:
            write_map(tmp / "own_map", *payload["own_map"])
            rec["own_map_file"] = f"runs/{run_id}/own_map.yaml"
        if payload.get("pose_graph") is not None and payload["pose_graph"].get("g2o"):
            (tmp / "pose_graph.g2o").write_text(payload["pose_graph"]["g2o"])
            rec["pose_graph_file"] = f"runs/{run_id}/pose_graph.g2o"
        if payload.get("diagnostics"):
            import pandas as pd

            pd.DataFrame(payload["diagnostics"]).to_csv(tmp / "diagnostics.csv", index_label="frame")
            rec["diagnostics_file"] = f"runs/{run_id}/diagnostics.csv"
        if payload.get("traceback"):
            (tmp / "traceback.txt").write_text(payload["traceback"])
        with open(tmp / "record.json", "w") as fh:
            json.dump({k: _clean(v) for k, v in rec.items()}, fh, indent=1, default=str)
            fh.flush()
            os.fsync(fh.fileno())
        final = self.runs / run_id
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)

    def load(self):
        return load_results(self.root)


def _records(runs: Path):
    """record.json of every finished run: a run folder, not a writer's hidden temporary one."""
    return sorted(p for p in runs.glob("*/record.json") if not p.parent.name.startswith("."))


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def load_results(root):
    """The runs of a results folder as one pandas DataFrame, one flat row per run spec.

    A folder that holds one spec under several code versions (runs made before and after a code
    change) gives the run of the current code version, else the newest one; the count of records
    left out is ``df.attrs["superseded"]``. Statistics over seeds never see a run twice."""
    import pandas as pd

    root = Path(root)
    if root.is_file() and root.suffix == ".csv":
        return pd.read_csv(root)
    runs = root / "runs"
    if not runs.exists():
        raise BenchError(f"{root}: no results here (expected a runs/ folder)")
    current = code_version()
    best: dict = {}  # spec -> (rank, record)
    n = 0
    for p in _records(runs):
        try:
            rec = json.loads(p.read_text())
            rank = (rec.get("code_version") == current, p.stat().st_mtime)
        except (json.JSONDecodeError, OSError) as e:
            raise BenchError(f"{p}: damaged record ({e})") from None
        n += 1
        key = rec.get("spec") or rec.get("run_id") or str(p)
        if key not in best or rank > best[key][0]:
            best[key] = (rank, rec)
    df = pd.DataFrame([rec for _, rec in best.values()])
    df.attrs["root"] = str(root)
    df.attrs["superseded"] = n - len(best)
    return df
