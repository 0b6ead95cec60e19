"""Open-vocabulary recognition with Moonshine tiny (English), from the `moonshine-voice` package.

Like Whisper it writes the words actually said, so speech outside the vocabulary comes out
as other words and the parser finds nothing in it. It is several times faster than Whisper
tiny.en but gives no confidence, so nothing is rejected by a gate: a yes/no is checked by
pocketsphinx with the placing vocabulary as for Whisper (`answer_check`; the speech process
drops the answer when pocketsphinx hears the opposite one).

`moonshine-voice` 0.0.73 ships the English model inside its wheel (later versions download
it): the model is loaded from the installed package's folder and nothing is downloaded at
run time. Moonshine's own voice-activity detector is turned off (threshold 0): utterances
are cut by the endpointer (`endpointer.py`; the same `Stream` as the other recognisers) and
each is transcribed whole once it ends. The model is loaded once per process.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from placemate.drivers.speech.recognizer import RATE, Hearing, RecognizerConfig
from placemate.drivers.speech.transcriber import Transcribing, plain

_model: Any = None
_model_lock = threading.Lock()  # loading, and one transcription at a time


@dataclass(frozen=True)
class MoonshineConfig:
    answer_check: bool = True  # decode an utterance that may hold an answer with pocketsphinx too
    endpointer: RecognizerConfig = RecognizerConfig(endpointer="silero")


def _transcriber() -> Any:
    global _model
    try:
        from moonshine_voice import ModelArch, get_model_path
        from moonshine_voice.transcriber import Transcriber
    except ImportError:
        raise ValueError("recognizer: moonshine needs the `moonshine` extra (moonshine-voice "
                         "0.0.73, which ships the English model): pip install "
                         "'placemate[moonshine]'") from None
    with _model_lock:
        if _model is None:
            path = Path(get_model_path("tiny-en"))
            if not (path / "encoder_model.ort").is_file():
                raise ValueError(f"recognizer: moonshine's tiny English model is not in {path}; "
                                 "install moonshine-voice==0.0.73 (later versions download it)")
            # the endpointer has cut the utterance: Moonshine's own detector must not split it
            _model = Transcriber(str(path), ModelArch.TINY,
                                 options={"vad_threshold": "0.0", "identify_speakers": "false"})
        return _model


class MoonshineRecognizer(Transcribing):
    """Moonshine tiny behind the same begin/feed/finish/stream calls as `Recognizer`."""

    def __init__(self, objects: Sequence[str], synonyms: Mapping[str, str] | None,
                 config: MoonshineConfig, cache_dir: Path | None = None) -> None:
        super().__init__(objects, synonyms, config.endpointer, config.answer_check, cache_dir)
        self.model = _transcriber()

    def finish(self, start: float = 0.0, end: float = 0.0) -> Hearing | None:
        x = self.take_audio()
        if x is None:
            return None
        text = self.transcribe(x)
        if not text:
            return None
        check = self.answer_check(text, start, end)
        return Hearing(text, 1.0, start, end, check=check)

    def transcribe(self, x: np.ndarray) -> str:
        """The text of float audio, as the parser's words."""
        with _model_lock:
            transcript = self.model.transcribe_without_streaming(x.tolist(), RATE)
        return plain(", ".join(line.text for line in transcript.lines if line.text.strip()))

