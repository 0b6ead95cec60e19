"""The fast decoding path (msgspec schemas) against the full check: it accepts only what the
full check accepts, builds the same header and message, and refuses the rest."""

from __future__ import annotations

import dataclasses
import math
from typing import Any
from unittest import mock

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from placemate.runtime import messages
from placemate.runtime.messages import ArmCommand, Header, MessageError, decode, encode
from tests.support.samples import SAMPLES

pytestmark = pytest.mark.timeout(120)

HEADER = Header(stamp=1700000000.5, src="test", seq=4)
FAST_TYPES = tuple(messages._FAST_DECODERS)
FAST_SAMPLES = [m for m in SAMPLES if type(m) in FAST_TYPES]

# values that sit at or over some rule's edge
ODD_VALUES = st.sampled_from([
    math.nan, math.inf, -math.inf, True, False, None, 0, 1, -1, 1 << 16, (1 << 16) + 1, 1 << 62, (1 << 62) + 1,
    1 << 63, -(1 << 63), 0.0, -0.0, 1.0, 1.0000001, -1e-300, 999.9, 1000.0, 1000.0001, -1000.0, 1e308, "",
    "left", "right", "hover", "home", "head", "x" * 64, "x" * 65, "é" * 64, b"head", [], [0.0], [0.0, 0.0],
    [0.0, 0.0, 0.0], [1, 2], [True, 0.0], [math.nan, 0.0], {}, {"head": [0.0, 0.0, 0.0]}, {1: 2},
    {"neck": 0.5}, {"nose": 1.0}, [0.0] * 4,
])


def full_check(msg_type: type[Any], data: bytes) -> tuple[Header, Any] | MessageError:
    """What `decode` gives without any fast path (its result or its error)."""
    with mock.patch.dict(messages._FAST_DECODERS, clear=True):
        try:
            return decode(msg_type, data)
        except MessageError as e:
            return e


def assert_agree(msg_type: type[Any], data: bytes) -> None:
    decoder = messages._FAST_DECODERS[msg_type]
    fast = messages._fast_decode(decoder, msg_type, data)
    full = full_check(msg_type, data)
    if fast is not None:
        assert not isinstance(full, MessageError), f"fast path accepted what the full check rejects: {full}"
        # repr, so that 1 and 1.0 (equal, of different types) count as different
        assert repr(fast) == repr(full)
    try:
        got: object = decode(msg_type, data)
    except MessageError as e:
        got = e
    assert repr(got) == repr(full) and type(got) is type(full)


def test_every_schema_lists_the_header_then_the_type_fields_in_order() -> None:
    header = Header.__struct_fields__
    for msg_type, decoder in messages._FAST_DECODERS.items():
        wire_fields = decoder.type.__struct_fields__
        assert wire_fields[:4] == header
        assert wire_fields[4:] == tuple(f.name for f in dataclasses.fields(msg_type)), msg_type.__name__


@pytest.mark.parametrize("msg", FAST_SAMPLES, ids=lambda m: type(m).__name__)
def test_well_formed_messages_take_the_fast_path(msg: Any) -> None:
    data = encode(msg, HEADER)
    fast = messages._fast_decode(messages._FAST_DECODERS[type(msg)], type(msg), data)
    # a command without an xy is left to the full check, which knows which kinds need one
    assert fast == (None if isinstance(msg, ArmCommand) and msg.xy is None else (HEADER, msg))
    assert_agree(type(msg), data)


def _mutate(draw: st.DrawFn, value: Any, depth: int = 0) -> Any:
    """`value` with one part replaced, dropped or added to."""
    if isinstance(value, dict) and value and depth < 3:
        keys = sorted(value, key=repr)
        key = draw(st.sampled_from(keys))
        action = draw(st.sampled_from(["replace", "deeper", "drop", "add"]))
        out = dict(value)
        if action == "drop":
            del out[key]
        elif action == "add":
            out[draw(st.sampled_from(["extra", "head", "nose", "v", "xy"]))] = draw(ODD_VALUES)
        elif action == "deeper":
            out[key] = _mutate(draw, value[key], depth + 1)
        else:
            out[key] = draw(ODD_VALUES)
        return out
    if isinstance(value, list | tuple) and value and depth < 3:
        out_list = list(value)
        i = draw(st.integers(0, len(out_list) - 1))
        out_list[i] = _mutate(draw, out_list[i], depth + 1) if draw(st.booleans()) else draw(ODD_VALUES)
        return out_list
    return draw(ODD_VALUES)


@st.composite
def hostile_payloads(draw: st.DrawFn) -> tuple[type[Any], bytes]:
    msg = draw(st.sampled_from(FAST_SAMPLES))
    plain = {**HEADER.to_wire(), **msg.to_wire()}
    for _ in range(draw(st.integers(1, 3))):
        plain = _mutate(draw, plain)
    data = bytes(msgpack.packb(plain, use_bin_type=True))
    if draw(st.integers(0, 9)) == 0:  # cut short or trailed by a byte
        data = data[: draw(st.integers(0, len(data)))] if draw(st.booleans()) else data + b"\x00"
    return type(msg), data


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hostile_payloads())
def test_fast_path_agrees_with_the_full_check(case: tuple[type[Any], bytes]) -> None:
    assert_agree(*case)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(FAST_TYPES), st.binary(max_size=64))
def test_random_bytes_agree(msg_type: type[Any], data: bytes) -> None:
    assert_agree(msg_type, data)


@pytest.mark.parametrize("msg", FAST_SAMPLES, ids=lambda m: type(m).__name__)
def test_unknown_fields_are_ignored_through_the_full_check(msg: Any) -> None:
    # an int key deep inside an unknown field: the full check's msgpack refuses it as before
    for extra, ok in (({"later": [1.0, "x"]}, True), ({"later": {1: 2}}, False)):
        data = bytes(msgpack.packb({**HEADER.to_wire(), **msg.to_wire(), **extra}, use_bin_type=True))
        assert messages._fast_decode(messages._FAST_DECODERS[type(msg)], type(msg), data) is None
        if ok:
            assert decode(type(msg), data) == (HEADER, msg)
        else:
            with pytest.raises(MessageError, match="not msgpack"):
                decode(type(msg), data)


PLAIN_LEAVES = (st.none() | st.booleans() | st.integers(-(1 << 63), (1 << 64) - 1) | st.floats()
                | st.text(max_size=300) | st.binary(max_size=300))
PLAIN_VALUES = st.recursive(PLAIN_LEAVES, lambda inner: st.lists(inner, max_size=20) | st.tuples(inner, inner)
                            | st.dictionaries(st.text(max_size=40), inner, max_size=20), max_leaves=60)


@settings(max_examples=500, deadline=None)
@given(PLAIN_VALUES)
def test_packing_writes_what_msgpack_writes(value: Any) -> None:
    assert messages._pack(value) == msgpack.packb(value, use_bin_type=True)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_encode_writes_the_header_then_the_body_as_msgpack_would(msg: Any) -> None:
    plain = {"v": HEADER.v, "stamp": HEADER.stamp, "src": HEADER.src, "seq": HEADER.seq, **msg.to_wire()}
    assert encode(msg, HEADER) == msgpack.packb(plain, use_bin_type=True)


def test_a_float_subclass_is_packed_as_a_float() -> None:
    assert messages._pack({"x": np.float64(0.5)}) == msgpack.packb({"x": 0.5})
