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
from tests.support.pulse import PulseDaemon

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


class Pulse(PulseDaemon):
    """A PulseAudio daemon of this test only with a pipe source, and the writer feeding it."""

    def __init__(self, folder: Path) -> None:
        self.fifo = folder / "capture.fifo"
        super().__init__(folder, f"load-module module-pipe-source source_name=placemate_pipe "
                                 f"file={self.fifo} rate=16000 channels=1 format=s16le\n"
                                 "set-default-source placemate_pipe\n")
        self.writer: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        self.fifo.unlink(missing_ok=True)  # the module makes its own fifo
        super().start()
        self.writer = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(self.fifo), str(AUDIO / "tflm_yes_1000ms.wav")],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        )

    def stop(self) -> None:
        if self.writer is not None and self.writer.poll() is None:
            os.killpg(self.writer.pid, signal.SIGKILL)
            self.writer.wait(timeout=10)
        super().stop()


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
