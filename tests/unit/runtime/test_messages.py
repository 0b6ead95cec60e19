"""The wire contract: every message round-trips, and nothing but MessageError escapes decode."""

from __future__ import annotations

import contextlib
import math

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from placemate.runtime.messages import (
    BY_KEY,
    MAX_COORD,
    MESSAGE_TYPES,
    ArmCommand,
    Header,
    MessageError,
    Pointing,
    _cell,
    _checked_cell,
    _checked_header,
    _checked_num,
    _checked_vec,
    _num,
    _vec,
    _xy,
    decode,
    encode,
    from_plain,
    to_plain,
)
from tests.support.samples import SAMPLES

HEADER = Header(stamp=1700000000.5, src="test", seq=4)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(msg: object) -> None:
    header, back = decode(type(msg), encode(msg, HEADER))  # type: ignore[arg-type]
    assert back == msg
    assert header == HEADER


def test_every_type_has_a_sample_and_a_key() -> None:
    assert {type(m) for m in SAMPLES} == set(MESSAGE_TYPES)
    assert set(BY_KEY) == {t.KEY for t in MESSAGE_TYPES}


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_plain_round_trip(msg: object) -> None:
    assert from_plain(type(msg), to_plain(msg)) == msg  # type: ignore[arg-type]


def _wire(msg: object, **changes: object) -> bytes:
    m = {**msg.to_wire(), **HEADER.to_wire(), **changes}  # type: ignore[attr-defined]
    return bytes(msgpack.packb(m, use_bin_type=True))


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"confidence": math.nan}, "confidence"),
        ({"confidence": 1.5}, "confidence"),
        ({"target": [0.1, math.inf]}, "target[1]"),
        ({"target": [0.1]}, "target"),
        ({"arm": "middle"}, "arm"),
        ({"arm": 3}, "arm"),
        ({"seq": -1}, "seq"),
        ({"v": 2}, "v"),
        ({"stamp": "now"}, "stamp"),
    ],
)
def test_bad_fields_are_named(change: dict[str, object], field: str) -> None:
    msg = Pointing(arm="left", origin=(1.0, 0.0, 0.5), target=(0.2, 0.3), confidence=0.5)
    with pytest.raises(MessageError) as e:
        decode(Pointing, _wire(msg, **change))
    assert e.value.field == field


def test_missing_field_is_named() -> None:
    m = {**HEADER.to_wire(), "id": 1, "kind": "hover"}
    with pytest.raises(MessageError) as e:
        decode(ArmCommand, bytes(msgpack.packb(m)))
    assert e.value.field == "xy"


def test_hover_without_a_point_is_rejected() -> None:
    with pytest.raises(MessageError) as e:
        decode(ArmCommand, _wire(ArmCommand(1, "home", None), kind="hover"))
    assert e.value.field == "xy"


def test_oversized_payload_is_rejected() -> None:
    with pytest.raises(MessageError):
        decode(ArmCommand, b"\x00" * (2 << 20))


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=512), t=st.sampled_from(MESSAGE_TYPES))
def test_random_bytes_raise_only_message_error(data: bytes, t: type) -> None:
    with contextlib.suppress(MessageError):
        decode(t, data)


plain = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**63 - 1) | st.floats() | st.text(max_size=8)
    | st.binary(max_size=8),
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=20,
)


@settings(max_examples=300, deadline=None)
@given(body=st.dictionaries(st.sampled_from(
    ["v", "stamp", "src", "seq", "user", "joints", "confidence", "arm", "origin", "target",
     "text", "affirm", "refs", "table", "objects", "held", "trial", "step", "shape", "probs",
     "argmax", "p_max", "entropy", "confusion", "committed", "kind", "cell", "xy", "question",
     "id", "ee", "holding", "busy", "last_id", "last_ok", "error", "cmd", "config", "task",
     "scenario", "duration", "start", "end", "say", "unreachable", "reason"]), plain, max_size=12),
    t=st.sampled_from(MESSAGE_TYPES))
def test_random_maps_raise_only_message_error(body: dict[str, object], t: type) -> None:
    with contextlib.suppress(MessageError):
        decode(t, bytes(msgpack.packb({**HEADER.to_wire(), **body}, use_bin_type=True)))


@settings(max_examples=200, deadline=None)
@given(sample=st.sampled_from(SAMPLES), key=st.text(max_size=10), value=plain)
def test_one_corrupted_field_raises_only_message_error(sample: object, key: str, value: object) -> None:
    m = {**sample.to_wire(), **HEADER.to_wire()}  # type: ignore[attr-defined]
    if m:
        k = key if key in m else sorted(m)[len(key) % len(m)]
        m[k] = value
    with contextlib.suppress(MessageError):
        decode(type(sample), bytes(msgpack.packb(m, use_bin_type=True)))  # type: ignore[arg-type]


def _outcome(f: object, *args: object) -> tuple[str, object]:
    try:
        return ("ok", f(*args))  # type: ignore[operator]
    except MessageError as e:
        return ("rejected", e.field)


scalar = (st.none() | st.booleans() | st.integers(-(2**63), 2**63 - 1) | st.floats()
          | st.floats(-MAX_COORD - 1, MAX_COORD + 1) | st.text(max_size=4))
value = scalar | st.lists(scalar, max_size=4) | st.lists(st.integers(-3, 2**16 + 3), max_size=3)


@settings(max_examples=500, deadline=None)
@given(v=value)
def test_fast_checks_agree_with_the_full_ones(v: object) -> None:
    """The decoders' fast paths accept only what the full checks accept, as the same value."""
    assert _outcome(_num, v, "x", 0.0, 1.0) == _outcome(_checked_num, v, "x", 0.0, 1.0)
    assert _outcome(_num, v, "x") == _outcome(_checked_num, v, "x", -math.inf, math.inf)
    assert _outcome(_vec, v, "x", 3) == _outcome(_checked_vec, v, "x", 3, MAX_COORD)
    assert _outcome(_xy, v, "x") == _outcome(_checked_vec, v, "x", 2, MAX_COORD)
    assert _outcome(_cell, v, "x") == _outcome(_checked_cell, v, "x")


@settings(max_examples=500, deadline=None)
@given(v=st.just(1) | value, stamp=st.floats(0.0) | value, src=st.text(max_size=70) | value,
       seq=st.integers(0, 2**63) | value)
def test_fast_header_agrees_with_the_full_check(v: object, stamp: object, src: object, seq: object) -> None:
    m = {"v": v, "stamp": stamp, "src": src, "seq": seq}
    assert _outcome(Header.from_wire, m) == _outcome(_checked_header, m)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_docs_describe_every_key_and_field(msg: object) -> None:
    """docs/messages.md stays in step with the wire: every key and field is documented."""
    from tests.support.harness import REPO

    doc = (REPO / "docs" / "messages.md").read_text()
    key = type(msg).KEY  # type: ignore[attr-defined]
    assert f"`{key}`" in doc
    section = doc.split(f"### `{key}`", 1)[1].split("\n### ", 1)[0]
    for field_name in msg.to_wire():  # type: ignore[attr-defined]
        assert f"`{field_name}`" in section, f"{key}: field {field_name} undocumented"
