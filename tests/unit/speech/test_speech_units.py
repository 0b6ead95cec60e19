"""Pieces of the speech process without a bus: transcripts, the language model, the
listener's publishing rules (own voice, rejected speech) and the robot's voice."""

from __future__ import annotations

import math
import shutil
import time
import wave
from pathlib import Path
from typing import Any

import pytest

from placemate.drivers.speech import Heard, SimSpeechConfig, TextSpeechConfig
from placemate.drivers.speech.lm import arpa, training_sentences
from placemate.drivers.speech.text import read_transcript
from placemate.processes.speech.main import Listener, SpeechOptions
from placemate.runtime.messages import ROBOT_REF, Expression, Ref, Utterance

pytestmark = pytest.mark.timeout(30)


def test_transcript_lines(tmp_path: Path) -> None:
    f = tmp_path / "t.txt"
    f.write_text("# comment\n\n1.5 to the left of the bowl  # trailing note\n4 yes\n")
    assert read_transcript(f) == [(1.5, "to the left of the bowl"), (4.0, "yes")]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("yes\n", "t.txt:1: a line is `SECONDS TEXT`"),
        ("2.0 yes\n1.0 no\n", "t.txt:2: lines must be in time order"),
        ("-1 yes\n", "t.txt:1: the time must be"),
        ("nan yes\n", "t.txt:1: the time must be"),
        ("1.0\n", "t.txt:1: no text"),
        ("# nothing\n", "no timed lines"),
    ],
)
def test_transcript_errors_name_the_line(tmp_path: Path, text: str, message: str) -> None:
    f = tmp_path / "t.txt"
    f.write_text(text)
    with pytest.raises(ValueError, match=message):
        read_transcript(f)


def test_driver_and_option_configs_name_the_field() -> None:
    with pytest.raises(ValueError, match="^path: "):
        TextSpeechConfig()
    with pytest.raises(ValueError, match="^speed: "):
        TextSpeechConfig(path="t.txt", speed=0)
    with pytest.raises(ValueError, match="^delay: "):
        SimSpeechConfig(delay=-1)
    with pytest.raises(ValueError, match="^voice: must be one of device, files, off"):
        SpeechOptions(voice="loud")


def test_language_model_is_a_proper_distribution() -> None:
    sents = [["yes"], ["no"], ["to", "the", "left"], ["to", "the", "right"], ["yes"]]
    text = arpa(sents, {"yes", "no", "to", "the", "left", "right", "spoon"})
    unigrams = {}
    section = ""
    for line in text.splitlines():
        if line.startswith("\\"):
            section = line
            continue
        if section == "\\1-grams:" and line.strip():
            parts = line.split()
            unigrams[parts[1]] = float(parts[0])
    assert "spoon" in unigrams  # in the vocabulary though in no sentence
    total = sum(10**p for w, p in unigrams.items() if w != "<s>")
    assert math.isclose(total, 1.0, rel_tol=1e-4)
    assert "ngram 3=" in text


def test_training_sentences_use_synonyms_and_contractions() -> None:
    sents = training_sentences(["cup", "spoon"], {"mug": "cup"}, n=2000, seed=1)
    words = {w for s in sents for w in s}
    assert {"mug", "cup", "spoon", "that's"} <= words


class FakeNode:
    """Collects what the listener publishes (pure logic under test, no bus)."""

    def __init__(self) -> None:
        self.published: list[Any] = []

    def publish(self, msg: Any) -> None:
        self.published.append(msg)


class FakeVoice:
    spoken = 0

    def speaking(self, start: float, end: float) -> bool:
        return start < 100.0


def heard(text: str, start: float = 1000.0, rejected: str = "") -> Heard:
    return Heard(text, 0.5, start, start + 1.0, time.monotonic(), rejected)


def test_listener_publishes_parses_rejects_and_ignores_its_own_voice() -> None:
    node = FakeNode()
    listener = Listener(node, ("cup", "spoon"), "box", {"mug": "cup"}, FakeVoice())  # type: ignore[arg-type]
    listener.on_heard(heard("left of the mug"))
    listener.on_heard(heard("feels like forever", rejected="out of vocabulary"))
    listener.on_heard(heard("should i put the box here", start=10.0))  # while the robot spoke
    listener.on_heard(heard("behind the box"))
    kinds = [type(m).__name__ for m in node.published]
    assert kinds == ["Utterance", "Expression", "Utterance", "Utterance", "Expression"]
    assert node.published[1] == Expression("left of the mug", None, (Ref("left", "cup"),))
    assert isinstance(node.published[2], Utterance) and node.published[2].text == "feels like forever"
    assert node.published[4].refs == (Ref("behind", ROBOT_REF),)  # the held object
    stats = listener.stats()
    assert (stats["utterances"], stats["expressions"], stats["rejected"], stats["own_voice"]) == (3, 2, 1, 1)
    listener.set_scene(("plate",), "box")
    listener.on_heard(heard("near the plate"))
    assert node.published[-1].refs == (Ref("near", "plate"),)


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="needs espeak-ng")
def test_voice_writes_one_wav_per_question_and_knows_when_it_spoke(tmp_path: Path) -> None:
    from placemate.drivers.speech.voice import Voice

    voice = Voice("files", tmp_path)
    before = time.time()
    voice.say("Should I put the box here?", "trial1-step0")
    voice.close()  # waits for the queue to drain
    with wave.open(str(tmp_path / "trial1-step0.wav")) as w:
        seconds = w.getnframes() / w.getframerate()
    assert 0.8 < seconds < 5.0
    assert voice.spoken == 1
    off = Voice("off", tmp_path)
    off.say("Here?", "x")
    assert off.spoken == 0 and not (tmp_path / "x.wav").exists()
    # files mode plays nothing, so nothing it heard can be its own voice
    assert not voice.speaking(before, time.time())
