"""One Registry type for estimators and pose optimisers.

An entry is a class with a ``Config`` dataclass (its parameters and defaults) plus a name, a
one-line description and parameter overrides; variants are one-line registrations of the same
class with other parameters::

    @OPTIMISERS.register("pso", "particle swarm: w=0.5, c1=c2=1.5, zero initial velocity")
    class PSO(PoseOptimiser): ...

    ESTIMATORS.add("fastslam-pso", GridFastSLAM, "grid FastSLAM with a PSO move", optimiser="pso")

Third-party packages register through the entry-point groups ``fastslam_bench.estimators`` and
``fastslam_bench.optimisers``: each entry point names a module (or callable) that registers on
import; ``load_plugins()`` imports them.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field


class RegistryError(ValueError):
    """Duplicate name, unknown name or bad parameter."""


@dataclass
class Entry:
    name: str
    cls: type
    description: str
    overrides: dict = field(default_factory=dict)

    def config_fields(self):
        cfg = getattr(self.cls, "Config", None)
        return dataclasses.fields(cfg) if cfg is not None and dataclasses.is_dataclass(cfg) else ()

    def defaults(self) -> dict:
        out = {}
        for f in self.config_fields():
            if f.default is not dataclasses.MISSING:
                out[f.name] = f.default
            elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
                out[f.name] = f.default_factory()  # type: ignore[misc]
        out.update(self.overrides)
        return out

    def make_config(self, **params):
        cfg_cls = getattr(self.cls, "Config", None)
        names = {f.name for f in self.config_fields()}
        merged = {**self.overrides, **params}
        unknown = sorted(set(merged) - names)
        if unknown:
            raise RegistryError(f"{self.name}: unknown parameter {unknown[0]!r} (parameters: {', '.join(sorted(names)) or 'none'})")
        hints = typing.get_type_hints(cfg_cls) if cfg_cls is not None else {}
        for k, v in list(merged.items()):
            merged[k] = _coerce(self.name, k, v, hints.get(k))
        try:
            cfg = cfg_cls(**merged) if cfg_cls is not None else None
        except (TypeError, ValueError) as e:
            raise RegistryError(f"{self.name}: {e}") from None
        check = getattr(cfg, "validate", None)
        if check is not None:
            try:
                check()
            except ValueError as e:
                raise RegistryError(f"{self.name}: {e}") from None
        return cfg

    def create(self, **params):
        obj = self.cls(self.make_config(**params))
        if getattr(self.cls, "Config", None) is not None and not hasattr(obj, "config"):
            raise RegistryError(f"{self.name}: {self.cls.__name__}.__init__ does not call super().__init__(config); "
                                "a plugin's parameters are the fields of its Config dataclass, not __init__ arguments")
        return obj


def _coerce(owner, key, value, hint):
    """Turn CLI strings into the declared parameter type (int, float, bool, str, tuple of floats)."""
    if hint is None:
        return value
    origin = typing.get_origin(hint)
    if not isinstance(value, str):  # a suite's TOML value: of the declared type, or refused in one line
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = {bool: isinstance(value, bool), int: number and float(value) == int(value) if number and math.isfinite(value) else False,
              float: number, str: False}.get(hint, True)
        if origin is tuple:
            ok = isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if not ok:
            raise RegistryError(f"{owner}: parameter {key!r} expects {getattr(hint, '__name__', hint)}, "
                                f"got {str(value)[:40]!r}")
        return int(value) if hint is int else value
    try:
        if hint is bool:
            if value.lower() in ("1", "true", "yes", "on"):
                return True
            if value.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(value)
        if hint is int:
            return int(value)
        if hint is float:
            return float(value)
        if origin is tuple:
            return tuple(float(v) for v in value.strip("()[] ").split(","))
        if hint is str or origin is typing.Union or origin is typing.Literal:
            return value
    except ValueError:
        raise RegistryError(f"{owner}: parameter {key!r} expects {getattr(hint, '__name__', hint)}, got {value!r}") from None
    return value


def _same_definition(a: type, b: type) -> bool:
    """Whether two distinct classes are one definition loaded twice (a plugin file loaded by path and
    then imported as a module): same name, same source file and line. Adding one class object twice
    stays an error."""
    import inspect

    if a is b:
        return False
    try:
        return (a.__qualname__ == b.__qualname__ and inspect.getsourcefile(a) == inspect.getsourcefile(b)
                and inspect.getsourcelines(a)[1] == inspect.getsourcelines(b)[1])
    except (OSError, TypeError):
        return False


class Registry:
    def __init__(self, kind: str, group: str):
        self.kind = kind
        self.group = group
        self._entries: dict[str, Entry] = {}
        self._plugins_loaded = False

    def add(self, name: str, cls: type, description: str, **overrides) -> Entry:
        if name in self._entries and _same_definition(self._entries[name].cls, cls) and self._entries[name].overrides == overrides:
            del self._entries[name]  # the same plugin file loaded again (by path, then imported as a module)
        if name in self._entries:
            raise RegistryError(f"{self.kind} {name!r} is already registered (by {self._entries[name].cls.__qualname__})")
        if not description or "\n" in description:
            raise RegistryError(f"{self.kind} {name!r}: give a one-line description")
        entry = Entry(name, cls, description, dict(overrides))
        if overrides:
            entry.make_config()  # fail at registration on a misspelt parameter
        self._entries[name] = entry
        return entry

    def register(self, name: str, description: str, **overrides):
        def deco(cls):
            self.add(name, cls, description, **overrides)
            return cls

        return deco

    def remove(self, name: str):
        self._entries.pop(name, None)

    def get(self, name: str) -> Entry:
        self.load_plugins()
        try:
            return self._entries[name]
        except KeyError:
            raise RegistryError(f"unknown {self.kind} {name!r} (known: {', '.join(self.names())})") from None

    def create(self, name: str, **params):
        return self.get(name).create(**params)

    def names(self) -> list[str]:
        self.load_plugins()
        return list(self._entries)

    def entries(self) -> list[Entry]:
        self.load_plugins()
        return list(self._entries.values())

    def __contains__(self, name) -> bool:
        self.load_plugins()
        return name in self._entries

    def load_plugins(self):
        if self._plugins_loaded:
            return
        self._plugins_loaded = True
        for ep in entry_points(group=self.group):
            obj = ep.load()
            if callable(obj) and not isinstance(obj, type):
                obj()


def entry_points(group: str):
    """``importlib.metadata.entry_points(group=...)``, imported on first use: a command that lists no
    estimators does not pay for it."""
    from importlib.metadata import entry_points as _entry_points

    return _entry_points(group=group)


ESTIMATORS = Registry("estimator", "fastslam_bench.estimators")
OPTIMISERS = Registry("pose optimiser", "fastslam_bench.optimisers")


def instance_name(name: str, params: dict) -> str:
    """``fastslam-pso[particles=50]``: the run name built from the non-default parameters."""
    if not params:
        return name
    inner = ",".join(f"{k}={_fmt(v)}" for k, v in sorted(params.items()))
    return f"{name}[{inner}]"


def _fmt(v):
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (tuple, list)):
        return "(" + ",".join(_fmt(a) for a in v) + ")"
    return str(v)
