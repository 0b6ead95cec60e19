"""Deploy files: TOML in, validated frozen dataclasses out.

Every table maps onto a dataclass; an unknown key, a wrong type or a bad choice
raises `ConfigError` naming the dotted key and what is allowed. `--set a.b=v`
overrides any key before validation.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from runtime.bus import BusConfig, namespace

T = TypeVar("T")


class ConfigError(ValueError):
    """A deploy-file problem; `key` is the dotted key at fault."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(f"{key}: {reason}" if key else reason)
        self.key = key
        self.reason = reason


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (tuple, list, Sequence):
        return "array"
    if origin in (dict, Mapping):
        return "table"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "nothing"
    return getattr(tp, "__name__", str(tp))


def _coerce(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(a, value, where)
            except ConfigError as e:
                errors.append(e.reason)
        raise ConfigError(where, f"expected {_type_name(tp)}, got {value!r}")
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(where, f"must be one of {', '.join(map(repr, choices))}; got {value!r}")
        return value
    if origin in (tuple, list, Sequence):
        if not isinstance(value, list | tuple):
            raise ConfigError(where, f"expected an array, got {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(where, f"expected {len(args)} items, got {len(value)}")
            return tuple(_coerce(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
        item = args[0] if args else Any
        out = [_coerce(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin in (dict, Mapping):
        if not isinstance(value, dict):
            raise ConfigError(where, f"expected a table, got {value!r}")
        args = typing.get_args(tp)
        vt = args[1] if args else Any
        return {str(k): _coerce(vt, v, f"{where}.{k}") for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(where, f"expected a table, got {value!r}")
        return build(tp, value, where)  # type: ignore[arg-type]
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(where, f"expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(where, f"expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(where, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(where, f"must be finite, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(where, f"expected a string, got {value!r}")
        return value
    raise ConfigError(where, f"unsupported field type {tp!r}")


def build(cls: type[T], table: Mapping[str, Any], where: str = "", *, ignore: Sequence[str] = ()) -> T:
    """Build dataclass `cls` from `table`, validating names and types; `ignore` lists
    keys that belong to someone else."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    prefix = f"{where}." if where else ""
    for k in table:
        if k not in fields and k not in ignore:
            allowed = ", ".join(sorted([*fields, *ignore]))
            raise ConfigError(f"{prefix}{k}", f"unknown key; allowed here: {allowed}")
    kwargs = {}
    for name, f in fields.items():
        if name in table:
            kwargs[name] = _coerce(hints[name], table[name], f"{prefix}{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{prefix}{name}", "missing")
    try:
        return cls(**kwargs)
    except ValueError as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(where, str(e)) from None


def to_table(obj: Any) -> Any:
    """The inverse of `build`: a dataclass as plain TOML/JSON-ready values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_table(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_table(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_table(v) for k, v in obj.items()}
    return obj


# --- the deploy file's sections ---


@dataclass(frozen=True)
class RobotConfig:
    name: str = "baxter"
    namespace: str = ""

    @property
    def ns(self) -> str:
        return self.namespace or namespace(self.name)


@dataclass(frozen=True)
class TableConfig:
    size: tuple[float, float] = (1.135, 1.88)
    grid: tuple[int, int] = (9, 15)

    def __post_init__(self) -> None:
        if min(self.size) <= 0:
            raise ConfigError("table.size", "both sides must be positive metres")
        if min(self.grid) < 1:
            raise ConfigError("table.grid", "needs at least one cell each way")


@dataclass(frozen=True)
class ObjectConfig:
    name: str
    xy: tuple[float, float]


DEFAULT_OBJECTS = (
    ObjectConfig("bowl", (0.30, 0.45)),
    ObjectConfig("fork", (0.55, 0.95)),
    ObjectConfig("spoon", (0.80, 1.45)),
    ObjectConfig("cup", (0.25, 1.60)),
)


@dataclass(frozen=True)
class SceneConfig:
    objects: tuple[ObjectConfig, ...] = DEFAULT_OBJECTS
    held: str = "box"


RESTART_POLICIES = ("never", "on-failure", "always")


@dataclass(frozen=True)
class RestartPolicy:
    """dora-rs's vocabulary: policy, doubling delay up to a maximum, restarts per window."""

    restart: str = "on-failure"
    restart_delay: float = 0.2
    max_restart_delay: float = 5.0
    max_restarts: int = 5
    restart_window: float = 60.0
    stop_timeout: float = 3.0
    ready_timeout: float = 30.0

    def __post_init__(self) -> None:
        if self.restart not in RESTART_POLICIES:
            raise ConfigError("restart", f"must be one of {', '.join(RESTART_POLICIES)}; got {self.restart!r}")


RESTART_KEYS = tuple(f.name for f in dataclasses.fields(RestartPolicy))


@dataclass(frozen=True)
class ProcessConfig:
    """One `[processes.<name>]` table, split into what it configures."""

    name: str
    enabled: bool
    restart: RestartPolicy
    options: Any
    driver: str | None
    driver_config: Any
    host: str = ""


@dataclass(frozen=True)
class Deploy:
    bus: BusConfig
    robot: RobotConfig
    table: TableConfig
    scene: SceneConfig
    processes: Mapping[str, ProcessConfig]
    source: str = ""
    raw: Mapping[str, Any] = field(default_factory=dict)

    @property
    def ns(self) -> str:
        return self.robot.ns


# --- processes: each names its options and drivers (see runtime.process.ProcessSpec) ---

PROCESS_MODULES = {
    "tracking": "processes.tracking.main",
    "speech": "processes.speech.main",
    "planner": "processes.planner.main",
    "arm": "processes.arm.main",
    "face": "processes.face.main",
    "testnode": "processes.testnode.main",
}


def process_spec(name: str) -> Any:
    """The ProcessSpec of a process kind (imports only its light main module)."""
    if name not in PROCESS_MODULES:
        raise ConfigError(f"processes.{name}", f"unknown process; known: {', '.join(PROCESS_MODULES)}")
    return importlib.import_module(PROCESS_MODULES[name]).SPEC


def _process(name: str, table: Mapping[str, Any], where: str) -> ProcessConfig:
    kind = table.get("kind", name)
    if not isinstance(kind, str):
        raise ConfigError(f"{where}.kind", f"expected a process kind name, got {kind!r}")
    spec = process_spec(kind) if kind in PROCESS_MODULES else None
    if spec is None:
        raise ConfigError(f"{where}", f"unknown process; known: {', '.join(PROCESS_MODULES)}")
    restart = build(RestartPolicy, {k: v for k, v in table.items() if k in RESTART_KEYS}, where)
    driver_name = table.get("driver")
    driver_cls = None
    if spec.drivers:
        if driver_name is None:
            driver_name = next(iter(spec.drivers))
        if driver_name not in spec.drivers:
            raise ConfigError(
                f"{where}.driver", f"unknown driver {driver_name!r}; choices: {', '.join(spec.drivers)}"
            )
        driver_cls = spec.drivers[driver_name]
    elif driver_name is not None:
        raise ConfigError(f"{where}.driver", f"the {kind} process has no drivers")
    option_keys = [f.name for f in dataclasses.fields(spec.options)]
    driver_keys = [f.name for f in dataclasses.fields(driver_cls)] if driver_cls else []
    own = ("driver", "enabled", "kind", "host", *RESTART_KEYS)
    clash = set(own) & {*option_keys, *driver_keys}
    if clash:  # a programming error in a process or driver, caught before it misroutes a key
        raise ConfigError(where, f"{kind}'s options or driver {driver_name!r} reuse the process keys "
                                 f"{', '.join(sorted(clash))}; rename them")
    for k in table:
        if k not in own and k not in option_keys and k not in driver_keys:
            allowed = ", ".join(sorted({*own, *option_keys, *driver_keys}))
            raise ConfigError(f"{where}.{k}", f"unknown key; allowed here: {allowed}")
    options = build(spec.options, {k: v for k, v in table.items() if k in option_keys}, where)
    driver_config = (
        build(driver_cls, {k: v for k, v in table.items() if k in driver_keys}, where) if driver_cls else None
    )
    enabled = _coerce(bool, table.get("enabled", True), f"{where}.enabled")
    host = _coerce(str, table.get("host", ""), f"{where}.host")
    return ProcessConfig(name, enabled, restart, options, driver_name, driver_config, host)


SECTIONS = ("bus", "robot", "table", "scene", "processes")


def parse_deploy(raw: Mapping[str, Any], source: str = "") -> Deploy:
    for k in raw:
        if k not in SECTIONS:
            raise ConfigError(k, f"unknown section; allowed: {', '.join(SECTIONS)}")
    procs_raw = raw.get("processes", {})
    if not isinstance(procs_raw, dict):
        raise ConfigError("processes", "expected a table of [processes.<name>] tables")
    procs = {}
    for name, table in procs_raw.items():
        if not isinstance(table, dict):
            raise ConfigError(f"processes.{name}", "expected a table")
        procs[name] = _process(name, table, f"processes.{name}")
    return Deploy(
        bus=build(BusConfig, raw.get("bus", {}), "bus"),
        robot=build(RobotConfig, raw.get("robot", {}), "robot"),
        table=build(TableConfig, raw.get("table", {}), "table"),
        scene=build(SceneConfig, raw.get("scene", {}), "scene"),
        processes=procs,
        source=source,
        raw=raw,
    )


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_sets(raw: dict[str, Any], sets: Sequence[str]) -> dict[str, Any]:
    """Apply `a.b.c=value` overrides (value as TOML, else a plain string) to a raw table."""
    for s in sets:
        if "=" not in s:
            raise ConfigError(s, "an override is KEY=VALUE, e.g. processes.arm.driver=file")
        dotted, value = s.split("=", 1)
        parts = dotted.strip().split(".")
        node = raw
        for i, p in enumerate(parts[:-1]):
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ConfigError(".".join(parts[: i + 1]), "is a value, not a table")
            node = nxt
        node[parts[-1]] = _parse_value(value.strip())
    return raw


def load_raw(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ConfigError("", f"deploy file {p} not found")
    try:
        return tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("", f"{p} is not valid TOML: {e}") from None


def load_deploy(path: str | Path, sets: Sequence[str] = ()) -> Deploy:
    raw = apply_sets(load_raw(path), sets)
    return parse_deploy(raw, str(path))
