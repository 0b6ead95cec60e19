"""Decoding ahead: a transcriber starts on an utterance when the speech pauses, throws that
away when the speech goes on, and gives the text of the audio up to the pause (as decoding
that audio at once would) and the same span as decoding at the end; the answer check runs
whenever the parser could find an answer in the text."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest

from placemate.drivers.speech.recognizer import RATE, Hearing, RecognizerConfig, Stream, read_wav
from placemate.drivers.speech.transcriber import Transcribing, may_hold_answer
from placemate.processes.speech.parser import parse
from placemate.runtime.messages import ROBOT_REF, Ref
from placemate.runtime.vocabulary import NO_HEARD_AS, SPOKEN, sentence
from tests.unit.speech.test_parser import OBJECTS, SYNONYMS, TABLE

AUDIO = Path(__file__).resolve().parents[2] / "data" / "audio"

pytestmark = pytest.mark.timeout(60)


class Lengths(Transcribing):
    """A transcriber whose text is the length of the audio it was given (pure logic: the
    stream, the pauses and the worker thread are real)."""

    def __init__(self, speculative: bool) -> None:
        super().__init__((), None, RecognizerConfig(), answer_check=False, cache_dir=None)
        self.speculative = speculative
        self.decoded: list[int] = []  # samples of every decode, in the order they ran
        self.pauses = self.resumes = 0

    def pause(self) -> None:
        self.pauses += 1
        super().pause()

    def resume(self) -> None:
        self.resumes += self._decoding is not None
        super().resume()

    def transcribe(self, x: np.ndarray) -> str:
        self.decoded.append(len(x))
        return f"{len(x)} samples"

    def finish(self, start: float = 0.0, end: float = 0.0) -> Hearing | None:
        x = self.take_audio()
        return None if x is None else Hearing(self.transcribed(x), 1.0, start, end)


def yes_pause_no() -> np.ndarray:
    """A real "yes", 0.18 s of quiet (longer than a pause, shorter than the endpointer's
    window: one utterance), a real "no", then silence."""
    rng = np.random.default_rng(3)
    yes = read_wav(AUDIO / "tflm_yes_1000ms.wav")[: int(0.93 * RATE)].astype(np.float64)
    no = read_wav(AUDIO / "tflm_no_1000ms.wav")[int(0.45 * RATE) :].astype(np.float64)
    parts = [yes, rng.normal(0, 10, int(0.18 * RATE)), no, rng.normal(0, 10, RATE // 2)]
    return np.clip(np.concatenate(parts), -32768, 32767).astype(np.int16)


def heard(recognizer: Transcribing, samples: np.ndarray) -> list[Hearing]:
    return list(recognizer.utterances(samples))


def test_a_pause_inside_an_utterance_is_decoded_ahead_and_thrown_away() -> None:
    ahead = Lengths(speculative=True)
    (h,) = heard(ahead, yes_pause_no())
    assert ahead.pauses == 2 and ahead.resumes == 1  # after "yes" (speech went on), after "no"
    assert len(ahead.decoded) in (1, 2)  # the first may be dropped before it started
    assert h.text == f"{ahead.decoded[-1]} samples"  # the decode begun after "no"
    # it ends `pause_frames` frames into the silence after "no" (the span ends one frame
    # into it), not 10 frames in, where the endpointer closed the utterance
    endpointer = Stream(ahead).endpointer
    assert ahead.decoded[-1] / RATE - (h.end - h.start) == pytest.approx(
        (endpointer.pause_frames - 1) * endpointer.frame_length)


def test_decoding_at_the_end_decodes_once_and_the_span_is_the_same() -> None:
    """The span (which the own-voice guard compares with the robot's speech) does not
    depend on decoding ahead; decoding at the end takes the audio up to the close."""
    samples = yes_pause_no()
    ahead, at_end = Lengths(speculative=True), Lengths(speculative=False)
    (a,), (b,) = heard(ahead, samples), heard(at_end, samples)
    assert (a.start, a.end) == (b.start, b.end)
    assert at_end.pauses == 2 and at_end.resumes == 0 and len(at_end.decoded) == 1
    frame = Stream(at_end).frame_samples / RATE
    assert at_end.decoded[0] / RATE - (b.end - b.start) == pytest.approx(9 * frame)


def test_the_stream_ending_in_speech_decodes_all_of_it() -> None:
    """No pause before the end of the stream: everything heard is decoded."""
    samples = read_wav(AUDIO / "fc_right.wav")  # loud to its last frame
    ahead = Lengths(speculative=True)
    (h,) = heard(ahead, samples)
    assert ahead.pauses == 0 and h.text == f"{ahead.decoded[0]} samples"
    assert ahead.decoded[0] == pytest.approx((h.end - h.start) * RATE, abs=1)


def test_the_answer_check_runs_whenever_the_parser_finds_an_answer() -> None:
    rng = random.Random(7)
    refs = [Ref(d, o) for d in SPOKEN.objects for o in OBJECTS] + [Ref(d, ROBOT_REF) for d in SPOKEN.robot]
    texts = [t for t, _, _ in TABLE] + [
        sentence(rng.choice([True, False, None]), tuple(rng.sample(refs, rng.choice([0, 1, 2]))), SPOKEN, rng) or "yes"
        for _ in range(400)
    ] + [f"{w}, left of the cup" for w in NO_HEARD_AS]
    answers = [t for t in texts if parse(t, OBJECTS, SYNONYMS).affirm is not None]
    assert len(answers) > 200
    assert all(may_hold_answer(t) for t in answers)
    # nothing to check in a sentence without an answer: pocketsphinx's final search is skipped
    assert not may_hold_answer("to the left of the cup, and in front of the bowl")
    assert not may_hold_answer("the weather is lovely this morning")


def test_real_whisper_decoding_ahead_gives_the_text_of_the_audio_up_to_the_pause(tmp_path: Path) -> None:
    pytest.importorskip("faster_whisper", reason="needs the whisper extra: pip install 'placemate[whisper]'")
    from placemate.drivers.speech.whisper import WhisperConfig, WhisperRecognizer

    samples = yes_pause_no()
    lengths = Lengths(speculative=True)
    (span,) = heard(lengths, samples)
    start = round(span.start * RATE)
    up_to_pause = samples[start : start + lengths.decoded[-1]].astype(np.float32) / 32768.0
    # the same endpointer as `Lengths`; fed as fast as it goes, the speech after the pause
    # comes long before the decode could close the utterance early
    whisper = WhisperRecognizer(OBJECTS, SYNONYMS, WhisperConfig(endpointer=RecognizerConfig()), tmp_path)
    (h,) = heard(whisper, samples)
    assert (h.start, h.end) == (span.start, span.end)
    assert h.text == whisper.transcribe(up_to_pause).text and parse(h.text, OBJECTS).affirm is not None
