"""The `mic` driver in real time: a PulseAudio daemon started by the test, with a
`module-pipe-source` at 16 kHz fed by a writer that keeps writing (a real "yes" every few
seconds, silence between; a pipe source without data can hang the stream's close). The
speech process captures it through PortAudio's ALSA `pulse` device, and gets it back when
the daemon dies and comes back."""

from __future__ import annotations

import ctypes.util
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from placemate.runtime.messages import Expression
from tests.support.harness import System

pytest.importorskip("sounddevice", reason="needs the mic extra: pip install 'placemate[mic]'")
pytestmark = [
    pytest.mark.timeout(150),
    pytest.mark.skipif(ctypes.util.find_library("portaudio") is None or shutil.which("pulseaudio") is None
                       or not Path("/usr/share/alsa/alsa.conf.d/pulse.conf").exists(),
                       reason="needs PortAudio, PulseAudio and its ALSA plugin: "
                              "apt-get install -y libportaudio2 pulseaudio libasound2-plugins"),
]

AUDIO = Path(__file__).resolve().parents[1] / "data" / "audio"
# Writes 16 kHz mono s16le to the fifo at the pace of real time: 0.5 s silence, the clip,
# 2.5 s silence, over and over, until it is stopped.
WRITER = """
import sys, time, wave
with wave.open(sys.argv[2]) as w:
    clip = w.readframes(w.getnframes())
cycle = bytes(16000) + clip + bytes(80000)
block = 640
with open(sys.argv[1], "wb", buffering=0) as f:
    t0, sent = time.monotonic(), 0
    while True:
        f.write((cycle * 2)[sent % len(cycle):][:block])
        sent += block
        time.sleep(max(0.0, t0 + sent / 32000 - time.monotonic()))
"""


class Pulse:
    """A PulseAudio daemon of this test only (its own socket, fifo and process group) and
    the writer feeding its pipe source."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        folder.mkdir(exist_ok=True)
        self.socket = folder / "native"
        self.fifo = folder / "capture.fifo"
        self.config = folder / "default.pa"
        self.config.write_text(
            f"load-module module-native-protocol-unix socket={self.socket} auth-anonymous=1\n"
            f"load-module module-pipe-source source_name=placemate_pipe file={self.fifo} "
            "rate=16000 channels=1 format=s16le\n"
            "set-default-source placemate_pipe\n"
        )
        self.daemon: subprocess.Popen[bytes] | None = None
        self.writer: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        self.fifo.unlink(missing_ok=True)  # the module makes its own fifo
        env = {**os.environ, "HOME": str(self.folder), "XDG_RUNTIME_DIR": str(self.folder)}
        self.daemon = subprocess.Popen(
            ["pulseaudio", "-n", "-F", str(self.config), "--daemonize=no", "--exit-idle-time=-1",
             "--use-pid-file=no", "--disable-shm=yes", "--log-target=stderr", "-v"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
        )
        assert self.daemon.stderr is not None
        for line in self.daemon.stderr:  # wait for the daemon to say it is ready
            if b"Daemon startup complete" in line:
                break
        else:
            raise RuntimeError("pulseaudio exited before it was ready")
        self.writer = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(self.fifo), str(AUDIO / "tflm_yes_1000ms.wav")],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        )

    def stop(self) -> None:
        for p in (self.writer, self.daemon):
            if p is not None and p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)
        if self.daemon is not None and self.daemon.stderr is not None:
            self.daemon.stderr.close()


@pytest.fixture
def pulse(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Pulse]:
    p = Pulse(tmp_path / "pa")
    p.start()
    monkeypatch.setenv("PULSE_SERVER", f"unix:{p.socket}")
    try:
        yield p
    finally:
        p.stop()


def test_mic_driver_hears_a_live_source_and_recovers_when_it_comes_back(
        system: System, pulse: Pulse) -> None:
    system.deploy["processes"]["speech"] = {"driver": "mic", "device": "pulse", "rate": 16000,
                                            "retry": 0.5}
    system.start("speech")
    system.open()
    expressions = system.inbox(Expression)
    system.wait_alive("speech", timeout=60)
    first = expressions.get(lambda e: e.affirm is True, timeout=40)
    assert first.text == "yes"
    # the sound server dies (the device is gone) and comes back
    pulse.stop()
    pulse.start()
    seen = len(expressions)
    assert expressions.get(lambda e: e.affirm is True, timeout=60, start=seen).text == "yes"
    log = system.log_tail("speech", 200)
    assert "microphone lost" in log and log.count("microphone 'pulse' open") >= 2, log
    assert system.alive("speech")
