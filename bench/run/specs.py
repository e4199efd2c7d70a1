"""Experiment suites: scenes or logs x estimators x parameter grids x seeds, from a TOML file.

A suite is ``suites/<name>.toml`` (or any path); see docs/reports.md for the format. Expansion gives
one :class:`RunSpec` per run, named from its parameters (``fastslam-pso[particles=50]``).
"""
from __future__ import annotations

import hashlib
import itertools
import json
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

from algorithms import ESTIMATORS, RegistryError, instance_name

from bench import PROJECT_ROOT, SUITES
from bench.errors import ConfigError, located, read_toml, resolve_named_toml
from bench.data.scene import is_scene_ref
from bench.data.sensors import NoiseModel

TOP_KEYS = {"name", "description", "seeds", "time_limit", "defaults", "experiment"}
# an experiment's keys, besides the options of the dataset readers (bench.data.readers: a bag's scan_topic, ...)
BASE_EXP_KEYS = {"name", "scenes", "logs", "datasets", "estimators", "params", "seeds", "sensor", "noise", "odom_noise",
                 "max_frames", "time_limit", "resolution", "description"}


def exp_keys() -> set[str]:
    from bench.data.readers import reader_options

    return BASE_EXP_KEYS | reader_options()


def default_keys() -> set[str]:
    return exp_keys() - {"name", "scenes", "logs", "datasets", "estimators", "description"}


def suites_dir() -> Path:
    return Path(os.environ.get("FASTSLAM_BENCH_SUITES", SUITES))


@dataclass(frozen=True)
class DataSpec:
    kind: str  # scene | log | file
    ref: str
    sensor: str | None = None
    noise: str | None = None
    odom_noise: float = 1.0
    max_frames: int | None = None
    resolution: float = 0.05  # logs only
    options: tuple = ()  # ROS bags: sorted (key, value) pairs of scan_topic, odom_topic, gt

    @property
    def label(self) -> str:
        return Path(self.ref).name.split(".")[0] if self.kind != "scene" else Path(self.ref).stem if self.ref.endswith(".toml") else self.ref


@dataclass(frozen=True)
class RunSpec:
    suite: str
    experiment: str
    estimator: str
    params: tuple  # sorted (key, value) pairs
    data: DataSpec
    seed: int
    time_limit: float = 0.0  # seconds; 0 = none

    @property
    def name(self) -> str:
        return instance_name(self.estimator, dict(self.params))

    def params_dict(self) -> dict:
        return nest_params(dict(self.params))

    def key(self) -> dict:
        d = asdict(self)
        d.pop("suite")
        d.pop("experiment")
        d.pop("time_limit")
        d["params"] = [list(p) for p in self.params]
        return d

    def run_id(self, code_version: str) -> str:
        blob = json.dumps({"spec": self.key(), "code": code_version}, sort_keys=True, default=str)
        return hashlib.sha1(blob.encode()).hexdigest()[:16]


@dataclass
class Suite:
    name: str
    description: str
    path: Path
    runs: list = field(default_factory=list)


def normalise_params(entry, params: dict) -> dict:
    """Parameter values as the estimator's Config reads them (CLI strings coerced: "20" -> 20),
    so that the same run written two ways gets the same id. Raises RegistryError."""
    cfg = entry.make_config(**nest_params(params))
    out = {}
    for k, v in params.items():
        out[k] = getattr(cfg, k) if "." not in k and hasattr(cfg, k) else v
    return out


def nest_params(flat: dict) -> dict:
    """``optimiser.iterations=20`` -> ``optimiser_params={"iterations": 20}``."""
    out = {}
    for k, v in flat.items():
        if "." in k:
            head, tail = k.split(".", 1)
            out.setdefault(f"{head}_params", {})[tail] = v
        else:
            out[k] = v
    return out


_EST_RE = re.compile(r"^\s*([A-Za-z0-9_.\-]+)\s*(?:\[(.*)\])?\s*$")


def parse_estimator(text: str) -> tuple[str, dict]:
    """``kiss-icp[odometry_guess=true,voxel_size=0.1]`` -> (name, params)."""
    m = _EST_RE.match(text)
    if not m:
        raise ConfigError(f"cannot read estimator {text!r} (write NAME or NAME[key=value,...])")
    params = {}
    if m.group(2):
        for part in m.group(2).split(","):
            if not part.strip():
                continue
            k, eq, v = part.partition("=")
            if not eq:
                raise ConfigError(f"estimator {text!r}: parameter {part!r} needs key=value")
            params[k.strip()] = v.strip()
    return m.group(1), params


def resolve_suite_path(name_or_path) -> Path:
    return resolve_named_toml(name_or_path, suites_dir(), "suite", ConfigError)


def _as_list(v):
    return v if isinstance(v, list) else [v]


def load_suite(name_or_path) -> Suite:
    path = resolve_suite_path(name_or_path)
    data = read_toml(path, "suite file (.toml)", ConfigError)
    for k in data:
        if k not in TOP_KEYS:
            raise ConfigError(located(path, k, f"unknown key (allowed: {', '.join(sorted(TOP_KEYS))})"))
    exps = data.get("experiment")
    if not isinstance(exps, list) or not exps:
        raise ConfigError(located(path, "experiment", "give at least one [[experiment]] table"))
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        raise ConfigError(located(path, "defaults", "expected a table"))
    for k in defaults:
        if k not in default_keys():
            raise ConfigError(located(path, f"defaults.{k}", f"unknown key (allowed: {', '.join(sorted(default_keys()))})"))
    top_seeds = data.get("seeds", [0])
    top_limit = data.get("time_limit", 0)
    name = data.get("name", path.stem)
    suite = Suite(name=name, description=data.get("description", ""), path=path)
    for n, exp in enumerate(exps):
        where = f"experiment[{n}]"
        if not isinstance(exp, dict):
            raise ConfigError(located(path, where, "expected a table"))
        for k in exp:
            if k not in exp_keys():
                raise ConfigError(located(path, f"{where}.{k}", f"unknown key (allowed: {', '.join(sorted(exp_keys()))})"))
        e = {**defaults, **exp}
        if "params" in defaults and "params" in exp:
            e["params"] = {**defaults["params"], **exp["params"]}
        suite.runs.extend(_expand(path, where, name, e, top_seeds, top_limit))
    return suite


def _expand(path, where, suite_name, e, top_seeds, top_limit):
    ename = e.get("name", where)
    sources = []
    for key, kind in (("scenes", "scene"), ("logs", "log"), ("datasets", "file")):
        for ref in _as_list(e.get(key, [])):
            if not isinstance(ref, str):
                raise ConfigError(located(path, f"{where}.{key}", f"expected names or paths, got {ref!r}"))
            if kind == "scene" and not is_scene_ref(ref):
                raise ConfigError(located(path, f"{where}.{key}", f"unknown scene {ref!r}"))
            if kind == "log" and _is_registry_log(ref, path):
                pass  # a public log by name: fetched (or skipped, saying why) when the suite runs
            elif kind != "scene":
                p = Path(ref)
                if not p.is_absolute():
                    # relative to the suite file, else to the working folder, else to a checkout's root
                    tries = [path.parent / p, Path.cwd() / p] + ([PROJECT_ROOT / p] if PROJECT_ROOT is not None else [])
                    p = next((t for t in tries if t.exists()), tries[-1]).resolve()
                from bench.data.readers import reader_for

                r = reader_for(p)
                if not p.is_file() and not (p.is_dir() and r is not None and r.folder):
                    raise ConfigError(located(path, f"{where}.{key}", f"{ref!r}: {'is a folder' if p.is_dir() else 'no such file'}"
                                              f" ({p})"))
                ref = str(p)
            sources.append((kind, ref))
    if not sources:
        raise ConfigError(located(path, where, "give scenes, logs or datasets"))
    ests = e.get("estimators")
    if not isinstance(ests, list) or not ests:
        raise ConfigError(located(path, f"{where}.estimators", "give a non-empty list of estimator names"))
    seeds = e.get("seeds", top_seeds)
    if not isinstance(seeds, list) or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds) or not seeds:
        raise ConfigError(located(path, f"{where}.seeds", "expected a non-empty list of integers"))
    grid = e.get("params", {})
    if not isinstance(grid, dict):
        raise ConfigError(located(path, f"{where}.params", "expected a table of parameter values or lists"))
    noises = _as_list(e.get("noise", None))
    for nz in noises:
        if nz is not None:
            try:
                NoiseModel.parse(nz)
            except ConfigError as err:
                raise ConfigError(located(path, f"{where}.noise", str(err))) from None
    sensor = e.get("sensor")
    if sensor is not None:
        from bench.data.sensors import get_profile

        try:
            get_profile(sensor)
        except ConfigError as err:
            raise ConfigError(located(path, f"{where}.sensor", str(err))) from None
    odom = e.get("odom_noise", 1.0)
    maxf = e.get("max_frames")
    if maxf is not None and (not isinstance(maxf, int) or isinstance(maxf, bool) or maxf < 1):
        raise ConfigError(located(path, f"{where}.max_frames", f"expected a whole number of frames >= 1, got {maxf!r}"))
    limit = e.get("time_limit", top_limit) or 0
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or limit < 0:
        raise ConfigError(located(path, f"{where}.time_limit", f"expected seconds >= 0 (0: no limit), got {limit!r}"))
    limit = float(limit)
    res = e.get("resolution", 0.05)
    if isinstance(res, bool) or not isinstance(res, (int, float)) or not (0 < res <= 100):
        raise ConfigError(located(path, f"{where}.resolution", f"expected a map resolution in metres (0 < r <= 100), "
                                                               f"got {str(res)[:40]}"))
    res = float(res)
    from bench.data.readers import READERS, reader_options

    path_opts = {o for r in READERS for o in r.path_options}
    bag_opts = {}  # options passed through to the readers of this experiment's logs
    for k in sorted(reader_options()):
        if k in e:
            if not isinstance(e[k], str):
                raise ConfigError(located(path, f"{where}.{k}", f"expected a string, got {e[k]!r}"))
            v = e[k]
            if k in path_opts and not Path(v).is_absolute():
                v = str((path.parent / v).resolve())
            bag_opts[k] = v
    used = set()
    specs = []
    for est_text in ests:
        if not isinstance(est_text, str):
            raise ConfigError(located(path, f"{where}.estimators", f"expected names, got {est_text!r}"))
        try:
            name, inline = parse_estimator(est_text)
            entry = ESTIMATORS.get(name)
        except (ConfigError, RegistryError) as err:
            raise ConfigError(located(path, f"{where}.estimators", str(err))) from None
        fields = set(entry.defaults())
        applicable = {k: _as_list(v) for k, v in grid.items() if k.split(".")[0] in fields or
                      (k.split(".")[0] + "_params") in fields}
        used |= set(applicable)
        keys = sorted(applicable)
        for combo in itertools.product(*(applicable[k] for k in keys)):
            params = dict(inline)
            params.update(dict(zip(keys, combo)))
            try:
                params = normalise_params(entry, params)
            except RegistryError as err:
                raise ConfigError(located(path, f"{where}.estimators", str(err))) from None
            for (kind, ref), nz, seed in itertools.product(sources, noises, seeds):
                ds = DataSpec(kind=kind, ref=ref, sensor=sensor if kind == "scene" else None,
                              noise=nz if kind == "scene" else None, odom_noise=float(odom),
                              max_frames=int(maxf) if maxf else None, resolution=res,
                              options=tuple(sorted(bag_opts.items())) if kind == "log" else ())
                specs.append(RunSpec(suite=suite_name, experiment=ename, estimator=name,
                                     params=tuple(sorted((k, _freeze(v)) for k, v in params.items())),
                                     data=ds, seed=int(seed), time_limit=limit))
    unused = set(grid) - used
    if unused:
        k = sorted(unused)[0]
        raise ConfigError(located(path, f"{where}.params.{k}", "no estimator of this experiment has this parameter"))
    return specs


def _is_registry_log(ref: str, suite_path: Path) -> bool:
    """A bare name of the dataset registry (``intel``, ``fr079``) with no file of that name beside
    the suite or in the working folder."""
    from bench.data.registry import is_registered

    return is_registered(ref) and not (suite_path.parent / ref).exists() and not Path(ref).exists()


def _freeze(v):
    return tuple(v) if isinstance(v, list) else v
