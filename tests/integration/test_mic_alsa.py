"""The `mic` driver through PortAudio without hardware: an ALSA `file` PCM device (defined in
a config file that `ALSA_CONFIG_PATH` points at) plays a real recording into the capture
side, bit-exact but not paced (then zeros once the file ends). The speech process hears it
as from a microphone; a device that is not there is a configuration error listing the
devices."""

from __future__ import annotations

import ctypes.util
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from placemate.drivers.speech.recognizer import RATE, read_wav
from placemate.runtime.messages import ROBOT_REF, Expression, Ref, Utterance
from tests.support.harness import System

pytest.importorskip("sounddevice", reason="needs the mic extra: pip install 'placemate[mic]'")
pytestmark = [
    pytest.mark.timeout(120),
    pytest.mark.skipif(ctypes.util.find_library("portaudio") is None,
                       reason="needs PortAudio: apt-get install -y libportaudio2"),
]

AUDIO = Path(__file__).resolve().parents[1] / "data" / "audio"
REPO = Path(__file__).resolve().parents[2]


def alsa_file_device(tmp: Path, clips: list[str], rate: int = RATE, times: int = 2) -> Path:
    """An ALSA config with one capture device, `placemate_test`, that reads `clips` (each
    followed by 1.5 s of a quiet room's noise), `times` over, from a raw file, at `rate`."""
    rng = np.random.default_rng(5)
    parts = []
    for clip in clips * times:
        parts += [read_wav(AUDIO / clip).astype(np.float64), rng.normal(0, 20, int(1.5 * RATE))]
    audio = np.concatenate(parts)
    if rate != RATE:
        from scipy.signal import resample_poly

        audio = resample_poly(audio, rate, RATE)
    raw = tmp / "capture.raw"
    raw.write_bytes(np.clip(audio, -32768, 32767).astype("<i2").tobytes())
    conf = tmp / "asound.conf"
    conf.write_text(
        "</usr/share/alsa/alsa.conf>\n"
        "pcm.placemate_test {\n"
        "    type file\n"
        "    slave.pcm { type null }\n"
        '    file "/dev/null"\n'
        f'    infile "{raw}"\n'
        '    format "raw"\n'
        '    hint { show on description "placemate test capture" }\n'
        "}\n"
    )
    return conf


@pytest.mark.parametrize("rate", [RATE, 48000])
def test_mic_driver_hears_a_capture_device(system: System, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch, rate: int) -> None:
    monkeypatch.setenv("ALSA_CONFIG_PATH", str(alsa_file_device(tmp_path, ["fc_right.wav",
                                                                           "tflm_no_1000ms.wav"], rate)))
    system.deploy["processes"]["speech"] = {"driver": "mic", "device": "placemate_test",
                                            "rate": rate}
    system.start("speech")
    system.open()
    expressions = system.inbox(Expression)
    utterances = system.inbox(Utterance)
    system.wait_alive("speech", timeout=60)
    assert expressions.get(lambda e: e.text == "right", timeout=40).refs == (Ref("right", ROBOT_REF),)
    assert expressions.get(lambda e: e.text == "no", timeout=20).affirm is False
    # the file holds the words twice: they come again, each with its own time span
    again = expressions.get(lambda e: e.text == "right", timeout=20, start=2)
    assert again.refs == (Ref("right", ROBOT_REF),)
    spans = [(u.start, u.end) for u in utterances.messages()]
    assert all(end >= start for start, end in spans) and spans == sorted(spans)
    assert f"at {rate} Hz" in system.log_tail("speech", 200)


def test_missing_device_is_a_config_error_listing_the_devices(system: System, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ALSA_CONFIG_PATH", str(alsa_file_device(tmp_path, ["tflm_yes_1000ms.wav"])))
    system.deploy["processes"]["speech"] = {"driver": "mic", "device": "no such microphone"}
    p = system.start("speech")
    assert p.wait(timeout=60) == 2
    log = system.log_tail("speech")
    assert "processes.speech.device" in log and "placemate_test" in log, log


def test_placemate_hear_mic_prints_what_it_hears(tmp_path: Path) -> None:
    """`placemate hear --mic DEVICE` at the device's own rate (44.1 kHz here), converted."""
    conf = alsa_file_device(tmp_path, ["tflm_yes_1000ms.wav"], rate=44100)
    env = {**os.environ, "ALSA_CONFIG_PATH": str(conf)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "placemate.app.cli", "hear", "--mic", "placemate_test", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=REPO, start_new_session=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # blocks until the first utterance (the test's timeout)
        assert json.loads(line) == {"text": "yes", "affirm": True, "refs": []}, line
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=20)
    assert proc.stderr is not None and "open at 44100 Hz" in proc.stderr.read().decode()
