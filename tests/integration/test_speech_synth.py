"""Synthesised speech through the whole chain: espeak-ng speaks sentences built from the
vocabulary in several voices and speeds, sox adds noise, pocketsphinx recognises the audio
streamed frame by frame, the parser parses it. Expression accuracy is printed and must
be at least 85%; unrelated sentences must rarely give an expression."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from placemate.drivers.speech.recognizer import Recognizer, RecognizerConfig
from placemate.drivers.speech.synth import SPEEDS, VOICES, score, synthesized_set
from placemate.processes.speech.parser import parse

OBJECTS = ("bowl", "fork", "spoon", "cup")

pytestmark = pytest.mark.skipif(
    shutil.which("espeak-ng") is None or shutil.which("sox") is None,
    reason="needs the Debian packages espeak-ng and sox (apt-get install -y espeak-ng sox)",
)


@pytest.mark.timeout(240)
def test_synthesised_sentences_are_recognised_and_parsed(tmp_path: Path) -> None:
    samples = synthesized_set(120, OBJECTS, seed=5, snr_db=(30.0, 25.0, 20.0, 15.0), unrelated=20)
    assert len({s.voice for s in samples}) == len(VOICES) >= 5
    assert len({s.speed for s in samples}) == len(SPEEDS) >= 3
    recognizer = Recognizer(OBJECTS, {"box": "robot"}, RecognizerConfig(), tmp_path)
    result = score(samples, recognizer, lambda text: parse(text, OBJECTS))
    print(f"\nexpression accuracy {result.accuracy:.1%} ({result.correct}/{result.total}); "
          f"unrelated speech giving an expression {result.false_expression_rate:.1%} "
          f"({result.false_expressions}/{result.unrelated}); real-time factor {result.rtf:.3f}")
    for voice, (ok, n) in sorted(result.by_voice.items()):
        print(f"  {voice:14s} {ok}/{n}")
    for s, heard in result.misses:
        print(f"  miss [{s.voice} {s.speed} wpm {s.snr_db:.0f} dB] {s.text!r} -> {heard!r}")
    assert result.total == 120 and result.unrelated == 20
    assert result.accuracy >= 0.85
    assert result.false_expression_rate <= 0.2
