"""Reading placemate's Foxglove channels as a viewer would: from an MCAP file with the schemas' own
decoders, or live from the Foxglove WebSocket server."""

from __future__ import annotations

import base64
import json
import struct
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory
from websockets.sync.client import connect

from placemate.runtime.messages import Belief, Pointing, decode

pytestmark = pytest.mark.timeout(240)

MESSAGE_DATA = 0x01  # the Foxglove WebSocket protocol's binary opcode for a message


def decoded_channels(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Every message of a recording by topic as (log time, decoded): protobuf with the
    channel's own schema, JSON parsed, msgpack left as bytes. Fails on anything undecodable."""
    out: dict[str, list[tuple[int, Any]]] = {}
    factory = DecoderFactory()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[factory])
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.message_encoding == "protobuf":
                decoder = factory.decoder_for("protobuf", schema)
                assert decoder is not None, channel.topic
                value: Any = decoder(message.data)
            elif channel.message_encoding == "json":
                value = json.loads(message.data)
            else:
                assert channel.message_encoding == "msgpack", channel.topic
                value = message.data
            out.setdefault(channel.topic, []).append((message.log_time, value))
    return out


def assert_frames_form_a_tree(transforms: list[Any]) -> None:
    parents: dict[str, str] = {}
    for t in transforms:
        assert parents.setdefault(t.child_frame_id, t.parent_frame_id) == t.parent_frame_id
    for frame in parents:  # every frame reaches the root, the table, without a cycle
        seen = {frame}
        while frame in parents:
            frame = parents[frame]
            assert frame not in seen, f"a cycle through {frame}"
            seen.add(frame)
        assert frame == "table"
    assert {"kinect", "robot_base"} <= set(parents)


def grid_cells(grid: Any) -> np.ndarray:
    """A /belief grid's cells back in the belief's [ix][iy] order."""
    rows = len(grid.data) // grid.row_stride
    return np.frombuffer(grid.data, dtype="<f4").reshape(rows, grid.column_count).T


def check_recording(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """The checks every Foxglove recording passes; the decoded channels."""
    channels = decoded_channels(path)
    assert {"/scene", "/tf", "/log"} <= set(channels)
    assert_frames_form_a_tree([t for _, t in channels["/tf"]])
    beliefs = {log_time: data for log_time, data in channels.get("planner/belief", [])}
    for log_time, grid in channels.get("/belief", []):
        assert grid.frame_id == "table"
        cells = grid_cells(grid)
        assert float(cells.sum()) == pytest.approx(1.0, abs=1e-3)
        _, belief = decode(Belief, beliefs[log_time])  # the msgpack belief at the same time
        assert np.array_equal(cells, np.frombuffer(belief.probs, dtype="<f4").reshape(belief.shape))
    pointings = {log_time: data for log_time, data in channels.get("gesture/pointing", [])}
    rays = [(t, e) for t, u in channels["/scene"] for e in u.entities if e.id == "pointing"]
    for log_time, ray in rays:
        _, pointing = decode(Pointing, pointings[log_time])
        end = ray.lines[0].points[-1]
        assert (end.x, end.y, end.z) == pytest.approx((*pointing.target, 0.0))
    return channels


class FoxgloveClient:
    """A Foxglove WebSocket client: collects advertised channels and, once subscribed, the
    messages of the chosen topics decoded with the advertised schemas."""

    def __init__(self, url: str) -> None:
        self.channels: dict[int, dict[str, Any]] = {}
        self.subscribed: dict[int, str] = {}
        self.decoders: dict[int, Callable[[bytes], Any]] = {}
        self.messages: dict[str, list[Any]] = {}
        self.cond = threading.Condition()
        self.connected = threading.Event()
        self.failure: list[BaseException] = []
        self.thread = threading.Thread(target=self._receive, args=(url,), daemon=True)
        self.thread.start()
        assert self.connected.wait(15) and not self.failure, f"cannot connect to {url}: {self.failure}"

    def _receive(self, url: str) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            with connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
                self.ws = ws
                self.connected.set()
                self._frames(ws)
        except (OSError, ConnectionClosed) as e:
            self.failure.append(e)
            self.connected.set()

    def _frames(self, ws: Any) -> None:
        for frame in ws:
            with self.cond:
                if isinstance(frame, str):
                    op = json.loads(frame)
                    if op.get("op") == "advertise":
                        for c in op["channels"]:
                            self.channels[c["id"]] = c
                elif frame[0] == MESSAGE_DATA:
                    sub_id, _t = struct.unpack_from("<IQ", frame, 1)
                    topic = self.subscribed[sub_id]
                    self.messages.setdefault(topic, []).append(self.decoders[sub_id](frame[13:]))
                self.cond.notify_all()

    def wait(self, done: Callable[[], bool], timeout: float = 30.0) -> None:
        with self.cond:
            assert self.cond.wait_for(done, timeout=timeout), f"not seen in {timeout} s"

    def subscribe(self, topics: list[str]) -> None:
        self.wait(lambda: set(topics) <= {c["topic"] for c in self.channels.values()})
        factory = DecoderFactory()
        subs = []
        with self.cond:
            for sub_id, (cid, c) in enumerate(sorted(self.channels.items()), start=1):
                if c["topic"] not in topics:
                    continue
                schema = Schema(id=cid, name=c["schemaName"], encoding=c["schemaEncoding"],
                                data=base64.b64decode(c["schema"]))
                decoder = factory.decoder_for("protobuf", schema)
                assert decoder is not None, c
                self.subscribed[sub_id] = c["topic"]
                self.decoders[sub_id] = decoder
                subs.append({"id": sub_id, "channelId": cid})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def close(self) -> None:
        self.ws.close()
        self.thread.join(timeout=5)
