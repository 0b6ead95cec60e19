"""Record and replay bus traffic as MCAP: the exact msgpack payloads, and Foxglove channels.

`record` writes every message under the namespace as it arrives on a channel per key
(message encoding `msgpack`, the payload bytes untouched, log time = arrival, publish
time = the message's own `stamp`) and, with the `foxglove` extra, the Foxglove channels
of `runtime.foxglove_channels` beside them (same log times). Chunks are written as they
fill, so a crash loses at most the last chunk. `replay` republishes the msgpack payloads
with the recorded spacing (scaled by `--speed`). `export` writes JSON lines, or with
`--foxglove` a copy of a recording with the Foxglove channels added.

A recording whose writer was killed or ran out of disk has no summary: it is read by a
pass over its records up to the last complete chunk, and the reader says how many
messages it recovered.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import shutil
import signal
import struct
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import msgpack
from mcap.exceptions import InvalidMagic, McapError
from mcap.records import Channel, Footer, Message
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from placemate.runtime.client import Client
from placemate.runtime.config import Deploy, load_deploy
from placemate.runtime.messages import BY_KEY, MessageError, Scene, SceneObject, decode, to_plain

PROFILE = "placemate"
CHUNK_BYTES = 64 * 1024
MSGPACK = "msgpack"
MAGIC_BYTES = 8
# `record` refuses a target with less room than this: a few seconds of a trial.
MIN_FREE_BYTES = 1024 * 1024
# How long a stopping recorder may take to write what it received before the stop.
DRAIN_S = 10.0
FOXGLOVE_HINT = "Foxglove channels need the foxglove extra: pip install 'placemate[foxglove]'"

FaceDrawer = Callable[[str, int], bytes]


class RecordingError(Exception):
    """A file that is not a readable recording: the message names the file and why."""


@dataclass(frozen=True)
class Recording:
    """The msgpack messages of a recording as (topic, log time ns, payload), in log-time
    order. `complete` is False for a recording without a summary (its writer was killed or
    its disk filled): then `messages` are those recovered up to its last complete chunk."""

    path: Path
    messages: list[tuple[str, int, bytes]]
    complete: bool

    def note(self) -> str:
        if self.complete:
            return f"{len(self.messages)} messages"
        return (f"{len(self.messages)} messages recovered (the recording has no summary: its writer "
                "stopped early; anything after its last complete chunk is lost)")


def load(path: str | Path) -> Recording:
    """Every msgpack message of a recording; a recording cut short is recovered up to its
    last complete chunk. Raises RecordingError for a file that is not MCAP or holds no
    complete chunk."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such recording")
    channels: dict[int, Channel] = {}
    messages: list[tuple[str, int, bytes]] = []
    complete = False
    size = path.stat().st_size
    with open(path, "rb") as f:
        reader = StreamReader(f, validate_crcs=True, record_size_limit=size)
        try:
            for record in reader.records:
                if isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is not None and channel.message_encoding == MSGPACK:
                        messages.append((channel.topic, record.log_time, record.data))
                elif isinstance(record, Footer):
                    complete = True
        except (McapError, EOFError, struct.error, ValueError) as e:
            # the tail a killed writer leaves: a record cut off, or a length past the end
            if not messages and not complete:
                magic = isinstance(e, InvalidMagic) or size < MAGIC_BYTES
                why = "not an MCAP file" if magic else "cut off before its first chunk"
                raise RecordingError(f"{path}: {why} ({type(e).__name__}: {str(e) or 'end of file'})") from None
    messages.sort(key=lambda m: m[1])
    return Recording(path, messages, complete)


def read(path: str | Path) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time ns, payload) of the msgpack channels, in log-time order."""
    yield from load(path).messages


class Recorder:
    """Writes samples under a namespace to an MCAP file (call `add` from one thread at a
    time). With a `view` (a `runtime.foxglove_channels.FoxgloveView`) each message's
    Foxglove channels are written beside it."""

    def __init__(self, out: IO[bytes], ns: str, view: Any = None) -> None:
        self.ns = ns
        self.out = out
        self.view = view
        self.writer = Writer(out, chunk_size=CHUNK_BYTES)
        self.writer.start(profile=PROFILE, library="placemate")
        self.schema = self.writer.register_schema(name="", encoding="", data=b"")
        self.channels: dict[str, int] = {}
        self.foxglove_channels: dict[str, int] = {}
        self.foxglove_schemas: dict[str, int] = {}
        self.count = 0
        self.foxglove_count = 0
        self.started = False

    def add(self, key: str, data: bytes, log_time: int | None = None) -> None:
        topic = key[len(self.ns) + 1:] if key.startswith(self.ns + "/") else key
        if topic.startswith(("alive/", "stats/", "supervisor/")):
            return
        now = time.time_ns() if log_time is None else log_time
        if self.view is not None and not self.started:
            self._write_foxglove(self.view.start(now / 1e9), now)
        self.started = True
        channel = self.channels.get(topic)
        if channel is None:
            channel = self.writer.register_channel(topic=topic, message_encoding=MSGPACK, schema_id=self.schema)
            self.channels[topic] = channel
        self.writer.add_message(channel_id=channel, log_time=now, data=data,
                                publish_time=_stamp_ns(data, now), sequence=self.count)
        self.count += 1
        if self.view is not None:
            self._write_foxglove(self.view.convert(topic, data), now)
        self.out.flush()  # a chunk the writer just closed reaches the file now, not at exit

    def _write_foxglove(self, outs: Sequence[Any], log_time: int) -> None:
        for out in outs:
            channel = self.foxglove_channels.get(out.topic)
            is_json = isinstance(out.message, dict)
            if channel is None:
                if is_json:
                    schema_id = 0  # schemaless JSON: any viewer reads it
                else:
                    schema = type(out.message).get_schema()
                    schema_id = self.foxglove_schemas.get(schema.name, 0)
                    if not schema_id:
                        schema_id = self.writer.register_schema(name=schema.name, encoding=schema.encoding,
                                                                data=bytes(schema.data))
                        self.foxglove_schemas[schema.name] = schema_id
                channel = self.writer.register_channel(
                    topic=out.topic, message_encoding="json" if is_json else "protobuf", schema_id=schema_id)
                self.foxglove_channels[out.topic] = channel
            data = json.dumps(out.message).encode() if is_json else out.message.encode()
            self.writer.add_message(channel_id=channel, log_time=log_time, data=data, publish_time=log_time,
                                    sequence=self.foxglove_count)
            self.foxglove_count += 1

    def finish(self) -> None:
        self.writer.finish()
        self.out.flush()


def _stamp_ns(data: bytes, default: int) -> int:
    try:
        m = msgpack.unpackb(data, raw=False)
        stamp = m.get("stamp") if isinstance(m, dict) else None
        if isinstance(stamp, int | float) and 0 <= stamp < 1e11:
            return int(stamp * 1e9)
    except Exception:  # a recorder keeps even what receivers would reject
        pass
    return default


def foxglove_view(deploy: Deploy, face: FaceDrawer | None) -> Any:
    """The converter to Foxglove channels for a deploy file, or None without the extra."""
    try:
        from placemate.runtime.foxglove_channels import FoxgloveView, Frames, frames_of
    except ImportError:
        return None
    scene = Scene(size=deploy.table.size, grid=deploy.table.grid,
                  objects=tuple(SceneObject(o.name, o.xy) for o in deploy.scene.objects), held=deploy.scene.held)
    default = Frames((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    return FoxgloveView(scene, frames_of(deploy.processes, default), face)


def check_target(path: Path) -> str | None:
    """Why a recording cannot be written to `path`, or None if it can."""
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        return f"{path} is a folder; give a file name such as {path / 'run.mcap'}"
    if not folder.is_dir():
        return f"{folder}: no such folder; create it first"
    if not os.access(folder, os.W_OK):
        return f"{folder}: not writable (read-only or not yours); record somewhere else"
    free = shutil.disk_usage(folder).free
    if free < MIN_FREE_BYTES:
        return f"{folder}: only {free // 1024} KiB free (at least {MIN_FREE_BYTES // 1024} KiB needed); free some space"
    return None


def record(a: argparse.Namespace, face: FaceDrawer | None = None) -> int:
    deploy = load_deploy(a.deploy, a.set)
    out_path = Path(a.out)
    problem = check_target(out_path)
    if problem is not None:
        print(f"record: {problem}", file=sys.stderr)
        return 2
    view = foxglove_view(deploy, face)
    if view is None:
        print(f"recording the msgpack channels only: {FOXGLOVE_HINT}", file=sys.stderr)
    stop = threading.Event()
    failure: list[OSError] = []
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        out = open(out_path, "wb")  # noqa: SIM115 (closed below, even after a failed write)
    except OSError as e:
        print(f"record: cannot write {out_path}: {e.strerror}", file=sys.stderr)
        return 2
    with Client(f"record-{out_path.stem}", deploy.ns, deploy.bus) as client:
        rec = Recorder(out, deploy.ns, view)
        lock = threading.Lock()

        def add(key: str, data: bytes) -> None:
            with lock:
                if failure:
                    return
                try:
                    rec.add(key, data)
                except OSError as e:
                    failure.append(e)
                    stop.set()

        client.node.subscribe_raw("**", add)
        until = f"for {a.duration:.1f} s" if a.duration else "until Ctrl-C"
        print(f"recording {deploy.ns}/** to {out_path} ({until})", file=sys.stderr)
        started = time.monotonic()
        while not stop.wait(1.0):
            if a.duration and time.monotonic() - started >= a.duration:
                break
            print(f"  {rec.count} messages on {len(rec.channels)} keys", file=sys.stderr)
        drained = threading.Event()
        client.node.post(drained.set)  # runs after the samples already received: they are kept
        drained.wait(timeout=DRAIN_S)
        client.node.stop()
        with lock:
            if not failure:
                try:
                    rec.finish()
                except OSError as e:
                    failure.append(e)
    try:
        out.close()
    except OSError as e:  # the bytes a failed write left in the buffer, tried once more
        failure.append(e)
    if failure:
        first = failure[0]
        cause = "the disk is full" if first.errno == errno.ENOSPC else (first.strerror or str(first))
        print(f"record: stopped: cannot write {out_path}: {cause}. The file is readable up to its last "
              f"complete chunk (`placemate export` and `replay` recover it).", file=sys.stderr)
        return 1
    print(f"wrote {rec.count} messages on {len(rec.channels)} keys to {out_path}"
          + (f" and {rec.foxglove_count} on {len(rec.foxglove_channels)} Foxglove channels" if view else ""),
          file=sys.stderr)
    if a.export_json:
        write_json(load(out_path), Path(a.export_json))
    return 0


def _load_or_report(path: Path) -> Recording | None:
    try:
        recording = load(path)
    except RecordingError as e:
        print(str(e), file=sys.stderr)
        return None
    if not recording.complete:
        print(f"{path}: {recording.note()}", file=sys.stderr)
    return recording


def replay(a: argparse.Namespace) -> int:
    if a.speed <= 0:
        print("--speed must be positive", file=sys.stderr)
        return 2
    path = Path(a.mcap)
    recording = _load_or_report(path)
    if recording is None:
        return 2
    deploy = load_deploy(a.deploy, a.set)
    messages = [m for m in recording.messages if not a.only or m[0] in a.only]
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


def json_lines(messages: Sequence[tuple[str, int, bytes]]) -> Iterator[dict[str, Any]]:
    for topic, log_time, data in messages:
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


def _write_whole(out: Path, write: Callable[[IO[bytes]], None]) -> None:
    """Write `out` through a temporary file beside it: on any failure no partial file is left."""
    part = out.with_name(out.name + ".part")
    try:
        with open(part, "wb") as f:
            write(f)
        os.replace(part, out)
    except BaseException:
        part.unlink(missing_ok=True)
        raise


def write_json(source: Recording | str | Path, out: Path) -> None:
    recording = source if isinstance(source, Recording) else load(source)

    def write(f: IO[bytes]) -> None:
        for line in json_lines(recording.messages):
            f.write(json.dumps(line).encode() + b"\n")

    _write_whole(out, write)
    print(f"wrote {len(recording.messages)} JSON lines to {out}", file=sys.stderr)


def write_foxglove(recording: Recording, out: Path, ns: str, view: Any) -> int:
    """A copy of a recording's msgpack channels (the same bytes and log times) with the
    Foxglove channels added; the number of Foxglove messages written."""
    written = 0

    def write(f: IO[bytes]) -> None:
        nonlocal written
        rec = Recorder(f, ns, view)
        for topic, log_time, data in recording.messages:
            rec.add(topic, data, log_time)
        rec.finish()
        written = rec.foxglove_count

    _write_whole(out, write)
    return written


def export(a: argparse.Namespace, face: FaceDrawer | None = None) -> int:
    path, out = Path(a.mcap), Path(a.out)
    if out.resolve() == path.resolve():
        print(f"{out}: the output would overwrite the recording; give another file name", file=sys.stderr)
        return 2
    problem = check_target(out)
    if problem is not None:
        print(f"export: {problem}", file=sys.stderr)
        return 2
    recording = _load_or_report(path)
    if recording is None:
        return 2
    if not a.foxglove:
        write_json(recording, out)
        return 0
    deploy = load_deploy(a.deploy, a.set)
    view = foxglove_view(deploy, face)
    if view is None:
        print(f"export --foxglove: {FOXGLOVE_HINT}", file=sys.stderr)
        return 2
    n = write_foxglove(recording, out, deploy.ns, view)
    print(f"wrote {len(recording.messages)} msgpack and {n} Foxglove messages to {out}", file=sys.stderr)
    return 0
