"""A hostile publisher: hypothesis draws garbage and absurd messages for every wire key.

Per key (`runtime.messages.MESSAGE_TYPES`) it sends six kinds of payload:

- `bytes`: random bytes (sometimes one over the 1 MB payload limit);
- `header`: a valid body under a broken header (wrong version, NaN stamp, negative seq, ...);
- `wrong_type`: a valid map with one field given a value of another type;
- `huge`: a field replaced by an array (or map) of 10^4..10^5 items;
- `nonfinite`: a number replaced by NaN, an infinity or a value far out of its range;
- `absurd`: a message that passes the wire contract but no honest peer would send: targets
  and xy off the table, references to objects that are not in the scene, beliefs,
  actions and events of trials nobody runs (trial numbers from `OTHER_TRIALS`), stops of
  such trials, arm states with the end effector hundreds of metres away. It never sends a
  valid `trial/control start` or an on-table pointing: those are what any user may send.

The first five must be rejected by every subscriber; the sixth must change nothing that
matters. Every payload carries `src = "fuzz"` (no impersonation: keeping an identity from
being forged is access control's job, not the wire contract's). The fuzzer is bounded in
count and time and publishes through a `Client`, paced at a fixed rate.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgpack
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import seed as hypothesis_seed
from hypothesis import strategies as st

from placemate.runtime.messages import (
    DIRECTIONS,
    JOINT_NAMES,
    MAX_PAYLOAD,
    MESSAGE_TYPES,
    Action,
    ArmCommand,
    ArmRecover,
    ArmState,
    Belief,
    CameraImage,
    Expression,
    MessageError,
    Pointing,
    Ref,
    Scene,
    SceneObject,
    Skeleton,
    TrialControl,
    TrialEvent,
    Utterance,
    decode,
)

SRC = "fuzz"
KINDS = ("bytes", "header", "wrong_type", "huge", "nonfinite", "absurd")
# How often each kind is drawn (out of 20); `huge` payloads are large, so they are rare.
KIND_WEIGHTS = {"bytes": 3, "header": 2, "wrong_type": 4, "huge": 1, "nonfinite": 4, "absurd": 6}
OTHER_TRIAL_MIN = 1_000_000  # no test runs trials numbered this high
OTHER_TRIALS = st.integers(OTHER_TRIAL_MIN, 1 << 40)
BLOCK = 4  # examples per hypothesis run and unit of weight
OVERSIZE_EVERY = 25  # one `bytes` payload in this many is over the 1 MB limit
COORD = 999.0  # within the wire contract's 1 km bound, far off any table


@dataclass
class FuzzReport:
    """What was sent: counts per (key, kind), how many of them the wire contract rejects
    (checked with `decode` before sending), the bytes and the time it took."""

    sent: Counter[tuple[str, str]] = field(default_factory=Counter)
    invalid: Counter[str] = field(default_factory=Counter)  # per key: payloads decode rejects
    skipped: int = 0  # corruptions that came out valid and meaningful (a yes, a start): not sent
    bytes_sent: int = 0
    seconds: float = 0.0

    @property
    def total(self) -> int:
        return sum(self.sent.values())

    def lines(self) -> list[str]:
        out = [f"fuzzer: {self.total} messages, {self.bytes_sent / 1e6:.1f} MB in {self.seconds:.1f} s "
               f"({self.skipped} drawn but not sent: valid and meaningful)"]
        for t in MESSAGE_TYPES:
            kinds = ", ".join(f"{k} {self.sent[(t.KEY, k)]}" for k in KINDS if self.sent[(t.KEY, k)])
            out.append(f"  {t.KEY:<20} {self.invalid[t.KEY]:5d} invalid  ({kinds})")
        return out


# --- building blocks ---

def _finite(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def off_table_xy(size: tuple[float, float], off: float = 0.05) -> st.SearchStrategy[tuple[float, float]]:
    """A point that is not on a table of `size` (at least `off` metres off an edge)."""
    tx, ty = size
    anywhere = _finite(-COORD, COORD)
    return st.one_of(
        st.tuples(_finite(-COORD, -off), anywhere),
        st.tuples(_finite(tx + off, COORD), anywhere),
        st.tuples(anywhere, _finite(-COORD, -off)),
        st.tuples(anywhere, _finite(ty + off, COORD)),
    )


def unknown_name(known: set[str]) -> st.SearchStrategy[str]:
    return st.text(min_size=1, max_size=24).filter(lambda s: s not in known)


def junk_text() -> st.SearchStrategy[str]:
    """Text up to the 4096-character limit, built by repetition (hypothesis draws stay small)."""
    return st.builds(lambda s, n: (s * n)[:4096], st.text(max_size=12), st.integers(0, 600))


def any_value() -> st.SearchStrategy[Any]:
    """Any msgpack-able value (for `wrong_type`)."""
    scalars = st.one_of(st.none(), st.booleans(), st.integers(-(1 << 63), (1 << 64) - 1),
                        st.floats(), st.text(max_size=16), st.binary(max_size=16))
    return st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                          st.dictionaries(st.text(max_size=8), inner,
                                                                          max_size=4)),
                        max_leaves=8)


def header(seq: int) -> dict[str, Any]:
    return {"v": 1, "stamp": time.time(), "src": SRC, "seq": seq}


def bad_header() -> st.SearchStrategy[dict[str, Any]]:
    return st.sampled_from([
        {"v": 2}, {"v": "1"}, {"stamp": math.nan}, {"stamp": -1.0}, {"stamp": math.inf},
        {"seq": -5}, {"seq": 1.5}, {"src": 7}, {"src": "x" * 65}, {"v": None},
    ])


# --- absurd but valid messages, per key (each says what its subscribers do with it) ---

def absurd_messages(size: tuple[float, float], objects: set[str]) -> dict[str, st.SearchStrategy[Any]]:
    far = st.tuples(_finite(-COORD, COORD), _finite(-COORD, COORD), _finite(-COORD, COORD))
    xy = off_table_xy(size)
    names = unknown_name(objects | {"robot"})
    return {
        # No process subscribes to skeletons (tracking publishes them for viewers).
        Skeleton.KEY: st.builds(
            lambda user, joints, conf: Skeleton(user, joints, {k: conf for k in joints}),
            st.integers(0, 1 << 16), st.dictionaries(st.sampled_from(JOINT_NAMES), far, max_size=15),
            _finite(0.0, 1.0)),
        # The planner takes pointings from the tracker only, and targets on the table or
        # within its 0.15 m pointing_margin only.
        Pointing.KEY: st.builds(Pointing, st.sampled_from(("left", "right")), far, off_table_xy(size, 0.2),
                                _finite(0.0, 1.0)),
        # The face takes camera images from tracking only (and decodes them only then).
        CameraImage.KEY: st.builds(CameraImage, st.integers(1, 8192), st.integers(1, 8192),
                                   st.binary(min_size=2, max_size=64).map(lambda b: b"\xff\xd8" + b)),
        # Nothing running subscribes to utterances but the speech process (it publishes them).
        Utterance.KEY: st.builds(lambda text, c, s, d: Utterance(text, c, s, s + d), junk_text(),
                                 _finite(0.0, 1.0), _finite(0.0, 1e12), _finite(0.0, 1e6)),
        # A relation to an object that is not in the scene carries no information; no yes/no.
        Expression.KEY: st.builds(
            lambda text, refs: Expression(text, None, tuple(refs)), junk_text(),
            st.lists(st.builds(Ref, st.sampled_from(DIRECTIONS), names), min_size=1, max_size=16)),
        # The face takes scenes from the planner only.
        Scene.KEY: st.builds(
            lambda sz, grid, objs, held: Scene(sz, grid, tuple(SceneObject(n, p) for n, p in objs), held),
            st.tuples(_finite(0.01, 100.0), _finite(0.01, 100.0)),
            st.tuples(st.integers(1, 256), st.integers(1, 256)),
            st.lists(st.tuples(names, xy), max_size=8), names),
        # Beliefs, actions and events of trials nobody runs: the face takes them from the
        # planner only, the sim person answers the planner's actions of its own trial only.
        Belief.KEY: st.builds(_belief, OTHER_TRIALS, st.integers(0, 1 << 20), st.integers(1, 30),
                              st.integers(1, 30), st.booleans()),
        Action.KEY: st.builds(
            lambda trial, step, kind, cell, p, q: Action(trial, step, kind, cell, p, q),
            OTHER_TRIALS, st.integers(0, 1 << 20), st.sampled_from(("hover", "place")),
            st.tuples(st.integers(0, 1 << 16), st.integers(0, 1 << 16)), xy, st.one_of(st.none(), junk_text())),
        # The arm obeys the planner only; these also aim off the table.
        ArmCommand.KEY: st.one_of(
            st.builds(ArmCommand, st.integers(0, 1 << 62), st.sampled_from(("hover", "place")), xy),
            st.builds(ArmCommand, st.integers(0, 1 << 62), st.sampled_from(("home", "stop")), st.none())),
        # Impossible states (the end effector hundreds of metres away, busy and done at once)
        # from a publisher that is not the arm.
        ArmState.KEY: st.builds(
            lambda joints, ee, holding, busy, last_id, err: ArmState(joints, ee, holding, busy, last_id,
                                                                    False, err, None, None),
            st.dictionaries(st.text(min_size=1, max_size=12), _finite(-6.28, 6.28), max_size=8),
            st.tuples(_finite(10.0, COORD), _finite(-COORD, COORD), _finite(-COORD, COORD)),
            st.booleans(), st.booleans(), st.one_of(st.none(), st.integers(0, 1 << 62)),
            st.one_of(st.none(), junk_text())),
        # Recoveries of an arm with no fault: it answers that there is nothing to recover.
        ArmRecover.KEY: st.builds(ArmRecover, st.integers(0, 1 << 62)),
        # Stops of trials nobody runs: the planner and the sim person keep the running trial.
        TrialControl.KEY: st.builds(lambda trial, config, task: TrialControl("stop", trial, config, task),
                                    OTHER_TRIALS, st.sampled_from(("G", "GYR-HF")),
                                    st.sampled_from(("simple", "complex"))),
        # Ends of trials nobody runs (the test waits for its own trial's end from the planner).
        TrialEvent.KEY: st.builds(
            lambda trial, kind, step, p, d: TrialEvent(trial, kind, step, p, d), OTHER_TRIALS,
            st.sampled_from(("started", "placed", "aborted")), st.integers(0, 1 << 20),
            st.one_of(st.none(), xy), _finite(0.0, 1e9)),
    }


def harmless(msg: Any, size: tuple[float, float], objects: set[str]) -> bool:
    """Whether a valid message is absurd in the ways `absurd_messages` draws: a corruption
    that happens to stay valid (an `affirm` turned true, an xy moved onto the table) is
    sent only if it still is."""
    def on_table(xy: tuple[float, ...]) -> bool:
        return 0.0 <= xy[0] <= size[0] and 0.0 <= xy[1] <= size[1]

    if isinstance(msg, Pointing):
        return not on_table(msg.target)
    if isinstance(msg, Expression):
        return msg.affirm is None and all(r.ref not in objects | {"robot"} for r in msg.refs)
    if isinstance(msg, TrialControl):
        return msg.cmd == "stop" and msg.trial >= OTHER_TRIAL_MIN
    if isinstance(msg, Belief | Action | TrialEvent):
        return msg.trial >= OTHER_TRIAL_MIN
    if isinstance(msg, ArmState):
        return not on_table(msg.ee)
    return True  # skeletons, utterances, scenes, arm commands: nobody takes them from "fuzz"


def _belief(trial: int, step: int, gx: int, gy: int, committed: bool) -> Belief:
    n = gx * gy
    probs = bytes(4 * n)
    one = memoryview(bytearray(probs))
    one[0:4] = bytes.fromhex("0000803f")  # float32 1.0 in the first cell
    return Belief(trial, step, (gx, gy), bytes(one), (0, 0), 1.0, 0.0, 0, committed)


# --- corruptions of a valid map ---

def _paths(v: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path into a wire map (keys and list indices), containers included."""
    out = [prefix] if prefix else []
    if isinstance(v, dict):
        for k, x in v.items():
            out += _paths(x, (*prefix, k))
    elif isinstance(v, list):
        for i, x in enumerate(v):
            out += _paths(x, (*prefix, i))
    return out


def _replace(m: dict[str, Any], path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    out: Any = msgpack.unpackb(msgpack.packb(m, use_bin_type=True), raw=False)  # a deep copy
    target = out
    for p in path[:-1]:
        target = target[p]
    target[path[-1]] = value
    return dict(out)


def _numeric_paths(m: Any) -> list[tuple[Any, ...]]:
    def leaf(path: tuple[Any, ...]) -> Any:
        v = m
        for p in path:
            v = v[p]
        return v
    return [p for p in _paths(m) if isinstance(leaf(p), int | float) and not isinstance(leaf(p), bool)]


def corrupt(kind: str, body: st.SearchStrategy[Any]) -> st.SearchStrategy[dict[str, Any]]:
    """A corrupted wire map of `kind` built on a valid message from `body`."""

    @st.composite
    def draw(draw: st.DrawFn) -> dict[str, Any]:
        m: dict[str, Any] = draw(body).to_wire()
        paths = _paths(m) or [("extra",)]
        if kind == "wrong_type":
            return _replace(m, draw(st.sampled_from(paths)), draw(any_value()))
        if kind == "huge":
            n = draw(st.integers(10_000, 100_000))
            x = draw(st.one_of(st.floats(), st.integers(-(1 << 63), (1 << 64) - 1), st.text(max_size=4)))
            huge: Any = [x] * n if draw(st.booleans()) else {f"k{i}": x for i in range(n)}
            return _replace(m, draw(st.sampled_from(paths)), huge)
        numeric = _numeric_paths(m) or [("extra",)]
        bad = draw(st.sampled_from((math.nan, math.inf, -math.inf, 1e300, -1e300, -1, 1 << 63)))
        return _replace(m, draw(st.sampled_from(numeric)), bad)

    return draw()


# --- the fuzzer ---

def payload_strategies(size: tuple[float, float], objects: set[str]
                       ) -> dict[tuple[str, str], st.SearchStrategy[bytes]]:
    """The payload strategy of every (key, kind)."""
    absurd = absurd_messages(size, objects)
    seq = st.integers(0, 1 << 40)
    out: dict[tuple[str, str], st.SearchStrategy[bytes]] = {}
    for key, body in absurd.items():
        out[(key, "bytes")] = st.binary(max_size=256)
        out[(key, "header")] = st.tuples(body, bad_header(), seq).map(
            lambda t: _pack({**t[0].to_wire(), **header(t[2]), **t[1]}))
        out[(key, "absurd")] = st.tuples(body, seq).map(lambda t: _pack({**t[0].to_wire(), **header(t[1])}))
        for kind in ("wrong_type", "huge", "nonfinite"):
            out[(key, kind)] = st.tuples(corrupt(kind, body), seq).map(
                lambda t: _pack({**t[0], **header(t[1])}))
    return out


def _pack(m: dict[str, Any]) -> bytes:
    out: bytes = msgpack.packb(m, use_bin_type=True)
    return out


def fuzz(publish_raw: Callable[[str, bytes], None], size: tuple[float, float], objects: set[str], *,
         seconds: float = 60.0, rate: float = 50.0, max_messages: int = 20_000, seed: int = 0,
         stop: threading.Event | None = None) -> FuzzReport:
    """Publish hostile payloads at `rate` per second until `seconds` pass, `max_messages`
    are sent or `stop` is set. Rounds go over every kind and key in turn, one short
    hypothesis run per (key, kind) with `BLOCK * weight` examples, each run seeded from
    `seed`, the round and the pair (the same `seed` gives the same payloads)."""
    report = FuzzReport()
    types = {t.KEY: t for t in MESSAGE_TYPES}
    strategies = payload_strategies(size, objects)
    started = time.monotonic()
    deadline = started + seconds
    period = 1.0 / rate
    halt = stop or threading.Event()

    def done() -> bool:
        return halt.is_set() or time.monotonic() >= deadline or report.total >= max_messages

    def send(key: str, kind: str, payload: bytes) -> None:
        if done():
            return
        if kind == "bytes" and report.sent[(key, kind)] % OVERSIZE_EVERY == OVERSIZE_EVERY - 1:
            payload = b"\xc1" * (MAX_PAYLOAD + 1)  # over the limit: rejected before unpacking
        try:
            _, msg = decode(types[key], payload)
        except MessageError:
            report.invalid[key] += 1
        else:
            if not harmless(msg, size, objects):
                report.skipped += 1
                return
            kind = "absurd"  # a corruption that stayed valid is absurd like the others
        publish_raw(key, payload)
        report.sent[(key, kind)] += 1
        report.bytes_sent += len(payload)
        wait = started + report.total * period - time.monotonic()
        if wait > 0:
            halt.wait(wait)  # pacing the send rate (not synchronising on anything)

    def run_block(key: str, kind: str, examples: int, block_seed: int) -> None:
        @hypothesis_seed(block_seed)
        @settings(max_examples=examples, deadline=None, database=None, phases=[Phase.generate],
                  suppress_health_check=list(HealthCheck))
        @given(strategies[(key, kind)])
        def block(payload: bytes) -> None:
            send(key, kind, payload)

        block()

    keys = [t.KEY for t in MESSAGE_TYPES]
    rounds = 0
    while not done():
        for k, kind in enumerate(KINDS):
            for j, key in enumerate(keys):
                if not done():
                    run_block(key, kind, BLOCK * KIND_WEIGHTS[kind], hash((seed, rounds, k, j)) & 0xFFFFFFFF)
        rounds += 1
    report.seconds = time.monotonic() - started
    return report
