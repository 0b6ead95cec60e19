"""The wire contract v1.1 (docs/messages.md): every message as a frozen dataclass, one msgpack codec.

Each message type knows its key (relative to the namespace) and how to turn itself into a
plain map and back. Decoding validates everything it reads and raises `MessageError`
naming the offending field; nothing else escapes `decode`.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar, Literal, Protocol, TypeVar

import msgpack
import msgspec
import numpy as np

WIRE_VERSION = 1
MAX_NAME_LEN = 64
MAX_TEXT_LEN = 4096
MAX_ITEMS = 64
MAX_CELLS = 1 << 16
MAX_COORD = 1e3
MAX_PAYLOAD = 1 << 20
MAX_JPEG = 256 << 10  # a camera image: 640x480 views are tens of KB at the quality sent

JOINT_NAMES = (
    "head",
    "neck",
    "torso",
    "left_shoulder",
    "left_elbow",
    "left_hand",
    "right_shoulder",
    "right_elbow",
    "right_hand",
    "left_hip",
    "left_knee",
    "left_foot",
    "right_hip",
    "right_knee",
    "right_foot",
)
DIRECTIONS = ("left", "right", "front", "behind", "on", "near")
ROBOT_REF = "robot"
CONFIGS = ("G", "GY", "GYR", "G-H", "GY-H", "GYR-H", "G-HF", "GY-HF", "GYR-HF")


class MessageError(ValueError):
    """A message that does not satisfy the wire contract; `field` names where."""

    def __init__(self, field_name: str, reason: str) -> None:
        super().__init__(f"{field_name}: {reason}")
        self.field = field_name
        self.reason = reason


# --- validation helpers: each takes the map, the key and the dotted path for errors ---
#
# Each helper first accepts the common well-formed case with exact-type checks and no string
# formatting (msgpack gives exactly float, int, str and list), then falls back to the full
# check, which accepts the same values and names the field of anything else. Decoding is on
# every message's path, so the fast case matters; `tests/test_messages.py` checks that both
# ways agree.

_INF = math.inf
MAX_INT = 1 << 62


def _get(m: Mapping[str, Any], key: str, path: str) -> Any:
    if key not in m:
        raise MessageError(f"{path}{key}", "missing")
    return m[key]


def _in_range(v: Any, lo: float, hi: float) -> bool:
    """The fast case of `_num`: a finite float within [lo, hi] (NaN fails every comparison)."""
    return type(v) is float and lo <= v <= hi and -_INF < v < _INF


def _num(v: Any, where: str, lo: float = -_INF, hi: float = _INF) -> float:
    if _in_range(v, lo, hi):
        return v  # type: ignore[no-any-return]
    return _checked_num(v, where, lo, hi)


def _checked_num(v: Any, where: str, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise MessageError(where, f"expected a number, got {type(v).__name__}")
    f = float(v)
    if not math.isfinite(f):
        raise MessageError(where, f"must be finite, got {f}")
    if not lo <= f <= hi:
        raise MessageError(where, f"must be within [{lo}, {hi}], got {f}")
    return f


def _int(v: Any, where: str, lo: int = -MAX_INT, hi: int = MAX_INT) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise MessageError(where, f"expected an integer, got {type(v).__name__}")
    if not lo <= v <= hi:
        raise MessageError(where, f"must be within [{lo}, {hi}], got {v}")
    return v


def _str(v: Any, where: str, max_len: int = MAX_NAME_LEN) -> str:
    if not isinstance(v, str):
        raise MessageError(where, f"expected a string, got {type(v).__name__}")
    if len(v) > max_len:
        raise MessageError(where, f"longer than {max_len} characters")
    return v


def _choice(v: Any, where: str, choices: Sequence[str]) -> str:
    if type(v) is str and v in choices:
        return v
    s = _str(v, where)
    if s not in choices:
        raise MessageError(where, f"must be one of {', '.join(choices)}; got {s!r}")
    return s


def _bool(v: Any, where: str) -> bool:
    if not isinstance(v, bool):
        raise MessageError(where, f"expected true or false, got {type(v).__name__}")
    return v


def _opt_bool(v: Any, where: str) -> bool | None:
    return None if v is None else _bool(v, where)


def _opt_str(v: Any, where: str, max_len: int = MAX_TEXT_LEN) -> str | None:
    return None if v is None else _str(v, where, max_len)


def _list(v: Any, where: str, max_len: int = MAX_ITEMS) -> list[Any]:
    if not isinstance(v, list | tuple):
        raise MessageError(where, f"expected an array, got {type(v).__name__}")
    if len(v) > max_len:
        raise MessageError(where, f"more than {max_len} items")
    return list(v)


def _map(v: Any, where: str, max_len: int = MAX_ITEMS) -> dict[Any, Any]:
    if not isinstance(v, dict):
        raise MessageError(where, f"expected a map, got {type(v).__name__}")
    if len(v) > max_len:
        raise MessageError(where, f"more than {max_len} entries")
    return v


def _fast_vec(v: Any, n: int, bound: float = MAX_COORD) -> tuple[float, ...] | None:
    """The fast case of `_vec`: a list of n floats within [-bound, bound]; else None."""
    if type(v) is not list or len(v) != n:
        return None
    for x in v:
        if not (type(x) is float and -bound <= x <= bound):
            return None
    return tuple(v)


def _vec(v: Any, where: str, n: int, bound: float = MAX_COORD) -> tuple[float, ...]:
    return _fast_vec(v, n, bound) or _checked_vec(v, where, n, bound)


def _checked_vec(v: Any, where: str, n: int, bound: float) -> tuple[float, ...]:
    items = _list(v, where)
    if len(items) != n:
        raise MessageError(where, f"expected {n} numbers, got {len(items)}")
    return tuple(_num(x, f"{where}[{i}]", -bound, bound) for i, x in enumerate(items))


def _xy(v: Any, where: str) -> tuple[float, float]:
    if type(v) is list and len(v) == 2:
        x, y = v
        if type(x) is float and type(y) is float and -MAX_COORD <= x <= MAX_COORD and -MAX_COORD <= y <= MAX_COORD:
            return (x, y)
    x, y = _checked_vec(v, where, 2, MAX_COORD)
    return (x, y)


def _xyz(v: Any, where: str) -> tuple[float, float, float]:
    x, y, z = _vec(v, where, 3)
    return (x, y, z)


def _opt_xy(v: Any, where: str) -> tuple[float, float] | None:
    return None if v is None else _xy(v, where)


def _cell(v: Any, where: str) -> tuple[int, int]:
    if type(v) is list and len(v) == 2:
        ix, iy = v
        if type(ix) is int and type(iy) is int and 0 <= ix <= MAX_CELLS and 0 <= iy <= MAX_CELLS:
            return (ix, iy)
    return _checked_cell(v, where)


def _checked_cell(v: Any, where: str) -> tuple[int, int]:
    items = _list(v, where)
    if len(items) != 2:
        raise MessageError(where, f"expected [ix, iy], got {len(items)} items")
    return (_int(items[0], f"{where}[0]", 0, MAX_CELLS), _int(items[1], f"{where}[1]", 0, MAX_CELLS))


def _opt_cell(v: Any, where: str) -> tuple[int, int] | None:
    return None if v is None else _cell(v, where)


def _plain(v: Any, where: str, depth: int = 0) -> Any:
    """A JSON-like value (for free-form scenario parameters), bounded in size and depth."""
    if depth > 4:
        raise MessageError(where, "nested too deeply")
    if v is None or isinstance(v, bool | str):
        return _str(v, where, MAX_TEXT_LEN) if isinstance(v, str) else v
    if isinstance(v, int | float):
        return _num(v, where) if isinstance(v, float) else v
    if isinstance(v, list | tuple):
        return [_plain(x, f"{where}[{i}]", depth + 1) for i, x in enumerate(_list(v, where))]
    if isinstance(v, dict):
        return {
            _str(k, f"{where}.<key>"): _plain(x, f"{where}.{k}", depth + 1)
            for k, x in _map(v, where).items()
        }
    raise MessageError(where, f"unsupported value of type {type(v).__name__}")


# --- header ---


class Header(msgspec.Struct, frozen=True, gc=False):
    """The fields every message carries: version, publish time, publisher, sequence.

    A frozen msgspec struct rather than a dataclass: two are built per message (when it is
    published and when it is decoded), and a struct is built ~15x faster."""

    stamp: float
    src: str
    seq: int
    v: int = WIRE_VERSION

    def to_wire(self) -> dict[str, Any]:
        return {"v": self.v, "stamp": self.stamp, "src": self.src, "seq": self.seq}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> Header:
        v: Any = m.get("v")
        stamp: Any = m.get("stamp")
        src: Any = m.get("src")
        seq: Any = m.get("seq")
        if (v == WIRE_VERSION and type(v) is int and _in_range(stamp, 0.0, _INF)
                and type(src) is str and len(src) <= MAX_NAME_LEN and type(seq) is int and 0 <= seq <= MAX_INT):
            return cls(stamp=stamp, src=src, seq=seq, v=v)
        return _checked_header(m)


def _checked_header(m: Mapping[str, Any]) -> Header:
    v = _int(_get(m, "v", ""), "v")
    if v != WIRE_VERSION:
        raise MessageError("v", f"unsupported wire version {v}, this build speaks {WIRE_VERSION}")
    return Header(
        stamp=_num(_get(m, "stamp", ""), "stamp", 0.0),
        src=_str(_get(m, "src", ""), "src"),
        seq=_int(_get(m, "seq", ""), "seq", 0),
        v=v,
    )


class Message(Protocol):
    KEY: ClassVar[str]

    def to_wire(self) -> dict[str, Any]: ...


M = TypeVar("M", bound="Message")


# --- message bodies ---


@dataclass(frozen=True)
class Skeleton:
    user: int
    joints: Mapping[str, tuple[float, float, float]]
    confidence: Mapping[str, float]
    KEY: ClassVar[str] = "kinect/skeleton"

    def to_wire(self) -> dict[str, Any]:
        # msgpack packs the (x, y, z) tuples as arrays
        return {"user": self.user, "joints": dict(self.joints), "confidence": dict(self.confidence)}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> Skeleton:
        fast = _fast_skeleton(m)
        if fast is not None:
            return fast
        # a skeleton has 30 values: a field's path is only formatted when its value is bad
        joints: dict[str, tuple[float, float, float]] = {}
        for k, v in _map(_get(m, "joints", ""), "joints").items():
            name = _choice(k, "joints.<name>", JOINT_NAMES)
            xyz = _fast_vec(v, 3) or _xyz(v, f"joints.{name}")
            joints[name] = (xyz[0], xyz[1], xyz[2])
        conf: dict[str, float] = {}
        for k, v in _map(_get(m, "confidence", ""), "confidence").items():
            name = _choice(k, "confidence.<name>", JOINT_NAMES)
            conf[name] = v if _in_range(v, 0.0, 1.0) else _num(v, f"confidence.{name}", 0.0, 1.0)
        return cls(user=_int(_get(m, "user", ""), "user", 0, 1 << 16), joints=joints, confidence=conf)


_JOINT_SET = frozenset(JOINT_NAMES)


def _fast_skeleton(m: Mapping[str, Any]) -> Skeleton | None:
    """The well-formed skeleton in one pass with exact types and no formatting; None sends
    anything else through the full check, which names the bad field."""
    user, joints_in, conf_in = m.get("user"), m.get("joints"), m.get("confidence")
    if not (type(user) is int and 0 <= user <= 1 << 16 and type(joints_in) is dict and type(conf_in) is dict
            and _JOINT_SET.issuperset(joints_in) and _JOINT_SET.issuperset(conf_in)):
        return None
    joints = {}
    b = MAX_COORD
    for k, v in joints_in.items():
        if type(v) is not list or len(v) != 3:
            return None
        x, y, z = v
        if not (type(x) is float and type(y) is float and type(z) is float
                and -b <= x <= b and -b <= y <= b and -b <= z <= b):
            return None
        joints[k] = (x, y, z)
    for c in conf_in.values():
        if not (type(c) is float and 0.0 <= c <= 1.0):
            return None
    return Skeleton(user=user, joints=joints, confidence=conf_in)


@dataclass(frozen=True)
class Pointing:
    arm: str
    origin: tuple[float, float, float]
    target: tuple[float, float]
    confidence: float
    KEY: ClassVar[str] = "gesture/pointing"

    def to_wire(self) -> dict[str, Any]:
        return {
            "arm": self.arm,
            "origin": list(self.origin),
            "target": list(self.target),
            "confidence": self.confidence,
        }

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> Pointing:
        return cls(
            arm=_choice(_get(m, "arm", ""), "arm", ("left", "right")),
            origin=_xyz(_get(m, "origin", ""), "origin"),
            target=_xy(_get(m, "target", ""), "target"),
            confidence=_num(_get(m, "confidence", ""), "confidence", 0.0, 1.0),
        )


@dataclass(frozen=True)
class CameraImage:
    """The tracking camera's view as one JPEG, the skeleton and the pointing ray drawn on it."""

    width: int
    height: int
    jpeg: bytes
    KEY: ClassVar[str] = "camera/image"

    def to_wire(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height, "jpeg": self.jpeg}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> CameraImage:
        jpeg = _get(m, "jpeg", "")
        if not isinstance(jpeg, bytes):
            raise MessageError("jpeg", f"expected bytes, got {type(jpeg).__name__}")
        if not 4 <= len(jpeg) <= MAX_JPEG or not jpeg.startswith(b"\xff\xd8"):
            raise MessageError("jpeg", f"must be a JPEG (starting FF D8) of at most {MAX_JPEG} bytes; "
                               f"got {len(jpeg)} bytes")
        return cls(width=_int(_get(m, "width", ""), "width", 1, 8192),
                   height=_int(_get(m, "height", ""), "height", 1, 8192), jpeg=jpeg)


@dataclass(frozen=True)
class Utterance:
    text: str
    confidence: float
    start: float
    end: float
    KEY: ClassVar[str] = "speech/utterance"

    def to_wire(self) -> dict[str, Any]:
        return {"text": self.text, "confidence": self.confidence, "start": self.start, "end": self.end}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> Utterance:
        start = _num(_get(m, "start", ""), "start", 0.0)
        end = _num(_get(m, "end", ""), "end", 0.0)
        if end < start:
            raise MessageError("end", f"before start ({end} < {start})")
        return cls(
            text=_str(_get(m, "text", ""), "text", MAX_TEXT_LEN),
            confidence=_num(_get(m, "confidence", ""), "confidence", 0.0, 1.0),
            start=start,
            end=end,
        )


@dataclass(frozen=True)
class Ref:
    """One referring relation: the goal lies in direction `dir` of `ref`."""

    dir: str
    ref: str

    def to_wire(self) -> dict[str, Any]:
        return {"dir": self.dir, "ref": self.ref}

    @classmethod
    def from_wire(cls, m: Any, where: str) -> Ref:
        mm = _map(m, where)
        return cls(
            dir=_choice(_get(mm, "dir", f"{where}."), f"{where}.dir", DIRECTIONS),
            ref=_str(_get(mm, "ref", f"{where}."), f"{where}.ref"),
        )


@dataclass(frozen=True)
class Expression:
    text: str
    affirm: bool | None
    refs: tuple[Ref, ...] = ()
    KEY: ClassVar[str] = "language/expression"

    def to_wire(self) -> dict[str, Any]:
        return {"text": self.text, "affirm": self.affirm, "refs": [r.to_wire() for r in self.refs]}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> Expression:
        refs = _list(m.get("refs", []), "refs", 16)  # optional: absent = no relation
        return cls(
            text=_str(_get(m, "text", ""), "text", MAX_TEXT_LEN),
            affirm=_opt_bool(_get(m, "affirm", ""), "affirm"),
            refs=tuple(Ref.from_wire(r, f"refs[{i}]") for i, r in enumerate(refs)),
        )


@dataclass(frozen=True)
class SceneObject:
    name: str
    xy: tuple[float, float]

    def to_wire(self) -> dict[str, Any]:
        return {"name": self.name, "xy": list(self.xy)}


def _mask(v: Any, where: str, shape: tuple[int, int]) -> bytes:
    """A mask over the cells of a `shape` grid: Gx·Gy bytes, row-major [ix][iy], each 0 or 1."""
    if not isinstance(v, bytes):
        raise MessageError(where, f"expected bytes, got {type(v).__name__}")
    n = shape[0] * shape[1]
    if len(v) != n:
        raise MessageError(where, f"expected {n} bytes for the grid {list(shape)}, got {len(v)}")
    if v.translate(None, b"\x00\x01"):  # what is left once every 0 and 1 is deleted
        raise MessageError(where, "every byte must be 0 or 1")
    return v


def mask_bytes(mask: np.ndarray) -> bytes:
    """The wire form of a (Gx, Gy) boolean cell mask: one byte (0 or 1) per cell, row-major."""
    return np.ascontiguousarray(mask, dtype=bool).astype(np.uint8).tobytes()


def mask_array(data: bytes, shape: tuple[int, int]) -> np.ndarray:
    """The (Gx, Gy) boolean cell mask of its wire form."""
    return np.frombuffer(data, dtype=np.uint8).reshape(shape).astype(bool)


GRID_ORDER = "row-major"  # cell [ix, iy] is index ix * Gy + iy


def _check_geometry(table: Mapping[str, Any], size: tuple[float, float], grid: tuple[int, int]) -> None:
    """The optional `origin`, `cell` and `order` of a scene's table: what size and grid imply."""
    origin = table.get("origin")
    if origin is not None and _vec(origin, "table.origin", 2) != (0.0, 0.0):
        raise MessageError("table.origin", "the grid starts at the table frame's origin: must be [0, 0]")
    cell = table.get("cell")
    if cell is not None:
        dx, dy = _vec(cell, "table.cell", 2, 100.0)
        want = (size[0] / grid[0], size[1] / grid[1])
        if not (math.isclose(dx, want[0], rel_tol=1e-4) and math.isclose(dy, want[1], rel_tol=1e-4)):
            raise MessageError("table.cell", f"must be size / grid = [{want[0]}, {want[1]}]")
    order = table.get("order")
    if order is not None:
        _choice(order, "table.order", (GRID_ORDER,))


@dataclass(frozen=True)
class Scene:
    size: tuple[float, float]
    grid: tuple[int, int]
    objects: tuple[SceneObject, ...]
    held: str
    # the cells the holding arm reaches (`mask_bytes` of its clearance map), None if unknown
    reachable: bytes | None = None
    KEY: ClassVar[str] = "scene"

    def to_wire(self) -> dict[str, Any]:
        gx, gy = self.grid
        # The grid's geometry spelled out (v1.1), so a client needs no other source for the
        # cell <-> point mapping: derived from size and grid, checked against them on decode.
        table = {"size": list(self.size), "grid": list(self.grid), "origin": [0.0, 0.0],
                 "cell": [self.size[0] / gx, self.size[1] / gy], "order": GRID_ORDER}
        return {
            "table": table,
            "objects": [o.to_wire() for o in self.objects],
            "held": self.held,
            "reachable": self.reachable,
        }

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> Scene:
        table = _map(_get(m, "table", ""), "table")
        size = _vec(_get(table, "size", "table."), "table.size", 2, 100.0)
        if min(size) <= 0:
            raise MessageError("table.size", "must be positive")
        gx, gy = _cell(_get(table, "grid", "table."), "table.grid")
        if gx < 1 or gy < 1 or gx * gy > MAX_CELLS:
            raise MessageError("table.grid", f"must be at least 1x1 and at most {MAX_CELLS} cells")
        _check_geometry(table, (size[0], size[1]), (gx, gy))
        objects = []
        for i, o in enumerate(_list(_get(m, "objects", ""), "objects")):
            om = _map(o, f"objects[{i}]")
            objects.append(
                SceneObject(
                    name=_str(_get(om, "name", f"objects[{i}]."), f"objects[{i}].name"),
                    xy=_xy(_get(om, "xy", f"objects[{i}]."), f"objects[{i}].xy"),
                )
            )
        reachable = m.get("reachable")  # optional: absent = nil
        return cls(
            size=(size[0], size[1]),
            grid=(gx, gy),
            objects=tuple(objects),
            held=_str(_get(m, "held", ""), "held"),
            reachable=None if reachable is None else _mask(reachable, "reachable", (gx, gy)),
        )


@dataclass(frozen=True)
class Belief:
    trial: int
    step: int
    shape: tuple[int, int]
    probs: bytes
    argmax: tuple[int, int]
    p_max: float
    entropy: float
    confusion: int
    committed: bool
    KEY: ClassVar[str] = "planner/belief"

    def to_wire(self) -> dict[str, Any]:
        return {
            "trial": self.trial,
            "step": self.step,
            "shape": list(self.shape),
            "probs": self.probs,
            "argmax": list(self.argmax),
            "p_max": self.p_max,
            "entropy": self.entropy,
            "confusion": self.confusion,
            "committed": self.committed,
        }

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> Belief:
        shape = _cell(_get(m, "shape", ""), "shape")
        n = shape[0] * shape[1]
        if n < 1 or n > MAX_CELLS:
            raise MessageError("shape", f"must hold 1..{MAX_CELLS} cells")
        probs = _get(m, "probs", "")
        if not isinstance(probs, bytes):
            raise MessageError("probs", f"expected bytes, got {type(probs).__name__}")
        if len(probs) != 4 * n:
            raise MessageError("probs", f"expected {4 * n} bytes for shape {list(shape)}, got {len(probs)}")
        p = np.frombuffer(probs, dtype="<f4")
        if not np.all(np.isfinite(p)) or p.min() < 0:
            raise MessageError("probs", "must be finite and non-negative")
        if abs(float(p.sum(dtype=np.float64)) - 1.0) > 1e-3:
            raise MessageError("probs", f"must sum to 1, sums to {float(p.sum()):.6f}")
        argmax = _cell(_get(m, "argmax", ""), "argmax")
        if argmax[0] >= shape[0] or argmax[1] >= shape[1]:
            raise MessageError("argmax", f"{list(argmax)} is outside shape {list(shape)}")
        return cls(
            trial=_int(_get(m, "trial", ""), "trial", 0),
            step=_int(_get(m, "step", ""), "step", 0),
            shape=shape,
            probs=probs,
            argmax=argmax,
            p_max=_num(_get(m, "p_max", ""), "p_max", 0.0, 1.0),
            entropy=_num(_get(m, "entropy", ""), "entropy", 0.0, math.log(MAX_CELLS) + 1e-6),
            confusion=_int(_get(m, "confusion", ""), "confusion", 0, 119),
            committed=_bool(_get(m, "committed", ""), "committed"),
        )


# "home" (v1.1): the trial's step limit is reached; the robot takes the object home and
# the trial ends aborted
ACTION_KINDS = ("wait", "hover", "place", "home")


@dataclass(frozen=True)
class Action:
    trial: int
    step: int
    kind: str
    cell: tuple[int, int] | None
    xy: tuple[float, float] | None
    question: str | None
    # v1.1, optional: what the robot says before its question, and for a hover or place at
    # the nearest cell the arm reaches, the cell the belief holds the goal to be in
    say: str | None = None
    unreachable: tuple[int, int] | None = None
    KEY: ClassVar[str] = "planner/action"

    def to_wire(self) -> dict[str, Any]:
        return {
            "trial": self.trial,
            "step": self.step,
            "kind": self.kind,
            "cell": None if self.cell is None else list(self.cell),
            "xy": None if self.xy is None else list(self.xy),
            "question": self.question,
            "say": self.say,
            "unreachable": None if self.unreachable is None else list(self.unreachable),
        }

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> Action:
        kind = _choice(_get(m, "kind", ""), "kind", ACTION_KINDS)
        cell = _opt_cell(_get(m, "cell", ""), "cell")
        xy = _opt_xy(_get(m, "xy", ""), "xy")
        if kind in ("hover", "place") and (cell is None or xy is None):
            raise MessageError("cell", f"a {kind} needs a cell and an xy")
        unreachable = _opt_cell(m.get("unreachable"), "unreachable")
        if unreachable is not None and kind not in ("hover", "place"):
            raise MessageError("unreachable", f"only a hover or a place has one, not a {kind}")
        return cls(
            trial=_int(_get(m, "trial", ""), "trial", 0),
            step=_int(_get(m, "step", ""), "step", 0),
            kind=kind,
            cell=cell,
            xy=xy,
            question=_opt_str(_get(m, "question", ""), "question"),
            say=_opt_str(m.get("say"), "say"),
            unreachable=unreachable,
        )


ARM_COMMAND_KINDS = ("hover", "place", "home", "stop")


@dataclass(frozen=True)
class ArmCommand:
    id: int
    kind: str
    xy: tuple[float, float] | None
    KEY: ClassVar[str] = "arm/command"

    def to_wire(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind, "xy": None if self.xy is None else list(self.xy)}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> ArmCommand:
        kind = _choice(_get(m, "kind", ""), "kind", ARM_COMMAND_KINDS)
        xy = _opt_xy(_get(m, "xy", ""), "xy")
        if kind in ("hover", "place") and xy is None:
            raise MessageError("xy", f"a {kind} command needs an xy")
        return cls(id=_int(_get(m, "id", ""), "id", 0), kind=kind, xy=xy)


@dataclass(frozen=True)
class ArmState:
    joints: Mapping[str, float]
    ee: tuple[float, float, float]
    holding: bool
    busy: bool
    last_id: int | None
    last_ok: bool
    error: str | None
    target: tuple[float, float] | None = None
    placed: tuple[float, float] | None = None
    # the arm's latched fault (None: none) and the last `arm/recover` request it answered
    fault: str | None = None
    recover_id: int | None = None
    KEY: ClassVar[str] = "arm/state"

    def to_wire(self) -> dict[str, Any]:
        return {
            "joints": dict(self.joints),
            "ee": list(self.ee),
            "holding": self.holding,
            "busy": self.busy,
            "last_id": self.last_id,
            "last_ok": self.last_ok,
            "error": self.error,
            "target": None if self.target is None else list(self.target),
            "placed": None if self.placed is None else list(self.placed),
            "fault": self.fault,
            "recover_id": self.recover_id,
        }

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> ArmState:
        joints_in = _map(_get(m, "joints", ""), "joints")
        joints = {
            _str(k, "joints.<name>"): _num(v, f"joints.{k}", -2 * math.pi, 2 * math.pi)
            for k, v in joints_in.items()
        }
        last_id = _get(m, "last_id", "")
        return cls(
            joints=joints,
            ee=_xyz(_get(m, "ee", ""), "ee"),
            holding=_bool(_get(m, "holding", ""), "holding"),
            busy=_bool(_get(m, "busy", ""), "busy"),
            last_id=None if last_id is None else _int(last_id, "last_id", 0),
            last_ok=_bool(_get(m, "last_ok", ""), "last_ok"),
            error=_opt_str(_get(m, "error", ""), "error"),
            # optional: the xy the last hover/place used (after safer actions) and where the
            # placed object came to rest
            target=_opt_xy(m.get("target"), "target"),
            placed=_opt_xy(m.get("placed"), "placed"),
            fault=_opt_str(m.get("fault"), "fault"),
            recover_id=None if m.get("recover_id") is None else _int(m["recover_id"], "recover_id", 0),
        )


@dataclass(frozen=True)
class ArmRecover:
    """The operator asks the arm to recover from its fault (`placemate arm recover`); the
    arm answers on `arm/state` with `recover_id` = `id` once it has tried."""

    id: int
    KEY: ClassVar[str] = "arm/recover"

    def to_wire(self) -> dict[str, Any]:
        return {"id": self.id}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> ArmRecover:
        return cls(id=_int(_get(m, "id", ""), "id", 0))


@dataclass(frozen=True)
class ArmClearance:
    """The arm's clearance map: the cells where the holding arm can hover and place safely.
    The arm answers it on its `arm/clearance` queryable; it is never published, so it is not
    one of MESSAGE_TYPES (the keys messages are put on)."""

    shape: tuple[int, int]
    valid: bytes  # `mask_bytes` of the (Gx, Gy) map: 1 where the arm reaches
    KEY: ClassVar[str] = "arm/clearance"

    def to_wire(self) -> dict[str, Any]:
        return {"shape": list(self.shape), "valid": self.valid}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> ArmClearance:
        gx, gy = _cell(_get(m, "shape", ""), "shape")
        if gx < 1 or gy < 1 or gx * gy > MAX_CELLS:
            raise MessageError("shape", f"must be at least 1x1 and at most {MAX_CELLS} cells")
        return cls(shape=(gx, gy), valid=_mask(_get(m, "valid", ""), "valid", (gx, gy)))


@dataclass(frozen=True)
class Goal:
    """Where the simulated person wants the object, from a step on."""

    xy: tuple[float, float]
    from_step: int

    def to_wire(self) -> dict[str, Any]:
        return {"xy": list(self.xy), "from_step": self.from_step}


@dataclass(frozen=True)
class Scenario:
    """What the simulated person does in a trial: goals, seed, behaviour."""

    goals: tuple[Goal, ...]
    seed: int
    person: Mapping[str, Any] = field(default_factory=dict)

    def to_wire(self) -> dict[str, Any]:
        return {
            "goals": [g.to_wire() for g in self.goals],
            "seed": self.seed,
            "person": dict(self.person),
        }

    @classmethod
    def from_wire(cls, m: Any, where: str) -> Scenario:
        mm = _map(m, where)
        goals = []
        for i, g in enumerate(_list(_get(mm, "goals", f"{where}."), f"{where}.goals", 16)):
            gm = _map(g, f"{where}.goals[{i}]")
            goals.append(
                Goal(
                    xy=_xy(_get(gm, "xy", f"{where}.goals[{i}]."), f"{where}.goals[{i}].xy"),
                    from_step=_int(
                        _get(gm, "from_step", f"{where}.goals[{i}]."),
                        f"{where}.goals[{i}].from_step",
                        0,
                        1 << 20,
                    ),
                )
            )
        if not goals:
            raise MessageError(f"{where}.goals", "needs at least one goal")
        person = _plain(mm.get("person", {}), f"{where}.person")
        if not isinstance(person, dict):
            raise MessageError(f"{where}.person", "expected a map")
        return cls(
            goals=tuple(goals),
            seed=_int(_get(mm, "seed", f"{where}."), f"{where}.seed", 0, (1 << 32) - 1),
            person=person,
        )


TRIAL_COMMANDS = ("start", "stop")
TASKS = ("simple", "complex")


@dataclass(frozen=True)
class TrialControl:
    cmd: str
    trial: int
    config: str
    task: str
    scenario: Scenario | None = None
    person: str = ""  # who the trial is with: the planner keeps a profile per id ("": unknown)
    KEY: ClassVar[str] = "trial/control"

    def to_wire(self) -> dict[str, Any]:
        return {
            "cmd": self.cmd,
            "trial": self.trial,
            "config": self.config,
            "task": self.task,
            "scenario": None if self.scenario is None else self.scenario.to_wire(),
            "person": self.person,
        }

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> TrialControl:
        scenario = m.get("scenario")  # optional: absent = nil
        return cls(
            cmd=_choice(_get(m, "cmd", ""), "cmd", TRIAL_COMMANDS),
            trial=_int(_get(m, "trial", ""), "trial", 0),
            config=_choice(_get(m, "config", ""), "config", CONFIGS),
            task=_choice(_get(m, "task", ""), "task", TASKS),
            scenario=None if scenario is None else Scenario.from_wire(scenario, "scenario"),
            person=_str(m.get("person", ""), "person"),  # optional: absent = ""
        )


TRIAL_EVENTS = ("started", "placed", "aborted")
# Why a trial ended (v1.1): placed at the believed goal or at the nearest cell the arm
# reaches (the person said yes to it); aborted by a stop, by a new start, at the step
# limit, or by the arm's failure or silence
PLACED_REASONS = ("goal", "nearest_reachable")
ABORTED_REASONS = ("stop", "replaced", "max_steps", "arm_failed", "arm_fault", "arm_timeout")


@dataclass(frozen=True)
class TrialEvent:
    trial: int
    kind: str
    step: int
    xy: tuple[float, float] | None
    duration: float
    reason: str | None = None  # v1.1, optional: one of PLACED_REASONS / ABORTED_REASONS
    KEY: ClassVar[str] = "trial/event"

    def to_wire(self) -> dict[str, Any]:
        return {
            "trial": self.trial,
            "kind": self.kind,
            "step": self.step,
            "xy": None if self.xy is None else list(self.xy),
            "duration": self.duration,
            "reason": self.reason,
        }

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> TrialEvent:
        kind = _choice(_get(m, "kind", ""), "kind", TRIAL_EVENTS)
        reason = m.get("reason")
        if reason is not None:
            if kind == "started":
                raise MessageError("reason", "a started event has none (nil)")
            reason = _choice(reason, "reason", PLACED_REASONS if kind == "placed" else ABORTED_REASONS)
        return cls(
            trial=_int(_get(m, "trial", ""), "trial", 0),
            kind=kind,
            step=_int(_get(m, "step", ""), "step", 0),
            xy=_opt_xy(_get(m, "xy", ""), "xy"),
            duration=_num(_get(m, "duration", ""), "duration", 0.0),
            reason=reason,
        )


MESSAGE_TYPES: tuple[type[Any], ...] = (
    Skeleton,
    Pointing,
    CameraImage,
    Utterance,
    Expression,
    Scene,
    Belief,
    Action,
    ArmCommand,
    ArmState,
    ArmRecover,
    TrialControl,
    TrialEvent,
)
BY_KEY: dict[str, type[Any]] = {t.KEY: t for t in MESSAGE_TYPES}


# --- fast decoding: the well-formed message of a hot type in one pass, in C ---
#
# A message type with a schema here is decoded and validated by msgspec in one pass, 2-3x
# faster than unpacking and then checking in Python (a skeleton: ~7 us instead of ~15, header
# and message built). The schema accepts only what the type's `from_wire` accepts and builds
# the same values (an int for a float becomes a float; NaN fails every bound, so each float
# has one; ints never take bools or floats). It forbids unknown fields, so a message that has
# any (or a field added to the type but not here) takes the full check, which ignores them;
# so does every message the schema refuses, and the full check names the field. A schema
# lists the header's fields, then the type's own, in their order
# (`tests/unit/runtime/test_codec_fast.py` checks this, and that both ways agree).

_FLOAT_MAX = 1.7976931348623157e308


def _float(lo: float = -_FLOAT_MAX, hi: float = _FLOAT_MAX) -> Any:
    return Annotated[float, msgspec.Meta(ge=lo, le=hi)]


def _integer(lo: int = -MAX_INT, hi: int = MAX_INT) -> Any:
    return Annotated[int, msgspec.Meta(ge=lo, le=hi)]


def _one_of(choices: Sequence[str]) -> Any:
    return Literal.__getitem__(tuple(choices))


def _coords(n: int, bound: float = MAX_COORD) -> Any:
    return tuple.__class_getitem__((_float(-bound, bound),) * n)


def _map_of(key: Any, value: Any) -> Any:
    return dict.__class_getitem__((key, value))


_UNIT = _float(0.0, 1.0)
_JOINT = _one_of(JOINT_NAMES)


class _WireHeader(msgspec.Struct, forbid_unknown_fields=True, gc=False):
    """Header's fields in its order (stamp, src, seq, v); no cycles, so no GC tracking."""

    stamp: Annotated[float, msgspec.Meta(ge=0.0, le=_FLOAT_MAX)]
    src: Annotated[str, msgspec.Meta(max_length=MAX_NAME_LEN)]
    seq: Annotated[int, msgspec.Meta(ge=0, le=MAX_INT)]
    v: Literal[1]  # WIRE_VERSION


def _schema(msg_type: type[Any], fields: list[tuple[str, Any]]) -> msgspec.msgpack.Decoder[Any]:
    wire = msgspec.defstruct(f"_{msg_type.__name__}Wire", fields, bases=(_WireHeader,))
    return msgspec.msgpack.Decoder(wire)


_FAST_DECODERS: dict[type[Any], msgspec.msgpack.Decoder[Any]] = {
    Skeleton: _schema(Skeleton, [("user", _integer(0, 1 << 16)),
                                 ("joints", _map_of(_JOINT, _coords(3))),
                                 ("confidence", _map_of(_JOINT, _UNIT))]),
    Pointing: _schema(Pointing, [("arm", _one_of(("left", "right"))),
                                 ("origin", _coords(3)),
                                 ("target", _coords(2)),
                                 ("confidence", _UNIT)]),
    # with an xy always: a hover or a place without one is for the full check to name
    ArmCommand: _schema(ArmCommand, [("id", _integer(0)), ("kind", _one_of(ARM_COMMAND_KINDS)),
                                     ("xy", _coords(2))]),
}


def _fast_decode(decoder: msgspec.msgpack.Decoder[Any], msg_type: type[M], data: bytes) -> tuple[Header, M] | None:
    """The header and message if the schema accepts `data` as it is; else None."""
    try:
        values = msgspec.structs.astuple(decoder.decode(data))
    except msgspec.MsgspecError:
        return None
    return Header(*values[:4]), msg_type(*values[4:])


# msgspec writes the bytes msgpack's `packb(use_bin_type=True)` writes for the plain values
# of `to_wire` (`tests/unit/runtime/test_codec_fast.py` checks it), faster: a skeleton with
# its header in ~2.3 us instead of ~6.
_ENCODER = msgspec.msgpack.Encoder()


def _pack(value: Any) -> bytes:
    try:
        return _ENCODER.encode(value)
    except TypeError:  # a subclass msgspec does not know (numpy's float64): msgpack packs it as its base
        return bytes(msgpack.packb(value, use_bin_type=True))


def encode(msg: Message, header: Header) -> bytes:
    """One msgpack map: the header's entries first (v, stamp as a float64, src, seq;
    `peek_origin` reads them without unpacking the rest), then the body's."""
    return _pack({"v": header.v, "stamp": float(header.stamp), "src": header.src, "seq": header.seq,
                  **msg.to_wire()})


# where the string of `src` starts in what `encode` writes: after the map's first byte, v, stamp and "src"
_SRC_AT = len(_pack({"v": WIRE_VERSION, "stamp": 0.0, "src": ""})) - 1


def peek_origin(data: bytes) -> tuple[str, int] | None:
    """The `src` and `seq` of a payload `encode` wrote (header first, a fixmap), read from
    its first bytes; None for anything else."""
    if len(data) < _SRC_AT + 6 or not 0x84 <= data[0] <= 0x8F or data[_SRC_AT - 4 : _SRC_AT] != b"\xa3src":
        return None
    n = data[_SRC_AT] - 0xA0
    if not 0 <= n < 32:
        return None
    at = _SRC_AT + 1 + n
    if data[at : at + 4] != b"\xa3seq":
        return None
    try:
        src = data[_SRC_AT + 1 : at].decode()
    except UnicodeDecodeError:
        return None
    kind = data[at + 4]
    if kind < 0x80:
        return src, kind
    width = {0xCC: 1, 0xCD: 2, 0xCE: 4, 0xCF: 8}.get(kind)
    if width is None or len(data) < at + 5 + width:
        return None
    return src, int.from_bytes(data[at + 5 : at + 5 + width], "big")


def decode(msg_type: type[M], data: bytes) -> tuple[Header, M]:
    """Decode and validate; raises only MessageError."""
    if len(data) > MAX_PAYLOAD:
        raise MessageError("<payload>", f"{len(data)} bytes is over the {MAX_PAYLOAD}-byte limit")
    decoder = _FAST_DECODERS.get(msg_type)
    if decoder is not None and (fast := _fast_decode(decoder, msg_type, data)) is not None:
        return fast
    try:
        m = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises a zoo of exception types on bad bytes
        raise MessageError("<payload>", f"not msgpack ({type(e).__name__})") from None
    if not isinstance(m, dict):
        raise MessageError("<payload>", f"expected a map, got {type(m).__name__}")
    header = Header.from_wire(m)
    try:
        body: M = msg_type.from_wire(m)  # type: ignore[attr-defined]
    except MessageError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError) as e:
        raise MessageError("<payload>", f"malformed ({e})") from None
    return header, body


def from_plain(msg_type: type[M], m: Mapping[str, Any]) -> M:
    """Build a message from a JSON-like map (what `placemate pub` reads), validated.

    JSON has no bytes, so a belief's `probs` may be given as a list of numbers, a cell
    mask (a scene's `reachable`, a clearance map's `valid`) as a list of 0s and 1s, and a
    camera image's `jpeg` as base64.
    """
    if msg_type is Belief and isinstance(m.get("probs"), list):
        probs = [_num(p, f"probs[{i}]", 0.0, 1.0) for i, p in enumerate(_list(m["probs"], "probs", MAX_CELLS))]
        m = {**m, "probs": np.asarray(probs, dtype="<f4").tobytes()}
    if msg_type is CameraImage and isinstance(m.get("jpeg"), str):
        try:
            m = {**m, "jpeg": base64.b64decode(m["jpeg"], validate=True)}
        except ValueError:
            raise MessageError("jpeg", "a JPEG in JSON is a base64 string") from None
    mask_key = {Scene: "reachable", ArmClearance: "valid"}.get(msg_type)
    if mask_key is not None and isinstance(m.get(mask_key), list):
        cells = _list(m[mask_key], mask_key, MAX_CELLS)
        m = {**m, mask_key: bytes(_int(c, f"{mask_key}[{i}]", 0, 1) for i, c in enumerate(cells))}
    try:
        return msg_type.from_wire(m)  # type: ignore[attr-defined, no-any-return]
    except MessageError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError) as e:
        raise MessageError("<payload>", f"malformed ({e})") from None


def to_plain(msg: Message) -> dict[str, Any]:
    """A JSON-ready map of a message (bytes of a belief become a list of floats, a cell
    mask a list of 0s and 1s)."""
    m = msg.to_wire()
    if isinstance(msg, Belief):
        m["probs"] = [float(p) for p in np.frombuffer(msg.probs, dtype="<f4")]
    if isinstance(msg, Scene) and msg.reachable is not None:
        m["reachable"] = list(msg.reachable)
    if isinstance(msg, ArmClearance):
        m["valid"] = list(msg.valid)
    if isinstance(msg, CameraImage):
        m["jpeg"] = base64.b64encode(msg.jpeg).decode()
    return m
