"""What the open-vocabulary recognisers (Whisper, Moonshine) share: the audio of one
utterance gathered while it is spoken and transcribed whole at its end, and the answer
check, in which pocketsphinx with the placing vocabulary hears the same utterance so that
a yes or a no a transcriber wrote can be confirmed (the speech process drops the answer
when pocketsphinx heard the opposite one). Both sit behind the same
begin/feed/finish/stream calls as `Recognizer`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from placemate.drivers.speech.recognizer import RATE, Recognizer, RecognizerConfig, Stream
from placemate.runtime.vocabulary import AFFIRM, PHRASES, tokens

# Words that may make an utterance a yes or a no ("right" by context).
ANSWER_WORDS = frozenset({w for phrase, (kind, _) in PHRASES.items() if kind == AFFIRM
                          for w in phrase} | {"right"})


def plain(text: str) -> str:
    """A transcriber's written text as the parser's words: lower case, sentence ends as
    commas (clause boundaries), other punctuation dropped ("Yes. Yes." -> "yes, yes")."""
    text = re.sub(r"[.!?;:]+", ",", text.lower())
    text = re.sub(r"[^a-z0-9', ]+", " ", text)
    text = re.sub(r"\s*,[\s,]*", ", ", text)
    return " ".join(text.split()).strip(", ")


class Transcribing:
    """One utterance's audio and the pocketsphinx answer check (None: no check)."""

    def __init__(self, objects: Sequence[str], synonyms: Mapping[str, str] | None,
                 endpointer: RecognizerConfig, answer_check: bool, cache_dir: Path | None) -> None:
        self.config = endpointer  # what `Stream` reads
        self.vocabulary: frozenset[str] = frozenset()  # open: any word
        self.checker = Recognizer(objects, synonyms, endpointer, cache_dir) if answer_check else None
        self._checking = False  # the checker is inside an utterance
        self._audio: list[bytes] = []

    # pocketsphinx hears each utterance while it is spoken, so that at its end only its
    # final search remains; its result is only asked for when the text may hold an answer,
    # otherwise the utterance is closed unread at the next one's start.

    def begin(self) -> None:
        self._audio = []
        if self.checker is not None:
            if self._checking:
                self.checker.finish()
            self.checker.begin()
            self._checking = True

    def feed(self, pcm: bytes) -> None:
        self._audio.append(pcm)
        if self.checker is not None:
            self.checker.feed(pcm)

    def take_audio(self) -> np.ndarray | None:
        """The utterance's audio as floats (None if under 0.1 s), and a fresh buffer."""
        pcm = b"".join(self._audio)
        self._audio = []
        if len(pcm) < 2 * (RATE // 10):
            return None
        return np.frombuffer(pcm, dtype="<i2").astype(np.float32) / 32768.0

    def answer_check(self, text: str, start: float, end: float) -> str | None:
        """What pocketsphinx heard, when `text` may hold an answer ("" if it heard nothing it
        accepts); None when there is nothing to check."""
        if self.checker is None or not ANSWER_WORDS & set(tokens(text)):
            return None
        second = self.checker.finish(start, end)
        self._checking = False
        return second.text if second is not None and second.accepted else ""

    decode = Recognizer.decode
    utterances = Recognizer.utterances

    def stream(self) -> Stream:
        return Stream(self)  # type: ignore[arg-type]
