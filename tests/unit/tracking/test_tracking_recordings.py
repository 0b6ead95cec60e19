"""Skeleton recordings: the file formats, the file driver's replay, and the real Kinect v2
recordings in tests/data/skeleton through the tracker."""

from __future__ import annotations

import json
import logging
import math
import threading
from pathlib import Path

import pytest

from placemate.drivers.kinect import FileKinectConfig, KinectFrame, make_kinect
from placemate.drivers.kinect.formats import FROM_KINECT_V2, RecordingError, load
from placemate.processes.tracking.cli import cli, gestures
from placemate.processes.tracking.pointing import PointingTracker, TrackingOptions
from placemate.runtime.config import ConfigError
from placemate.runtime.geometry import sub
from placemate.runtime.messages import Skeleton

pytestmark = pytest.mark.timeout(30)

DATA = Path(__file__).resolve().parents[2] / "data" / "skeleton"
GES05 = DATA / "ms_laban_Ges05_demopoint.csv"
GES04 = DATA / "ms_laban_Ges04_comehere.csv"
TABLE = (1.135, 1.88)


def replay(path: Path, **config: object) -> list[KinectFrame]:
    """Every frame the file driver delivers, replayed with its own timing (sped up)."""
    driver = make_kinect(FileKinectConfig(path=str(path), **config))  # type: ignore[arg-type]
    frames: list[KinectFrame] = []
    done = threading.Event()
    total = len(load(path))

    def on_frame(f: KinectFrame) -> None:
        frames.append(f)
        if len(frames) == total:
            done.set()

    driver.start(on_frame)
    try:
        assert done.wait(10.0), f"only {len(frames)} of {total} frames replayed"
    finally:
        driver.close()
    return frames


def track(frames: list[KinectFrame]) -> list:
    tr = PointingTracker(TrackingOptions(), TABLE)
    return [tr.update(f.t, f.joints, f.confidence) for f in frames]


def test_kinect_v2_csv_maps_joints_and_axes() -> None:
    frames = load(GES05)
    assert len(frames) == 190
    assert frames[0].t == 0.0 and 6.3 < frames[-1].t < 6.4
    f = frames[0]
    assert set(f.joints) == set(FROM_KINECT_V2)
    # Kinect frame: x = depth (the person stands ~2.7 m away), z = up (head above feet),
    # y = the sensor's left; the person faces the sensor, so their right is on its left.
    assert 2.5 < f.joints["torso"][0] < 2.9
    assert f.joints["head"][2] > f.joints["torso"][2] > f.joints["left_foot"][2]
    assert f.joints["right_shoulder"][1] > f.joints["left_shoulder"][1]
    assert all(c in (0.0, 0.5, 1.0) for c in f.confidence.values())


def test_ges05_right_arm_raised_only_during_the_gesture_and_above_the_horizontal() -> None:
    results = track(replay(GES05, speed=20.0))
    spans = gestures(results)
    assert [g.arm for g in spans] == ["right"]
    g = spans[0]
    # The recording's gesture: about 3.3 s to 4.7 s.
    assert 3.3 <= g.start <= 3.6 and 4.4 <= g.end <= 4.7, (g.start, g.end)
    assert g.elevation[0] > 25.0  # the ray rises well above the horizontal ...
    assert not g.targets  # ... so it never meets the table
    assert all(r.pointing is None for r in results)
    rest = [r for r in results if r.t < 3.3 or r.t > 4.75]
    assert rest and all(a.state != "raised" for r in rest for a in r.arms)


def test_ges04_comehere_is_a_held_arm_whose_ray_lands_behind_the_person() -> None:
    """Measured: in "come here" the right arm is held straight, 28-40 degrees below the
    horizontal and out to the person's right, from about 1.2 s to 4.6 s, while the left
    hand beckons with a bent elbow. The tracker takes the held right arm for a raised,
    pointing arm; its ray meets the table plane about 2.7 m from the sensor, behind the
    person (with the default extrinsic the table ends at x = 1.135 m), so there is no
    table target. The beckoning left arm is never taken for a gesture."""
    results = track(load(GES04))
    spans = gestures(results)
    assert [g.arm for g in spans] == ["right"]
    g = spans[0]
    assert 1.1 <= g.start <= 1.3 and 4.5 <= g.end <= 4.7, (g.start, g.end)
    assert g.elevation[0] > -42.0 and g.elevation[1] < -26.0
    assert not g.targets and all(r.pointing is None for r in results)
    tr = PointingTracker(TrackingOptions(), TABLE)
    f = load(GES04)[80]  # t = 2.7 s
    origin = tr.extrinsic.to_table(f.joints["right_shoulder"])
    d = sub(tr.extrinsic.to_table(f.joints["right_hand"]), origin)
    plane_x = origin[0] - origin[2] / d[2] * d[0]
    assert plane_x > origin[0] > TABLE[0] + 1.0


def test_real_held_arms_are_steady_and_real_raises_are_not() -> None:
    """Measured on the recordings (the ray's angular speed over steady_window): held arms
    turn their ray at <= 11 deg/s (Ges04, 1.5-4.4 s) and <= 38 deg/s (Ges05 while raised);
    raising and lowering arms at 60-280 deg/s (past their first frames), above the default
    steady_speed of 40."""
    o = TrackingOptions()

    def speeds(path: Path, lo: float, hi: float) -> list[float]:
        results = track(load(path))
        return [s for r in results if lo <= r.t < hi and (s := r.arms[1].speed) is not None]

    held04 = speeds(GES04, 1.5, 4.4)
    assert len(held04) > 80 and max(held04) < 12.0
    raised05 = [a.speed for r in track(load(GES05)) if (a := r.arms[1]).state == "raised" and a.pose != "out"]
    assert raised05 and all(s is not None and s < o.steady_speed for s in raised05)
    rise04, lower04 = speeds(GES04, 1.0, 1.2), speeds(GES04, 4.6, 4.95)
    rise05, lower05 = speeds(GES05, 3.1, 3.45), speeds(GES05, 4.6, 4.9)
    for moving in (rise04, lower04, rise05, lower05):
        assert moving and min(moving) > 1.5 * o.steady_speed, moving


def test_corrupt_csv_rows_are_skipped_with_the_line_named(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    rows = GES05.read_text().splitlines()
    bad = tmp_path / "bad.csv"
    fields = rows[5].split(",")
    fields[7] = "x"
    bad.write_text("\n".join([*rows[:3], "1,2,3", ",".join(fields), rows[1], *rows[10:20]]) + "\n")
    with caplog.at_level(logging.WARNING):
        frames = load(bad)
    assert len(frames) == 3 + 10
    text = caplog.text
    # too few values, not a number, a timestamp going back
    assert "bad.csv:4" in text and "bad.csv:5" in text and "bad.csv:6" in text


def test_missing_or_empty_recordings_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="no such recording"):
        load(tmp_path / "none.csv")
    empty = tmp_path / "empty.jsonl"
    empty.write_text("not json\n")
    with pytest.raises(RecordingError, match="no valid skeleton frame"):
        load(empty)
    with pytest.raises(RecordingError, match="extension"):
        load(Path(__file__))  # a .py file is no recording
    with pytest.raises(ConfigError, match="path.*no such recording"):
        make_kinect(FileKinectConfig(path=str(tmp_path / "none.csv")))
    with pytest.raises(ValueError, match="path"):
        FileKinectConfig()


def test_jsonl_dump_of_skeleton_messages(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    frames = load(GES05)[:20]
    lines = []
    for i, f in enumerate(frames):
        sk = Skeleton(f.user, f.joints, f.confidence)
        lines.append(json.dumps({**sk.to_wire(), "v": 1, "stamp": 1000.0 + f.t, "src": "tracking", "seq": i}))
    lines.insert(3, '{"user": 1, "joints": {"elbow": [0, 0, 0]}, "confidence": {}}')  # unknown joint
    lines.insert(6, "{truncated")
    path = tmp_path / "dump.jsonl"
    path.write_text("\n".join(lines) + "\n")
    with caplog.at_level(logging.WARNING):
        back = load(path)
    assert len(back) == 20 and "dump.jsonl:4" in caplog.text and "dump.jsonl:7" in caplog.text
    assert back[5].t == pytest.approx(frames[5].t)
    assert back[5].joints["right_hand"] == pytest.approx(frames[5].joints["right_hand"])


def test_ntu_skeleton_file(tmp_path: Path) -> None:
    """NTU RGB+D text: the same Kinect v2 camera space and joint order as the CSV."""
    rows = [r.rstrip(",").split(",") for r in GES05.read_text().splitlines()[100:104]]
    out = [str(len(rows))]
    for r in rows:
        out += ["2"]  # two bodies: the second one is the recorded person
        for body in range(2):
            out += ["72057594037931101 0 1 1 1 1 0 0.1 0.2 2", "25"]
            for j in range(25):
                x, y, z, state = r[1 + 4 * j: 5 + 4 * j]
                if body == 0:
                    x, y, z = "0.0", "0.0", "1.0"
                out.append(f"{x} {y} {z} 250.1 200.2 1000.3 500.4 0.1 0.2 0.3 0.9 {state}")
    path = tmp_path / "S001C001P001R001A001.skeleton"
    path.write_text("\n".join(out) + "\n")
    frames = load(path, body=1)
    csv = load(GES05)[100:104]
    assert len(frames) == 4
    assert frames[1].t == pytest.approx(1 / 30)
    for a, b in zip(frames, csv, strict=True):
        for name in a.joints:
            assert math.dist(a.joints[name], b.joints[name]) < 1e-9
    assert load(path, body=0)[0].joints["torso"] == pytest.approx((1.0, 0.0, 0.0))


def test_replay_speed_and_loop_keep_source_time_monotonic() -> None:
    config = FileKinectConfig(path=str(GES05), speed=50.0, loop=True)
    driver = make_kinect(config)
    frames: list[KinectFrame] = []
    done = threading.Event()

    def on_frame(f: KinectFrame) -> None:
        frames.append(f)
        if len(frames) == 400:
            done.set()

    driver.start(on_frame)
    try:
        assert done.wait(10.0)
    finally:
        driver.close()
    ts = [f.t for f in frames[:400]]
    assert all(b > a for a, b in zip(ts, ts[1:], strict=False))
    assert ts[190] > ts[189] and ts[190] - ts[189] < 0.05  # the second pass follows on


def test_track_cli_prints_the_span_and_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli([str(GES05)]) == 0
    text = capsys.readouterr().out
    assert "right arm raised 3." in text and "above the horizontal" in text and "no table target" in text
    assert cli([str(GES05), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == 190 and out["format"] == "csv" and out["sensor_frame"] == "kinect_v2_camera"
    assert out["pointing"] == [] and [g["arm"] for g in out["gestures"]] == ["right"]
    assert set(out["gestures"][0]) == {"arm", "start", "end", "frames", "elevation", "steady", "targets",
                                       "target_elevation", "mean_target"}
    assert cli(["/no/such/file.csv"]) == 2
    assert "no such recording" in capsys.readouterr().err


def _record_mcap(path: Path, frames: list[KinectFrame]) -> None:
    """A recording as `placemate record` writes it, skeletons among other traffic."""
    from placemate.runtime.messages import Header, Utterance, encode
    from placemate.runtime.recording import Recorder

    ns = "placemate/baxter"
    with path.open("wb") as out:
        rec = Recorder(out, ns)
        for i, f in enumerate(frames):
            header = Header(stamp=1000.0 + f.t, src="tracking", seq=i)
            rec.add(f"{ns}/kinect/skeleton", encode(Skeleton(f.user, f.joints, f.confidence), header))
            if i == 2:
                rec.add(f"{ns}/speech/utterance", encode(Utterance("yes", 0.9, 1.0, 1.5), header))
                rec.add(f"{ns}/kinect/skeleton", b"\x93not a map")
        rec.finish()


def test_mcap_recording_from_placemate_record(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    frames = load(GES05)[:30]
    path = tmp_path / "session.mcap"
    _record_mcap(path, frames)
    with caplog.at_level(logging.WARNING):
        back = load(path)
    assert len(back) == 30 and "session.mcap" in caplog.text  # the corrupt message, named
    assert back[0].t == 0.0 and back[-1].t > 0
    assert back[7].joints["left_elbow"] == pytest.approx(frames[7].joints["left_elbow"])


def test_export_json_lines_of_a_recording(tmp_path: Path) -> None:
    from placemate.runtime.recording import write_json

    frames = load(GES05)[:30]
    mcap = tmp_path / "session.mcap"
    _record_mcap(mcap, frames)
    lines = tmp_path / "session.jsonl"
    write_json(mcap, lines)
    assert '"topic": "speech/utterance"' in lines.read_text()
    back = load(lines)  # the utterance line is skipped quietly, the rejected one with a warning
    assert len(back) == 30
    assert back[12].joints["right_hand"] == pytest.approx(frames[12].joints["right_hand"])
