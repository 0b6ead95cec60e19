"""The Whisper recogniser (the `wav` driver's default) on real recordings and on the worst
cases for a false yes; the speech process dropping an answer the recogniser is unsure of;
the real clips' tuning/reporting manifest."""

from __future__ import annotations

import shutil
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from placemate.drivers.speech import Heard, SceneInfo, WavSpeechConfig, make_speech
from placemate.drivers.speech.recognizer import RATE, read_wav
from placemate.processes.speech.main import Listener
from placemate.processes.speech.parser import parse
from placemate.runtime.config import TableConfig
from placemate.runtime.messages import ROBOT_REF, Expression, Ref
from tests.support.speech import AUDIO, OBJECTS, SYNONYMS, understood

pytest.importorskip("faster_whisper", reason="needs the whisper extra: pip install 'placemate[whisper]'")
from placemate.drivers.speech.grammar import written  # noqa: E402
from placemate.drivers.speech.transcriber import plain  # noqa: E402
from placemate.drivers.speech.whisper import (  # noqa: E402
    Decoded,
    WhisperConfig,
    WhisperRecognizer,
    _unrepeated,
)

HAS_TTS = shutil.which("espeak-ng") is not None and shutil.which("sox") is not None

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def whisper() -> WhisperRecognizer:
    return WhisperRecognizer(OBJECTS, SYNONYMS, WhisperConfig())


@pytest.mark.parametrize(
    ("clip", "affirm", "refs"),
    [
        ("tflm_yes_1000ms.wav", True, set()),
        ("tflm_no_1000ms.wav", False, set()),
        ("fc_right.wav", None, {Ref("right", ROBOT_REF)}),
        ("fc_back_0.wav", None, {Ref("behind", ROBOT_REF)}),
        ("fc_front_2.wav", None, {Ref("front", ROBOT_REF)}),
        ("ps_forever_input_2_16k.wav", None, set()),
        ("fc_stop_0.wav", None, set()),
        ("ps_numbers.wav", None, set()),
        ("fc_none_0.wav", None, set()),
    ],
)
def test_real_recordings(whisper: WhisperRecognizer, clip: str, affirm: bool | None,
                         refs: set[Ref]) -> None:
    assert understood(whisper, read_wav(AUDIO / clip)) == (affirm, refs)


@pytest.mark.skipif(not HAS_TTS, reason="needs espeak-ng and sox (apt-get install -y espeak-ng sox)")
@pytest.mark.parametrize(
    ("said", "affirm"),
    [("right", None), ("left", None), ("not quite", False), ("no, right of the cup", False),
     ("three four six", None), ("stop", None), ("yes", True)],
)
@pytest.mark.parametrize("voice", ["en-us", "en-us+f2", "en-gb"])
def test_never_a_false_yes(whisper: WhisperRecognizer, said: str, affirm: bool | None,
                           voice: str) -> None:
    """The worst cases: an answer is either heard right or dropped, never turned round or
    made up (espeak's "not quite" is "that's right" to Whisper: the check drops it)."""
    from placemate.drivers.speech.synth import speak, with_noise

    heard, refs = understood(whisper, with_noise(speak(said, voice), 25.0, seed=3))
    assert heard in (affirm, None), (heard, refs)
    if said in ("right", "left"):  # a bare direction word is a direction, never a "yes"
        assert refs == {Ref(said, ROBOT_REF)}


def test_whispers_text_becomes_the_parsers_words() -> None:
    assert plain(" Yes. Yes.") == "yes, yes"
    assert plain("No, that's it!") == "no, that's it"
    assert _unrepeated("left, left, left", cut=False) == "left"
    # at the length limit the last clause is unfinished: "right on the" without its object
    assert _unrepeated("right on the spoon, right on the spoon, right on the", cut=True) == \
        "right on the spoon"


def test_a_sentence_is_put_to_whisper_as_it_writes_one() -> None:
    assert written("no close to there") == " No, close to there."
    assert written("that's it to the right of the fork") == " That's it, to the right of the fork."
    assert written("no not there") == " No, not there."
    assert written("yes") == " Yes."


def test_only_text_with_words_the_parser_does_not_know_is_rescored(whisper: WhisperRecognizer) -> None:
    assert whisper.rescorer.whole("no, a bit more to the left of the cup and also toward you")
    assert not whisper.rescorer.whole("connect")
    assert not whisper.rescorer.whole("i'm there")


def test_whisper_scores_what_was_said_above_what_was_not(whisper: WhisperRecognizer) -> None:
    for clip, said, other in (("tflm_yes_1000ms.wav", "yes", "no"), ("tflm_no_1000ms.wav", "no", "yes"),
                              ("fc_back_0.wav", "back", "that's it")):
        x = read_wav(AUDIO / clip).astype(np.float32) / 32768.0
        right, wrong = whisper.rescorer.scores(whisper.encode(x), [said, other])
        assert right > wrong + 1.0, (clip, right, wrong)


def test_pocketsphinx_sentence_is_taken_only_when_whisper_finds_it_about_as_likely(
        whisper: WhisperRecognizer) -> None:
    rescorer = whisper.rescorer
    # unrelated speech that pocketsphinx forced into the vocabulary: far below Whisper's text
    x = read_wav(AUDIO / "ps_002.wav").astype(np.float32) / 32768.0
    assert rescorer.choose(whisper.encode(x), "four queen of clothes", "fork way nope close") is None
    x = read_wav(AUDIO / "fc_back_0.wav").astype(np.float32) / 32768.0
    assert rescorer.choose(whisper.encode(x), "back", "that's it") is None  # never an answer made up
    if HAS_TTS:
        from placemate.drivers.speech.synth import speak, with_noise

        x = with_noise(speak("on there", "en-us"), 25.0, seed=3).astype(np.float32) / 32768.0
        assert rescorer.choose(whisper.encode(x), "i'm there", "on there") == "on there"


def test_the_gate_rejects_what_whisper_doubts(whisper: WhisperRecognizer) -> None:
    strict = WhisperRecognizer(OBJECTS, SYNONYMS, WhisperConfig(min_logprob=-0.01))
    (h,) = strict.utterances(read_wav(AUDIO / "tflm_yes_1000ms.wav"))
    assert h.rejected.startswith("unsure")
    sure_of_nothing = WhisperRecognizer(OBJECTS, SYNONYMS, WhisperConfig(min_answer_logprob=-0.01))
    (h,) = sure_of_nothing.utterances(read_wav(AUDIO / "tflm_yes_1000ms.wav"))
    assert not h.rejected and not h.answer_ok


class FakeNode:
    """Collects what the listener publishes (pure logic under test, no bus)."""

    def __init__(self) -> None:
        self.published: list[Any] = []

    def publish(self, msg: Any) -> None:
        self.published.append(msg)


def test_an_answer_the_recogniser_is_unsure_of_is_dropped_and_counted() -> None:
    node = FakeNode()
    listener = Listener(node, ("cup",), "box", {})  # type: ignore[arg-type]
    now = time.time()
    listener.on_heard(Heard("yes", 0.3, now, now + 0.5, time.monotonic(), answer_ok=False))
    listener.on_heard(Heard("left", 0.3, now, now + 0.5, time.monotonic(), answer_ok=False))
    # the second recogniser heard "not quite" where the first heard "that's right"
    listener.on_heard(Heard("that's right", 0.9, now, now + 0.5, time.monotonic(), check="not quite"))
    listener.on_heard(Heard("no", 0.9, now, now + 0.5, time.monotonic(), check="no"))
    expressions = [m for m in node.published if isinstance(m, Expression)]
    assert [e.text for e in expressions] == ["left", "no"]  # a direction needs no second opinion
    assert listener.stats()["unsure"] == 2


def test_wav_driver_uses_whisper_by_default(tmp_path: Path) -> None:
    clips = tmp_path / "clips"
    clips.mkdir()
    for name in ("fc_right.wav", "ps_forever_input_2_16k.wav", "tflm_no_1000ms.wav", "tflm_yes_1000ms.wav"):
        shutil.copy(AUDIO / name, clips / name)
    config = WavSpeechConfig(path=str(clips), realtime=False)
    assert config.recognizer == "whisper"
    scene = SceneInfo(objects={o: (0.5, 0.5) for o in OBJECTS}, table=TableConfig(), synonyms=SYNONYMS)
    driver = make_speech(config, scene, tmp_path)
    heard: list[Heard] = []
    done = threading.Event()

    def on_heard(h: Heard) -> None:
        heard.append(h)
        if len(heard) == 4:
            done.set()

    driver.start(on_heard)
    try:
        assert done.wait(60), [h.text for h in heard]
    finally:
        driver.close()
    assert [h.text for h in heard] == ["right", "feels like these days go on forever", "no", "yes"]
    assert parse(heard[1].text, OBJECTS) == Expression(heard[1].text, None, ())


def test_recognizer_field_is_checked() -> None:
    with pytest.raises(ValueError, match="^recognizer: must be one of whisper, moonshine, pocketsphinx, "):
        WavSpeechConfig(path="x.wav", recognizer="sphinx")
    with pytest.raises(ValueError, match="^max_no_speech: "):
        WavSpeechConfig(path="x.wav", max_no_speech=2.0)


def test_real_clips_are_split_into_disjoint_parts() -> None:
    rows = [line.split("\t") for line in (AUDIO / "clips.tsv").read_text().splitlines()
            if line and not line.startswith("#")]
    names = [r[0] for r in rows]
    assert len(names) == len(set(names)) and set(names) == {p.name for p in AUDIO.glob("*.wav")}
    parts = {r[3] for r in rows}
    assert parts == {"tuning", "reporting", "none"}
    for r in rows:
        assert r[2] in ("command", "unrelated", "noise"), r
        assert len(read_wav(AUDIO / r[0])) > RATE // 2


def test_the_model_is_a_local_folder_never_a_download(whisper: WhisperRecognizer) -> None:
    import os

    from placemate.drivers.speech.whisper import model_path

    folder = Path(model_path())
    assert (folder / "model.bin").is_file() and (folder / "tokenizer.json").is_file()
    assert os.environ["HF_HUB_OFFLINE"] == "1"  # set by the recogniser: the hub stays offline


def test_a_bare_answer_whisper_finds_nearly_as_likely_as_a_direction_word_is_dropped(
        whisper: WhisperRecognizer) -> None:
    """A real, noisy "left", cut 0.1 s after its end as an endpointer may cut it, that the
    prompt makes Whisper write as "that's it" (pocketsphinx hears "yes"): without the prompt
    "left" scores close to it, so the answer is not taken; a real "yes" and "no" lead every
    direction word by far."""
    left = read_wav(AUDIO / "fc2_left_1.wav")[: int(0.64 * RATE)]
    h = whisper.decode(left.astype("<i2").tobytes())
    assert h is not None and h.text == "that's it" and not h.rejected
    assert not h.answer_ok
    for clip, answer in (("tflm_yes_1000ms.wav", "yes"), ("tflm_no_1000ms.wav", "no")):
        x = read_wav(AUDIO / clip).astype(np.float32) / 32768.0
        assert whisper.rescorer.answer_lead(whisper.encode(x), answer) > 3.0, clip


def test_whole_utterances_are_those_that_need_nothing_more(whisper: WhisperRecognizer) -> None:
    x = read_wav(AUDIO / "tflm_yes_1000ms.wav").astype(np.float32) / 32768.0
    encoded = whisper.encode(x)

    def whole(text: str, logprob: float = -0.3) -> bool:
        return whisper.whole_utterance(Decoded(text, logprob, 0.01, encoded))

    assert whole("no") and whole("behind the cup") and whole("no, not there")
    assert not whole("left")  # may begin "left of the cup"
    assert not whole("to the left of") and not whole("a bit")
    assert not whole("")
    assert not whole("behind the cup", logprob=-2.0)  # the gate would reject it


def test_a_whole_utterance_closes_without_the_rest_of_the_silence(whisper: WhisperRecognizer) -> None:
    """A real "no" and a second of quiet: once the decode begun at the pause has finished and
    reads as whole, the next frame closes the utterance, long before the silence would."""
    rng = np.random.default_rng(2)
    no = read_wav(AUDIO / "tflm_no_1000ms.wav").astype(np.float64)
    pcm = np.clip(np.concatenate([no, rng.normal(0, 10, RATE)]), -32768, 32767).astype("<i2")
    stream = whisper.stream()
    n = stream.frame_samples
    for i in range(0, len(pcm) - n + 1, n):
        h = stream.push(pcm[i : i + n].tobytes())
        if whisper._decoding is not None:
            whisper._decoding.result(timeout=30)  # the decode ahead has finished
        if h is not None:
            break
    assert h is not None and h.text == "no"
    closed_at = (i + n) / RATE
    silence = stream.endpointer.window
    assert closed_at < h.end + silence - 0.05


@pytest.mark.parametrize(("clip", "affirm"), [("tflm_yes_1000ms.wav", True), ("tflm_no_1000ms.wav", False)])
def test_the_answer_check_hears_real_answers_without_second_passes(whisper: WhisperRecognizer, clip: str,
                                                                   affirm: bool) -> None:
    # the check skips pocketsphinx's passes after the utterance's end (their time)
    assert whisper.checker is not None and not whisper.checker.config.second_passes
    h = whisper.checker.decode(read_wav(AUDIO / clip).astype("<i2").tobytes())
    assert h is not None and h.accepted and parse(h.text, OBJECTS, SYNONYMS).affirm is affirm
