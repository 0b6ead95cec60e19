"""Deploy files: TOML in, validated frozen dataclasses out.

Every table maps onto a dataclass; an unknown key, a wrong type or a bad choice
raises `ConfigError` naming the dotted key and what is allowed. `--set a.b=v`
overrides any key before validation.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import importlib.metadata
import math
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from placemate.runtime.messages import BY_KEY
from placemate.runtime.tls import NAME_RE

T = TypeVar("T")

# Field metadata of a path a deploy file names (an input file, a certificate folder, a
# cache): a relative one is relative to the deploy file's folder, as in ROS launch files,
# so a deploy file and the files beside it work from any directory.
DEPLOY_PATH = {"path": "deploy"}
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
MODES = ("peer", "client", "router")


def namespace(robot: str) -> str:
    return f"placemate/{robot}"


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the bus. `router_listen` is where the supervisor's router listens.

    `tls_dir`: the folder `placemate certs` wrote; a process presents `<name>.pem`.
    `writers`: key (under the namespace) -> the only certificate names that may put on it.
    """

    mode: str = "peer"
    connect: tuple[str, ...] = (DEFAULT_ROUTER,)
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    router_listen: tuple[str, ...] = (DEFAULT_ROUTER,)
    multicast: bool = False
    router_host: str = ""  # whose supervisor hosts the router ("" = any); see `placemate up --host`
    # seconds a silent link is trusted before its peers count as gone (keep-alives every lease/4);
    # zenoh's 10 s would let a cut link go unnoticed and deliver stale commands when it returns
    lease: float = 10.0
    tls: dict[str, str] = field(default_factory=dict)
    tls_dir: str = ""  # relative to the working directory, like the run and state folders
    writers: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"bus.mode must be one of {', '.join(MODES)}; got {self.mode!r}")
        if not 0.1 <= self.lease <= 3600:
            raise ValueError(f"bus.lease must be 0.1..3600 seconds; got {self.lease}")
        if self.writers and not self.tls_dir:
            raise ValueError("bus.writers needs bus.tls_dir: access control knows processes by their "
                             "certificates (make them with `placemate certs DIR`)")
        for k, names in self.writers.items():
            if k not in BY_KEY:
                raise ValueError(f"bus.writers: unknown key {k!r}; keys: {', '.join(BY_KEY)}")
            if not names:
                raise ValueError(f"bus.writers.{k!r}: name at least one process that may put on it")
            for n in names:
                if not NAME_RE.match(n):
                    raise ValueError(f"bus.writers.{k!r}: {n!r} is not a process name (letters, digits, _ and -)")
        if not self.tls_dir:
            return
        if self.mode == "peer":
            raise ValueError('bus.mode must be "client" with bus.tls_dir: peers connect to each other directly, '
                             "past the router and its access control, and only the router's certificate may "
                             "accept connections")
        for name in ("connect", "listen", "router_listen"):
            for endpoint in getattr(self, name):
                if not endpoint.startswith("tls/"):
                    raise ValueError(f"bus.{name}: {endpoint!r} is not a tls/HOST:PORT endpoint, "
                                     "which bus.tls_dir needs for every endpoint")
        if self.mode == "client" and self.listen:
            raise ValueError("bus.listen must be [] with bus.tls_dir: a listening client could be reached "
                             "directly, past the router's access control")

    def as_router(self) -> BusConfig:
        """The config of the session that hosts the rendezvous point."""
        return BusConfig(
            mode="router",
            connect=(),
            listen=self.router_listen,
            router_listen=self.router_listen,
            multicast=self.multicast,
            router_host=self.router_host,
            lease=self.lease,
            tls=self.tls,
            tls_dir=self.tls_dir,
            writers=self.writers,
        )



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


@dataclass(frozen=True)
class PathBase:
    """Where relative `DEPLOY_PATH` fields resolve: the deploy file's folder, or the
    working directory for keys given on the command line (`--set KEY=...`)."""

    folder: Path
    from_command_line: frozenset[str] = frozenset()

    def resolve(self, key: str, value: str) -> str:
        if not value or Path(value).is_absolute():
            return value
        base = Path.cwd() if key in self.from_command_line else self.folder
        return str(base / value)


def build(cls: type[T], table: Mapping[str, Any], where: str = "", *, ignore: Sequence[str] = (),
          paths: PathBase | None = None) -> T:
    """Build dataclass `cls` from `table`, validating names and types; `ignore` lists
    keys that belong to someone else; `paths` resolves relative `DEPLOY_PATH` fields."""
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
            if paths is not None and f.metadata == DEPLOY_PATH and isinstance(kwargs[name], str):
                kwargs[name] = paths.resolve(f"{prefix}{name}", kwargs[name])
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{prefix}{name}", "missing")
    try:
        return cls(**kwargs)
    except ValueError as e:
        if isinstance(e, ConfigError):
            if not where or e.key == where or e.key.startswith(prefix):
                raise
            raise ConfigError(f"{prefix}{e.key}", e.reason) from None  # a key of this table, named alone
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

    def __post_init__(self) -> None:
        if not NAME_RE.match(self.name):
            raise ConfigError("robot.name", f"{self.name!r} is not a name: 1..64 letters, digits, _ and - "
                                            "(it is a key of the bus, where * and $ are wildcards)")
        chunks = self.namespace.split("/")
        if self.namespace and not all(NAME_RE.match(c) for c in chunks):
            raise ConfigError("robot.namespace", f"{self.namespace!r}: write NAME/NAME/..., each name letters, "
                                                 "digits, _ and - (no wildcards, no empty parts)")

    @property
    def ns(self) -> str:
        return self.namespace or namespace(self.name)


# The planner's decision latency and the arm's start-up clearance map grow with the cells
# (docs/planner.md: 540 cells decide in about 2 ms; 135 cells map in a few seconds).
MAX_GRID_CELLS = 1024


@dataclass(frozen=True)
class TableConfig:
    size: tuple[float, float] = (1.135, 1.88)
    grid: tuple[int, int] = (9, 15)

    def __post_init__(self) -> None:
        if min(self.size) <= 0:
            raise ConfigError("table.size", "both sides must be positive metres")
        if min(self.grid) < 1:
            raise ConfigError("table.grid", "needs at least one cell each way")
        if self.grid[0] * self.grid[1] > MAX_GRID_CELLS:
            raise ConfigError("table.grid", f"{self.grid[0]} x {self.grid[1]} cells is over the {MAX_GRID_CELLS} "
                                            "the planner decides on within its latency budget and the arm maps "
                                            "at start-up; use a coarser grid (the default is 9 x 15)")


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
        if self.max_restarts < 0:
            raise ConfigError("max_restarts", f"must be >= 0 (0: never restart); got {self.max_restarts}")
        for name in ("restart_delay", "max_restart_delay"):
            if getattr(self, name) < 0:
                raise ConfigError(name, f"must be >= 0 seconds; got {getattr(self, name)}")
        for name in ("restart_window", "stop_timeout", "ready_timeout"):
            if not getattr(self, name) > 0:
                raise ConfigError(name, f"must be > 0 seconds; got {getattr(self, name)}")


RESTART_KEYS = tuple(f.name for f in dataclasses.fields(RestartPolicy))


@dataclass(frozen=True)
class ProcessConfig:
    """One `[processes.<name>]` table, split into what it configures."""

    name: str
    module: str  # where its ProcessSpec lives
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

PROCESS_GROUP = "placemate.processes"


@functools.cache
def installed_processes() -> dict[str, str]:
    """Process kinds by name -> the module holding their `SPEC`: the `placemate.processes`
    entry points of placemate and of any package that adds processes of its own."""
    return {ep.name: ep.module for ep in importlib.metadata.entry_points(group=PROCESS_GROUP)}


def process_module(kind: str, where: str) -> str:
    modules = installed_processes()
    if kind not in modules:
        raise ConfigError(where, f"unknown process; known: {', '.join(sorted(modules))} "
                                 "(or name a module with `module = \"package.module\"`)")
    return modules[kind]


def process_spec(module: str, where: str = "") -> Any:
    """The ProcessSpec of a process module (imports only its light main module)."""
    try:
        spec = importlib.import_module(module).SPEC
    except ModuleNotFoundError as e:
        raise ConfigError(where, f"cannot import process module {module!r}: {e}") from None
    except AttributeError:
        raise ConfigError(where, f"module {module!r} has no SPEC (a placemate.runtime.process.ProcessSpec)") from None
    return spec


def _process(name: str, table: Mapping[str, Any], where: str, paths: PathBase | None) -> ProcessConfig:
    kind = table.get("kind", name)
    if not isinstance(kind, str):
        raise ConfigError(f"{where}.kind", f"expected a process kind name, got {kind!r}")
    module = table.get("module")
    if module is None:
        module = process_module(kind, where)
    elif not isinstance(module, str) or not module:
        raise ConfigError(f"{where}.module", f"expected a module path such as 'mypkg.myprocess', got {module!r}")
    spec = process_spec(module, f"{where}.module" if "module" in table else where)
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
    own = ("driver", "enabled", "kind", "module", "host", *RESTART_KEYS)
    clash = set(own) & {*option_keys, *driver_keys}
    if clash:  # a programming error in a process or driver, caught before it misroutes a key
        raise ConfigError(where, f"{kind}'s options or driver {driver_name!r} reuse the process keys "
                                 f"{', '.join(sorted(clash))}; rename them")
    for k in table:
        if k not in own and k not in option_keys and k not in driver_keys:
            allowed = ", ".join(sorted({*own, *option_keys, *driver_keys}))
            raise ConfigError(f"{where}.{k}", f"unknown key; allowed here: {allowed}")
    options = build(spec.options, {k: v for k, v in table.items() if k in option_keys}, where, paths=paths)
    driver_config = (
        build(driver_cls, {k: v for k, v in table.items() if k in driver_keys}, where, paths=paths)
        if driver_cls else None
    )
    enabled = _coerce(bool, table.get("enabled", True), f"{where}.enabled")
    host = _coerce(str, table.get("host", ""), f"{where}.host")
    return ProcessConfig(name, module, enabled, restart, options, driver_name, driver_config, host)


SECTIONS = ("bus", "robot", "table", "scene", "processes")


def parse_deploy(raw: Mapping[str, Any], source: str = "", paths: PathBase | None = None) -> Deploy:
    """Validate a deploy file's tables; with `paths`, relative paths in it are resolved."""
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
        procs[name] = _process(name, table, f"processes.{name}", paths)
    return Deploy(
        bus=build(BusConfig, raw.get("bus", {}), "bus", paths=paths),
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


def bundled_deploys() -> dict[str, Path]:
    """The deploy files shipped with placemate, by name (`sim`, `replay`, ...)."""
    folder = resources.files("placemate") / "deploy"
    return {p.name.removesuffix(".toml"): Path(str(p)) for p in folder.iterdir() if p.name.endswith(".toml")}


def resolve_deploy(path_or_name: str | Path) -> Path:
    """A deploy file by path, else by the name of a bundled one (`sim` is deploy/sim.toml)."""
    p = Path(path_or_name)
    if p.is_file():
        return p.resolve()
    bundled = bundled_deploys()
    name = str(path_or_name).removesuffix(".toml").removeprefix("deploy/")
    if name in bundled:
        return bundled[name]
    raise ConfigError("", f"deploy file {p} not found, and no bundled deploy file has that name "
                          f"(bundled: {', '.join(sorted(bundled))})")


def load_raw(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("", f"{path} is not valid TOML: {e}") from None
    except OSError as e:
        raise ConfigError("", f"cannot read deploy file {path}: {e.strerror}") from None


def load_deploy(path_or_name: str | Path, sets: Sequence[str] = ()) -> Deploy:
    """Load, override and validate a deploy file; `Deploy.source` is its absolute path."""
    path = resolve_deploy(path_or_name)
    raw = apply_sets(load_raw(path), sets)
    given = frozenset(s.split("=", 1)[0].strip() for s in sets)
    return parse_deploy(raw, str(path), PathBase(path.parent, given))
