"""The endpointers on real recordings: where the speech of a real "yes" starts and ends, steady
noise that is no speech, two words with a short gap that stay one utterance, and frames of the
wrong size."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from placemate.drivers.speech import synth
from placemate.drivers.speech.endpointer import RATE, PocketsphinxEndpointer, SileroEndpointer
from placemate.drivers.speech.recognizer import Hearing, RecognizerConfig, Stream, read_wav

AUDIO = Path(__file__).resolve().parents[2] / "data" / "audio"

pytestmark = pytest.mark.timeout(60)


def spans(endpointer: SileroEndpointer | PocketsphinxEndpointer, samples: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) of every utterance the endpointer closes, in seconds."""
    n = endpointer.frame_samples
    out = []
    for i in range(0, len(samples) - n + 1, n):
        was = endpointer.in_speech
        endpointer.process(samples[i : i + n].astype("<i2").tobytes())
        if was and not endpointer.in_speech:
            out.append((endpointer.speech_start, endpointer.speech_end))
    return out


def last_sound(recording: np.ndarray) -> float:
    return synth.last_sound(recording, level=0.1)  # above the recordings' noise floor


def quiet(seconds: float, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(0, 10, int(seconds * RATE))


def test_silero_closes_a_real_yes_soon_after_its_last_sound() -> None:
    yes = read_wav(AUDIO / "tflm_yes_1000ms.wav").astype(np.float64)
    samples = np.concatenate([quiet(0.5), yes, quiet(1.0)]).astype(np.int16)
    [(start, end)] = spans(SileroEndpointer(0.5, 0.2, 0.1), samples)
    assert 0.5 - 0.05 <= start <= 0.5 + last_sound(yes)
    # the end within a few 32 ms frames of the last loud sound, not the whole clip's length
    assert abs(end - (0.5 + last_sound(yes))) < 0.15


def test_silero_hears_no_speech_in_recorded_noise() -> None:
    noise = read_wav(AUDIO / "tflm_noise_1000ms.wav")
    assert spans(SileroEndpointer(0.5, 0.2, 0.1), np.tile(noise, 3)) == []


def test_a_gap_shorter_than_the_silence_keeps_one_utterance() -> None:
    """A real "yes", 0.12 s of quiet, a real "no": one utterance with a 0.2 s silence, two
    when the silence that ends an utterance is shorter than the gap."""
    yes = read_wav(AUDIO / "tflm_yes_1000ms.wav")[: int(0.93 * RATE)].astype(np.float64)
    no = read_wav(AUDIO / "tflm_no_1000ms.wav")[int(0.45 * RATE) :].astype(np.float64)
    samples = np.concatenate([quiet(0.3), yes, quiet(0.12), no, quiet(1.0)]).astype(np.int16)
    assert len(spans(SileroEndpointer(0.5, 0.3, 0.1), samples)) == 1
    assert len(spans(SileroEndpointer(0.5, 0.064, 0.064), samples)) == 2


def test_frames_of_another_size_are_refused() -> None:
    with pytest.raises(ValueError, match="512 samples"):
        SileroEndpointer(0.5, 0.2, 0.1).process(b"\0\0" * 480)


class Recording:
    """A recogniser that keeps the spans it is asked to finish (pure logic)."""

    def __init__(self, config: RecognizerConfig) -> None:
        self.config = config
        self.pauses = 0

    def begin(self) -> None:
        pass

    def feed(self, pcm: bytes) -> None:
        pass

    def pause(self) -> None:
        self.pauses += 1

    def finish(self, start: float, end: float) -> Hearing:
        return Hearing("heard", 1.0, start, end)


@pytest.mark.parametrize("endpointer", ["silero", "pocketsphinx"])
def test_the_stream_cuts_one_utterance_with_either_endpointer(endpointer: str) -> None:
    yes = read_wav(AUDIO / "tflm_yes_1000ms.wav").astype(np.float64)
    samples = np.concatenate([quiet(0.5), yes, quiet(1.0)]).astype("<i2")
    rec = Recording(RecognizerConfig(endpointer=endpointer))
    stream = Stream(rec)  # type: ignore[arg-type]
    n = stream.frame_samples
    heard = [h for i in range(0, len(samples) - n + 1, n) if (h := stream.push(samples[i : i + n].tobytes()))]
    assert len(heard) == 1 and rec.pauses == 1
    assert heard[0].start < 0.5 and heard[0].end > 0.5 + last_sound(yes) - 0.05


def test_the_endpointer_fields_are_checked() -> None:
    from placemate.drivers.speech import MicSpeechConfig, WavSpeechConfig

    with pytest.raises(ValueError, match="^endpointer: must be one of silero, pocketsphinx; got 'webrtc'"):
        WavSpeechConfig(path="x.wav", endpointer="webrtc")
    with pytest.raises(ValueError, match=r"^vad_silence: must be within 0.1 \.\. 2.0 s"):
        MicSpeechConfig(vad_silence=0.05)


def test_silero_without_the_whisper_extra_says_which_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from placemate.drivers.speech import endpointer

    monkeypatch.setattr(endpointer, "_session", None)
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # as if not installed
    with pytest.raises(ValueError, match=r"needs the `whisper` extra.*endpointer = \"pocketsphinx\""):
        SileroEndpointer(0.5, 0.3, 0.064)


def test_a_quiet_no_after_a_loud_right_is_heard() -> None:
    """A loud, clipped "right", 1.5 s of a quiet room, a quieter "no", twice: four
    utterances (the model's state carried on from "right" heard the "no" at 0.46 at most)."""
    rng = np.random.default_rng(5)
    parts = []
    for clip in ["fc_right.wav", "tflm_no_1000ms.wav"] * 2:
        parts += [read_wav(AUDIO / clip).astype(np.float64), rng.normal(0, 20, int(1.5 * RATE))]
    samples = np.clip(np.concatenate(parts), -32768, 32767).astype(np.int16)
    assert len(spans(SileroEndpointer(0.5, 0.3, 0.064), samples)) == 4
