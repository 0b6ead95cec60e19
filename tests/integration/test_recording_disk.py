"""`placemate record` against real traffic (the tracking process replaying a skeleton file
fast): a disk that fills, a read-only folder, and a recorder killed with SIGKILL, each read
back by `export` and `replay`."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from placemate.runtime.messages import Skeleton
from placemate.runtime.recording import load
from tests.support.harness import REPO, System

pytestmark = pytest.mark.timeout(120)

GES05 = REPO / "tests" / "data" / "skeleton" / "ms_laban_Ges05_demopoint.csv"
CLI = [sys.executable, "-m", "placemate.app.cli"]


def _traffic(system: System) -> None:
    system.deploy["processes"]["tracking"] = {"driver": "file", "path": str(GES05), "speed": 4.0, "loop": True}
    system.start("tracking")
    system.open()
    skeletons = system.inbox(Skeleton)
    system.wait_alive("tracking")
    skeletons.get(timeout=20)


def _cli(system: System, *args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args, "--deploy", str(system.path)], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


@contextlib.contextmanager
def _tmpfs(where: Path, options: str) -> Iterator[Path]:
    where.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, f"placemate-{uuid.uuid4().hex[:6]}", str(where)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip()}); the unit tests check a read-only folder")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def test_a_full_disk_stops_the_recording_cleanly_and_it_reads_back(system: System, tmp_path: Path) -> None:
    _traffic(system)
    with _tmpfs(tmp_path / "small", "size=1536k") as small:
        out = small / "run.mcap"
        done = _cli(system, "record", str(out))  # no duration: until the disk is full
        assert done.returncode == 1, done.stderr
        assert "the disk is full" in done.stderr and "Traceback" not in done.stderr
        recording = load(out)
        assert not recording.complete and len(recording.messages) > 100
        assert {topic for topic, _, _ in recording.messages} >= {"kinect/skeleton"}
        exported = subprocess.run([*CLI, "export", str(out), str(tmp_path / "run.jsonl")], cwd=REPO,
                                  capture_output=True, text=True, timeout=60)
        assert exported.returncode == 0, exported.stderr
        assert f"{len(recording.messages)} messages recovered" in exported.stderr
        again = _cli(system, "record", str(small / "again.mcap"), "--duration", "1")
        assert again.returncode == 2 and "KiB free" in again.stderr  # checked before it starts
        assert not (small / "again.mcap").exists()


def test_a_read_only_folder_is_refused_before_recording(system: System, tmp_path: Path) -> None:
    system.write()
    with _tmpfs(tmp_path / "ro", "size=1m,ro") as ro:
        done = _cli(system, "record", str(ro / "run.mcap"), "--duration", "1")
        assert done.returncode == 2 and "not writable" in done.stderr and "Traceback" not in done.stderr


def test_a_recording_killed_with_sigkill_is_recovered_by_export_and_replay(system: System, tmp_path: Path) -> None:
    _traffic(system)
    out = tmp_path / "killed.mcap"
    recorder = subprocess.Popen([*CLI, "record", str(out), "--deploy", str(system.path)], cwd=REPO,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert recorder.stderr is not None
        for line in recorder.stderr:  # the progress line, once a second
            if line.strip().endswith("keys") and int(line.split()[0]) >= 600:
                break
        os.killpg(recorder.pid, signal.SIGKILL)
        recorder.wait(timeout=10)
    finally:
        if recorder.poll() is None:
            os.killpg(recorder.pid, signal.SIGKILL)
    recording = load(out)
    assert not recording.complete and len(recording.messages) >= 300
    foxglove = tmp_path / "killed-foxglove.mcap"
    exported = subprocess.run([*CLI, "export", str(out), str(foxglove), "--foxglove"], cwd=REPO,
                              capture_output=True, text=True, timeout=60)
    assert exported.returncode == 0, exported.stderr
    assert f"{len(recording.messages)} messages recovered" in exported.stderr
    assert load(foxglove).complete and len(load(foxglove).messages) == len(recording.messages)
    replayed = _cli(system, "replay", str(out), "--speed", "50", "--only", "kinect/skeleton")
    assert replayed.returncode == 0, replayed.stderr
    assert f"{len(recording.messages)} messages recovered" in replayed.stderr
    assert f"replayed {sum(t == 'kinect/skeleton' for t, _, _ in recording.messages)} messages" in replayed.stderr
