"""The robot's own voice through a live sound device: a PulseAudio daemon started by the
test (its own socket, in its own process group) with a null sink, whose monitor is the `mic`
driver's capture device. The speech process speaks a planner question into that sink (sox's
`play`, the `device` voice); the microphone hears it, and the own-voice guard drops it (no
`language/expression`, counted as `own_voice`). A person's real "yes" played into the same
sink after the robot spoke is heard."""

from __future__ import annotations

import ctypes.util
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from placemate.runtime.messages import Action, Expression, Utterance
from tests.support.harness import System
from tests.support.pulse import PulseDaemon

pytest.importorskip("sounddevice", reason="needs the mic extra: pip install 'placemate[mic]'")
pytestmark = [
    pytest.mark.timeout(180),
    pytest.mark.skipif(ctypes.util.find_library("portaudio") is None
                       or not all(shutil.which(t) for t in ("pulseaudio", "paplay", "sox", "play", "espeak-ng"))
                       or not Path("/usr/share/alsa/alsa.conf.d/pulse.conf").exists(),
                       reason="needs PortAudio, PulseAudio with its ALSA plugin and tools, sox and "
                              "espeak-ng: apt-get install -y libportaudio2 pulseaudio pulseaudio-utils "
                              "libasound2-plugins sox espeak-ng"),
]

AUDIO = Path(__file__).resolve().parents[1] / "data" / "audio"
SINK = "placemate_room"  # the room: what the speakers play and the microphone hears


class Room(PulseDaemon):
    """A PulseAudio daemon of this test only, with one null sink that is the default output
    (the robot's voice, the person) and whose monitor is the default input (the mic)."""

    def __init__(self, folder: Path) -> None:
        super().__init__(folder, f"load-module module-null-sink sink_name={SINK} rate=16000 channels=1\n"
                                 f"set-default-sink {SINK}\n"
                                 f"set-default-source {SINK}.monitor\n")
        self.start()

    def say(self, clip: Path, after: float) -> None:
        """A person speaking `after` s from now: the clip played into the room, in real time."""
        padded = self.folder / f"said-{clip.name}"
        subprocess.run(["sox", str(clip), str(padded), "pad", str(after), "0"], check=True, timeout=30)
        subprocess.run(["paplay", f"--device={SINK}", str(padded)], env=self.env, check=True,
                       timeout=30, start_new_session=True)


@pytest.fixture
def room(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Room]:
    r = Room(tmp_path / "pa")
    monkeypatch.setenv("PULSE_SERVER", f"unix:{r.socket}")  # the speech process's sound server
    try:
        yield r
    finally:
        r.stop()


def test_robot_voice_heard_by_the_mic_is_dropped_and_the_person_after_it_is_heard(
        room: Room, system: System) -> None:  # the room outlives the process
    system.deploy["processes"]["speech"] = {"driver": "mic", "device": "pulse", "rate": 16000,
                                            "voice": "device", "planner_sources": ["planner", "test"]}
    system.start("speech")
    system.open()
    utterances = system.inbox(Utterance)
    expressions = system.inbox(Expression)
    system.wait_alive("speech", timeout=60)
    system.publish(Action(trial=1, step=0, kind="hover", cell=(4, 7), xy=(0.1, 0.2),
                          question="Should I put the box here, to the left of the cup?"))
    # The robot spoke through the device and the microphone heard it.
    deadline = time.monotonic() + 60
    stats = system.stats("speech")
    while not (stats.get("own_voice", 0) >= 1 and stats["voice_spoken"] >= 1) and time.monotonic() < deadline:
        stats = system.stats("speech")  # each query is a round trip to the process
    assert stats.get("own_voice", 0) >= 1 and stats["voice_spoken"] >= 1, (stats, system.log_tail("speech"))
    assert "playing failed" not in system.log_tail("speech", 200)
    # Its own voice gave nothing: no utterance, no expression.
    assert len(utterances) == 0 and len(expressions) == 0, (utterances.messages(), expressions.messages())
    # Then the person answers, into the same room, half a second after the robot finished
    # (the room's echo is over 0.3 s after it, `ECHO_MARGIN`).
    room.say(AUDIO / "tflm_yes_1000ms.wav", after=0.5)
    yes = expressions.get(lambda e: True, timeout=60)
    assert yes.affirm is True and yes.text.strip(" .!").lower() == "yes", yes
    assert system.stats("speech")["expressions"] == 1
