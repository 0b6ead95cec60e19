"""Record and replay bus traffic as MCAP (message encoding `msgpack`, one channel per key).

`record` writes every message under the namespace as it arrives (the payload bytes
untouched, log time = arrival, publish time = the message's own `stamp`), flushing
chunks as it goes so that a crash loses at most the last chunk. `replay` republishes
the payloads with the recorded spacing (scaled by `--speed`). `export` writes JSON
lines for viewers that do not read msgpack (Foxglove among them).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import msgpack
from mcap.reader import make_reader
from mcap.writer import Writer

from placemate.runtime.client import Client
from placemate.runtime.config import load_deploy
from placemate.runtime.messages import BY_KEY, MessageError, decode, to_plain

PROFILE = "placemate"
CHUNK_BYTES = 64 * 1024


class Recorder:
    """Writes samples under a namespace to an MCAP file (call `add` from the loop thread)."""

    def __init__(self, out: IO[bytes], ns: str) -> None:
        self.ns = ns
        self.writer = Writer(out, chunk_size=CHUNK_BYTES)
        self.writer.start(profile=PROFILE, library="placemate")
        self.schema = self.writer.register_schema(name="", encoding="", data=b"")
        self.channels: dict[str, int] = {}
        self.count = 0

    def add(self, key: str, data: bytes) -> None:
        topic = key[len(self.ns) + 1:] if key.startswith(self.ns + "/") else key
        if topic.startswith(("alive/", "stats/", "supervisor/")):
            return
        channel = self.channels.get(topic)
        if channel is None:
            channel = self.writer.register_channel(topic=topic, message_encoding="msgpack",
                                                   schema_id=self.schema)
            self.channels[topic] = channel
        now = time.time_ns()
        self.writer.add_message(channel_id=channel, log_time=now, data=data,
                                publish_time=_stamp_ns(data, now), sequence=self.count)
        self.count += 1

    def finish(self) -> None:
        self.writer.finish()


def _stamp_ns(data: bytes, default: int) -> int:
    try:
        m = msgpack.unpackb(data, raw=False)
        stamp = m.get("stamp") if isinstance(m, dict) else None
        if isinstance(stamp, int | float) and 0 <= stamp < 1e11:
            return int(stamp * 1e9)
    except Exception:  # a recorder keeps even what receivers would reject
        pass
    return default


def read(path: str | Path) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time ns, payload) in log-time order."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            yield channel.topic, message.log_time, message.data


def record(a: argparse.Namespace) -> int:
    deploy = load_deploy(a.deploy, a.set)
    out_path = Path(a.out)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with open(out_path, "wb") as out, Client(f"record-{out_path.stem}", deploy.ns, deploy.bus) as client:
        rec = Recorder(out, deploy.ns)
        lock = threading.Lock()

        def add(key: str, data: bytes) -> None:
            with lock:
                rec.add(key, data)

        client.node.subscribe_raw("**", add)
        until = f"for {a.duration:.1f} s" if a.duration else "until Ctrl-C"
        print(f"recording {deploy.ns}/** to {out_path} ({until})", file=sys.stderr)
        started = time.monotonic()
        while not stop.wait(1.0):
            if a.duration and time.monotonic() - started >= a.duration:
                break
            print(f"  {rec.count} messages on {len(rec.channels)} keys", file=sys.stderr)
        client.node.stop()
        with lock:
            rec.finish()
    print(f"wrote {rec.count} messages on {len(rec.channels)} keys to {out_path}", file=sys.stderr)
    if a.export_json:
        write_json(out_path, Path(a.export_json))
    return 0


def replay(a: argparse.Namespace) -> int:
    if a.speed <= 0:
        print("--speed must be positive", file=sys.stderr)
        return 2
    path = Path(a.mcap)
    if not path.is_file():
        print(f"{path}: no such recording", file=sys.stderr)
        return 2
    deploy = load_deploy(a.deploy, a.set)
    messages = [m for m in read(path) if not a.only or m[0] in a.only]
    with Client(f"replay-{path.stem}", deploy.ns, deploy.bus) as client:
        if a.wait_for:
            client.wait_alive(a.wait_for, timeout=60)
        count = replay_messages(client, messages, a.speed)
    print(f"replayed {count} messages from {path}", file=sys.stderr)
    return 0


def replay_messages(client: Client, messages: Sequence[tuple[str, int, bytes]], speed: float) -> int:
    if not messages:
        return 0
    t0_log = messages[0][1]
    t0 = time.monotonic()
    for topic, log_time, data in messages:
        due = t0 + (log_time - t0_log) / 1e9 / speed
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)  # pacing the replay itself, not synchronising a test
        client.publish_raw(topic, data)
    return len(messages)


def json_lines(path: str | Path) -> Iterator[dict[str, Any]]:
    for topic, log_time, data in read(path):
        line: dict[str, Any] = {"topic": topic, "log_time": log_time / 1e9}
        msg_type = BY_KEY.get(topic)
        if msg_type is None:
            line["bytes"] = len(data)
        else:
            try:
                header, msg = decode(msg_type, data)
                line["message"] = {**header.to_wire(), **to_plain(msg)}
            except MessageError as e:
                line["rejected"] = str(e)
        yield line


def write_json(mcap_path: Path, out: Path) -> None:
    n = 0
    with open(out, "w") as f:
        for line in json_lines(mcap_path):
            f.write(json.dumps(line) + "\n")
            n += 1
    print(f"wrote {n} JSON lines to {out}", file=sys.stderr)


def export_json(a: argparse.Namespace) -> int:
    path = Path(a.mcap)
    if not path.is_file():
        print(f"{path}: no such recording", file=sys.stderr)
        return 2
    write_json(path, Path(a.out))
    return 0
