"""Skeleton recordings on disk, read into `KinectFrame`s in the Kinect frame.

- `jsonl`: the project's JSON lines: one skeleton message per line as `placemate echo
  kinect/skeleton` prints them (`user`, `joints`, `confidence`, optionally `stamp`), or
  the lines of `placemate export` (`topic`, `log_time`, `message`; other topics skipped);
- `mcap`: a `placemate record` recording (its `kinect/skeleton` channel, msgpack);
- `csv`: Kinect v2 CSV as Microsoft's KinectReader writes it (a timestamp in 100 ns, then
  25 joints x (X, Y, Z, tracking state));
- `ntu`: NTU RGB+D `.skeleton` text files (30 fps, 25 joints of 12 values per body).

A corrupt line is skipped with a warning naming the file and line; a file that yields no
frame at all is an error.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterator
from pathlib import Path

from placemate.drivers.kinect import KINECT_V2_CAMERA, OPENNI_FRAME, KinectFrame, SensorFrame
from placemate.runtime.messages import MessageError, Skeleton

log = logging.getLogger("placemate.kinect.file")
FRAME_PERIOD = 1.0 / 30.0  # sources without their own clock run at the Kinect's 30 Hz
KINECT_V2_JOINTS = 25
# Kinect v2 joint index for each of openni_tracker's joints. openni's neck sits
# on the shoulder line, which is Kinect v2's SpineShoulder; its torso is SpineMid.
FROM_KINECT_V2 = {
    "head": 3,
    "neck": 20,
    "torso": 1,
    "left_shoulder": 4,
    "left_elbow": 5,
    "left_hand": 7,
    "right_shoulder": 8,
    "right_elbow": 9,
    "right_hand": 11,
    "left_hip": 12,
    "left_knee": 13,
    "left_foot": 15,
    "right_hip": 16,
    "right_knee": 17,
    "right_foot": 19,
}
TRACKING_CONFIDENCE = {0: 0.0, 1: 0.5, 2: 1.0}  # not tracked, inferred, tracked
EXTENSIONS = {".jsonl": "jsonl", ".json": "jsonl", ".csv": "csv", ".skeleton": "ntu", ".mcap": "mcap"}


class RecordingError(ValueError):
    """A recording that cannot be replayed at all (missing, unknown kind, no frames)."""


def detect_format(path: Path) -> str:
    fmt = EXTENSIONS.get(path.suffix.lower())
    if fmt is None:
        raise RecordingError(
            f"{path}: cannot tell the format from the extension {path.suffix!r}; "
            f"use one of {', '.join(EXTENSIONS)} or set format = jsonl|csv|ntu|mcap"
        )
    return fmt


def sensor_frame(fmt: str) -> SensorFrame:
    return KINECT_V2_CAMERA if fmt in ("csv", "ntu") else OPENNI_FRAME


def load(path: str | Path, fmt: str = "auto", body: int = 0) -> list[KinectFrame]:
    """Every valid frame of a recording, in time order, `t` from 0 at the first frame."""
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{p}: no such recording file")
    kind = detect_format(p) if fmt == "auto" else fmt
    if kind == "mcap":
        frames = list(_read_mcap(p))
    else:
        with p.open(encoding="utf-8", errors="replace") as f:
            lines = enumerate(f, start=1)
            if kind == "jsonl":
                frames = list(_read_jsonl(p, lines))
            elif kind == "csv":
                frames = list(_read_kinect_csv(p, lines))
            elif kind == "ntu":
                frames = list(_read_ntu(p, lines, body))
            else:
                raise RecordingError(f"{p}: unknown format {kind!r}")
    if not frames:
        raise RecordingError(f"{p}: no valid skeleton frame in this {kind} file")
    t0 = frames[0].t
    return [KinectFrame(f.t - t0, f.user, f.joints, f.confidence) for f in frames]


def _warn(path: Path, line: int, why: str) -> None:
    log.warning("%s:%d: skipped (%s)", path, line, why)


def _read_jsonl(path: Path, lines: Iterator[tuple[int, str]]) -> Iterator[KinectFrame]:
    last_t = -math.inf
    index = 0
    for n, text in lines:
        if not text.strip():
            continue
        try:
            m = json.loads(text)
            if not isinstance(m, dict):
                raise MessageError("<line>", "expected a JSON object")
            stamp = m.get("stamp")
            if "topic" in m:  # `placemate export`: {"topic", "log_time", "message"}
                if m["topic"] != Skeleton.KEY:
                    continue
                stamp = m.get("log_time")
                m = m.get("message")
                if not isinstance(m, dict):
                    raise MessageError("message", "expected the decoded skeleton message")
            sk = Skeleton.from_wire(m)
            t = float(stamp) if isinstance(stamp, int | float) else index * FRAME_PERIOD
        except (ValueError, MessageError) as e:
            _warn(path, n, str(e))
            continue
        if not t > last_t:
            _warn(path, n, f"stamp {t} does not follow the previous frame's {last_t}")
            continue
        last_t = t
        index += 1
        yield KinectFrame(t, sk.user, dict(sk.joints), dict(sk.confidence))


def _read_mcap(path: Path) -> Iterator[KinectFrame]:
    from mcap.reader import make_reader

    from placemate.runtime.messages import decode

    with path.open("rb") as f:
        reader = make_reader(f)
        messages = reader.iter_messages(topics=[Skeleton.KEY], log_time_order=True)
        for n, (_, _channel, message) in enumerate(messages, start=1):
            try:
                _, sk = decode(Skeleton, message.data)
            except MessageError as e:
                _warn(path, n, f"message {n}: {e}")
                continue
            yield KinectFrame(message.log_time / 1e9, sk.user, dict(sk.joints), dict(sk.confidence))


def _kinect_v2_joints(
    values: list[float], states: list[int], frame: SensorFrame
) -> tuple[dict[str, tuple[float, float, float]], dict[str, float]]:
    joints = {}
    conf = {}
    for name, i in FROM_KINECT_V2.items():
        joints[name] = frame.to_kinect((values[3 * i], values[3 * i + 1], values[3 * i + 2]))
        conf[name] = TRACKING_CONFIDENCE[states[i]]
    return joints, conf


def _read_kinect_csv(path: Path, lines: Iterator[tuple[int, str]]) -> Iterator[KinectFrame]:
    last_t = -math.inf
    for n, text in lines:
        cells = [c.strip() for c in text.strip().split(",")]
        if cells and cells[-1] == "":  # KinectReader ends every row with a comma
            cells.pop()
        if not cells or cells == [""]:
            continue
        if len(cells) != 1 + 4 * KINECT_V2_JOINTS:
            _warn(path, n, f"expected {1 + 4 * KINECT_V2_JOINTS} values, got {len(cells)}")
            continue
        try:
            t = int(cells[0]) / 1e7
            nums = [float(c) for c in cells[1:]]
        except ValueError as e:
            _warn(path, n, f"not a number: {e}")
            continue
        states = [int(nums[4 * j + 3]) for j in range(KINECT_V2_JOINTS)]
        if any(s not in TRACKING_CONFIDENCE for s in states):
            _warn(path, n, "a tracking state is not 0, 1 or 2")
            continue
        if not t > last_t:
            _warn(path, n, f"timestamp {cells[0]} does not follow the previous row's")
            continue
        last_t = t
        xyz = [v for j in range(KINECT_V2_JOINTS) for v in nums[4 * j : 4 * j + 3]]
        joints, conf = _kinect_v2_joints(xyz, states, KINECT_V2_CAMERA)
        yield KinectFrame(t, 1, joints, conf)


def _read_ntu(path: Path, lines: Iterator[tuple[int, str]], body: int) -> Iterator[KinectFrame]:
    n = 0

    def next_line() -> tuple[int, list[str]]:
        n, text = next(lines)
        return n, text.split()

    try:
        n, head = next_line()
        frame_count = int(head[0])
        for index in range(frame_count):
            n, head = next_line()
            bodies = int(head[0])
            picked: KinectFrame | None = None
            corrupt = ""
            for b in range(bodies):
                next_line()  # body info: id, clipped edges, hand states, lean, tracking state
                n, head = next_line()
                count = int(head[0])
                xyz: list[float] = []
                states: list[int] = []
                for _ in range(count):
                    n, vals = next_line()
                    if corrupt:
                        continue
                    try:
                        if len(vals) != 12:
                            raise ValueError(f"expected 12 values per joint, got {len(vals)}")
                        xyz += [float(v) for v in vals[:3]]
                        states.append(int(vals[11]))
                    except ValueError as e:
                        corrupt = f"line {n}: {e}"
                if b != body or corrupt:
                    continue
                if count != KINECT_V2_JOINTS or any(s not in TRACKING_CONFIDENCE for s in states):
                    corrupt = f"line {n}: expected {KINECT_V2_JOINTS} joints with states 0..2"
                    continue
                joints, conf = _kinect_v2_joints(xyz, states, KINECT_V2_CAMERA)
                picked = KinectFrame(index * FRAME_PERIOD, body + 1, joints, conf)
            if corrupt:
                _warn(path, n, f"frame {index}: {corrupt}")
            elif picked is not None:
                yield picked
    except StopIteration:
        _warn(path, n, "the file ends inside a frame")
    except (ValueError, IndexError) as e:
        _warn(path, n, f"a count line is corrupt ({e}); the rest of the file is unreadable")
